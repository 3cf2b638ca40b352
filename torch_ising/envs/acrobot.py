"""Batched Acrobot as pure functions over a (B, 4) state tensor (gymnax style).

State: a tensor of shape (B, 4), columns ``[theta1, theta2, dtheta1, dtheta2]`` (theta1 = 0: first
link hanging down; theta2 relative to the first link), float64 by default.
Action: a tensor of shape (B,) with values in {-1, 0, +1}, the torque on the joint between the
links. Gymnasium's discrete actions map as ``a = discrete - 1`` (its ``AVAIL_TORQUE[discrete]``).

One step reproduces gymnasium's ``AcrobotEnv.step`` ("book" dynamics by default): one RK4 step
of length dt over the state augmented with the torque (whose derivative is 0), with the same
operation order as gymnasium's ``rk4`` and ``_dsdt``; then both angles are wrapped into
[-pi, pi] by repeated +-2 pi (as gymnasium's ``wrap``) and the speeds clipped to +-max_vel_1,
+-max_vel_2. Torque noise (``torque_noise_max``, 0 by default as in gymnasium) is added to the
torque before integration when positive; it then needs a generator.

Presets: [`AcrobotParams.paper`][] (link masses 1.75, no termination) and
[`AcrobotParams.classic`][] (gymnasium's Acrobot-v1: masses 1, ends when the tip height > 1).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np
import torch

from torch_ising.envs._checks import check_action, check_batch_size, check_state
from torch_ising.envs.coding import speed_coding
from torch_ising.envs.plotting import acrobot_frame, acrobot_trajectory
from torch_ising.envs import kernel_forms
from torch_ising.envs.registry import DifficultyProtocol, EnvSpec, register_env

__all__ = [
    "AcrobotParams", "STATE_DIM", "OBS_DIM", "reset", "step", "dsdt", "observation", "height",
    "tip_position", "sensor_speed", "sensor_range", "goal_reached", "terminated",
    "state_bounds", "SPEC",
]

STATE_DIM = 4
OBS_DIM = 6
NAME = "acrobot"
PI = math.pi


@dataclass(frozen=True)
class AcrobotParams:
    """Every constant of the Acrobot, as plain floats/bools (so a kernel can take them).

    Names follow gymnasium's ``AcrobotEnv`` attributes (``LINK_MASS_1`` -> ``link_mass_1``, ...).
    ``book=False`` selects gymnasium's ``book_or_nips = "nips"`` equations. ``goal_height``
    defines [`goal_reached`][] (tip height > goal_height); the episode ends there only when
    ``terminate_at_goal`` is true. Start: all four state values ~ U[init_low, init_high].
    ``speed_coding`` names the speed sensor's bin edges (``torch_ising.envs.coding.SPEED_CODINGS``).
    """

    dt: float = 0.2
    link_length_1: float = 1.0
    link_length_2: float = 1.0
    link_mass_1: float = 1.0
    link_mass_2: float = 1.0
    link_com_pos_1: float = 0.5
    link_com_pos_2: float = 0.5
    link_moi: float = 1.0
    gravity: float = 9.8
    max_vel_1: float = 4 * PI
    max_vel_2: float = 9 * PI
    torque_noise_max: float = 0.0
    book: bool = True
    terminate_at_goal: bool = True
    goal_height: float = 1.0
    init_low: float = -0.1
    init_high: float = 0.1
    speed_coding: str = "uniform"

    def __post_init__(self) -> None:
        speed_coding(self.speed_coding)  # a clear error for an unknown name
        if not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if not (self.max_vel_1 > 0 and self.max_vel_2 > 0):
            raise ValueError(f"max_vel_1, max_vel_2 must be > 0, got {self.max_vel_1}, "
                             f"{self.max_vel_2}")
        if self.torque_noise_max < 0:
            raise ValueError(f"torque_noise_max must be >= 0, got {self.torque_noise_max}")
        if not self.init_low <= self.init_high:
            raise ValueError(f"init_low ({self.init_low}) must be <= init_high ({self.init_high})")

    @classmethod
    def classic(cls) -> AcrobotParams:
        """Gymnasium's Acrobot-v1 (terminates when the tip height exceeds 1); the speed sensor
        (not part of gymnasium) uses the ``uniform`` bin edges."""
        return cls()

    @classmethod
    def paper(cls) -> AcrobotParams:
        """The paper's Acrobot: both link masses 1.75, no termination. ``goal_height = 1.8`` is
        used only by [`goal_reached`][] (the task-difficulty success: y > 1.8 once). The
        speed sensor bins as the published experiments do (``acrobot_published``)."""
        return cls(link_mass_1=1.75, link_mass_2=1.75, terminate_at_goal=False,
                   goal_height=1.8, speed_coding="acrobot_published")


def reset(params: AcrobotParams, batch_size: int, generator: torch.Generator | None = None,
          dtype: torch.dtype = torch.float64, device: torch.device | str | None = None
          ) -> torch.Tensor:
    """Start states (B, 4): every value ~ U[init_low, init_high] (links hanging down).

    ``generator=None`` draws from torch's global RNG; the device is ``device``, else the
    generator's, else the default one.
    """
    check_batch_size(batch_size)
    if generator is not None and device is None:
        device = generator.device
    u = torch.rand(batch_size, STATE_DIM, dtype=dtype, device=device, generator=generator)
    return params.init_low + (params.init_high - params.init_low) * u


def dsdt(theta1: torch.Tensor, theta2: torch.Tensor, dtheta1: torch.Tensor,
         dtheta2: torch.Tensor, a: torch.Tensor, params: AcrobotParams
         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Time derivative of the state; every argument (B,). Written as gymnasium's ``_dsdt``,
    term by term in the same order, so float64 results agree to rounding of cos/sin."""
    m1 = params.link_mass_1
    m2 = params.link_mass_2
    l1 = params.link_length_1
    lc1 = params.link_com_pos_1
    lc2 = params.link_com_pos_2
    I1 = params.link_moi
    I2 = params.link_moi
    g = params.gravity
    cos, sin = torch.cos, torch.sin
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * cos(theta2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * cos(theta2)) + I2
    phi2 = m2 * lc2 * g * cos(theta1 + theta2 - PI / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dtheta2**2 * sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * cos(theta1 - PI / 2)
        + phi2
    )
    if params.book:
        ddtheta2 = (
            a + d2 / d1 * phi1 - m2 * l1 * lc2 * dtheta1**2 * sin(theta2) - phi2
        ) / (m2 * lc2**2 + I2 - d2**2 / d1)
    else:
        ddtheta2 = (a + d2 / d1 * phi1 - phi2) / (m2 * lc2**2 + I2 - d2**2 / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    return dtheta1, dtheta2, ddtheta1, ddtheta2


def _wrap(x: torch.Tensor, m: float, M: float) -> torch.Tensor:
    # Repeated +-diff, not a modulo, so the rounding is gymnasium's; more than one turn is rare.
    diff = M - m
    x = torch.where(x > M, x - diff, x)
    while bool((x > M).any()):
        x = torch.where(x > M, x - diff, x)
    x = torch.where(x < m, x + diff, x)
    while bool((x < m).any()):
        x = torch.where(x < m, x + diff, x)
    return x


def step(state: torch.Tensor, action: torch.Tensor, params: AcrobotParams, *,
         generator: torch.Generator | None = None, check: bool = True) -> torch.Tensor:
    """Advance every acrobot one step. state (B, 4), action (B,) in {-1,0,+1} -> state (B, 4).

    ``generator`` is needed only when ``params.torque_noise_max > 0``. ``check=False`` skips the
    input checks (each costs a device sync on CUDA) for hot loops.
    """
    if check:
        check_state(state, STATE_DIM, NAME)
        a = check_action(action, state)
    else:
        a = action.to(state.dtype)
    if params.torque_noise_max > 0:
        u = torch.rand(a.shape, dtype=a.dtype, device=a.device, generator=generator)
        a = a + (2 * u - 1) * params.torque_noise_max
    th1, th2, w1, w2 = state.unbind(dim=1)
    # gymnasium's rk4 over t = [0, dt]: dt2 = dt / 2.0, result y0 + dt / 6.0 * (k1+2k2+2k3+k4).
    dt = params.dt
    dt2 = dt / 2.0
    k1 = dsdt(th1, th2, w1, w2, a, params)
    k2 = dsdt(th1 + dt2 * k1[0], th2 + dt2 * k1[1], w1 + dt2 * k1[2], w2 + dt2 * k1[3], a, params)
    k3 = dsdt(th1 + dt2 * k2[0], th2 + dt2 * k2[1], w1 + dt2 * k2[2], w2 + dt2 * k2[3], a, params)
    k4 = dsdt(th1 + dt * k3[0], th2 + dt * k3[1], w1 + dt * k3[2], w2 + dt * k3[3], a, params)
    th1 = th1 + dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
    th2 = th2 + dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    w1 = w1 + dt / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    w2 = w2 + dt / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
    th1 = _wrap(th1, -PI, PI)
    th2 = _wrap(th2, -PI, PI)
    w1 = torch.clamp(w1, -params.max_vel_1, params.max_vel_1)
    w2 = torch.clamp(w2, -params.max_vel_2, params.max_vel_2)
    return torch.stack((th1, th2, w1, w2), dim=1)


def observation(state: torch.Tensor, params: AcrobotParams) -> torch.Tensor:
    """Observation (B, 6) = ``[cos th1, sin th1, cos th2, sin th2, dth1, dth2]`` (gymnasium's)."""
    check_state(state, STATE_DIM, NAME)
    th1, th2, w1, w2 = state.unbind(dim=1)
    return torch.stack((torch.cos(th1), torch.sin(th1), torch.cos(th2), torch.sin(th2), w1, w2),
                       dim=1)


def height(state: torch.Tensor, params: AcrobotParams) -> torch.Tensor:
    """Height of the tip (B,): y = -cos(theta1) - cos(theta1 + theta2) (link lengths 1)."""
    check_state(state, STATE_DIM, NAME)
    th1, th2 = state[:, 0], state[:, 1]
    return -torch.cos(th1) - torch.cos(th2 + th1)


def tip_position(state: torch.Tensor, params: AcrobotParams) -> torch.Tensor:
    """Tip (x, y) of shape (B, 2), pivot at the origin, y up, with the params' link lengths."""
    check_state(state, STATE_DIM, NAME)
    th1, th2 = state[:, 0], state[:, 1]
    x = params.link_length_1 * torch.sin(th1) + params.link_length_2 * torch.sin(th1 + th2)
    y = -params.link_length_1 * torch.cos(th1) - params.link_length_2 * torch.cos(th1 + th2)
    return torch.stack((x, y), dim=1)


def sensor_speed(state: torch.Tensor, params: AcrobotParams) -> torch.Tensor:
    """The speed the agent feels (B,): angular speed of the first link, dtheta1."""
    check_state(state, STATE_DIM, NAME)
    return state[:, 2]


def sensor_range(params: AcrobotParams) -> float:
    """v_max of the speed sensor: the first link's max angular speed (4 pi)."""
    return float(params.max_vel_1)


def goal_reached(state: torch.Tensor, params: AcrobotParams) -> torch.Tensor:
    """(B,) bool: tip height > goal_height (whether or not it terminates)."""
    return height(state, params) > params.goal_height


def terminated(state: torch.Tensor, params: AcrobotParams) -> torch.Tensor:
    """(B,) bool: episode over. Always False unless ``params.terminate_at_goal``."""
    reached = goal_reached(state, params)
    if not params.terminate_at_goal:
        return torch.zeros_like(reached)
    return reached


def state_bounds(params: AcrobotParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), float64 (4,): the box every reachable ``[th1, th2, dth1, dth2]`` lies in.

    Angles within [-pi, pi] (the step wraps them), |dth1| <= max_vel_1, |dth2| <= max_vel_2
    (clipped); the start range [init_low, init_high] is included, in case a preset starts
    outside those limits.
    """
    low = [-math.pi, -math.pi, -params.max_vel_1, -params.max_vel_2]
    high = [math.pi, math.pi, params.max_vel_1, params.max_vel_2]
    low = [min(v, params.init_low) for v in low]
    high = [max(v, params.init_high) for v in high]
    return np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)


#: The Acrobot in the environment registry (torch_ising.envs.registry): 4 speed bits, 2 motors;
#: random controllers succeed in 3.1% of the runs in the paper's task-difficulty protocol
#: (5000 sweeps from the bottom); its compiled form (envs.kernel_forms).
SPEC = register_env(EnvSpec(
    name="acrobot", module=sys.modules[__name__], params_type=AcrobotParams,
    presets={"paper": AcrobotParams.paper, "classic": AcrobotParams.classic},
    n_sensors=4, n_motors=2, title="Acrobot",
    difficulty=DifficultyProtocol(sweeps=5000, paper_rate=0.031),
    plot_trajectory=acrobot_trajectory, draw_state=acrobot_frame,
    kernel=kernel_forms.ACROBOT,
    gym_ids={"paper": ("torch_ising/AcrobotPaper-v0", 50_000),  # the paper's reset period
             "classic": ("torch_ising/AcrobotClassic-v0", 500)},
    goal="y > 1.8",
))
