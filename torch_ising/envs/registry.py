"""The environment registry: one [`EnvSpec`][] per body, looked up by name everywhere.

An [`EnvSpec`][] is data: the module of pure functions of the body, its presets, its numbers
of sensor and motor units, its task-difficulty protocol, its figure title, its drawing hooks and
(optionally) its compiled form. Everything else in the library (agents,
training, the CLI, task difficulty, figures, backends) asks the registry instead of naming
bodies, so a new body is one module and one [`register_env`][] call:

    from torch_ising.envs.registry import EnvSpec, register_env
    import my_pendulum                    # reset, step, height, sensor_speed, ... (see EnvModule)

    register_env(EnvSpec(name="pendulum", module=my_pendulum,
                         params_type=my_pendulum.PendulumParams,
                         presets={"paper": my_pendulum.PendulumParams}))

A body that senses more than one speed, or decodes its motors its own way, adds ``sense`` and
``act`` to its module (see [`EnvModule`][]); one that should run at built-in speed on the
compiled backends adds ``kernel=KernelBody(step, sense, height)``, three numba-compilable
per-chain functions with the exact signatures of [`torch_ising.sampler.kernel_body`][]::

    step(state: float64[:] (D,), action: float64, p: float64[:] (P,)) -> None    # in place
    sense(state: float64[:] (D,), p: float64[:], out: float64[:] (n_sensors,)) -> None
    height(state: float64[:] (D,), p: float64[:]) -> float64

(``p``: [`EnvSpec.kernel_form`][]'s constants). The built-in bodies give theirs the same way
([`torch_ising.envs.kernel_forms`][]). Check a compiled form against the torch functions with
[`torch_ising.envs.kernel_check.check_kernel_body`][]. An
[`Embodiment`][torch_ising.sampler.rules.embodied.Embodiment] of five callables becomes a spec with
``agents.bodies.spec_from_embodiment``. ``torch_ising.envs.cartpole`` is the worked example.

Names are matched after [`normalize_name`][] (case, surrounding blanks and ``_`` versus ``-``
do not matter: "Mountain_Car" is "mountain-car"); a spec's ``aliases`` add other names. A
preset-qualified name such as "mountain_car_paper" or "acrobot-classic" is split by
[`split_preset_name`][]. The built-in bodies register themselves when
``torch_ising.envs.mountain_car``, ``torch_ising.envs.acrobot`` and ``torch_ising.envs.cartpole``
are imported (importing ``torch_ising.envs`` does it).

Two more ways in, for a body that lives in another package:

* **An entry point** in the group ``torch_ising.envs`` ([`ENTRY_POINT_GROUP`][]), declared in
  the user package's ``pyproject.toml``::

      [project.entry-points."torch_ising.envs"]
      pendulum = "my_pkg.bodies:PENDULUM"

  The object it names is an [`EnvSpec`][], or a zero-argument callable that returns one
  (or registers one under the entry point's name and returns None), or a module that
  registers one under that name when imported (``cartpole = "torch_ising.envs.cartpole"``). The
  entry point's name
  must be the spec's name or one of its aliases. Entry points are loaded lazily, once per
  process, at the first lookup ([`get_env`][], [`registered_envs`][], ...), so an
  installed body is known to every command and every Dask worker with the package installed;
  one that fails to load is an [`EnvEntryPointError`][] naming the entry point.
* **A reference** ``"package.module:NAME"`` wherever a body's name is taken ([`get_env`][],
  ``torch-ising train --env package.module:NAME``): the module is imported and its ``NAME``
  (an EnvSpec or such a callable) is registered, in this process only.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
from dataclasses import dataclass, field
from types import MappingProxyType, ModuleType
from typing import Any, Protocol
from collections.abc import Callable, Iterator, Mapping, Sequence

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
           "registered_envs", "registered_specs", "env_for_params", "speed_encoder",
           "resolve_params", "split_preset_name", "normalize_name", "RegistryView",
           "RegisteredNames", "ENTRY_POINT_GROUP", "EnvEntryPointError", "load_entry_points",
           "load_reference", "reference_of", "is_reference"]

#: the entry-point group through which an installed package adds bodies (see the module doc)
ENTRY_POINT_GROUP = "torch_ising.envs"

#: functions every body's module must have (state (B, D), params -> ...; see EnvModule)
REQUIRED_FUNCTIONS = ("reset", "step", "observation", "height", "sensor_speed", "sensor_range",
                      "goal_reached")
_NAME = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*$")


class EnvModule(Protocol):
    """What a body's module provides (the built-ins: ``torch_ising.envs.mountain_car``,
    ``.acrobot``).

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
              dtype: torch.dtype = torch.float64, device: Any = None) -> torch.Tensor:
        """B random initial states (B, D)."""
        ...

    def step(self, state: torch.Tensor, action: torch.Tensor, params: Any, *,
             check: bool = True) -> torch.Tensor:
        """The states (B, D) after one step with actions (B,) in {-1, 0, +1}."""
        ...

    def height(self, state: torch.Tensor, params: Any) -> torch.Tensor:
        """The body's height y (B,)."""
        ...

    def sensor_speed(self, state: torch.Tensor, params: Any) -> torch.Tensor:
        """The speed (B,) the speed sensor reads."""
        ...

    def sensor_range(self, params: Any) -> float:
        """v_max: the speed sensor covers [-v_max, v_max]."""
        ...

    def goal_reached(self, state: torch.Tensor, params: Any) -> torch.Tensor:
        """(B,) bool: whether each body is at its goal."""
        ...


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
        module: the body's pure functions ([`EnvModule`][]).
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
        kernel: the body's compiled form
            ([`KernelBody`][torch_ising.sampler.kernel_body.KernelBody])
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


