"""The environment registry: one :class:`EnvSpec` per body, looked up by name everywhere.

An :class:`EnvSpec` is data: the module of pure functions of the body, its presets, its numbers
of sensor and motor units, its task-difficulty protocol, its figure title, its drawing hooks and
(optionally) its compiled form. Everything else in the library (agents,
training, the CLI, task difficulty, figures, backends) asks the registry instead of naming
bodies, so a new body is one module and one :func:`register_env` call::

    from torch_ising.envs.registry import EnvSpec, register_env
    import my_pendulum                    # reset, step, height, sensor_speed, ... (see EnvModule)

    register_env(EnvSpec(name="pendulum", module=my_pendulum,
                         params_type=my_pendulum.PendulumParams,
                         presets={"paper": my_pendulum.PendulumParams}))

A body that senses more than one speed, or decodes its motors its own way, adds ``sense`` and
``act`` to its module (see :class:`EnvModule`); one that should run at built-in speed on the
compiled backends adds ``kernel=KernelBody(step, sense, height)``, three numba-compilable
per-chain functions with the exact signatures of :mod:`torch_ising.sampler.kernel_body`::

    step(state: float64[:] (D,), action: float64, p: float64[:] (P,)) -> None    # in place
    sense(state: float64[:] (D,), p: float64[:], out: float64[:] (n_sensors,)) -> None
    height(state: float64[:] (D,), p: float64[:]) -> float64

(``p``: :meth:`EnvSpec.kernel_form`'s constants). The built-in bodies give theirs the same way
(:mod:`torch_ising.envs.kernel_forms`). Check a compiled form against the torch functions with
:func:`torch_ising.envs.kernel_check.check_kernel_body`. An
:class:`~torch_ising.sampler.rules.embodied.Embodiment` of five callables becomes a spec with
``agents.bodies.spec_from_embodiment``. ``torch_ising.envs.cartpole`` is the worked example.

Names are matched after :func:`normalize_name` (case, surrounding blanks and ``_`` versus ``-``
do not matter: "Mountain_Car" is "mountain-car"); a spec's ``aliases`` add other names. A
preset-qualified name such as "mountain_car_paper" or "acrobot-classic" is split by
:func:`split_preset_name`. The built-in bodies register themselves when
``torch_ising.envs.mountain_car`` and ``torch_ising.envs.acrobot`` are imported (importing
``torch_ising.envs`` does it).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Iterator, Mapping, Protocol, Sequence

import numpy as np
import torch

from torch_ising.envs.coding import (
    BinarySpeedEncoder,
    SpeedCoding,
    encode_speed,
    speed_bin_edges,
    speed_coding,
)
from torch_ising.sampler.kernel_body import KernelBody, KernelForm

__all__ = ["EnvSpec", "EnvModule", "DifficultyProtocol", "register_env", "get_env",
           "registered_envs", "registered_specs", "env_for_params", "speed_encoder", "resolve_params", "split_preset_name",
           "normalize_name", "RegistryView", "RegisteredNames"]

#: functions every body's module must have (state (B, D), params -> ...; see EnvModule)
REQUIRED_FUNCTIONS = ("reset", "step", "observation", "height", "sensor_speed", "sensor_range",
                      "goal_reached")
_NAME = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*$")


class EnvModule(Protocol):
    """What a body's module provides (the built-ins: ``torch_ising.envs.mountain_car``, ``.acrobot``).

    ``STATE_DIM`` = D. ``reset(params, B, generator, dtype=, device=) -> (B, D)``;
    ``step(state (B, D), action (B,), params, *, check=True) -> (B, D)``;
    ``observation(state, params) -> (B, O)``; ``height(state, params) -> (B,)``;
    ``sensor_speed(state, params) -> (B,)`` (what the speed sensor reads);
    ``sensor_range(params) -> float`` (v_max of the sensor); ``goal_reached(state, params) ->
    (B,) bool``. Optional: ``state_bounds(params) -> (low (D,), high (D,))`` float64,
    ``terminated``, ``NAME``; ``sense(state (B, D), params) -> (B, n_sensors)`` the sensor
    inputs (default: ``sensor_speed`` in 2^n_sensors bins of [-sensor_range, sensor_range] under
    the params' ``speed_coding``, written as bits, ``envs.coding.encode_speed``);
    ``act(motor_spins (B, n_motors)) -> (B,)`` the action (default: ``envs.coding.decode_motors``,
    the mean of the spins rounded to {-1, 0, +1}).
    """

    STATE_DIM: int

    def reset(self, params: Any, batch_size: int, generator: torch.Generator | None = None,
              dtype: torch.dtype = torch.float64, device: Any = None) -> torch.Tensor: ...

    def step(self, state: torch.Tensor, action: torch.Tensor, params: Any, *,
             check: bool = True) -> torch.Tensor: ...

    def height(self, state: torch.Tensor, params: Any) -> torch.Tensor: ...

    def sensor_speed(self, state: torch.Tensor, params: Any) -> torch.Tensor: ...

    def sensor_range(self, params: Any) -> float: ...

    def goal_reached(self, state: torch.Tensor, params: Any) -> torch.Tensor: ...


@dataclass(frozen=True)
class DifficultyProtocol:
    """The task-difficulty protocol of a body (paper Methods, ``analysis.task_difficulty``):
    random controllers run ``sweeps`` sweeps under ``preset``; success is the module's
    ``goal_reached`` at least once. ``paper_rate``: the paper's success rate (None if the paper
    has none)."""

    sweeps: int
    paper_rate: float | None = None
    preset: str = "paper"

    def __post_init__(self) -> None:
        if isinstance(self.sweeps, bool) or not isinstance(self.sweeps, int) or self.sweeps < 1:
            raise ValueError(f"difficulty sweeps must be an int >= 1, got {self.sweeps!r}")
        if self.paper_rate is not None and not 0.0 <= float(self.paper_rate) <= 1.0:
            raise ValueError(f"paper_rate must be in [0, 1] or None, got {self.paper_rate!r}")


def normalize_name(name: str) -> str:
    """The lookup key of a name: stripped, lower case, ``_`` read as ``-``."""
    if not isinstance(name, str):
        raise TypeError(f"env must be a string, got {type(name).__name__}")
    return name.strip().lower().replace("_", "-")


@dataclass(frozen=True)
class EnvSpec:
    """Everything the library needs to know about one body.

    Attributes:
        name: canonical name, lower case words joined by ``-`` (e.g. "mountain-car").
        module: the body's pure functions (:class:`EnvModule`).
        params_type: the class of its constants (a frozen dataclass; kernels take plain floats).
        presets: preset name -> zero-argument constructor of ``params_type`` ("paper",
            "classic"); ``default_preset`` must be one of them.
        aliases: other names that resolve to this spec (normalized like ``name``).
        n_sensors, n_motors: sensor units (bits of the speed code) and motor units of the
            paper's controller for this body (4 and 2 for the built-ins).
        title: the body's name in figures (default: ``name``).
        difficulty: the task-difficulty protocol, or None.
        plot_trajectory: ``(params, states (T, D) float64 ndarray, ax, *, kind, height_form,
            **line_kwargs) -> ax`` (see ``envs.plotting.plot_trajectory``), or None.
        draw_state: ``(params, state (D,) float64 ndarray, ax) -> None`` (one frame), or None.
        gym_ids: preset -> (gymnasium id, max_episode_steps) registered by
            ``envs.registration.register_envs``.
        goal: the task's goal in words, for reports (e.g. "x = pi/6 = 0.524"), or "".
        progress: (label, state column) of the coordinate whose maximum tells how far a run
            got (Mountain Car: ("x", 0)), or None to report the maximum height ("y").
        kernel: the body's compiled form (:class:`~torch_ising.sampler.kernel_body.KernelBody`)
            for the compiled backends, or None (the body runs on the eager torch path).
    """

    name: str
    module: Any
    params_type: type
    presets: Mapping[str, Callable[[], Any]]
    default_preset: str = "paper"
    aliases: tuple[str, ...] = ()
    n_sensors: int = 4
    n_motors: int = 2
    title: str = ""
    difficulty: DifficultyProtocol | None = None
    plot_trajectory: Callable[..., Any] | None = None
    draw_state: Callable[..., Any] | None = None
    gym_ids: Mapping[str, tuple[str, int]] = field(default_factory=dict)
    goal: str = ""
    progress: tuple[str, int] | None = None
    kernel: KernelBody | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"env name must be lower case words joined by '-' (e.g. "
                             f"'mountain-car'), got {self.name!r}")
        missing = [f for f in REQUIRED_FUNCTIONS if not callable(getattr(self.module, f, None))]
        if missing:
            raise ValueError(f"env {self.name!r}: its module lacks the functions {missing}")
        dim = getattr(self.module, "STATE_DIM", None)
        if isinstance(dim, bool) or not isinstance(dim, int) or dim < 1:
            raise ValueError(f"env {self.name!r}: module.STATE_DIM must be an int >= 1, "
                             f"got {dim!r}")
        if not isinstance(self.params_type, type):
            raise TypeError(f"env {self.name!r}: params_type must be a class")
        presets = dict(self.presets)
        if not presets or not all(isinstance(k, str) and callable(v) for k, v in presets.items()):
            raise ValueError(f"env {self.name!r}: presets must map names to constructors")
        if self.default_preset not in presets:
            raise ValueError(f"env {self.name!r}: default_preset {self.default_preset!r} is not "
                             f"one of its presets {sorted(presets)}")
        for count, low, high in (("n_sensors", 1, 16), ("n_motors", 1, 64)):
            value = getattr(self, count)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ValueError(f"env {self.name!r}: {count} must be an int in {low}..{high}, "
                                 f"got {value!r}")
        for hook in ("plot_trajectory", "draw_state"):
            if getattr(self, hook) is not None and not callable(getattr(self, hook)):
                raise TypeError(f"env {self.name!r}: {hook} must be callable or None")
        if self.kernel is not None and not isinstance(self.kernel, KernelBody):
            raise TypeError(f"env {self.name!r}: kernel must be a KernelBody or None")
        for hook in ("sense", "act"):
            if getattr(self.module, hook, None) is not None \
                    and not callable(getattr(self.module, hook)):
                raise TypeError(f"env {self.name!r}: module.{hook} must be callable")
        if self.difficulty is not None and self.difficulty.preset not in presets:
            raise ValueError(f"env {self.name!r}: the difficulty protocol's preset "
                             f"{self.difficulty.preset!r} is not one of {sorted(presets)}")
        gym_ids = dict(self.gym_ids)
        unknown = sorted(set(gym_ids) - set(presets))
        if unknown:
            raise ValueError(f"env {self.name!r}: gym_ids name unknown presets {unknown}")
        object.__setattr__(self, "presets", MappingProxyType(presets))
        object.__setattr__(self, "gym_ids", MappingProxyType(gym_ids))
        object.__setattr__(self, "aliases", tuple(normalize_name(a) for a in self.aliases))
        object.__setattr__(self, "title", self.title or self.name)

    # ----- derived -------------------------------------------------------------------------
    @property
    def state_dim(self) -> int:
        """D, the width of the body's state tensors (B, D)."""
        return int(self.module.STATE_DIM)

    @property
    def n_io_units(self) -> int:
        """Sensor plus motor units: a controller with N_h hidden units has N_h + this."""
        return self.n_sensors + self.n_motors

    @property
    def snake_name(self) -> str:
        """``name`` with ``_`` (the spelling of preset names such as "mountain_car_paper")."""
        return self.name.replace("-", "_")

    def params(self, preset: str | None = None) -> Any:
        """The constants under ``preset`` (default: ``default_preset``)."""
        preset = self.default_preset if preset is None else preset
        if preset not in self.presets:
            raise ValueError(f"unknown preset {preset!r} of env {self.name!r}; expected one "
                             f"of {list(self.presets)}")
        return self.presets[preset]()

    def sensor_coding(self, params: Any = None) -> SpeedCoding:
        """The speed sensor's bin edges: the params' ``speed_coding`` ("uniform" when the
        params have none; default params: the default preset's)."""
        params = self.params() if params is None else params
        return speed_coding(getattr(params, "speed_coding", "uniform"))

    def sense(self, state: torch.Tensor, params: Any, n_sensors: int | None = None
              ) -> torch.Tensor:
        """Sensor inputs (B, n_sensors) of states (B, D) under ``params``: the module's
        ``sense``, or its ``sensor_speed`` in the library's speed code (``n_sensors`` bits,
        v_max = ``sensor_range(params)``, the params' ``speed_coding``)."""
        own = getattr(self.module, "sense", None)
        if own is not None:
            return own(state, params)
        n_bits = self.n_sensors if n_sensors is None else int(n_sensors)
        return encode_speed(self.module.sensor_speed(state, params),
                            self.module.sensor_range(params), n_bits,
                            self.sensor_coding(params))

    def kernel_form(self, params: Any = None, n_sensors: int | None = None
                    ) -> KernelForm | None:
        """The compiled form of the body under ``params`` (default: the default preset's) with
        ``n_sensors`` sensor units (default: the spec's), or None when it has none (no
        ``kernel``, or one that does not describe these params).

        Its constants are ``kernel.pack(params)``; a body sensing with the library's speed code
        (no module ``sense``) gets its sensor's 2^n_sensors - 1 bin edges after them (v_max =
        ``sensor_range(params)``, the params' ``speed_coding``), as the torch encoder bins.
        """
        params = self.params() if params is None else params
        n_sensors = self.n_sensors if n_sensors is None else int(n_sensors)
        if self.kernel is None or not self.kernel.describes(params):
            return None
        p = self.kernel.packed(params)
        if getattr(self.module, "sense", None) is None:
            edges = speed_bin_edges(float(self.module.sensor_range(params)), n_sensors,
                                    getattr(params, "speed_coding", "uniform"))
            p = np.concatenate((p, edges))
        return KernelForm(self.kernel, p, self.state_dim, n_sensors)

    def state_bounds(self, params: Any) -> Any:
        """(low, high) float64 (D,) of the module's ``state_bounds``; refused if it has none."""
        fn = getattr(self.module, "state_bounds", None)
        if fn is None:
            raise NotImplementedError(f"env {self.name!r} declares no state_bounds")
        return fn(params)


