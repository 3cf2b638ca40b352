"""The compiled forms of the built-in bodies: per-chain scalar Mountain Car and Acrobot.

Each is a [`KernelBody`][torch_ising.sampler.kernel_body.KernelBody] (step, sense, height on one
chain's float64 state row) that the compiled backends fuse into their sweep, exactly as they
run a user's body. Written operation for operation as the torch code of
[`torch_ising.envs.mountain_car`][] and [`torch_ising.envs.acrobot`][], so float64 results
agree to the rounding of cos/sin (``tests/envs/test_kernel_parity.py`` checks it on many
states). The speed sensors are the library's speed code ([`speed_bits`][]): the constants
``p`` are the body's packed constants followed by the sensor's bin edges (``EnvSpec.
kernel_form``). The functions are compiled with numba when it is installed
([`kernel_function`][]); this module imports without it.
"""

from __future__ import annotations

import math

import numpy as np

from torch_ising.sampler.kernel_body import KernelBody, kernel_function, speed_bits

__all__ = ["MOUNTAIN_CAR", "ACROBOT", "MOUNTAIN_CAR_FIELDS", "ACROBOT_FIELDS"]

PI = math.pi

#: the Mountain Car constants in ``p``, in this order (then the speed sensor's bin edges)
MOUNTAIN_CAR_FIELDS = ("force", "gravity", "min_position", "max_position", "max_speed",
                       "right_wall_stops")
#: the Acrobot constants in ``p``, in this order (then the speed sensor's bin edges)
ACROBOT_FIELDS = ("dt", "link_length_1", "link_length_2", "link_mass_1", "link_mass_2",
                  "link_com_pos_1", "link_com_pos_2", "link_moi", "gravity", "max_vel_1",
                  "max_vel_2", "book")
_MC_EDGES, _AB_EDGES = len(MOUNTAIN_CAR_FIELDS), len(ACROBOT_FIELDS)


def _pack(params: object, names: tuple[str, ...]) -> np.ndarray:
    try:
        return np.array([float(getattr(params, name)) for name in names], dtype=np.float64)
    except AttributeError as err:
        raise ValueError(f"params lack a constant the kernel needs: {err}") from None


def pack_mountain_car(params: object) -> np.ndarray:
    """float64 (6,): the MountainCarParams constants of [`MOUNTAIN_CAR_FIELDS`][]."""
    return _pack(params, MOUNTAIN_CAR_FIELDS)


def pack_acrobot(params: object) -> np.ndarray:
    """float64 (12,): the AcrobotParams constants of [`ACROBOT_FIELDS`][]."""
    return _pack(params, ACROBOT_FIELDS)


# ----- Mountain Car --------------------------------------------------------------------------
@kernel_function
def mountain_car_dynamics(x, v, a, p):
    """One Mountain Car step of scalars (x, v) with action a -> (x, v)."""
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


@kernel_function
def mountain_car_step(state, a, p):
    """One chain's step in place: state (2,) = [x, v]."""
    state[0], state[1] = mountain_car_dynamics(state[0], state[1], a, p)


@kernel_function
def mountain_car_sense(state, p, out):
    """The speed sensor: bits of the bin of v (edges after the 6 constants of ``p``)."""
    speed_bits(state[1], p[_MC_EDGES:], out)


@kernel_function
def mountain_car_height(state, p):
    """y = sin(3x), the authors' code's height (``mountain_car.height``, form "code")."""
    return math.sin(3 * state[0])


# ----- Acrobot -------------------------------------------------------------------------------
@kernel_function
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


@kernel_function
def _wrap(x, m, M):
    diff = M - m
    while x > M:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@kernel_function
def acrobot_dynamics(th1, th2, w1, w2, a, p):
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


@kernel_function
def acrobot_step(state, a, p):
    """One chain's step in place: state (4,) = [theta1, theta2, dtheta1, dtheta2]."""
    state[0], state[1], state[2], state[3] = acrobot_dynamics(state[0], state[1], state[2],
                                                              state[3], a, p)


@kernel_function
def acrobot_sense(state, p, out):
    """The speed sensor: bits of the bin of dtheta1 (edges after the 12 constants of ``p``)."""
    speed_bits(state[2], p[_AB_EDGES:], out)


@kernel_function
def acrobot_height(state, p):
    """y = -cos(theta1) - cos(theta1 + theta2), the tip's height."""
    return -math.cos(state[0]) - math.cos(state[1] + state[0])


def acrobot_without_noise(params: object) -> bool:
    """Whether the compiled Acrobot is the body under ``params``: not with torque noise on
    (the torch step draws it from the chain's generator)."""
    return float(getattr(params, "torque_noise_max", 0.0)) <= 0.0


#: Mountain Car's compiled form
MOUNTAIN_CAR = KernelBody(step=mountain_car_step, sense=mountain_car_sense,
                          height=mountain_car_height, pack=pack_mountain_car)
#: the Acrobot's compiled form (none under torque noise)
ACROBOT = KernelBody(step=acrobot_step, sense=acrobot_sense, height=acrobot_height,
                     pack=pack_acrobot, describes=acrobot_without_noise)
