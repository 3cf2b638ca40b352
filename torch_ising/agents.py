"""Embodied agents (SPEC 4): a controller network wired to a registered body.

:func:`make_embodiment` turns a body of the environment registry (:mod:`torch_ising.envs.registry`:
Mountain Car, the Acrobot, or one a user registered) into an
:class:`~torch_ising.embodied_sweep.Embodiment`: the speed sensor written as bits on the
sensor units, the motor decoder on the motor units, the preset's constants, the body's goal.
:class:`EmbodiedAgents` bundles B agents of one size: the topology (the body's sensors, N_h
hidden, its motors: 4 + N_h + 2 units for the built-ins), parameters, each unit's sorted
reference correlations and target means, the embodiment and the per-trial training logs. Agent
files are plain ``.npz`` laid out like the authors' (``h`` (N,), ``J`` (N, N) upper-triangular,
``m_target``, ``c_reference``) plus our ``references``, settings and logs, so the two load the
same way.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from torch_ising.envs.coding import decode_motors, encode_speed
from torch_ising.envs.registry import EnvSpec, RegistryView, get_env, registered_specs

from .authors import load_authors_npz
from .embodied_sweep import Embodiment
from .io import FileFormatError, load_npz, save_npz_atomic, settings_of
from .params import IsingParams
from .topology import Topology, embodied

__all__ = ["ENVIRONMENTS", "PRESETS", "make_embodiment", "env_params", "EmbodiedAgents",
           "agent_file_name", "LOG_KEYS"]

#: Read-only view of the environment registry kept for old callers: env name -> (module of
#: pure functions, kernel kind or None, params class). New code calls
#: ``torch_ising.envs.registry.get_env``.
ENVIRONMENTS: RegistryView = RegistryView(
    lambda: {s.name: (s.module, s.kernel_kind, s.params_type) for s in registered_specs()},
    "ENVIRONMENTS")
PRESETS = ("paper", "classic")  # the built-in bodies' presets (a spec lists its own)
N_BITS = 4                      # the built-in bodies' speed sensor: 16 bins as 4 bits (SPEC 4)
LOG_KEYS = ("fit_error", "mean_height", "max_height")


def _env_name(env: str) -> str:
    """The canonical name of ``env`` (any spelling or alias), through the registry."""
    return get_env(env).name


def env_params(env: str, preset: str | None = None) -> Any:
    """The constants of environment ``env`` under ``preset`` (default: the body's default
    preset, "paper" for the built-ins; they also have "classic")."""
    return get_env(env).params(preset)


def make_embodiment(env: str | EnvSpec, n_sensors: int | None = None, n_hidden: int = 1,
                    preset: str | None = None, n_motors: int | None = None) -> Embodiment:
    """The registered body ``env`` ("mountain-car", "acrobot", ...) as an :class:`Embodiment`.

    Units follow :func:`torch_ising.topology.embodied` (sensors, hidden, motors; the counts
    default to the body's ``n_sensors`` and ``n_motors``, 4 and 2 for the built-ins): the
    sensed speed (car velocity / first link's angular speed) is cut into 2^n_sensors bins over
    [-v_max, v_max], v_max = the body's ``sensor_range``, with the bin edges of the preset's
    ``speed_coding`` (the paper presets: the published experiments' formulas, SPEC 4), and
    written MSB first as inputs +-1 on the ``n_sensors`` sensor units; the mean of the
    ``n_motors`` motor spins is the action. Env states are (B, D) tensors (D = 2 for Mountain
    Car, 4 for the Acrobot) on the reset generator's device. ``goal_reached`` is the body's
    task success under ``preset``. ``kernel_spec`` (bodies with a ``kernel_kind``) describes
    the same so a compiled backend can fuse it.
    """
    spec = get_env(env)
    module = spec.module
    preset = spec.default_preset if preset is None else preset
    params = spec.params(preset)
    n_bits = spec.n_sensors if n_sensors is None else int(n_sensors)
    topo = embodied(n_hidden, n_bits, spec.n_motors if n_motors is None else n_motors)
    v_max = module.sensor_range(params)
    coding = spec.sensor_coding(params)

    def reset(batch_size: int, generator: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
        return module.reset(params, batch_size, generator, dtype=dtype, device=generator.device)

    def step(env_state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        # The sweep only ever passes decoded actions, so the per-step checks (a device sync
        # each on CUDA) are skipped.
        return module.step(env_state, action, params, check=False)

    def sense(env_state: torch.Tensor) -> torch.Tensor:
        return encode_speed(module.sensor_speed(env_state, params), v_max, n_bits, coding)

    def height(env_state: torch.Tensor) -> torch.Tensor:
        return module.height(env_state, params)

    def goal_reached(env_state: torch.Tensor) -> torch.Tensor:
        return module.goal_reached(env_state, params)

    kernel = None
    if spec.kernel_kind is not None:
        kernel = {"env": spec.kernel_kind, "env_params": params, "n_bits": n_bits,
                  "v_max": float(v_max)}
    return Embodiment(reset=reset, step=step, sense=sense, act=decode_motors, height=height,
                      sensor_units=topo.group("sensors"), motor_units=topo.group("motors"),
                      name=f"{spec.name}-{preset}", kernel_spec=kernel,
                      goal_reached=goal_reached)


def _topology(spec: EnvSpec, n_hidden: int) -> Topology:
    """The controller of ``spec``'s body with ``n_hidden`` hidden units."""
    return embodied(n_hidden, spec.n_sensors, spec.n_motors)


def agent_file_name(n_hidden: int, index: int) -> str:
    """``nhNN-agentK.npz``, the authors' naming."""
    return f"nh{int(n_hidden):02d}-agent{int(index)}.npz"


def _check_n_hidden(n_hidden: object) -> int:
    if isinstance(n_hidden, bool) or not isinstance(n_hidden, (int, np.integer)):
        raise TypeError(f"n_hidden must be an int, got {type(n_hidden).__name__}")
    if n_hidden < 1:
        raise ValueError(f"n_hidden (N_h, the number of hidden units) must be >= 1, "
                         f"got {n_hidden}")
    return int(n_hidden)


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
        """The registered body these agents drive."""
        return get_env(self.env)

    @property
    def n_hidden(self) -> int:
        """N_h."""
        return len(self.topology.group("hidden"))

    # ----- constructors ----------------------------------------------------------------
    @classmethod
    def new(cls, env: str, n_hidden: int, n_agents: int, generator: torch.Generator,
            reference: Any = None, preset: str | None = None,
            dtype: torch.dtype = torch.float64) -> "EmbodiedAgents":
        """``n_agents`` untrained agents (h = J = 0) with fresh sorted references per unit.

        ``reference``: a :class:`~torch_ising.reference.ReferenceCorrelations` (None: the
        shipped default). References (B, N, N-1) are drawn from ``generator`` (whose device
        the agents live on); target means are 0. ``preset`` None: the body's default.
        """
        n_hidden = _check_n_hidden(n_hidden)
        if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)):
            raise TypeError(f"n_agents must be an int, got {type(n_agents).__name__}")
        if n_agents < 1:
            raise ValueError(f"n_agents must be >= 1, got {n_agents}")
        spec = get_env(env)
        preset = spec.default_preset if preset is None else preset
        embodiment = make_embodiment(spec, n_hidden=n_hidden, preset=preset)
        if reference is None:
            from .reference import ReferenceCorrelations
            reference = ReferenceCorrelations.default()
        topo = _topology(spec, n_hidden)
        device = generator.device
        params = IsingParams.zeros(int(n_agents), topo, dtype, device)
        refs = reference.sample_sorted(int(n_agents), topo.n_units, generator, dtype=dtype,
                                       device=device)
        m_target = torch.zeros(int(n_agents), topo.n_units, dtype=dtype, device=device)
        return cls(spec.name, params, refs, m_target, embodiment, preset,
                   names=[agent_file_name(n_hidden, k)[:-4] for k in range(int(n_agents))])

    @classmethod
    def from_authors(cls, source: str | os.PathLike | Sequence[str | os.PathLike], env: str,
                     n_hidden: int | None = None, preset: str | None = None,
                     dtype: torch.dtype = torch.float64) -> "EmbodiedAgents":
        """The authors' trained agents of one size (SPEC 6), batched.

        ``source``: a list of ``nhNN-agentK.npz`` files, or a folder holding them (the
        reference-data folder itself or its ``mountain-car``/``acrobot`` subfolder). With a
        folder, ``n_hidden`` picks the size (required when the folder holds several).
        Units are sensors, hidden, motors (the body's counts); loading checks that
        sensor-sensor, sensor-motor and motor-motor couplings and the sensor fields are 0.
        """
        spec = get_env(env)
        key = spec.name
        preset = spec.default_preset if preset is None else preset
        paths = _authors_paths(source, key, n_hidden)
        models = [load_authors_npz(p, embodied_agent=True, dtype=dtype,
                                   n_sensors=spec.n_sensors, n_motors=spec.n_motors)
                  for p in paths]
        sizes = {m.params.n_units for m in models}
        if len(sizes) != 1:
            raise ValueError(f"agents of one batch must have one size; got N = {sorted(sizes)} "
                             f"from {[str(p) for p in paths]}")
        n = sizes.pop()
        nh = _check_n_hidden(n - spec.n_io_units)
        if n_hidden is not None and nh != n_hidden:
            raise ValueError(f"n_hidden={n_hidden} requested but the files have N_h = {nh}")
        params = IsingParams.concatenate([m.params for m in models])
        refs, targets = [], []
        for p, m in zip(paths, models):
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
        ``fit_error``, ``mean_height``, ``max_height`` (T,) and the settings. Returns the paths.
        """
        directory = Path(directory)
        J_upper = self.params.to_upper_triangular()
        out = []
        for k, name in enumerate(self.names):
            arrays = {"h": self.params.h[k], "J": J_upper[k], "references": self.references[k],
                      "c_reference": self.references[k], "m_target": self.m_target[k]}
            for log in LOG_KEYS:
                if log in self.logs:
                    arrays[log] = self.logs[log][:, k].to(torch.float64)
            settings = dict(self.settings, env=self.env, preset=self.preset,
                            n_hidden=self.n_hidden, agent=k, name=name,
                            dtype=str(self.params.dtype).replace("torch.", ""))
            out.append(save_npz_atomic(directory / f"{name}.npz", arrays, settings=settings))
        return out

    @classmethod
    def load(cls, files: str | os.PathLike | Sequence[str | os.PathLike],
             env: str | None = None, device: torch.device | str | None = None,
             dtype: torch.dtype | None = None) -> "EmbodiedAgents":
        """Agents from one or several of our agent files (one size), batched in file order.

        ``env`` and ``preset`` come from the files' settings unless ``env`` is given.
        """
        paths = [Path(files)] if isinstance(files, (str, os.PathLike)) else [Path(f) for f in files]
        if not paths:
            raise ValueError("no agent files given")
        hs, Js, refs, targets, logs, names = [], [], [], [], {k: [] for k in LOG_KEYS}, []
        settings: dict[str, Any] = {}
        for p in paths:
            data = load_npz(p, required=("h", "J", "references", "m_target"),
                            real=("h", "J", "references", "m_target") + tuple(LOG_KEYS))
            s = settings_of(data)
            if settings and (s.get("env"), s.get("n_hidden")) != (settings.get("env"),
                                                                 settings.get("n_hidden")):
                raise ValueError(f"{p}: agent of env {s.get('env')!r}, N_h {s.get('n_hidden')} "
                                 f"does not match the first file's {settings.get('env')!r}, "
                                 f"N_h {settings.get('n_hidden')}")
            settings = settings or s
            file_dtype = getattr(torch, str(s.get("dtype", "float64")), torch.float64)
            want = dtype or file_dtype
            hs.append(torch.as_tensor(data["h"], dtype=want))
            Js.append(torch.as_tensor(data["J"], dtype=want))
            refs.append(torch.as_tensor(data["references"], dtype=want))
            targets.append(torch.as_tensor(data["m_target"], dtype=want))
            for k in LOG_KEYS:
                if k in data:
                    logs[k].append(torch.as_tensor(data[k], dtype=torch.float64))
            names.append(p.stem)
        n = hs[0].shape[0]
        if any(h.shape[0] != n for h in hs):
            raise ValueError(f"agent files have different sizes N: {[h.shape[0] for h in hs]}")
        spec = get_env(env if env is not None else settings.get("env", ""))
        key = spec.name
        preset = settings.get("preset", spec.default_preset)
        nh = _check_n_hidden(n - spec.n_io_units)
        topo = _topology(spec, nh)
        try:
            params = IsingParams.from_upper_triangular(torch.stack(hs), torch.stack(Js), topo)
        except ValueError as exc:
            raise FileFormatError(f"{paths[0]}..: {exc}") from exc
        log_tensors = {k: torch.stack(v, dim=1) for k, v in logs.items()
                       if v and len(v) == len(paths) and len({x.shape for x in v}) == 1}
        agents = cls(key, params, torch.stack(refs), torch.stack(targets),
                     make_embodiment(key, n_hidden=nh, preset=preset), preset, log_tensors,
                     names, {k: v for k, v in settings.items()
                             if k not in ("agent", "name", "n_hidden", "env", "preset", "dtype")})
        return agents.to(device) if device is not None else agents

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> "EmbodiedAgents":
        """A copy with params, references and targets on ``device`` / in ``dtype``."""
        return replace(self, params=self.params.to(device, dtype),
                       references=self.references.to(device=device, dtype=dtype),
                       m_target=self.m_target.to(device=device, dtype=dtype))

    def mean_abs_coupling(self) -> torch.Tensor:
        """(B,) mean |J_ij| over the allowed pairs i < j of each agent."""
        upper = self.topology.coupling_mask.triu(1).to(self.params.device)
        return self.params.J.abs()[:, upper].mean(-1)


_AGENT_FILE = re.compile(r"^nh(\d+)-agent(\d+)\.npz$")


def _authors_paths(source: Any, env: str, n_hidden: int | None) -> list[Path]:
    if not isinstance(source, (str, os.PathLike)):
        paths = [Path(p) for p in source]
        if not paths:
            raise ValueError("no agent files given")
        return paths
    folder = Path(source)
    if folder.is_file():
        return [folder]
    if (folder / env).is_dir():
        folder = folder / env
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder of agent files")
    found: dict[int, list[tuple[int, Path]]] = {}
    for p in folder.iterdir():
        m = _AGENT_FILE.match(p.name)
        if m:
            found.setdefault(int(m.group(1)), []).append((int(m.group(2)), p))
    if not found:
        raise FileNotFoundError(f"{folder}: no nhNN-agentK.npz files")
    if n_hidden is None:
        if len(found) > 1:
            raise ValueError(f"{folder} holds agents of several sizes N_h = {sorted(found)}; "
                             f"pass n_hidden")
        n_hidden = next(iter(found))
    n_hidden = _check_n_hidden(n_hidden)
    if n_hidden not in found:
        raise FileNotFoundError(f"{folder}: no agents with N_h = {n_hidden}; sizes present: "
                                f"{sorted(found)}")
    return [p for _, p in sorted(found[n_hidden])]
