"""Scalar (per chain) forms of the built-in environments, the speed encoder and motor decoder.

Written operation for operation as the torch code in `envs` so float64 results agree to
rounding of cos/sin; the speed sensor bins against the same float64 edges as
``torch_ising.envs.coding``. Constants arrive packed in a float64 array (see `pack_env`), because a
compiled kernel cannot take a dataclass. Env kinds: 0 Mountain Car, 1 Acrobot; a registered body
names its kind (a key of `ENV_KINDS`) in ``EnvSpec.kernel_kind`` ([`torch_ising.envs.registry`][]),
which is how the backends find the kernel form of a body.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

MOUNTAIN_CAR, ACROBOT = 0, 1
#: kernel kind name (``EnvSpec.kernel_kind``) -> the integer the kernels branch on
ENV_KINDS = {"mountain_car": MOUNTAIN_CAR, "acrobot": ACROBOT}
STATE_DIMS = {MOUNTAIN_CAR: 2, ACROBOT: 4}
PI = math.pi

_MC_FIELDS = ("force", "gravity", "min_position", "max_position", "max_speed",
              "right_wall_stops")
_AB_FIELDS = ("dt", "link_length_1", "link_length_2", "link_mass_1", "link_mass_2",
              "link_com_pos_1", "link_com_pos_2", "link_moi", "gravity", "max_vel_1",
              "max_vel_2", "book")


def pack_env(kind: int, env_params: object) -> np.ndarray:
    """The constants of ``env_params`` (a MountainCarParams / AcrobotParams) as float64 (P,)."""
    names = _MC_FIELDS if kind == MOUNTAIN_CAR else _AB_FIELDS
    try:
        return np.array([float(getattr(env_params, name)) for name in names], dtype=np.float64)
    except AttributeError as err:
        raise ValueError(f"env_params lacks a constant the kernel needs: {err}") from None


@njit(cache=True)
def mountain_car_step(x, v, a, p):
    """One Mountain Car step of scalars (x, v) with action a; p from `pack_env`."""
    force, gravity, lo, hi, vmax = p[0], p[1], p[2], p[3], p[4]
    v = v + (a * force + math.cos(3 * x) * (-gravity))
    v = min(max(v, -vmax), vmax)
    x = x + v
    x = min(max(x, lo), hi)
    if x == lo and v < 0:
        v = 0.0
    if p[5] != 0.0 and x == hi and v > 0:
        v = 0.0
    return x, v


@njit(cache=True)
def acrobot_dsdt(theta1, theta2, dtheta1, dtheta2, a, p):
    """Time derivative of the Acrobot state (gymnasium's ``_dsdt``, same term order)."""
    m1, m2, l1 = p[3], p[4], p[1]
    lc1, lc2 = p[5], p[6]
    I1 = p[7]
    I2 = p[7]
    g = p[8]
    cos, sin = math.cos, math.sin
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * cos(theta2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * cos(theta2)) + I2
    phi2 = m2 * lc2 * g * cos(theta1 + theta2 - PI / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * cos(theta1 - PI / 2)
        + phi2
    )
    if p[11] != 0.0:
        ddtheta2 = (
            a + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * sin(theta2) - phi2
        ) / (m2 * lc2**2 + I2 - d2**2 / d1)
    else:
        ddtheta2 = (a + d2 / d1 * phi1 - phi2) / (m2 * lc2**2 + I2 - d2**2 / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2


@njit(cache=True)
def _wrap(x, m, M):
    diff = M - m
    while x > M:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@njit(cache=True)
def acrobot_step(th1, th2, w1, w2, a, p):
    """One RK4 Acrobot step of scalars (gymnasium's ``rk4`` + wrap + clip)."""
    dt = p[0]
    dt2 = dt / 2.0
    k10, k11, k12, k13 = acrobot_dsdt(th1, th2, w1, w2, a, p)
    k20, k21, k22, k23 = acrobot_dsdt(th1 + dt2 * k10, th2 + dt2 * k11, w1 + dt2 * k12,
                                      w2 + dt2 * k13, a, p)
    k30, k31, k32, k33 = acrobot_dsdt(th1 + dt2 * k20, th2 + dt2 * k21, w1 + dt2 * k22,
                                      w2 + dt2 * k23, a, p)
    k40, k41, k42, k43 = acrobot_dsdt(th1 + dt * k30, th2 + dt * k31, w1 + dt * k32,
                                      w2 + dt * k33, a, p)
    th1 = th1 + dt / 6.0 * (k10 + 2 * k20 + 2 * k30 + k40)
    th2 = th2 + dt / 6.0 * (k11 + 2 * k21 + 2 * k31 + k41)
    w1 = w1 + dt / 6.0 * (k12 + 2 * k22 + 2 * k32 + k42)
    w2 = w2 + dt / 6.0 * (k13 + 2 * k23 + 2 * k33 + k43)
    th1 = _wrap(th1, -PI, PI)
    th2 = _wrap(th2, -PI, PI)
    w1 = min(max(w1, -p[9]), p[9])
    w2 = min(max(w2, -p[10]), p[10])
    return th1, th2, w1, w2


@njit(cache=True)
def env_step(kind, env, a, p):
    """Advance one chain's env state ``env`` (D,) in place with action a."""
    if kind == MOUNTAIN_CAR:
        env[0], env[1] = mountain_car_step(env[0], env[1], a, p)
    else:
        env[0], env[1], env[2], env[3] = acrobot_step(env[0], env[1], env[2], env[3], a, p)


@njit(cache=True)
def env_speed(kind, env):
    """The sensed speed: Mountain Car v, Acrobot dtheta1."""
    if kind == MOUNTAIN_CAR:
        return env[1]
    return env[2]


@njit(cache=True)
def env_height(kind, env, height_offset, height_scale):
    """Height y: Mountain Car offset + scale sin(3x); Acrobot -cos th1 - cos(th1 + th2)."""
    if kind == MOUNTAIN_CAR:
        s = math.sin(3 * env[0])
        if height_offset == 0.0 and height_scale == 1.0:
            return s
        return height_offset + height_scale * s
    return -math.cos(env[0]) - math.cos(env[1] + env[0])


@njit(cache=True)
def speed_bin(speed, edges):
    """Bin index of ``speed``: the number of bin edges (``torch_ising.envs.coding.speed_bin_edges``,
    float64, increasing) at or below it. Comparisons are exact, so this reads the same bin as
    the torch encoder for every float64 speed, on every device."""
    k = 0
    for j in range(edges.shape[0]):
        k += speed >= edges[j]
    return k


@njit(cache=True)
def encode_bit(k, bit, n_bits):
    """Sensor input 2b - 1 of bit ``bit`` (0 = most significant) of bin index k."""
    return 2.0 * ((k >> (n_bits - 1 - bit)) & 1) - 1.0


@njit(cache=True)
def decode_motors(s, motor_units):
    """Action in {-1, 0, +1}: mean of the motor spins rounded, ties to even (envs.coding)."""
    total = 0
    for m in range(motor_units.shape[0]):
        total += 1 if s[motor_units[m]] > 0 else -1
    if 2 * abs(total) > motor_units.shape[0]:
        return 1.0 if total > 0 else -1.0
    return 0.0
