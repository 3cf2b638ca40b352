"""Batched Mountain Car as pure functions over a (B, 2) state tensor (gymnax style).

State: a tensor of shape (B, 2), columns ``[x, v]`` (position, velocity), float64 by default.
Action: a tensor of shape (B,) with values in {-1, 0, +1} (the paper's motor output). Gymnasium's
discrete actions map as ``a = discrete - 1``: 0 (push left) -> -1, 1 (no push) -> 0,
2 (push right) -> +1.

One step (gymnasium's ``MountainCarEnv.step``, in the same operation order):

    v <- clip(v + (a * force + cos(3 x) * (-gravity)), -max_speed, max_speed)
    x <- clip(x + v, min_position, max_position)
    v <- 0  if x == min_position and v < 0                       (left wall, always)
    v <- 0  if x == max_position and v > 0                       (right wall, paper only)

Presets: [`MountainCarParams.paper`][] (the paper's variant: x in [-pi/2, pi/6], max speed
0.045, both walls stop the car, no goal, start in the valley) and
[`MountainCarParams.classic`][] (gymnasium's MountainCar-v0).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from torch_ising.envs._checks import check_action, check_batch_size, check_state
from torch_ising.envs.coding import speed_coding
from torch_ising.envs.plotting import mountain_car_frame, mountain_car_trajectory
from torch_ising.envs import kernel_forms
from torch_ising.envs.registry import DifficultyProtocol, EnvSpec, register_env

__all__ = [
    "MountainCarParams", "STATE_DIM", "OBS_DIM", "reset", "step", "observation", "height",
    "sensor_speed", "sensor_range", "goal_reached", "terminated", "state_bounds", "SPEC",
]

STATE_DIM = 2
OBS_DIM = 2
NAME = "mountain_car"


@dataclass(frozen=True)
class MountainCarParams:
    """Every constant of Mountain Car, as plain floats/bools (so a kernel can take them).

    ``right_wall_stops``: the paper's car is stopped by both walls; gymnasium only zeroes the
    velocity at the left wall. ``goal_position``/``goal_velocity`` define [`goal_reached`][]
    (x >= goal_position and v >= goal_velocity); the episode ends there only when
    ``terminate_at_goal`` is true. ``init_low``/``init_high``: start x ~ U[init_low, init_high],
    v = 0.
    """

    force: float = 0.001
    gravity: float = 0.0025
    min_position: float = -1.2
    max_position: float = 0.6
    max_speed: float = 0.07
    right_wall_stops: bool = False
    terminate_at_goal: bool = True
    goal_position: float = 0.5
    goal_velocity: float = 0.0
    init_low: float = -0.6
    init_high: float = -0.4
    speed_coding: str = "uniform"

    def __post_init__(self) -> None:
        speed_coding(self.speed_coding)  # a clear error for an unknown name
        if not self.min_position < self.max_position:
            raise ValueError(f"min_position ({self.min_position}) must be < max_position "
                             f"({self.max_position})")
        if not self.max_speed > 0:
            raise ValueError(f"max_speed must be > 0, got {self.max_speed}")
        if not self.init_low <= self.init_high:
            raise ValueError(f"init_low ({self.init_low}) must be <= init_high ({self.init_high})")

    @classmethod
    def classic(cls) -> MountainCarParams:
        """Gymnasium's MountainCar-v0 (goal at x = 0.5 ends the episode); the speed sensor
        (not part of gymnasium) uses the ``uniform`` bin edges."""
        return cls()

    @classmethod
    def paper(cls) -> MountainCarParams:
        """The paper's Mountain Car: hill tops at -pi/2 and pi/6, max speed 0.045 (lowered on
        purpose), both walls stop the car, no termination. ``goal_position = pi/6`` is used only
        by [`goal_reached`][] (the task-difficulty success: reaching the right end once).
        The speed sensor bins as the published experiments do (``mountain_car_published``:
        v = 0 reads bin 7)."""
        return cls(
            min_position=-math.pi / 2, max_position=math.pi / 6, max_speed=0.045,
            right_wall_stops=True, terminate_at_goal=False,
            goal_position=math.pi / 6, goal_velocity=-math.inf,
            init_low=-math.pi / 6 - 0.1, init_high=-math.pi / 6 + 0.1,
            speed_coding="mountain_car_published",
        )


def reset(params: MountainCarParams, batch_size: int, generator: torch.Generator | None = None,
          dtype: torch.dtype = torch.float64, device: torch.device | str | None = None
          ) -> torch.Tensor:
    """Start states (B, 2): x ~ U[init_low, init_high], v = 0.

    ``generator=None`` draws from torch's global RNG; the device is ``device``, else the
    generator's, else the default one.
    """
    check_batch_size(batch_size)
    if generator is not None and device is None:
        device = generator.device
    u = torch.rand(batch_size, dtype=dtype, device=device, generator=generator)
    state = torch.zeros(batch_size, STATE_DIM, dtype=dtype, device=device)
    state[:, 0] = params.init_low + (params.init_high - params.init_low) * u
    return state


def step(state: torch.Tensor, action: torch.Tensor, params: MountainCarParams, *,
         check: bool = True) -> torch.Tensor:
    """Advance every car one step. state (B, 2), action (B,) in {-1,0,+1} -> new state (B, 2).

    ``check=False`` skips the input checks (each costs a device sync on CUDA) for hot loops.
    """
    if check:
        check_state(state, STATE_DIM, NAME)
        a = check_action(action, state)
    else:
        a = action.to(state.dtype)
    x = state[:, 0]
    v = state[:, 1]
    # Same grouping as gymnasium: v + ((a * force) + (cos(3x) * -gravity)), so float64 matches.
    v = v + (a * params.force + torch.cos(3 * x) * (-params.gravity))
    v = torch.clamp(v, -params.max_speed, params.max_speed)
    x = x + v
    x = torch.clamp(x, params.min_position, params.max_position)
    zero = torch.zeros_like(v)
    v = torch.where((x == params.min_position) & (v < 0), zero, v)
    if params.right_wall_stops:
        v = torch.where((x == params.max_position) & (v > 0), zero, v)
    return torch.stack((x, v), dim=1)


def observation(state: torch.Tensor, params: MountainCarParams) -> torch.Tensor:
    """Observation (B, 2) = ``[x, v]`` (as gymnasium, in the state's dtype)."""
    check_state(state, STATE_DIM, NAME)
    return state.clone()


def height(state: torch.Tensor, params: MountainCarParams, *,
           form: Literal["code", "paper"] = "code") -> torch.Tensor:
    """Height of the car (B,). ``form="code"``: y = sin(3x), as in the authors' code and SPEC
    section 4; ``form="paper"``: y = 0.55 + 0.45 sin(3x), as the paper writes it (and as
    gymnasium draws the landscape). Say which one a figure uses."""
    check_state(state, STATE_DIM, NAME)
    s = torch.sin(3 * state[:, 0])
    if form == "code":
        return s
    if form == "paper":
        return 0.55 + 0.45 * s
    raise ValueError(f"form must be 'code' or 'paper', got {form!r}")


def sensor_speed(state: torch.Tensor, params: MountainCarParams) -> torch.Tensor:
    """The speed the agent feels (B,): the car's velocity v."""
    check_state(state, STATE_DIM, NAME)
    return state[:, 1]


def sensor_range(params: MountainCarParams) -> float:
    """v_max of the speed sensor: the car's max speed (0.045 in the paper)."""
    return float(params.max_speed)


def goal_reached(state: torch.Tensor, params: MountainCarParams) -> torch.Tensor:
    """(B,) bool: x >= goal_position and v >= goal_velocity (whether or not it terminates)."""
    check_state(state, STATE_DIM, NAME)
    return (state[:, 0] >= params.goal_position) & (state[:, 1] >= params.goal_velocity)


def terminated(state: torch.Tensor, params: MountainCarParams) -> torch.Tensor:
    """(B,) bool: episode over. Always False unless ``params.terminate_at_goal``."""
    reached = goal_reached(state, params)
    if not params.terminate_at_goal:
        return torch.zeros_like(reached)
    return reached


def state_bounds(params: MountainCarParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), float64 (2,): the box every reachable ``[x, v]`` lies in.

    x within [min_position, max_position], |v| <= max_speed (the step clips both); the start
    range [init_low, init_high] is included, in case a preset starts outside the walls.
    Compare a float32 state against the bounds cast to float32: the step clips in the state's
    dtype.
    """
    low = [params.min_position, -params.max_speed]
    high = [params.max_position, params.max_speed]
    low[0], high[0] = min(low[0], params.init_low), max(high[0], params.init_high)
    return np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)


#: Mountain Car in the environment registry (torch_ising.envs.registry): the paper's body with
#: 4 speed bits and 2 motors; random controllers succeed in 6.1% of the runs in the paper's
#: task-difficulty protocol (1000 sweeps from the valley); its compiled form (envs.kernel_forms).
SPEC = register_env(EnvSpec(
    name="mountain-car", module=sys.modules[__name__], params_type=MountainCarParams,
    presets={"paper": MountainCarParams.paper, "classic": MountainCarParams.classic},
    n_sensors=4, n_motors=2, title="Mountain Car",
    difficulty=DifficultyProtocol(sweeps=1000, paper_rate=0.061),
    plot_trajectory=mountain_car_trajectory, draw_state=mountain_car_frame,
    kernel=kernel_forms.MOUNTAIN_CAR,
    gym_ids={"paper": ("torch_ising/MountainCarPaper-v0", 50_000),  # the paper's reset period
             "classic": ("torch_ising/MountainCarClassic-v0", 200)},
    goal="x = pi/6 = 0.524", progress=("x", 0),
))
