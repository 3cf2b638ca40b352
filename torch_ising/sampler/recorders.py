"""What a run records, declared as data, and the accumulators that hold it.

A *recorder* says what to measure on every recorded sweep; it holds no tensors:

- [`Moments`][] -- means <s_i> and (optionally) raw correlations <s_i s_j> per chain;
- [`EnergyMoments`][] -- <E> and Var E per chain (heat capacity);
- [`Behaviour`][] -- mean and maximum of the body's height per chain (embodied runs);
- [`StateCounts`][] -- per-chain histograms of the states of named unit groups (entropy,
  Zipf's law).

A [`Recording`][] is those recorders' accumulators for B chains of N units. It is filled by
[`torch_ising.sampler.core.run`][] or [`torch_ising.sampler.core.Sampler`][] (any number of calls:
the sums simply go on) and read afterwards. A backend that lists a recorder's key in
[`torch_ising.sampler.registry.Backend.recorders`][] computes it inside its sweep (fused); the
sampler computes the others from the states after each sweep. Either way the numbers land in
the same accumulators, so what a recording holds does not depend on who computed it (the
parity tests check fused against eager counts and sums).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar
from collections.abc import Iterable, Mapping

import torch

from torch_ising.sampler.histograms import StateHistogram, pack_states
from torch_ising.sampler.statistics import BehaviourStatistics, SweepStatistics

__all__ = ["Moments", "EnergyMoments", "Behaviour", "StateCounts", "Recording", "RECORDERS",
           "code_weights"]


@dataclass(frozen=True)
class Moments:
    """Means and raw correlations of the spins (the learning rules' statistics)."""

    correlations: bool = True
    key: ClassVar[str] = "moments"


@dataclass(frozen=True)
class EnergyMoments:
    """<E> and Var E of every chain; E includes the external (sensor) input."""

    key: ClassVar[str] = "energy"


@dataclass(frozen=True)
class Behaviour:
    """Mean and maximum of the body's height over the recorded sweeps (embodied runs only)."""

    key: ClassVar[str] = "behaviour"


@dataclass(frozen=True)
class StateCounts:
    """Per-chain histograms of the joint states of unit groups.

    ``groups``: name -> unit indices (first unit = most significant bit of the state code, as
    [`torch_ising.sampler.histograms.pack_states`][]). Stored as a tuple of pairs so the
    recorder stays hashable data.
    """

    groups: Any
    key: ClassVar[str] = "histograms"

    def __post_init__(self) -> None:
        items = self.groups.items() if isinstance(self.groups, Mapping) else self.groups
        groups = tuple((str(g), tuple(int(i) for i in units)) for g, units in items)
        for g, units in groups:
            if not units:
                raise ValueError(f"state-count group {g!r} has no units")
            if len(set(units)) != len(units):
                raise ValueError(f"state-count group {g!r} lists a unit twice: {units}")
        if len({g for g, _ in groups}) != len(groups):
            raise ValueError("state-count groups must have distinct names")
        object.__setattr__(self, "groups", groups)

    @property
    def group_units(self) -> dict[str, tuple[int, ...]]:
        """name -> unit indices."""
        return dict(self.groups)


#: the recorder types, for users listing what can be recorded
RECORDERS = (Moments, EnergyMoments, Behaviour, StateCounts)


def code_weights(groups: Mapping[str, tuple[int, ...]], n_units: int,
                 device: torch.device) -> torch.Tensor:
    """(N, G) float64 with code_g = sum_j [s_j > 0] W[j, g]: the codes of
    [`torch_ising.sampler.histograms.pack_states`][] for groups of <= 52 units, as one matmul
    (exact: the codes stay below float64's 2^53)."""
    w = torch.zeros(n_units, len(groups), dtype=torch.float64, device=device)
    for col, units in enumerate(groups.values()):
        for pos, unit in enumerate(units):
            w[unit, col] += 2.0 ** (len(units) - 1 - pos)
    return w


@dataclass
class Recording:
    """The accumulators of a set of recorders for B chains of N units.

    Attributes:
        recorders: the recorders, as given.
        statistics: [`SweepStatistics`][torch_ising.sampler.statistics.SweepStatistics] (moments
            and energy), or None when neither [`Moments`][] nor [`EnergyMoments`][] is recorded.
        behaviour: [`BehaviourStatistics`][torch_ising.sampler.statistics.BehaviourStatistics]
            or None.
        histograms: group -> [`StateHistogram`][torch_ising.sampler.histograms.StateHistogram],
            or None.
        backend: the backend that ran the last call (what ``"auto"`` chose).
        fused_counts / eager_counts: sweeps whose states a backend counted inside its kernel,
            and sweeps the sampler counted from the states.
    """

    recorders: tuple
    batch_size: int
    n_units: int
    statistics: SweepStatistics | None = None
    behaviour: BehaviourStatistics | None = None
    histograms: dict | None = None
    groups: dict[str, tuple[int, ...]] = field(default_factory=dict)
    backend: str | None = None
    fused_counts: int = 0
    eager_counts: int = 0
    fused: Any = None  # a backend's in-kernel tables not yet folded in (backends.sessions)
    _weights: Any = field(default=None, repr=False)  # code_weights of the small groups

    @classmethod
    def of(cls, recorders: Iterable, batch_size: int, n_units: int,
           device: torch.device | str | None = None) -> Recording:
        """Fresh accumulators for ``recorders`` (instances of [`RECORDERS`][])."""
        recorders = tuple(recorders)
        for r in recorders:
            if not isinstance(r, RECORDERS):
                raise TypeError(f"recorders must be instances of "
                                f"{[c.__name__ for c in RECORDERS]}, got {r!r}")
        keys = [r.key for r in recorders]
        if len(set(keys)) != len(keys):
            raise ValueError(f"each recorder may be given once, got {keys}")
        rec = cls(recorders, int(batch_size), int(n_units))
        by_key = {r.key: r for r in recorders}
        if "moments" in by_key or "energy" in by_key:
            corr = "moments" in by_key and by_key["moments"].correlations
            rec.statistics = SweepStatistics(batch_size, n_units, device, correlations=corr)
        if "behaviour" in by_key:
            rec.behaviour = BehaviourStatistics(batch_size, device)
        if "histograms" in by_key:
            rec.groups = by_key["histograms"].group_units
            for g, units in rec.groups.items():
                if max(units) >= n_units or min(units) < 0:
                    raise ValueError(f"group {g!r} has unit indices {units} outside "
                                     f"0..{n_units - 1}")
            rec.histograms = {g: StateHistogram(batch_size, len(u))
                              for g, u in rec.groups.items()}
        return rec

    # ----- what the sampler calls --------------------------------------------------------
    def check_fits(self, batch_size: int, n_units: int, embodied: bool) -> None:
        """Refuse a recording made for other chains, or behaviour of an isolated run."""
        if self.statistics is not None and (self.statistics.batch_size,
                                            self.statistics.n_units) != (batch_size, n_units):
            raise ValueError("statistics were made for another batch size or number of units")
        if self.behaviour is not None and self.behaviour.sum_height.shape[0] != batch_size:
            raise ValueError("behaviour statistics were made for another batch size")
        if self.histograms is not None and (self.batch_size, self.n_units) != (batch_size,
                                                                                 n_units):
            raise ValueError(f"the recording is for {self.batch_size} chains of "
                             f"{self.n_units} units, the run has {batch_size} of {n_units}")
        if self.behaviour is not None and not embodied:
            raise ValueError("the Behaviour recorder needs an embodied run (an embodiment)")

    def add_states(self, states: torch.Tensor, heights: torch.Tensor | None = None) -> None:
        """Count a chunk of states (B, T, N) into the histograms; add heights (T, B)."""
        if self.histograms:
            small = {g: u for g, u in self.groups.items() if len(u) <= 52}
            if small:
                if self._weights is None or self._weights.device != states.device:
                    self._weights = code_weights(small, self.n_units, states.device)
                codes = ((states > 0).to(torch.float64) @ self._weights).to(torch.int64)
                for col, g in enumerate(small):
                    self.histograms[g].update(codes[:, :, col:col + 1])
            for g, units in self.groups.items():
                if len(units) > 52:
                    idx = torch.as_tensor(units, dtype=torch.int64, device=states.device)
                    self.histograms[g].update(pack_states(states.index_select(2, idx)))
            self.eager_counts += states.shape[1]
        if heights is not None and self.behaviour is not None:
            h = heights.to(torch.float64)
            self.behaviour.merge_sums(h.shape[0], h.sum(0), h.max(0).values)

    def collect(self) -> Recording:
        """Fold a backend's in-kernel tables into the accumulators (idempotent); returns self."""
        if self.fused is not None:
            self.fused.fold_into(self)
            self.fused = None
        return self

    # ----- reading -------------------------------------------------------------------------
    def counts(self) -> dict[str, torch.Tensor]:
        """group -> (B, K) int64 zero-padded counts of the distinct states seen."""
        self.collect()
        if self.histograms is None:
            raise ValueError("no StateCounts recorder in this recording")
        return {g: h.counts for g, h in self.histograms.items()}

    @property
    def counted_by(self) -> str:
        """Who counted the states: "kernel", "torch", "kernel+torch" or "" (nothing yet)."""
        fused = self.fused_counts > 0 or self.fused is not None
        return ("kernel" if fused else "") + ("+" if fused and self.eager_counts else "") + \
            ("torch" if self.eager_counts else "")