# ----- bodies from other packages: entry points and "module:NAME" references ------------------
class EnvEntryPointError(ValueError):
    """An installed ``torch_ising.envs`` entry point, or a ``module:NAME`` reference, that
    could not be loaded or does not give a usable body (the message names it)."""


# loaded: every entry point registered; loading: inside load_entry_points (a body's module
# may look names up while it is imported); error: the failure, raised again by every lookup
_EP_STATE: dict[str, Any] = {"loaded": False, "loading": False, "error": None}
_REFERENCES: dict[str, str] = {}  # canonical name -> the "module:NAME" it was registered from


def _entry_points() -> tuple[importlib.metadata.EntryPoint, ...]:
    """The installed entry points of [`ENTRY_POINT_GROUP`][] (every dist-info on sys.path)."""
    return tuple(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP))


def _spec_of(obj: Any, name: str | None, what: str) -> EnvSpec:
    """The spec an entry point or reference gives: ``obj`` itself, or what calling it returns
    (a callable that returns None must have registered a spec called ``name``). Registered
    here unless it already is (a module that registers its spec at import, as the built-ins
    do, gives the registered object)."""
    if isinstance(obj, ModuleType) and name is not None:
        # an entry point naming a module that registers its body when imported
        key = normalize_name(name)
        obj = _SPECS.get(_ALIASES.get(key, key), obj)
    elif not isinstance(obj, EnvSpec) and callable(obj) and not isinstance(obj, type):
        made = obj()
        if made is None and name is not None:
            key = normalize_name(name)
            made = _SPECS.get(_ALIASES.get(key, key))
        obj = made
    if not isinstance(obj, EnvSpec):
        raise EnvEntryPointError(f"{what} gives a {type(obj).__name__}, not an EnvSpec (or a "
                                 f"zero-argument callable returning one)")
    if name is not None and normalize_name(name) not in (obj.name, *obj.aliases):
        raise EnvEntryPointError(f"{what} gives the body {obj.name!r}: the entry point's name "
                                 f"must be the body's name or one of its aliases "
                                 f"{list(obj.aliases)}")
    if _SPECS.get(obj.name) is not obj:
        try:
            register_env(obj)
        except (TypeError, ValueError) as exc:
            raise EnvEntryPointError(f"{what}: {exc}") from exc
    return obj


