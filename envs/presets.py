"""Named presets and the lookup from a params object to its environment module."""

from __future__ import annotations

from types import ModuleType
from typing import Union

from . import acrobot, mountain_car
from .acrobot import AcrobotParams
from .mountain_car import MountainCarParams

__all__ = ["EnvParams", "PRESETS", "preset", "module_for", "resolve"]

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
    """The module (``envs.mountain_car`` or ``envs.acrobot``) whose functions take ``params``."""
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
