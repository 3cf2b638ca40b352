"""CartPole as a user-style body: batched torch functions, a compiled form, one registration.

This module is the worked example of adding a body (README "Extending"): it uses only the
public registry ([`EnvSpec`][], [`register_env`][]) and [`KernelBody`][], as a user's
module would, and is registered as ``"cartpole"`` when imported (``import torch_ising.envs``
does it, after the paper's two bodies, so ``torch-ising train --env cartpole`` works; the
paper's reproduction stages name their bodies and never run it).

State (B, 4), float64 by default: ``[x, x_dot, theta, theta_dot]``, theta = 0 upright, theta > 0
leaning towards +x. Action (B,) in {-1, 0, +1}: push with force ``action * force_mag`` (gymnasium's
discrete 0 / 1 are -1 / +1; 0, no push, is ours).

Dynamics: gymnasium's ``CartPoleEnv.step`` (CartPole-v1: gravity 9.8, cart 1 kg, pole 0.1 kg,
half-length 0.5, force 10 N, tau 0.02 s, the ``euler`` integrator), in the same operation order
so float64 agrees with gymnasium step for step while the pole is within its termination limits
(tested). What differs, chosen so that the pole can swing all the way round and an episode
never ends (the paper's bodies never terminate either):

* no termination: theta is wrapped into [-pi, pi) after each step (``theta - 2 pi floor((theta
  + pi) / 2 pi)``, exactly theta when it is already in range);
* walls at ``|x| = x_limit`` (2.4, gymnasium's termination distance): x is clipped to them and a
  cart at a wall moving into it stops (x_dot = 0), as Mountain Car's walls stop the car;
* theta_dot is clipped to ``max_angular_speed`` (8 pi rad/s; a bound on the state, so a step
  turns the pole by less than a full turn and the wrap above is exact; not reached by a 10 N
  cart in practice).

Sensors (4 units, first listed first): bit 1 the pole's side (+1 when theta > 0), bit 2 whether
it is above the horizontal (+1 when |theta| < pi/2), bits 3-4 theta_dot in 4 uniform bins of
[-sense_angular_speed, sense_angular_speed] (2 pi rad/s; the bin index written MSB first, as
``envs.coding``'s speed code; faster speeds fall in the end bins). Why: the paper's agents feel
only a speed; a pole must also be told where it is, and side + up/down + swing direction and
speed is the least that lets a controller both pump energy into the swing and catch it at the
top, in the paper's 4 sensor bits. Every comparison is on the state itself (no sin/cos), so the
torch and compiled sensors read the same bits for every state.

Motors: 2 units, decoded by the library's rule (``envs.coding.decode_motors``): both +1 push
right, both -1 push left, otherwise no push. Height y = cos(theta): 1 upright, -1 hanging.
``goal_reached``: the pole within ``goal_angle`` (12 degrees, gymnasium's limit) of upright.

Presets: ``"swing_up"`` (default: the pole starts hanging, theta ~ pi + U[-0.05, 0.05], the rest
U[-0.05, 0.05]) and ``"classic"`` (gymnasium's reset: all four U[-0.05, 0.05]).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
import torch

from torch_ising.envs._checks import check_action, check_batch_size, check_state
from torch_ising.envs.registry import DifficultyProtocol, EnvSpec, register_env
from torch_ising.sampler.kernel_body import KernelBody

__all__ = ["CartPoleParams", "STATE_DIM", "reset", "step", "observation", "height", "sense",
           "sensor_speed", "sensor_range", "goal_reached", "terminated", "state_bounds",
           "pack", "KERNEL", "SPEC"]

STATE_DIM = 4
NAME = "cartpole"
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class CartPoleParams:
    """Every constant of the CartPole body (gymnasium's CartPole-v1 physics; see the module
    docstring for the walls, the wrap and the sensors). ``start_theta``: the centre of the
    start angle (pi: hanging; 0: upright); every coordinate starts within ``start_spread``
    of its centre."""

    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5  # half the pole's length, as gymnasium
    force_mag: float = 10.0
    tau: float = 0.02
    x_limit: float = 2.4
    max_angular_speed: float = 8 * math.pi
    sense_angular_speed: float = 2 * math.pi
    goal_angle: float = 12 * 2 * math.pi / 360
    start_theta: float = math.pi
    start_spread: float = 0.05

    def __post_init__(self) -> None:
        for name in ("masscart", "masspole", "length", "tau", "x_limit", "max_angular_speed",
                     "sense_angular_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def swing_up(cls) -> CartPoleParams:
        """The pole starts hanging down: the controller must swing it up (default)."""
        return cls()

    @classmethod
    def classic(cls) -> CartPoleParams:
        """Gymnasium's start: every coordinate U[-0.05, 0.05], the pole nearly upright."""
        return cls(start_theta=0.0)


