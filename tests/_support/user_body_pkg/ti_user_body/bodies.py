"""A damped pendulum driven by the agent's torque: the smallest body a user package might ship.

State (B, 2) ``[theta, omega]``; one step: ``omega <- 0.95 omega + dt (torque * a - g sin
theta)``, ``theta <- theta + dt omega``. Height cos(pi - theta) (-1 hanging, 1 upright); the
speed sensor reads omega in +-``max_speed``; goal: |theta| > 3 (near the top).

The module only defines the spec; torch-ising registers it when it loads the entry point
``pendulum = "ti_user_body.bodies:PENDULUM"`` (pyproject.toml).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import torch

from torch_ising.envs.registry import EnvSpec

STATE_DIM = 2


@dataclass(frozen=True)
class PendulumParams:
    torque: float = 2.0
    gravity: float = 9.8
    dt: float = 0.05
    max_speed: float = 8.0


def reset(params, batch_size, generator=None, dtype=torch.float64, device=None):
    return 0.1 * torch.rand(batch_size, STATE_DIM, dtype=dtype, device=device,
                            generator=generator) - 0.05


def step(state, action, params, *, check=True):
    theta, omega = state.unbind(1)
    a = action.to(state.dtype)
    omega = (0.95 * omega + params.dt * (params.torque * a - params.gravity * torch.sin(theta)))
    omega = omega.clamp(-params.max_speed, params.max_speed)
    return torch.stack((theta + params.dt * omega, omega), dim=1)


def observation(state, params):
    return state.clone()


def height(state, params):
    return -torch.cos(state[:, 0])


def sensor_speed(state, params):
    return state[:, 1]


def sensor_range(params):
    return float(params.max_speed)


def goal_reached(state, params):
    return state[:, 0].abs() > 3.0


PENDULUM = EnvSpec(name="pendulum", module=sys.modules[__name__], params_type=PendulumParams,
                   presets={"paper": PendulumParams}, title="Pendulum")
