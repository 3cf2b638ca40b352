"""Batched torch environments: the paper's (Mountain Car, Acrobot), exact to gymnasium, and
CartPole (a swing-up variant of gymnasium's, the worked example of a user-style body).

Each environment is a module of pure functions over a (B, state_dim) tensor and a frozen params
dataclass: ``reset``, ``step``, ``observation``, ``height``, ``sensor_speed``, ``sensor_range``,
``goal_reached``, ``terminated``, ``state_bounds``. Each registers an
[`EnvSpec`][torch_ising.envs.registry.EnvSpec] (its presets, sensor and motor counts, drawing
hooks, task-difficulty protocol, compiled form: ``envs.kernel_forms``) in the environment
registry, which the rest of the library asks for names ([`get_env`][], [`register_env`][] for
a new body; another package adds bodies through the ``torch_ising.envs`` entry-point group,
loaded at the first lookup, or a ``"package.module:NAME"`` reference, see
[`torch_ising.envs.registry`][]). Sensor encoding and motor decoding live in
``torch_ising.envs.coding``; gymnasium adapters in ``torch_ising.envs.gym_adapters``; the
parity check of a compiled form in ``torch_ising.envs.kernel_check``; drawings in
``torch_ising.envs.plotting`` (matplotlib is imported only when drawing). Importing ``envs``
registers the gymnasium ids of the built-in bodies (``torch_ising.envs.registration.ENV_IDS``)
without loading entry points.
"""

# Mountain Car first: registration order is the order of figure columns and of the CLI's lists
# (the paper's two bodies, then CartPole, which no stage of the paper's reproduction runs).
from torch_ising.envs import mountain_car  # isort: skip
from torch_ising.envs import acrobot  # isort: skip
from torch_ising.envs import cartpole  # isort: skip
from torch_ising.envs.acrobot import AcrobotParams
from torch_ising.envs.cartpole import CartPoleParams
from torch_ising.envs.coding import (
    SPEED_CODINGS,
    BinarySpeedEncoder,
    MotorDecoder,
    SpeedCoding,
    decode_motors,
    encode_speed,
    speed_bin,
    speed_bin_edges,
)
from torch_ising.envs.gym_adapters import TorchEnv, TorchVectorEnv
from torch_ising.envs.kernel_check import check_kernel_body
from torch_ising.envs.mountain_car import MountainCarParams
from torch_ising.envs.presets import (
    PRESETS,
    EnvParams,
    module_for,
    preset,
    resolve,
    state_bounds,
)
from torch_ising.envs.registration import ENV_IDS, register_envs
from torch_ising.envs.registry import (
    DifficultyProtocol,
    EnvSpec,
    env_for_params,
    get_env,
    register_env,
    registered_envs,
    registered_specs,
)
from torch_ising.sampler.kernel_body import KernelBody, KernelForm, pack_params
from torch_ising.envs.plotting import plot_trajectory as _plot

__all__ = [
    "acrobot", "mountain_car", "cartpole", "CartPoleParams", "AcrobotParams",
    "MountainCarParams", "EnvParams", "PRESETS",
    "preset", "module_for", "resolve", "state_bounds", "BinarySpeedEncoder", "MotorDecoder",
    "encode_speed", "decode_motors", "speed_bin", "speed_bin_edges", "SpeedCoding",
    "SPEED_CODINGS", "TorchEnv", "TorchVectorEnv", "ENV_IDS", "register_envs",
    "plot_trajectory", "EnvSpec", "DifficultyProtocol", "register_env", "get_env",
    "registered_envs", "registered_specs", "env_for_params", "KernelBody", "KernelForm",
    "pack_params", "check_kernel_body",
]


def plot_trajectory(*args, **kwargs):
    """See [`torch_ising.envs.plotting.plot_trajectory`][] (imported lazily to keep ``import
    torch_ising.envs`` light)."""

    return _plot(*args, **kwargs)


register_envs(entry_points=False)