def reset(params: CartPoleParams, batch_size: int, generator: torch.Generator | None = None,
          dtype: torch.dtype = torch.float64, device: torch.device | str | None = None
          ) -> torch.Tensor:
    """Start states (B, 4): each coordinate its centre (0, or ``start_theta`` for theta)
    + U[-start_spread, start_spread], theta wrapped into [-pi, pi)."""
    check_batch_size(batch_size)
    if generator is not None and device is None:
        device = generator.device
    u = torch.rand(batch_size, STATE_DIM, dtype=dtype, device=device, generator=generator)
    state = (2 * u - 1) * params.start_spread
    state[:, 2] = _wrap(state[:, 2] + params.start_theta)
    return state


def _wrap(theta: torch.Tensor) -> torch.Tensor:
    # exactly theta inside [-pi, pi): floor(...) is 0 there and theta - 0.0 == theta
    return theta - TWO_PI * torch.floor((theta + math.pi) / TWO_PI)


def step(state: torch.Tensor, action: torch.Tensor, params: CartPoleParams, *,
         check: bool = True) -> torch.Tensor:
    """Advance every cart one step. state (B, 4), action (B,) in {-1, 0, +1} -> (B, 4)."""
    if check:
        check_state(state, STATE_DIM, NAME)
        a = check_action(action, state)
    else:
        a = action.to(state.dtype)
    x, x_dot, theta, theta_dot = state.unbind(1)
    total_mass = params.masspole + params.masscart
    polemass_length = params.masspole * params.length
    force = a * params.force_mag
    costheta, sintheta = torch.cos(theta), torch.sin(theta)
    # gymnasium's expressions, same grouping, so float64 results match it bit for bit
    temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass
    thetaacc = (params.gravity * sintheta - costheta * temp) / (
        params.length * (4.0 / 3.0 - params.masspole * (costheta * costheta) / total_mass))
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    x = x + params.tau * x_dot
    x_dot = x_dot + params.tau * xacc
    theta = theta + params.tau * theta_dot
    theta_dot = theta_dot + params.tau * thetaacc
    # ours: no termination; walls, the wrap and the angular speed bound
    x = torch.clamp(x, -params.x_limit, params.x_limit)
    zero = torch.zeros_like(x_dot)
    x_dot = torch.where(((x == -params.x_limit) & (x_dot < 0))
                        | ((x == params.x_limit) & (x_dot > 0)), zero, x_dot)
    theta_dot = torch.clamp(theta_dot, -params.max_angular_speed, params.max_angular_speed)
    return torch.stack((x, x_dot, _wrap(theta), theta_dot), dim=1)


def observation(state: torch.Tensor, params: CartPoleParams) -> torch.Tensor:
    """Observation (B, 4) = the state (as gymnasium's)."""
    check_state(state, STATE_DIM, NAME)
    return state.clone()


def height(state: torch.Tensor, params: CartPoleParams) -> torch.Tensor:
    """(B,) cos(theta): 1 with the pole upright, -1 hanging."""
    check_state(state, STATE_DIM, NAME)
    return torch.cos(state[:, 2])


def sense(state: torch.Tensor, params: CartPoleParams) -> torch.Tensor:
    """Sensor inputs (B, 4) in {-1, +1} (the state's dtype): side, up, theta_dot bin (2 bits)."""
    check_state(state, STATE_DIM, NAME)
    theta, w = state[:, 2], state[:, 3]
    vmax = params.sense_angular_speed
    k = torch.floor((w + vmax) / (2.0 * vmax) * 4.0).clamp(0, 3)
    bits = torch.stack((theta > 0, theta.abs() < math.pi / 2, k >= 2, torch.fmod(k, 2) == 1),
                       dim=1)
    return (2 * bits.to(state.dtype) - 1)


def sensor_speed(state: torch.Tensor, params: CartPoleParams) -> torch.Tensor:
    """(B,) theta_dot, what the speed bits read (``sense`` adds the angle bits)."""
    check_state(state, STATE_DIM, NAME)
    return state[:, 3]


