"""Batched torch environments of the paper (Mountain Car, Acrobot), exact to gymnasium.

Each environment is a module of pure functions over a (B, state_dim) tensor and a frozen params
dataclass: ``reset``, ``step``, ``observation``, ``height``, ``sensor_speed``, ``sensor_range``,
``goal_reached``, ``terminated``. Sensor encoding and motor decoding live in ``torch_ising.envs.coding``;
gymnasium adapters in ``torch_ising.envs.gym_adapters``; drawings in ``torch_ising.envs.plotting`` (matplotlib is
imported only when drawing). Importing ``envs`` registers the gymnasium ids of
``torch_ising.envs.registration.ENV_IDS``.
"""

from . import acrobot, mountain_car
from .acrobot import AcrobotParams
from .coding import (SPEED_CODINGS, BinarySpeedEncoder, MotorDecoder, SpeedCoding, decode_motors,
                     encode_speed, speed_bin, speed_bin_edges)
from .gym_adapters import TorchEnv, TorchVectorEnv
from .mountain_car import MountainCarParams
from .presets import PRESETS, EnvParams, module_for, preset, resolve, state_bounds
from .registration import ENV_IDS, register_envs

__all__ = [
    "acrobot", "mountain_car", "AcrobotParams", "MountainCarParams", "EnvParams", "PRESETS",
    "preset", "module_for", "resolve", "state_bounds", "BinarySpeedEncoder", "MotorDecoder",
    "encode_speed", "decode_motors", "speed_bin", "speed_bin_edges", "SpeedCoding",
    "SPEED_CODINGS", "TorchEnv", "TorchVectorEnv", "ENV_IDS", "register_envs",
    "plot_trajectory",
]


def plot_trajectory(*args, **kwargs):
    """See :func:`torch_ising.envs.plotting.plot_trajectory` (imported lazily to keep ``import torch_ising.envs`` light)."""
    from .plotting import plot_trajectory as _plot

    return _plot(*args, **kwargs)


register_envs()