# ----- the registry ---------------------------------------------------------------------------
_SPECS: dict[str, EnvSpec] = {}   # canonical name -> spec, in registration order
_ALIASES: dict[str, str] = {}     # normalized alias -> canonical name


def register_env(spec: EnvSpec, *, replace: bool = False) -> EnvSpec:
    """Add ``spec`` to the registry and return it.

    A name (or alias) already taken by another spec is refused; ``replace=True`` replaces the
    spec of the same ``name`` (its old aliases go with it) but still refuses a clash with a
    different spec.
    """
    if not isinstance(spec, EnvSpec):
        raise TypeError(f"register_env takes an EnvSpec, got {type(spec).__name__}")
    for preset in spec.presets:  # a clear error now rather than at the first use
        params = spec.presets[preset]()
        if not isinstance(params, spec.params_type):
            raise TypeError(f"env {spec.name!r}: preset {preset!r} makes a "
                            f"{type(params).__name__}, not a {spec.params_type.__name__}")
        spec.sensor_coding(params)
    if spec.name in _SPECS and not replace:
        raise ValueError(f"env {spec.name!r} is already registered; pass replace=True to "
                         f"replace it")
    taken = {k: v for k, v in _ALIASES.items() if v != spec.name}
    taken.update({k: k for k in _SPECS if k != spec.name})
    for key in (spec.name, *spec.aliases):
        if key in taken:
            raise ValueError(f"env name {key!r} of {spec.name!r} is already taken by env "
                             f"{taken[key]!r}")
    for alias in [a for a, owner in _ALIASES.items() if owner == spec.name]:
        del _ALIASES[alias]
    _SPECS[spec.name] = spec
    for alias in spec.aliases:
        if alias != spec.name:
            _ALIASES[alias] = spec.name
    return spec


