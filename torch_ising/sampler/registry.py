"""One registry of sweep backends: what each one can run, declared as data.

A [`Backend`][] names the device types it runs on, its isolated-network form (what
[`run_sweeps`][torch_ising.sampler.rules.glauber.run_sweeps] calls), its embodied form (what
[`run_embodied_sweeps`][torch_ising.sampler.rules.embodied.run_embodied_sweeps] calls), whether it
has a kernel session with in-kernel state recording ([`torch_ising.sampler.backends.sessions`][]),
and which statistics it fuses into its sweep. [`select_backend`][] turns a requested name into the
backend that runs a request, or a clear error saying why it cannot; ``"auto"`` picks the registered
default of the device type (the eager ``"torch"`` backend where none is registered). An embodied
form may answer ``NotImplemented`` for an embodiment it cannot run (a user environment without a
kernel form): for an explicit name that is an error, for ``"auto"`` the eager backend runs it.

The eager ``"torch"`` backend registers itself from [`torch_ising.sampler.rules.glauber`][] and
[`torch_ising.sampler.rules.embodied`][]; the compiled ones from [`torch_ising.sampler.backends`][]
when that package is first needed ([`select_backend`][] imports it). This module imports none of
them at import time, so registering cannot form an import cycle.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from collections.abc import Callable
from typing import Any

import torch

__all__ = ["Backend", "BACKENDS", "register_backend", "extend_backend", "select_backend",
           "backend_names", "auto_backend_name", "KINDS"]

#: what a request runs: an isolated network, or a network with its environment
KINDS = ("isolated", "embodied")


@dataclass(frozen=True)
class Backend:
    """A sweep backend.

    Attributes:
        name: what users pass as ``backend=``.
        devices: device types it runs on (``"cpu"``, ``"cuda"``; ``"any"`` for all).
        isolated: ``fn(state, params, beta, generator, n_sweeps, field, clamped, statistics,
            progress=False) -> state`` or None.
        embodied: ``fn(state, env_state, field, params, beta, generator, n_sweeps, embodiment,
            statistics, behaviour, progress=False) -> (state, env_state, field)`` (or
            ``NotImplemented`` for an embodiment it cannot run), or None.
        session: has a kernel session (``torch_ising.sampler.backends.sessions.open_session``).
        recorders: the statistics it accumulates inside its sweep (the others are computed by
            its caller): ``"moments"`` (means, correlations), ``"energy"``, ``"behaviour"``
            (heights), ``"histograms"`` (state counts, through a session).
        auto_for: device types on which ``"auto"`` picks it.
    """

    name: str
    devices: tuple[str, ...]
    isolated: Callable | None = None
    embodied: Callable | None = None
    session: bool = False
    recorders: tuple[str, ...] = ()
    auto_for: tuple[str, ...] = ()

    def runs_on(self, device: torch.device | str) -> bool:
        """Whether it runs tensors of ``device``."""
        return "any" in self.devices or torch.device(device).type in self.devices

    def can_run(self, kind: str) -> bool:
        """Whether it has a form for ``kind`` ("isolated" or "embodied")."""
        return (self.isolated if kind == "isolated" else self.embodied) is not None


#: name -> backend, in registration order
BACKENDS: dict[str, Backend] = {}


def register_backend(backend: Backend, *, replace: bool = False) -> Backend:
    """Add ``backend`` (a [`Backend`][]) to [`BACKENDS`][]; a second registration of a name
    must say ``replace=True``. Returns it."""
    if not isinstance(backend, Backend):
        raise TypeError(f"backend must be a Backend, got {type(backend).__name__}")
    if not backend.name or backend.name == "auto":
        raise ValueError(f"a backend needs a name other than 'auto', got {backend.name!r}")
    if backend.isolated is None and backend.embodied is None:
        raise ValueError(f"backend {backend.name!r} runs nothing (no isolated or embodied form)")
    if backend.name in BACKENDS and not replace:
        raise ValueError(f"a backend {backend.name!r} is registered already; pass replace=True")
    BACKENDS[backend.name] = backend
    return backend


def extend_backend(name: str, **forms: Any) -> Backend:
    """Give the registered backend ``name`` more forms (e.g. its embodied form, registered by
    another module), keeping the rest."""
    backend = dataclasses.replace(BACKENDS[name], **forms)
    BACKENDS[name] = backend
    return backend


def _load_compiled() -> None:
    # The eager backend registers from glauber and embodied_sweep, "block-gibbs" from
    # block_gibbs, the compiled ones when the torch_ising.sampler.backends package imports (it never
    # fails: a broken one only warns). Imported for that side effect only.
    from torch_ising.sampler import backends  # noqa: F401
    from torch_ising.sampler.rules import block_gibbs, embodied as embodied_sweep, glauber  # noqa: F401


def backend_names(kind: str | None = None) -> list[str]:
    """Sorted names of the registered backends (that run ``kind``, when given)."""
    _load_compiled()
    return sorted(n for n, b in BACKENDS.items() if kind is None or b.can_run(kind))


def auto_backend_name(device: torch.device | str, kind: str = "isolated") -> str:
    """The backend ``"auto"`` picks for ``kind`` on ``device``'s type ("torch" when none)."""
    _load_compiled()
    dev = torch.device(device).type
    for b in BACKENDS.values():
        if dev in b.auto_for and b.can_run(kind):
            return b.name
    return "torch"


def select_backend(name: str, kind: str, device: torch.device | str) -> Backend:
    """The backend that runs a ``kind`` request on ``device`` for the requested ``name``
    (``"auto"``: [`auto_backend_name`][]); a ValueError naming what is wrong otherwise."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if not isinstance(name, str):
        raise TypeError(f"backend must be a name (str), got {type(name).__name__}")
    _load_compiled()
    chosen = auto_backend_name(device, kind) if name == "auto" else name
    if chosen not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; available: {backend_names(kind)} or 'auto'")
    backend = BACKENDS[chosen]
    if not backend.can_run(kind):
        raise ValueError(f"backend {chosen!r} cannot run {kind} networks; available: "
                         f"{backend_names(kind)} or 'auto'")
    if not backend.runs_on(device):
        raise ValueError(f"backend {chosen!r} runs on {list(backend.devices)}, not on "
                         f"{torch.device(device)}; use backend='auto'")
    return backend