def _describe(ep: importlib.metadata.EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    where = f" (distribution {dist.name} {dist.version})" if dist is not None else ""
    return f"the {ENTRY_POINT_GROUP} entry point '{ep.name} = {ep.value}'{where}"


def load_entry_points() -> tuple[str, ...]:
    """Register the bodies of every installed [`ENTRY_POINT_GROUP`][] entry point, once per
    process (later calls return at once); returns the names this call added.

    Every lookup of the registry calls this first. An entry point that fails to import, gives
    no [`EnvSpec`][] or clashes with a registered name raises [`EnvEntryPointError`][]
    naming it and its distribution; the error is kept and raised again by every later lookup
    (a half-loaded set of bodies would make some names silently unknown).
    """
    if _EP_STATE["error"] is not None:
        raise _EP_STATE["error"]
    if _EP_STATE["loaded"] or _EP_STATE["loading"]:
        return ()
    _EP_STATE["loading"] = True
    added = []
    try:
        for ep in _entry_points():
            what = _describe(ep)
            try:
                obj = ep.load()
                added.append(_spec_of(obj, ep.name, what).name)
            except EnvEntryPointError:
                raise
            except Exception as exc:
                raise EnvEntryPointError(f"{what} failed to load: {type(exc).__name__}: "
                                         f"{exc}; fix or uninstall that package") from exc
        _EP_STATE["loaded"] = True
    except EnvEntryPointError as exc:
        _EP_STATE["error"] = exc
        raise
    finally:
        _EP_STATE["loading"] = False
    return tuple(added)


def is_reference(name: Any) -> bool:
    """Whether ``name`` is a ``"package.module:NAME"`` reference (a body's name has no ``:``)."""
    return isinstance(name, str) and ":" in name


def load_reference(reference: str) -> EnvSpec:
    """The body of ``"package.module:NAME"``: imports ``package.module``, takes its attribute
    ``NAME`` (dots walk into it: ``module:Class.SPEC``), an [`EnvSpec`][] or a zero-argument
    callable returning one, and registers it in this process unless it already is."""
    module_name, _, attr = reference.strip().partition(":")
    what = f"the body reference {reference!r}"
    if not module_name or not attr:
        raise EnvEntryPointError(f"{what}: give 'package.module:NAME' (an EnvSpec called NAME "
                                 f"in an importable module)")
    load_entry_points()  # so that a referenced body cannot take an installed one's name
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise EnvEntryPointError(f"{what}: cannot import {module_name!r} ({exc}); is it on "
                                 f"sys.path (PYTHONPATH)?") from exc
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise EnvEntryPointError(f"{what}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    spec = _spec_of(obj, None, what)
    _REFERENCES[spec.name] = reference.strip()
    return spec


def reference_of(name: str | EnvSpec) -> str | None:
    """The ``"module:NAME"`` reference body ``name`` was registered from in this process, or
    None (a built-in body, an entry point's, or one of a [`register_env`][] call). Such a
    body is unknown to other processes (Dask workers) unless they import it too."""
    return _REFERENCES.get(get_env(name).name)


def registered_envs() -> tuple[str, ...]:
    """Canonical names of the registered bodies, in registration order (those of installed
    entry points included)."""
    load_entry_points()
    return tuple(_SPECS)


def registered_specs(*, entry_points: bool = True) -> tuple[EnvSpec, ...]:
    """The registered specs, in registration order (installed entry points' included;
    ``entry_points=False``: only those registered so far, loading nothing)."""
    if entry_points:
        load_entry_points()
    return tuple(_SPECS.values())


def _unknown(name: str) -> ValueError:
    aliases = f" (aliases: {sorted(_ALIASES)})" if _ALIASES else ""
    return ValueError(f"unknown environment {name!r}; known environments: "
                      f"{sorted(_SPECS)}{aliases}; add one with torch_ising.envs.register_env, "
                      f"a {ENTRY_POINT_GROUP!r} entry point or 'package.module:NAME'")


def get_env(name: str | EnvSpec) -> EnvSpec:
    """The spec called ``name`` (any spelling or alias; a spec is returned as it is; a
    ``"package.module:NAME"`` reference is imported and registered, [`load_reference`][])."""
    if isinstance(name, EnvSpec):
        return name
    if is_reference(name):
        return load_reference(name)
    load_entry_points()
    key = normalize_name(name)
    key = _ALIASES.get(key, key)
    if key not in _SPECS:
        raise _unknown(name)
    return _SPECS[key]


def split_preset_name(name: str) -> tuple[EnvSpec, str]:
    """(spec, preset) of an env name ("acrobot": its default preset) or of a
    preset-qualified name ("mountain_car_paper", "acrobot-classic")."""
    if is_reference(name):
        spec = load_reference(name)
        return spec, spec.default_preset
    load_entry_points()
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
    load_entry_points()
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
        return len(registered_envs())

    def __repr__(self) -> str:
        return f"RegisteredNames{registered_envs()!r}"
