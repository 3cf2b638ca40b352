"""What defines an embodied training run ([`TrainingConfig`][]): the body, its controller
and the learning protocol. ``torch_ising.agents.training`` runs it; a checkpoint resumes only
the identical configuration ([`TrainingConfig.as_settings`][]).

The body is anything [`torch_ising.agents.bodies.resolve_body`][] takes (a registered name, an
EnvSpec, an Embodiment); the controller is the paper's ``embodied`` topology unless
``topology`` says otherwise (a factory ``(n_hidden, n_sensors, n_motors) -> Topology`` such as
``topology.layered``, or a fixed Topology). Settings of runs with the defaults are those of
earlier versions (no ``topology`` key), so their checkpoints and output folders still resume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import torch

from torch_ising.envs.registry import EnvSpec

from torch_ising.agents.bodies import controller_topology, resolve_body, topology_label
from torch_ising.model.topology import Topology
from torch_ising._utils.bounds import check, check_total
from torch_ising._utils.validation import check_seed
from torch_ising.runs.memory import check_memory
from torch_ising.learning.rules import CriticalRule

__all__ = ["TrainingConfig", "DTYPES"]

DTYPES = {"float64": torch.float64, "float32": torch.float32}
DTYPE_BYTES = {"float64": 8, "float32": 4}


@dataclass(frozen=True)
class TrainingConfig:
    """What defines a training run; a checkpoint only resumes the identical configuration.

    Attributes:
        env: the body: a registered name ("mountain-car", "acrobot", ...; stored as its
            canonical name), an [`EnvSpec`][] (registered or not) or an
            [`Embodiment`][torch_ising.sampler.rules.embodied.Embodiment]; ``env`` then holds the
            spec's name and [`spec`][] the spec. ``preset``: one of its presets (None, the default:
            the body's default preset, "paper" for the built-ins).
        sizes: the N_h to train (paper: 1, 2, 4, 8, 16, 32, 64).
        n_agents: agents per size (paper: 10).
        trials: learning steps (paper: 1000).
        sweeps: embodied sweeps per trial (paper: 5000).
        seed: base seed; size N uses ``size_seed(seed, N)``.
        reset_every: trials between resets of network state and environment (paper: 10).
        learning_rate: mu (paper: 0.01). ``clip``: bound on |h|, |J| (paper: 2).
        beta: inverse temperature while learning (1).
        dtype: "float64" or "float32". ``backend``: embodied sweep backend ("auto", "torch",
            or a registered name); part of the configuration because backends need not draw
            their random numbers alike.
        topology: the controller: None (``topology.embodied``, the paper's), a factory
            ``(n_hidden, n_sensors, n_motors) -> Topology`` or a Topology (then ``sizes`` must
            be its one N_h). Its groups ``sensors`` / ``motors`` must have the body's counts.
        rule: the learning rule ([`torch_ising.learning.rules`][]): None (the paper's
            critical rule on each agent's references and target means), a rule object, or a
            factory ``agents -> rule`` (e.g. moment matching to per-size targets). Settings
            record its ``name``; a checkpoint resumes only under the same one.
    """

    env: str | EnvSpec | Any
    sizes: tuple[int, ...]
    n_agents: int = 10
    trials: int = 1000
    sweeps: int = 5000
    seed: int = 0
    reset_every: int = 10
    learning_rate: float = 0.01
    clip: float = 2.0
    beta: float = 1.0
    preset: str | None = None
    dtype: str = "float64"
    backend: str = "auto"
    topology: Any = None
    rule: Any = None

    def __post_init__(self) -> None:
        spec = resolve_body(self.env)
        object.__setattr__(self, "_spec", spec)  # not a field: settings hold the name only
        object.__setattr__(self, "env", spec.name)
        sizes = tuple(self.sizes) if not isinstance(self.sizes, int) else (self.sizes,)
        if not sizes:
            raise ValueError("sizes must name at least one N_h")
        sizes = tuple(check("hidden", n, "sizes") for n in sizes)
        if len(set(sizes)) != len(sizes):
            raise ValueError(f"sizes must not repeat, got {list(sizes)}")
        object.__setattr__(self, "sizes", sizes)
        # The declared bounds (torch_ising._utils.bounds), shared with the command's flags;
        # a run of zero trials would write untrained agents (h = J = 0), so trials >= 1.
        for name, bound in (("n_agents", "agents"), ("trials", "trials"), ("sweeps", "sweeps"),
                            ("reset_every", "reset-every")):
            object.__setattr__(self, name, check(bound, getattr(self, name), name))
        check_total(self.trials * self.sweeps, f"--trials {self.trials} x --sweeps "
                                               f"{self.sweeps}")
        object.__setattr__(self, "learning_rate",
                           check("learning-rate", self.learning_rate, "learning_rate"))
        object.__setattr__(self, "beta", check("beta", self.beta))
        for name in ("clip",):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer,
                                                                 np.floating)):
                raise TypeError(f"{name} must be a number, got {type(value).__name__}")
            value = float(value)
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be finite and > 0, got {value}")
            object.__setattr__(self, name, value)
        if self.dtype not in DTYPES:
            raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {self.dtype!r}")
        if self.preset is None:
            object.__setattr__(self, "preset", spec.default_preset)
        if self.preset not in spec.presets:
            raise ValueError(f"preset must be one of {list(spec.presets)} for "
                             f"{self.env}, got {self.preset!r}")
        object.__setattr__(self, "seed", check_seed(self.seed))
        if isinstance(self.topology, Topology):
            fixed = self.topology.groups.get("hidden")
            if fixed is None or sizes != (len(fixed),):
                raise ValueError(f"a fixed topology trains one size, its hidden group's "
                                 f"({'none' if fixed is None else len(fixed)} units): pass "
                                 f"sizes=({'N_h' if fixed is None else len(fixed)},), got "
                                 f"{list(sizes)}")
        # Before any topology is built: its (N, N) masks of a huge --hidden alone would fill
        # the memory (N = N_h + the body's sensor and motor units; the paper's N_h <= 64).
        n = max(sizes) + spec.n_sensors + spec.n_motors
        check_memory(self.n_agents * n * n * (4 * DTYPE_BYTES[self.dtype] + 3 * 8) + 3 * n * n,
                     f"{self.n_agents} agents (--agents) of N_h = {max(sizes)} (--hidden)",
                     fix="use fewer --agents or smaller --hidden (the paper's largest N_h "
                         "is 64)")
        for nh in sizes:  # a clear error now, not after the first sizes trained
            self.topology_for(nh)
        rule = self.rule
        if rule is not None and not callable(getattr(rule, "targets", None)) \
                and not callable(rule):
            raise TypeError(f"rule must be a learning rule (targets(), fit_error()) or a "
                            f"factory agents -> rule, got {type(rule).__name__}")

    @property
    def spec(self) -> EnvSpec:
        """The body being trained."""
        return self._spec  # type: ignore[attr-defined]

    @property
    def torch_dtype(self) -> torch.dtype:
        """The ``dtype`` setting as a torch dtype."""
        return DTYPES[self.dtype]

    def topology_for(self, n_hidden: int) -> Topology:
        """The controller of size ``n_hidden`` (see ``bodies.controller_topology``)."""
        return controller_topology(self.spec, n_hidden, self.topology)

    def rule_for(self, agents: Any) -> Any:
        """The rule object that trains ``agents``
        ([`EmbodiedAgents`][torch_ising.agents.embodied.EmbodiedAgents])."""
        if self.rule is None:
            return CriticalRule(agents.references, agents.m_target)
        if callable(getattr(self.rule, "targets", None)):
            return self.rule
        made = self.rule(agents)
        if not (callable(getattr(made, "targets", None))
                and callable(getattr(made, "fit_error", None))):
            raise TypeError(f"the rule factory returned {type(made).__name__}, not a "
                            f"learning rule (targets(), fit_error())")
        return made

    @property
    def rule_name(self) -> str | None:
        """What the settings record of ``rule`` (None for the default critical rule)."""
        if self.rule is None:
            return None
        return str(getattr(self.rule, "name", None) or getattr(self.rule, "__name__", None)
                   or type(self.rule).__name__)

    def as_settings(self) -> dict[str, Any]:
        """JSON-serialisable form (stored in checkpoints and agent files). ``topology`` and
        ``rule`` are there only when not the default (``bodies.topology_label``,
        [`rule_name`][]), so runs of the paper's configuration keep their settings."""
        d = {f.name: getattr(self, f.name) for f in fields(self)
             if f.name not in ("topology", "rule")}
        if self.rule is not None:
            d["rule"] = self.rule_name
        d["sizes"] = list(self.sizes)
        label = topology_label(self.topology)
        if label is not None:
            d["topology"] = label
        return d