def registered_envs() -> tuple[str, ...]:
    """Canonical names of the registered bodies, in registration order."""
    return tuple(_SPECS)


def registered_specs() -> tuple[EnvSpec, ...]:
    """The registered specs, in registration order."""
    return tuple(_SPECS.values())


def _unknown(name: str) -> ValueError:
    aliases = f" (aliases: {sorted(_ALIASES)})" if _ALIASES else ""
    return ValueError(f"unknown environment {name!r}; known environments: "
                      f"{sorted(_SPECS)}{aliases}; torch_ising.envs.register_env adds one")


def get_env(name: str | EnvSpec) -> EnvSpec:
    """The spec called ``name`` (any spelling or alias; a spec is returned as it is)."""
    if isinstance(name, EnvSpec):
        return name
    key = normalize_name(name)
    key = _ALIASES.get(key, key)
    if key not in _SPECS:
        raise _unknown(name)
    return _SPECS[key]


def split_preset_name(name: str) -> tuple[EnvSpec, str]:
    """(spec, preset) of an env name ("acrobot": its default preset) or of a
    preset-qualified name ("mountain_car_paper", "acrobot-classic")."""
    key = normalize_name(name)
    if _ALIASES.get(key, key) in _SPECS:
        spec = get_env(key)
        return spec, spec.default_preset
    parts = key.split("-")
    for cut in range(len(parts) - 1, 0, -1):  # the env part is the longest that resolves
        env, preset = "-".join(parts[:cut]), "-".join(parts[cut:])
        env = _ALIASES.get(env, env)
        if env in _SPECS:
            for p in _SPECS[env].presets:
                if normalize_name(p) == preset:
                    return _SPECS[env], p
    choices = sorted(f"{s.snake_name}_{p}" for s in _SPECS.values() for p in s.presets)
    raise ValueError(f"unknown environment preset {name!r}; expected one of "
                     f"{choices + sorted(s.snake_name for s in _SPECS.values())}")


