"""Embodied agents ([protocol: embodied agents][embodied-agents]): a controller network wired to a
registered body.

[`make_embodiment`][] turns a body of the environment registry ([`torch_ising.envs.registry`][]:
Mountain Car, the Acrobot, or one a user registered) into an
[`Embodiment`][torch_ising.sampler.rules.embodied.Embodiment]: the speed sensor written as bits on
the sensor units, the motor decoder on the motor units, the preset's constants, the body's goal.
[`EmbodiedAgents`][] bundles B agents of one size: the topology (the body's sensors, N_h
hidden, its motors: 4 + N_h + 2 units for the built-ins), parameters, each unit's sorted
reference correlations and target means, the embodiment and the per-trial training logs. Agent
files are plain ``.npz`` laid out like the authors' (``h`` (N,), ``J`` (N, N) upper-triangular,
``m_target``, ``c_reference``) plus our ``references``, settings and logs, so the two load the
same way.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np
import torch

from torch_ising.envs.coding import decode_motors, encode_speed
from torch_ising.envs.registry import EnvSpec, get_env

from torch_ising.agents.files import (
    LOG_KEYS,
    authors_paths,
    body_of_folder,
    read_agent_files,
    stored_topology,
)
from torch_ising.authors.networks import load_authors_npz
from torch_ising.agents.bodies import controller_topology, resolve_body, unregistered_message
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising._utils.io import FileFormatError, save_npz_atomic
from torch_ising._utils.validation import InputError, check_n_hidden
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import Topology, embodied
from torch_ising.lattice.reference import ReferenceCorrelations

__all__ = ["make_embodiment", "env_params", "EmbodiedAgents",
           "agent_file_name", "LOG_KEYS"]

# the built-in bodies' speed sensor: 16 bins as 4 bits (see the protocol: embodied agents)
N_BITS = 4


def _env_name(env: str) -> str:
    """The canonical name of ``env`` (any spelling or alias), through the registry."""
    return get_env(env).name


def env_params(env: str, preset: str | None = None) -> Any:
    """The constants of environment ``env`` under ``preset`` (default: the body's default
    preset, "paper" for the built-ins; they also have "classic")."""
    return get_env(env).params(preset)


def make_embodiment(env: str | EnvSpec, n_sensors: int | None = None, n_hidden: int = 1,
                    preset: str | None = None, n_motors: int | None = None,
                    topology: Topology | None = None) -> Embodiment:
    """The registered body ``env`` ("mountain-car", "acrobot", ...) as an [`Embodiment`][].

    Units follow [`torch_ising.model.topology.embodied`][] (sensors, hidden, motors; the counts
    default to the body's ``n_sensors`` and ``n_motors``, 4 and 2 for the built-ins): the
    sensed speed (car velocity / first link's angular speed) is cut into 2^n_sensors bins over
    [-v_max, v_max], v_max = the body's ``sensor_range``, with the bin edges of the preset's
    ``speed_coding`` (the paper presets: the published experiments' formulas,
    [protocol: embodied agents][embodied-agents]), and
    written MSB first as inputs +-1 on the ``n_sensors`` sensor units; the mean of the
    ``n_motors`` motor spins is the action. Env states are (B, D) tensors (D = 2 for Mountain
    Car, 4 for the Acrobot) on the reset generator's device. ``goal_reached`` is the body's
    task success under ``preset``. ``kernel`` is the body's compiled form under ``preset``
    (``EnvSpec.kernel_form``, None for a body without one) so a compiled backend can fuse it.

    A body whose module has ``sense`` / ``act`` (EnvModule) is sensed and driven by those
    instead (its ``n_sensors`` / ``n_motors`` are then the spec's). ``topology``: wire the
    sensor and motor units of this controller instead of ``embodied``'s (its groups
    ``sensors`` and ``motors``).
    """
    spec = get_env(env)
    module = spec.module
    preset = spec.default_preset if preset is None else preset
    params = spec.params(preset)
    n_bits = spec.n_sensors if n_sensors is None else int(n_sensors)
    custom_sense = getattr(module, "sense", None)
    if custom_sense is not None and n_bits != spec.n_sensors:
        raise ValueError(f"{spec.name!r} senses with its own sense(): it has {spec.n_sensors} "
                         f"sensor units, not {n_bits}")
    topo = topology if topology is not None else \
        embodied(n_hidden, n_bits, spec.n_motors if n_motors is None else n_motors)
    wrapped = getattr(module, "EMBODIMENT", None)  # a body made from an Embodiment
    if wrapped is not None:
        return replace(wrapped, sensor_units=topo.group("sensors"),
                       motor_units=topo.group("motors"))
    v_max = module.sensor_range(params)
    coding = spec.sensor_coding(params)

    def reset(batch_size: int, generator: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
        return module.reset(params, batch_size, generator, dtype=dtype, device=generator.device)

    def step(env_state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        # The sweep only ever passes decoded actions, so the per-step checks (a device sync
        # each on CUDA) are skipped.
        return module.step(env_state, action, params, check=False)

    def sense(env_state: torch.Tensor) -> torch.Tensor:
        if custom_sense is not None:
            return custom_sense(env_state, params)
        return encode_speed(module.sensor_speed(env_state, params), v_max, n_bits, coding)

    def height(env_state: torch.Tensor) -> torch.Tensor:
        return module.height(env_state, params)

    def goal_reached(env_state: torch.Tensor) -> torch.Tensor:
        return module.goal_reached(env_state, params)

    act = getattr(module, "act", None) or decode_motors
    return Embodiment(reset=reset, step=step, sense=sense, act=act, height=height,
                      sensor_units=topo.group("sensors"), motor_units=topo.group("motors"),
                      name=f"{spec.name}-{preset}",
                      kernel=spec.kernel_form(params, n_bits),
                      goal_reached=goal_reached)


def _topology(spec: EnvSpec, n_hidden: int, topology: Any = None) -> Topology:
    """The controller of ``spec``'s body with ``n_hidden`` hidden units (default: the
    paper's, ``embodied``; see ``bodies.controller_topology``)."""
    return controller_topology(spec, n_hidden, topology)


def agent_file_name(n_hidden: int, index: int) -> str:
    """``nhNN-agentK.npz``, the authors' naming."""
    return f"nh{int(n_hidden):02d}-agent{int(index)}.npz"


@dataclass
class EmbodiedAgents:
    """B agents of one size driving one environment.

    Attributes:
        env: the canonical name of a registered body ("mountain-car", "acrobot", ...);
            ``preset``: one of its presets ("paper" or "classic" for the built-ins).
        params: (B, N) fields and (B, N, N) couplings over ``topology`` (N = n_sensors + N_h
            + n_motors of the body: N_h + 6 for the built-ins).
        references: (B, N, N-1) each unit's reference correlations, sorted decreasing.
        m_target: (B, N) target means (0 in the paper).
        embodiment: the environment as the embodied sweep sees it.
        logs: per-trial training logs, name -> (T, B) float64 (``fit_error``,
            ``mean_height``, ``max_height``); empty before training.
        names: one label per agent (file stem), length B.
        settings: how the agents were made (JSON-serialisable).
        body: the spec of the body when it is not registered (a spec given to ``new`` /
            ``load``, or one made from an Embodiment); None for registered bodies, which are
            looked up by ``env``.
    """

    env: str
    params: IsingParams
    references: torch.Tensor
    m_target: torch.Tensor
    embodiment: Embodiment
    preset: str = "paper"
    logs: dict[str, torch.Tensor] = field(default_factory=dict)
    names: list[str] = field(default_factory=list)
    settings: dict[str, Any] = field(default_factory=dict)
    body: EnvSpec | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        b, n = self.params.batch_size, self.params.n_units
        if tuple(self.references.shape) != (b, n, n - 1):
            raise ValueError(f"references must have shape (B, N, N-1) = {(b, n, n - 1)}, got "
                             f"{tuple(self.references.shape)}")
        if tuple(self.m_target.shape) != (b, n):
            raise ValueError(f"m_target must have shape (B, N) = {(b, n)}, got "
                             f"{tuple(self.m_target.shape)}")
        if not self.names:
            self.names = [f"agent{k}" for k in range(b)]
        if len(self.names) != b:
            raise ValueError(f"names must have one entry per agent ({b}), got {len(self.names)}")

    # ----- shape -----------------------------------------------------------------------
    @property
    def topology(self) -> Topology:
        """The shared topology (sensors, hidden, motors)."""
        return self.params.topology

    @property
    def n_agents(self) -> int:
        """B."""
        return self.params.batch_size

    @property
    def n_units(self) -> int:
        """N = n_sensors + N_h + n_motors (N_h + 6 for the built-in bodies)."""
        return self.params.n_units

    @property
    def spec(self) -> EnvSpec:
        """The body these agents drive (``body``, else the registered one named ``env``)."""
        if self.body is not None:
            return self.body
        try:
            return get_env(self.env)
        except ValueError:
            raise ValueError(unregistered_message(self.env)) from None

    @property
    def n_hidden(self) -> int:
        """N_h: the ``hidden`` group, else the units that are neither sensors nor motors."""
        groups = self.topology.groups
        if "hidden" in groups:
            return len(groups["hidden"])
        return self.n_units - len(groups.get("sensors", ())) - len(groups.get("motors", ()))

    # ----- constructors ----------------------------------------------------------------
    @classmethod
    def new(cls, env: str | EnvSpec | Embodiment, n_hidden: int, n_agents: int,
            generator: torch.Generator, reference: Any = None, preset: str | None = None,
            dtype: torch.dtype = torch.float64, topology: Any = None) -> EmbodiedAgents:
        """``n_agents`` untrained agents (h = J = 0) with fresh sorted references per unit.

        ``env``: a registered name, an EnvSpec or an Embodiment (``bodies.resolve_body``).
        ``reference``: a
        [`ReferenceCorrelations`][torch_ising.lattice.reference.ReferenceCorrelations] (None: the
        shipped default). References (B, N, N-1) are drawn from ``generator`` (whose device the
        agents live on); target means are 0. ``preset`` None: the body's default. ``topology``: None
        (the paper's ``embodied``), a factory ``(n_hidden, n_sensors, n_motors) -> Topology`` such
        as ``topology.layered``, or a Topology (its groups ``sensors``, ``hidden``, ``motors`` must
        match the body).
        """
        n_hidden = check_n_hidden(n_hidden)
        if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)):
            raise TypeError(f"n_agents must be an int, got {type(n_agents).__name__}")
        if n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {n_agents}")
        spec = resolve_body(env)
        preset = spec.default_preset if preset is None else preset
        topo = _topology(spec, n_hidden, topology)
        embodiment = make_embodiment(spec, n_hidden=n_hidden, preset=preset, topology=topo)
        if reference is None:
            reference = ReferenceCorrelations.default()
        device = generator.device
        params = IsingParams.zeros(int(n_agents), topo, dtype, device)
        refs = reference.sample_sorted(int(n_agents), topo.n_units, generator, dtype=dtype,
                                       device=device)
        m_target = torch.zeros(int(n_agents), topo.n_units, dtype=dtype, device=device)
        return cls(spec.name, params, refs, m_target, embodiment, preset,
                   names=[agent_file_name(n_hidden, k)[:-4] for k in range(int(n_agents))],
                   body=body_if_unregistered(spec))

    @classmethod
    def from_authors(cls, source: str | os.PathLike | Sequence[str | os.PathLike], env: str,
                     n_hidden: int | None = None, preset: str | None = None,
                     dtype: torch.dtype = torch.float64) -> EmbodiedAgents:
        """The authors' trained agents of one size ([protocol: the authors' data][authors-data]),
        batched.

        ``source``: a list of ``nhNN-agentK.npz`` files, or a folder holding them (the
        reference-data folder itself or its ``mountain-car``/``acrobot`` subfolder). With a
        folder, ``n_hidden`` picks the size (required when the folder holds several).
        Units are sensors, hidden, motors (the body's counts); loading checks that
        sensor-sensor, sensor-motor and motor-motor couplings and the sensor fields are 0.
        """
        spec = get_env(env)
        key = spec.name
        preset = spec.default_preset if preset is None else preset
        paths = authors_paths(source, key, n_hidden)
        for p in paths:   # the authors' files say their body only by their folder's name
            stated = body_of_folder(p)
            if stated is not None and stated != key:
                raise InputError(f"{p}: an agent of the {stated!r} folder cannot be loaded "
                                 f"as {key!r}; give env={stated!r}, or the {key!r} folder")
        models = [load_authors_npz(p, embodied_agent=True, dtype=dtype,
                                   n_sensors=spec.n_sensors, n_motors=spec.n_motors)
                  for p in paths]
        sizes = {m.params.n_units for m in models}
        if len(sizes) != 1:
            raise ValueError(f"agents of one batch must have one size; got N = {sorted(sizes)} "
                             f"from {[str(p) for p in paths]}")
        n = sizes.pop()
        nh = check_n_hidden(n - spec.n_io_units)
        if n_hidden is not None and nh != n_hidden:
            raise ValueError(f"n_hidden={n_hidden} requested but the files have N_h = {nh}")
        params = IsingParams.concatenate([m.params for m in models])
        refs, targets = [], []
        for p, m in zip(paths, models, strict=True):
            if m.c_reference is None or m.m_target is None:
                raise FileFormatError(f"{p}: an agent file needs c_reference and m_target")
            refs.append(m.c_reference)
            targets.append(m.m_target)
        return cls(key, params, torch.stack(refs), torch.stack(targets),
                   make_embodiment(key, n_hidden=nh, preset=preset), preset,
                   names=[Path(p).stem for p in paths],
                   settings={"source": "authors", "files": [str(p) for p in paths]})

    # ----- files -----------------------------------------------------------------------
    def save(self, directory: str | os.PathLike) -> list[Path]:
        """Write one ``DIR/<name>.npz`` per agent (names default to ``nhNN-agentK``).

        Each holds ``h`` (N,), ``J`` (N, N) upper-triangular (as the authors'),
        ``references`` and ``c_reference`` (N, N-1), ``m_target`` (N,), the per-trial logs
        ``fit_error``, ``mean_height``, ``max_height`` (T,), the controller's
        ``coupling_mask`` (N, N) and ``field_mask`` (N,) bool, and the settings (with the
        env name, preset, and the topology's ``groups`` and ``input_units``). Returns the paths.
        """
        directory = Path(directory)
        J_upper = self.params.to_upper_triangular()
        topo = self.topology
        out = []
        for k, name in enumerate(self.names):
            arrays = {"h": self.params.h[k], "J": J_upper[k], "references": self.references[k],
                      "c_reference": self.references[k], "m_target": self.m_target[k],
                      "coupling_mask": topo.coupling_mask, "field_mask": topo.field_mask}
            for log in LOG_KEYS:
                if log in self.logs:
                    arrays[log] = self.logs[log][:, k].to(torch.float64)
            settings = dict(self.settings, env=self.env, preset=self.preset,
                            n_hidden=self.n_hidden, agent=k, name=name,
                            dtype=str(self.params.dtype).replace("torch.", ""),
                            groups={g: list(u) for g, u in topo.groups.items()},
                            input_units=list(topo.input_units))
            out.append(save_npz_atomic(directory / f"{name}.npz", arrays, settings=settings))
        return out

    @classmethod
    def load(cls, files: str | os.PathLike | Sequence[str | os.PathLike],
             env: str | EnvSpec | Embodiment | None = None,
             device: torch.device | str | None = None,
             dtype: torch.dtype | None = None) -> EmbodiedAgents:
        """Agents from one or several of our agent files (one size), batched in file order.

        ``env`` (a registered name, an EnvSpec or an Embodiment) and ``preset`` come from the
        files' settings unless ``env`` is given (a warning when it is not the files' body). A file
        that stores its controller (``coupling_mask``, ``field_mask`` and the settings' ``groups``;
        every file saved by [`save`][] since the mask was stored) is loaded with that topology,
        whatever ``embodied`` would rebuild (a layered agent stays layered); older files get
        ``embodied(N - n_sensors - n_motors)`` as before. The body of a file that names an
        unregistered body (and no ``env``) cannot be rebuilt: its parameters still load, with
        a warning saying how to register it, and ``embodiment`` is None.
        """
        paths = [Path(files)] if isinstance(files, (str, os.PathLike)) else [Path(f) for f in files]
        read = read_agent_files(paths, dtype)
        settings, n, masks = read.settings, read.n_units, read.masks
        name = str(settings.get("env", ""))
        spec = resolve_body(env) if env is not None else _registered_or_none(name)
        if spec is not None and name and name != spec.name:
            # A file that states its body is loaded only as that body: another one is what a
            # wrong folder looks like, and its numbers would be of another task.
            raise InputError(f"{paths[0]}: agents trained in {name!r} cannot be loaded as "
                             f"{spec.name!r}; leave env out (or give env={name!r}) to load "
                             f"them as the body they were trained in")
        if masks is not None:
            topo = stored_topology(paths[0], masks, settings)
        elif spec is None:
            raise ValueError(f"{paths[0]}: {unregistered_message(name)} (this file stores no "
                             f"controller mask, so nothing can be loaded without its body)")
        else:
            topo = _topology(spec, check_n_hidden(n - spec.n_io_units))
        if topo.n_units != n:
            raise FileFormatError(f"{paths[0]}: stored coupling_mask is for N = "
                                  f"{topo.n_units} units, h for {n}")
        try:
            params = IsingParams.from_upper_triangular(read.h, read.J, topo)
        except ValueError as exc:
            raise FileFormatError(f"{paths[0]}..: {exc}") from exc
        embodiment, preset = None, str(settings.get("preset", ""))
        if spec is None:
            warnings.warn(f"{paths[0]}: loaded the parameters only (embodiment is None); "
                          f"{unregistered_message(name)}", UserWarning, stacklevel=2)
        else:
            for group, count in (("sensors", spec.n_sensors), ("motors", spec.n_motors)):
                if len(topo.groups.get(group, ())) != count:
                    raise ValueError(f"{paths[0]}: the stored controller has "
                                     f"{len(topo.groups.get(group, ()))} {group} units; body "
                                     f"{spec.name!r} has {count}")
            preset = preset if preset in spec.presets else spec.default_preset
            nh = check_n_hidden(n - spec.n_io_units)
            embodiment = make_embodiment(spec, n_hidden=nh, preset=preset, topology=topo)
            name = spec.name
        agents = cls(name, params, read.references, read.m_target, embodiment,
                     preset, read.logs, read.names,
                     {k: v for k, v in settings.items()
                      if k not in ("agent", "name", "n_hidden", "env", "preset", "dtype",
                                   "groups", "input_units")},
                     body=None if spec is None else body_if_unregistered(spec))
        return agents.to(device) if device is not None else agents

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> EmbodiedAgents:
        """A copy with params, references and targets on ``device`` / in ``dtype``."""
        return replace(self, params=self.params.to(device, dtype),
                       references=self.references.to(device=device, dtype=dtype),
                       m_target=self.m_target.to(device=device, dtype=dtype))

    def mean_abs_coupling(self) -> torch.Tensor:
        """(B,) mean |J_ij| over the allowed pairs i < j of each agent."""
        upper = self.topology.coupling_mask.triu(1).to(self.params.device)
        return self.params.J.abs()[:, upper].mean(-1)


def _registered_or_none(name: str) -> EnvSpec | None:
    try:
        return get_env(name)
    except ValueError:
        return None


def body_if_unregistered(spec: EnvSpec) -> EnvSpec | None:
    """``spec`` when the registry does not hold it under its name (agents keep it), else None."""
    return None if _registered_or_none(spec.name) is spec else spec


