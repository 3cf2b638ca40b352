"""A body given on the command line as ``--env tests._support.user_body_mod:BODY``: a module
that defines an EnvSpec without registering it (the reference registers it for that run).

"slider": state (B, 2) ``[x, v]``, ``v <- 0.9 v + push * a``, ``x <- clip(x + v, -1, 1)``;
height x; the speed sensor reads v in +-0.1; goal x > 0.5. ``make_body`` is the same spec
behind a zero-argument callable; ``NOT_A_SPEC`` is what a wrong reference names.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import torch

from torch_ising.envs.registry import EnvSpec

STATE_DIM = 2
NOT_A_SPEC = 42


@dataclass(frozen=True)
class SliderParams:
    push: float = 0.01

    @classmethod
    def strong(cls) -> "SliderParams":
        return cls(push=0.03)


def reset(params, batch_size, generator=None, dtype=torch.float64, device=None):
    return torch.zeros(batch_size, STATE_DIM, dtype=dtype, device=device)


def step(state, action, params, *, check=True):
    v = (0.9 * state[:, 1] + params.push * action.to(state.dtype)).clamp(-0.1, 0.1)
    return torch.stack(((state[:, 0] + v).clamp(-1.0, 1.0), v), dim=1)


def observation(state, params):
    return state.clone()


def height(state, params):
    return state[:, 0]


def sensor_speed(state, params):
    return state[:, 1]


def sensor_range(params):
    return 0.1


def goal_reached(state, params):
    return state[:, 0] > 0.5


BODY = EnvSpec(name="slider", module=sys.modules[__name__], params_type=SliderParams,
               presets={"paper": SliderParams, "strong": SliderParams.strong}, title="Slider")


def make_body() -> EnvSpec:
    """The same spec, from a callable (what an entry point may name instead of a spec)."""
    return BODY
