"""Named presets and the lookup from a params object to its environment module.

Thin front ends over the environment registry ([`torch_ising.envs.registry`][]): a preset
name is ``<env>_<preset>`` ("mountain_car_paper", "acrobot_classic") or a bare env name (its
default preset, the paper's variant); every registered body's presets are listed here.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from torch_ising.envs.acrobot import AcrobotParams
from torch_ising.envs.mountain_car import MountainCarParams
from torch_ising.envs.registry import (
    RegistryView,
    env_for_params,
    registered_specs,
    resolve_params,
    split_preset_name,
)

__all__ = ["EnvParams", "PRESETS", "DEFAULT_PRESET", "preset", "module_for", "resolve",
           "state_bounds"]

#: what the gymnasium adapters build when given no env
DEFAULT_PRESET = "mountain_car_paper"

#: the built-in bodies' params (any registered body's params work where this is accepted)
EnvParams = MountainCarParams | AcrobotParams

#: preset name ("mountain_car_paper", ...) -> zero-argument constructor of its params
PRESETS = RegistryView(lambda: {f"{s.snake_name}_{p}": ctor for s in registered_specs()
                                for p, ctor in s.presets.items()}, "PRESETS")


def preset(name: str) -> Any:
    """Params of a named preset: one of ``PRESETS`` or a bare env name such as
    ``"mountain_car"``/``"acrobot"`` (its default preset, the paper's variant)."""
    spec, which = split_preset_name(name)
    return spec.params(which)


def module_for(params: Any) -> ModuleType:
    """The module (``torch_ising.envs.mountain_car``, ``torch_ising.envs.acrobot``, or a
    registered body's) whose functions take ``params``."""
    return env_for_params(params).module


def resolve(env: str | Any) -> tuple[ModuleType, Any]:
    """(module, params) from a preset name or a params object."""
    spec, params = resolve_params(env)
    return spec.module, params


def state_bounds(params: Any) -> tuple[np.ndarray, np.ndarray]:
    """(low, high), float64 (state_dim,): the box every reachable state lies in (the body's
    ``state_bounds``; see ``mountain_car.state_bounds``, ``acrobot.state_bounds``). Compare a
    float32 state against the bounds cast to float32: the step clips in the state's dtype."""
    return env_for_params(params).state_bounds(params)
