"""Named presets and the lookup from a params object to its environment module."""

from __future__ import annotations

import math
from types import ModuleType
from typing import Union

import numpy as np

from . import acrobot, mountain_car
from .acrobot import AcrobotParams
from .mountain_car import MountainCarParams

__all__ = ["EnvParams", "PRESETS", "preset", "module_for", "resolve", "state_bounds"]

EnvParams = Union[MountainCarParams, AcrobotParams]

#: preset name -> zero-argument constructor of its params
PRESETS = {
    "mountain_car_paper": MountainCarParams.paper,
    "mountain_car_classic": MountainCarParams.classic,
    "acrobot_paper": AcrobotParams.paper,
    "acrobot_classic": AcrobotParams.classic,
}
# Bare environment names mean the paper's variant (what the experiments use).
_ALIASES = {"mountain_car": "mountain_car_paper", "acrobot": "acrobot_paper"}


def preset(name: str) -> EnvParams:
    """Params of a named preset: one of ``PRESETS`` or ``"mountain_car"``/``"acrobot"``
    (the paper's variants)."""
    key = _ALIASES.get(name, name)
    if key not in PRESETS:
        raise ValueError(f"unknown environment preset {name!r}; expected one of "
                         f"{sorted(PRESETS) + sorted(_ALIASES)}")
    return PRESETS[key]()


def module_for(params: EnvParams) -> ModuleType:
    """The module (``torch_ising.envs.mountain_car`` or ``torch_ising.envs.acrobot``) whose functions take ``params``."""
    if isinstance(params, MountainCarParams):
        return mountain_car
    if isinstance(params, AcrobotParams):
        return acrobot
    raise TypeError(f"params must be MountainCarParams or AcrobotParams, got "
                    f"{type(params).__name__}")


def resolve(env: str | EnvParams) -> tuple[ModuleType, EnvParams]:
    """(module, params) from a preset name or a params object."""
    params = preset(env) if isinstance(env, str) else env
    return module_for(params), params


def state_bounds(params: EnvParams) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), float64 (state_dim,): the box every reachable state lies in.

    Mountain Car ``[x, v]``: x within [min_position, max_position], |v| <= max_speed (the step
    clips both). Acrobot ``[th1, th2, dth1, dth2]``: angles within [-pi, pi] (the step wraps
    them), |dth1| <= max_vel_1, |dth2| <= max_vel_2 (clipped). The start range
    [init_low, init_high] is included, in case a preset starts outside those limits. Compare
    a float32 state against the bounds cast to float32: the step clips in the state's dtype.
    """
    if isinstance(params, MountainCarParams):
        low = [params.min_position, -params.max_speed]
        high = [params.max_position, params.max_speed]
        low[0], high[0] = min(low[0], params.init_low), max(high[0], params.init_high)
    elif isinstance(params, AcrobotParams):
        low = [-math.pi, -math.pi, -params.max_vel_1, -params.max_vel_2]
        high = [math.pi, math.pi, params.max_vel_1, params.max_vel_2]
        low = [min(v, params.init_low) for v in low]
        high = [max(v, params.init_high) for v in high]
    else:
        module_for(params)  # raises the usual TypeError
    return np.array(low, dtype=np.float64), np.array(high, dtype=np.float64)
