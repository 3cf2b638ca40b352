"""Markov rules and the backends that implement them, registered as data.

A [`Rule`][] is a Markov chain over spins: the sequential random-order Glauber sweep
(``"glauber"``), the embodied sweep of a controller and its environment (``"embodied"``), or
the colour-class block-Gibbs sweep (``"block-gibbs"``). Each rule's readable eager form lives
in [`torch_ising.sampler.rules`][]; the built-in rules are registered there.

A [`Backend`][] is an implementation: it names the device types it runs on, one function
per rule it implements, the factory of its kernel session (the stepwise, in-kernel recording
path of beta sweeps and Zipf counts) if it has one, and which recorders it computes inside its
sweep. The built-in backends (the eager ``"torch"`` one and the compiled numba ones) are
registered by [`torch_ising.sampler.backends`][], the one registration table.

[`select_backend`][] turns a requested backend name and rule into the backend that runs the
request, or a clear error saying why it cannot; ``"auto"`` picks the registered default of the
device type for that rule (the eager ``"torch"`` backend where none is registered). An
embodied implementation may answer ``NotImplemented`` for an embodiment it has no compiled
form of: for an explicit name that is an error, for ``"auto"`` the eager backend runs it.

This module imports no rule and no backend, so registering can never form an import cycle;
importing [`torch_ising.sampler`][] fills both tables.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any
from collections.abc import Callable, Mapping

import torch

__all__ = ["Rule", "RULES", "register_rule", "get_rule", "rule_names", "default_rule",
           "Backend", "BACKENDS", "register_backend", "select_backend", "backend_names",
           "auto_backend_name"]


@dataclass(frozen=True)
class Rule:
    """A Markov rule (a chain's transition kernel), in its readable eager form.

    Attributes:
        name: what users pass as ``rule=``.
        embodied: True for a rule that steps an environment too (it needs an embodiment).
        sweep: one sweep, ``(state, params, beta, generator, ...) -> state`` (embodied:
            ``(state, env_state, field, params, beta, generator, embodiment) -> (state,
            env_state, field)``): the reference every implementation is checked against.
        summary: one line saying what the chain does.
    """

    name: str
    embodied: bool
    sweep: Callable[..., Any]
    summary: str = ""


#: name -> rule, in registration order
RULES: dict[str, Rule] = {}


def register_rule(rule: Rule, *, replace: bool = False) -> Rule:
    """Add ``rule`` to [`RULES`][]; a second registration of a name must say
    ``replace=True``. Returns it."""
    if not isinstance(rule, Rule):
        raise TypeError(f"rule must be a Rule, got {type(rule).__name__}")
    if not rule.name:
        raise ValueError("a rule needs a name")
    if rule.name in RULES and not replace:
        raise ValueError(f"a rule {rule.name!r} is registered already; pass replace=True")
    RULES[rule.name] = rule
    return rule


def rule_names() -> list[str]:
    """Sorted names of the registered rules."""
    return sorted(RULES)


def get_rule(name: str) -> Rule:
    """The registered rule ``name``; a ValueError listing the known ones otherwise."""
    if not isinstance(name, str):
        raise TypeError(f"rule must be a name (str), got {type(name).__name__}")
    if name not in RULES:
        raise ValueError(f"unknown rule {name!r}; available: {rule_names()}")
    return RULES[name]


def default_rule(embodied: bool) -> str:
    """The rule a request runs when it names none: the embodied sweep for embodied chains,
    sequential Glauber otherwise."""
    return "embodied" if embodied else "glauber"


@dataclass(frozen=True)
class Backend:
    """An implementation of one or more rules.

    Attributes:
        name: what users pass as ``backend=``.
        devices: device types it runs on (``"cpu"``, ``"cuda"``; ``"any"`` for all).
        rules: rule name -> implementation of ``n_sweeps`` sweeps. A non-embodied rule's:
            ``fn(state, params, beta, generator, n_sweeps, field, clamped, statistics,
            progress=False) -> state``; the embodied rule's: ``fn(state, env_state, field,
            params, beta, generator, n_sweeps, embodiment, statistics, behaviour,
            progress=False) -> (state, env_state, field)`` or ``NotImplemented`` for an
            embodiment it has no compiled form of.
        session: the factory of its kernel session for embodied chains, ``fn(params, beta,
            embodiment, state, env_state, field, generator) -> session or None`` (None:
            it cannot run these chains), or None for a backend without sessions.
        recorders: the recorder keys it computes inside its sweep (the others are computed
            by the sampler): ``"moments"``, ``"energy"``, ``"behaviour"``, ``"histograms"``
            (state counts, through its session).
        auto_for: device types on which ``"auto"`` picks it.
    """

    name: str
    devices: tuple[str, ...]
    rules: Mapping[str, Callable[..., Any]] = field(default_factory=dict)
    session: Callable[..., Any] | None = None
    recorders: tuple[str, ...] = ()
    auto_for: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "rules", MappingProxyType(dict(self.rules)))

    def runs_on(self, device: torch.device | str) -> bool:
        """Whether it runs tensors of ``device``."""
        return "any" in self.devices or torch.device(device).type in self.devices

    def implements(self, rule: str) -> bool:
        """Whether it has an implementation of ``rule``."""
        return rule in self.rules


#: name -> backend, in registration order
BACKENDS: dict[str, Backend] = {}


def register_backend(backend: Backend, *, replace: bool = False) -> Backend:
    """Add ``backend`` (a [`Backend`][]) to [`BACKENDS`][]; a second registration of a name
    must say ``replace=True``. Returns it."""
    if not isinstance(backend, Backend):
        raise TypeError(f"backend must be a Backend, got {type(backend).__name__}")
    if not backend.name or backend.name == "auto":
        raise ValueError(f"a backend needs a name other than 'auto', got {backend.name!r}")
    if not backend.rules:
        raise ValueError(f"backend {backend.name!r} implements no rule")
    if backend.name in BACKENDS and not replace:
        raise ValueError(f"a backend {backend.name!r} is registered already; pass replace=True")
    BACKENDS[backend.name] = backend
    return backend


def backend_names(rule: str | None = None) -> list[str]:
    """Sorted names of the registered backends (that implement ``rule``, when given)."""
    return sorted(n for n, b in BACKENDS.items() if rule is None or b.implements(rule))


def auto_backend_name(device: torch.device | str, rule: str = "glauber") -> str:
    """The backend ``"auto"`` picks for ``rule`` on ``device``'s type ("torch" when none)."""
    dev = torch.device(device).type
    for b in BACKENDS.values():
        if dev in b.auto_for and b.implements(rule):
            return b.name
    return "torch"


def select_backend(name: str, rule: str, device: torch.device | str) -> Backend:
    """The backend that runs ``rule`` on ``device`` for the requested ``name`` (``"auto"``:
    [`auto_backend_name`][]); a ValueError naming what is wrong otherwise."""
    get_rule(rule)
    if not isinstance(name, str):
        raise TypeError(f"backend must be a name (str), got {type(name).__name__}")
    chosen = auto_backend_name(device, rule) if name == "auto" else name
    if chosen not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; available for rule {rule!r}: "
                         f"{backend_names(rule)} or 'auto'")
    backend = BACKENDS[chosen]
    if not backend.implements(rule):
        raise ValueError(f"backend {chosen!r} does not implement rule {rule!r} (it implements "
                         f"{sorted(backend.rules)}); backends for {rule!r}: "
                         f"{backend_names(rule)} or 'auto'")
    if not backend.runs_on(device):
        raise ValueError(f"backend {chosen!r} runs on {list(backend.devices)}, not on "
                         f"{torch.device(device)}; use backend='auto'")
    return backend