def env_for_params(params: Any) -> EnvSpec:
    """The registered spec whose ``params_type`` ``params`` is an instance of."""
    for spec in _SPECS.values():
        if isinstance(params, spec.params_type):
            return spec
    names = [s.params_type.__name__ for s in _SPECS.values()]
    listed = " or ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)
    raise TypeError(f"params must be {listed} (the params of a registered env), got "
                    f"{type(params).__name__}")


def speed_encoder(params: Any, n_bits: int = 4) -> BinarySpeedEncoder:
    """The encoder of a registered body's speed sensor for its ``params``: v_max = the body's
    ``sensor_range``, bin edges = its ``speed_coding``."""
    spec = env_for_params(params)
    return BinarySpeedEncoder(n_bits=n_bits, v_max=spec.module.sensor_range(params),
                              coding=spec.sensor_coding(params))


def resolve_params(env: str | Any) -> tuple[EnvSpec, Any]:
    """(spec, params) from a (preset-qualified) name or a params object."""
    if isinstance(env, str):
        spec, preset = split_preset_name(env)
        return spec, spec.params(preset)
    return env_for_params(env), env


# ----- read-only views for the old per-module tables ------------------------------------------
class RegistryView(Mapping):
    """A read-only mapping rebuilt from the registry on every access, so it follows bodies
    registered later (the old constant tables, e.g. ``analysis.task_difficulty.PROTOCOL``)."""

    def __init__(self, build: Callable[[], dict], what: str) -> None:
        self._build, self._what = build, what

    def __getitem__(self, key: Any) -> Any:
        return self._build()[key]

    def __iter__(self) -> Iterator:
        return iter(self._build())

    def __len__(self) -> int:
        return len(self._build())

    def __repr__(self) -> str:
        return f"<{self._what} (from the env registry): {self._build()!r}>"


class RegisteredNames(Sequence):
    """The canonical names of the registered bodies as a live read-only sequence."""

    def __getitem__(self, index: Any) -> Any:
        return registered_envs()[index]

    def __len__(self) -> int:
        return len(_SPECS)

    def __repr__(self) -> str:
        return f"RegisteredNames{registered_envs()!r}"