def sensor_range(params: CartPoleParams) -> float:
    """The angular speed the speed bits span: +-``sense_angular_speed``."""
    return float(params.sense_angular_speed)


def goal_reached(state: torch.Tensor, params: CartPoleParams) -> torch.Tensor:
    """(B,) bool: the pole within ``goal_angle`` of upright."""
    check_state(state, STATE_DIM, NAME)
    return state[:, 2].abs() < params.goal_angle


def terminated(state: torch.Tensor, params: CartPoleParams) -> torch.Tensor:
    """(B,) bool: always False (this body never terminates; see the module docstring)."""
    check_state(state, STATE_DIM, NAME)
    return torch.zeros(state.shape[0], dtype=torch.bool, device=state.device)


def state_bounds(params: CartPoleParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float64 (4,): x within the walls, theta in [-pi, pi], theta_dot within
    ``max_angular_speed``; x_dot has no bound (the walls keep it finite)."""
    w = params.max_angular_speed
    return (np.array([-params.x_limit, -np.inf, -math.pi, -w]),
            np.array([params.x_limit, np.inf, math.pi, w]))


# ----- the compiled form: per-chain scalar functions (sampler.kernel_body) -------------------
def pack(params: CartPoleParams) -> np.ndarray:
    """The kernel's constants p (9,): gravity, masscart, masspole, length, force_mag, tau,
    x_limit, max_angular_speed, sense_angular_speed."""
    return np.array([params.gravity, params.masscart, params.masspole, params.length,
                     params.force_mag, params.tau, params.x_limit, params.max_angular_speed,
                     params.sense_angular_speed], dtype=np.float64)


def kernel_step(s, a, p):
    """One chain's step in place: s (4,) float64, a in {-1.0, 0.0, 1.0}, p from ``pack``."""
    gravity, masscart, masspole, length, force_mag, tau = p[0], p[1], p[2], p[3], p[4], p[5]
    x_limit, max_w = p[6], p[7]
    x, x_dot, theta, theta_dot = s[0], s[1], s[2], s[3]
    total_mass = masspole + masscart
    polemass_length = masspole * length
    force = a * force_mag
    costheta, sintheta = math.cos(theta), math.sin(theta)
    temp = (force + polemass_length * (theta_dot * theta_dot) * sintheta) / total_mass
    thetaacc = (gravity * sintheta - costheta * temp) / (
        length * (4.0 / 3.0 - masspole * (costheta * costheta) / total_mass))
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    x = x + tau * x_dot
    x_dot = x_dot + tau * xacc
    theta = theta + tau * theta_dot
    theta_dot = theta_dot + tau * thetaacc
    x = min(max(x, -x_limit), x_limit)
    if (x == -x_limit and x_dot < 0) or (x == x_limit and x_dot > 0):
        x_dot = 0.0
    s[0], s[1] = x, x_dot
    s[2] = theta - TWO_PI * math.floor((theta + math.pi) / TWO_PI)
    s[3] = min(max(theta_dot, -max_w), max_w)


def kernel_sense(s, p, out):
    """One chain's sensor inputs into out (4,), as [`sense`][]."""
    vmax = p[8]
    k = math.floor((s[3] + vmax) / (2.0 * vmax) * 4.0)
    k = min(max(k, 0.0), 3.0)
    out[0] = 1.0 if s[2] > 0 else -1.0
    out[1] = 1.0 if abs(s[2]) < math.pi / 2 else -1.0
    out[2] = 1.0 if k >= 2.0 else -1.0
    out[3] = 1.0 if k == 1.0 or k == 3.0 else -1.0


def kernel_height(s, p):
    """One chain's height cos(theta)."""
    return math.cos(s[2])


#: the compiled form: plain functions, compiled with numba.njit by the backend on first use
KERNEL = KernelBody(step=kernel_step, sense=kernel_sense, height=kernel_height, pack=pack)

#: CartPole in the environment registry: 4 sensor bits, 2 motors, the compiled form above.
SPEC = register_env(EnvSpec(
    name="cartpole", module=sys.modules[__name__], params_type=CartPoleParams,
    presets={"swing_up": CartPoleParams.swing_up, "classic": CartPoleParams.classic},
    default_preset="swing_up", aliases=("cart-pole",), n_sensors=4, n_motors=2,
    title="CartPole", difficulty=DifficultyProtocol(sweeps=1000, preset="swing_up"),
    kernel=KERNEL, goal="|theta| < 12 degrees",
), replace=True)
