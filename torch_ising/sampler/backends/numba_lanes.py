"""Lane sweeps on the CPU: groups of L chains share each sweep's order and run in SIMD lanes.

Chains are grouped L = `LANES` at a time (chain b = g * L + lane, G = ceil(B / L));
the chains of a group visit the slots of a sweep in one shared random order, while each
keeps its own uniforms, spins, local fields, couplings (or one shared J, e.g. the betas of one
agent) and environment. [`lanes_reference`][] is the eager form of that sweep; the kernel is
``_lane_kernels`` (its docstring gives the layout and the exact draw order). Each chain's
law is that of the ``"glauber"`` rule; chains of one group are correlated
through their shared orders, so statistics are kept per chain.

Random numbers: one seed (an int, or one draw of a torch generator) gives the chain streams
``seed_states(seed, G * L)`` (row b for chain b) and the group streams
``seed_states(splitmix64(seed ^ GROUP_SALT), G)``, so a chain's trajectory depends on the seed,
its index and its group's order only: adding chains (or groups) leaves the others' unchanged.
[`lane_draws`][] returns the draws a run makes, to feed the eager reference.

In the sampler core it is the opt-in backend ``"numba-lanes"`` (registered by
[`torch_ising.sampler.backends`][]): [`LaneSession`][] is its kernel session (beta sweeps, Zipf
counts and everything else that goes through [`torch_ising.sampler.core.Sampler`][]), and
[`lanes_backend`][] / [`lanes_embodied_backend`][] its isolated and embodied forms (one
session per call). [`LaneLayout`][] puts the betas or replicas of one model (runs of equal
J, as ``IsingParams.repeat`` lays them out) in groups of their own that share one J.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.sampler.backends._lane_kernels import LANES, draws, run_lanes
from torch_ising.sampler.backends._rng import seed_states, splitmix64
from torch_ising.sampler.backends.numba_cpu import (
    HistogramLayout,
    _threads_for,
    kernel_environment,
)
from torch_ising.sampler.backends.sessions import KernelSession
from torch_ising.sampler.backends.sessions import kernel_form, stream_seed

__all__ = ["LANES", "LaneRun", "LaneLayout", "LaneSession", "lane_sweeps",
           "lane_sweeps_with_randomness", "lane_draws", "lane_embodied_sweeps", "lanes_backend",
           "lanes_embodied_backend", "GROUP_SALT"]

GROUP_SALT = 0x6C616E65_67726F75  # "lanegrou"
_E1, _E3, _E4 = np.zeros(0), np.zeros((1, 1, 1)), np.zeros((0, 0, 0, 0))
_I1, _I2, _I3 = (np.zeros((0,) * k, dtype=np.int64) for k in (1, 2, 3))


@dataclass
class LaneRun:
    """What a lane run returns (B chains, N units, T sweeps).

    state (B, N); env_state (B, D) / field (B, N) for embodied runs (else None); count = T;
    sum_s (B, N) and sum_ss (B, N, N) float64 (diagonal = count) when moments were asked;
    e_shift, sum_e, sum_e2 (B,): energy sums relative to e_shift (the energy before the first
    sweep), as [`SweepStatistics.merge_sums`][] takes them; sum_height / max_height (B,)
    for embodied runs; hist (B, width) int64 dense histograms (``HistogramLayout``) or None;
    trajectory (T, B, N) when asked.
    """

    state: torch.Tensor
    count: int
    env_state: torch.Tensor | None = None
    field: torch.Tensor | None = None
    sum_s: torch.Tensor | None = None
    sum_ss: torch.Tensor | None = None
    e_shift: torch.Tensor | None = None
    sum_e: torch.Tensor | None = None
    sum_e2: torch.Tensor | None = None
    sum_height: torch.Tensor | None = None
    max_height: torch.Tensor | None = None
    hist: torch.Tensor | None = None
    trajectory: torch.Tensor | None = None

    def fold_into(self, statistics: SweepStatistics) -> None:
        """Merge the moments of this run into ``statistics`` (made for B chains, N units)."""
        if self.sum_s is None:
            raise ValueError("the run kept no moments (moments=False)")
        statistics.merge_sums(self.count, self.sum_s, self.sum_ss, self.e_shift, self.sum_e,
                              self.sum_e2)


def _np64(x: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(x.detach().to(torch.float64).cpu().numpy())


@dataclass(frozen=True)
class LaneLayout:
    """Where B chains run: chain b in lane slot ``slot[b]`` = g * L + l (group g, lane l).

    ``lane_row`` (G, L): the chain of each slot, -1 for a padding lane. ``shared``: the lanes
    of group g all have the couplings of chain ``js_chain[js_index[g]]`` (one (N, N) J per
    group, read once for all its lanes); otherwise every lane has its own J (interleaved).
    """

    groups: int
    slot: np.ndarray
    lane_row: np.ndarray
    shared: bool
    js_index: np.ndarray
    js_chain: np.ndarray

    @classmethod
    def contiguous(cls, batch: int, shared: bool = False) -> LaneLayout:
        """Chain b in slot b (groups of L consecutive chains; the last one padded)."""
        g = -(-batch // LANES)
        row = np.full(g * LANES, -1, dtype=np.int64)
        row[:batch] = np.arange(batch)
        return cls(g, np.arange(batch, dtype=np.int64), row.reshape(g, LANES), shared,
                   np.zeros(g, dtype=np.int64), np.zeros(1, dtype=np.int64))

    @classmethod
    def of(cls, J: torch.Tensor) -> LaneLayout:
        """The layout for couplings J (B, N, N): runs of consecutive chains with equal J (the
        betas or replicas of one model, as ``IsingParams.repeat`` lays them out) get groups of
        their own, sharing J, when the runs average >= L chains (padding then costs at most
        half the lanes); otherwise the contiguous per-chain layout."""
        b = J.shape[0]
        if b > 1:
            same = (J[1:] == J[:-1]).reshape(b - 1, -1).all(1).cpu().numpy()
            starts = np.concatenate([[0], np.flatnonzero(~same) + 1])
        else:
            starts = np.zeros(1, dtype=np.int64)
        lengths = np.diff(np.concatenate([starts, [b]]))
        if lengths.mean() < LANES:
            return cls.contiguous(b)
        per_run = -(-lengths // LANES)
        g = int(per_run.sum())
        slot = np.empty(b, dtype=np.int64)
        js_index = np.repeat(np.arange(len(starts)), per_run).astype(np.int64)
        first = np.concatenate([[0], np.cumsum(per_run)[:-1]])
        for start, length, g0 in zip(starts, lengths, first, strict=False):
            slot[start:start + length] = g0 * LANES + np.arange(length)
        row = np.full(g * LANES, -1, dtype=np.int64)
        row[slot] = np.arange(b)
        return cls(g, slot, row.reshape(g, LANES), True, js_index, starts.astype(np.int64))

    def rows(self, x: np.ndarray, fill: float | None = None) -> np.ndarray:
        """(B, ...) -> (G * L, ...) one row per slot; a padding lane gets ``fill``, or with
        None a copy of the first chain of its group (a valid environment state)."""
        out = np.empty((self.groups * LANES,) + x.shape[1:], dtype=x.dtype)
        if fill is None:
            first = self.lane_row[:, 0]
            out[:] = np.repeat(x[first], LANES, axis=0)
        else:
            out[:] = fill
        out[self.slot] = x
        return out

    def to_lanes(self, x: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """(B, ...) -> (G, ..., L), lane axis last."""
        y = self.rows(x, fill).reshape((self.groups, LANES) + x.shape[1:])
        return np.ascontiguousarray(np.moveaxis(y, 1, -1))

    def from_lanes(self, y: np.ndarray) -> np.ndarray:
        """(G, ..., L) -> (B, ...), dropping padding lanes."""
        x = np.moveaxis(y, -1, 1)
        return np.ascontiguousarray(x.reshape((-1,) + x.shape[2:])[self.slot])

    def couplings(self, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's (J (G, N, N, L) or empty, Js (K, N, N)) for J (B, N, N) float64."""
        if self.shared:
            return _E4, np.ascontiguousarray(J[self.js_chain])
        return self.to_lanes(J), _E3


def _seed_int(seed: int | torch.Generator) -> int:
    if isinstance(seed, torch.Generator):
        return int(torch.randint(0, 2**62, (1,), generator=seed, device=seed.device))
    return int(seed) & (2**64 - 1)


def _streams(seed: int, groups: int) -> tuple[np.ndarray, np.ndarray]:
    """(chain streams (G * L, 4), group streams (G, 4)) of ``seed``."""
    group_seed = int(splitmix64(np.uint64(seed ^ GROUP_SALT)))
    return (seed_states(np.uint64(seed), groups * LANES),
            seed_states(np.uint64(group_seed), groups))


def lane_draws(seed: int, batch: int, n_slots: int, n_sweeps: int
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """The draws of a lane run of ``batch`` chains in the contiguous layout from ``seed`` (an
    int): order (T, G, S) int64 group orders and uniforms (T, B, S) float64, S = N (isolated)
    or N + 1 (embodied)."""
    groups = -(-batch // LANES)
    chain_rng, group_rng = _streams(seed, groups)
    order, u = draws(chain_rng, group_rng, n_slots, n_sweeps)
    return torch.from_numpy(order), torch.from_numpy(u[:, :batch])


class _Sums:
    """Lane-layout moment sums of one kernel call, and the chain-layout heights."""

    def __init__(self, layout: LaneLayout, batch: int, n: int, moments: bool,
                 correlations: bool, behaviour: bool) -> None:
        G, L = layout.groups, LANES
        self.layout, self.moments, self.corr = layout, moments, moments and correlations
        self.sum_s = np.zeros((G, n, L) if moments else (0, 0, 0), dtype=np.int64)
        self.sum_ss = np.zeros((G, n, n, L) if self.corr else (0, 0, 0, 0), dtype=np.int64)
        self.e_shift, self.sum_e, self.sum_e2 = (np.zeros((G, L)) for _ in range(3))
        self.behaviour = behaviour
        self.sum_height = np.zeros(batch if behaviour else 0)
        self.max_height = np.full(batch if behaviour else 0, -np.inf)

    def args(self) -> tuple:
        """The kernel's ``do_stats ... sum_e2`` arguments."""
        return (self.moments, self.corr, self.sum_s, self.sum_ss, self.e_shift, self.sum_e,
                self.sum_e2)

    def into(self, out: LaneRun) -> None:
        """Chain-layout sums of ``count`` sweeps into ``out``."""
        lay, T = self.layout, out.count
        if self.moments:
            out.sum_s = torch.from_numpy(lay.from_lanes(self.sum_s)).to(torch.float64)
            if self.corr:
                upper = torch.from_numpy(lay.from_lanes(self.sum_ss)).to(torch.float64)
                out.sum_ss = upper + upper.transpose(1, 2)
                out.sum_ss.diagonal(dim1=1, dim2=2).fill_(float(T))
            out.e_shift, out.sum_e, out.sum_e2 = (torch.from_numpy(lay.from_lanes(x))
                                                  for x in (self.e_shift, self.sum_e,
                                                            self.sum_e2))
        if self.behaviour:
            out.sum_height = torch.from_numpy(self.sum_height)
            out.max_height = torch.from_numpy(self.max_height)


_NO_ENV = (False, np.zeros((1, 1)), _E1, run_lanes)  # embodied, env rows, constants, kernel


def _run(state, J, h, beta, n_sweeps, seed, order, uniforms, field, clamped, moments,
         correlations, hist_groups, trajectory, env=None, env_state=None, sensors=_I1,
         motors=_I1, behaviour=False) -> LaneRun:
    for t in (state, J, h, beta, field, env_state):
        if isinstance(t, torch.Tensor) and t.device.type != "cpu":
            raise ValueError(f"the lane kernel runs on CPU tensors, got one on {t.device}")
    b, n = state.shape
    shared = J.ndim == 2
    if J.shape != ((n, n) if shared else (b, n, n)) or h.shape != (b, n):
        raise ValueError(f"J must be (N, N) or (B, N, N) and h (B, N) for state {(b, n)}; got "
                         f"{tuple(J.shape)} and {tuple(h.shape)}")
    lay = LaneLayout.contiguous(b, shared)
    G = lay.groups
    s = lay.to_lanes(_np64(state), 1.0)
    Jl, Js = (_E4, _np64(J)[None]) if shared else (lay.to_lanes(_np64(J)), _E3)
    I = np.zeros((b, n)) if field is None else _np64(field)
    Il = lay.to_lanes(I)
    tb = lay.to_lanes(_np64(2.0 * torch.as_tensor(beta, dtype=torch.float64).expand(b)), 2.0)
    cl = (np.zeros(n, dtype=np.bool_) if clamped is None
          else np.ascontiguousarray(clamped.detach().cpu().numpy().astype(np.bool_)))
    given = order is not None
    if given:
        T = order.shape[0]
        o = np.ascontiguousarray(order.detach().cpu().numpy().astype(np.int64))
        u = lay.to_lanes(np.moveaxis(_np64(uniforms), 1, 0), 0.5)  # (G, T, S, L)
        u = np.ascontiguousarray(np.moveaxis(u, 0, 1))
        chain_rng, group_rng = np.zeros((G * LANES, 4), np.uint64), np.zeros((G, 4), np.uint64)
    else:
        T, o, u = n_sweeps, _I3, _E4
        chain_rng, group_rng = _streams(_seed_int(seed), G)
    sums = _Sums(lay, b, n, moments, correlations, behaviour)
    layout = HistogramLayout(hist_groups) if hist_groups else None
    counts = np.zeros((b, layout.width) if layout else (0, 0), dtype=np.int64)
    traj = np.zeros((T, G, n, LANES) if trajectory else (0, 0, 0, 0))
    if env is None:
        embodied, e, packed, kernel = _NO_ENV
    else:
        e = lay.rows(_np64(env_state))
        embodied, packed, kernel = True, env.packed, env.kernels.run_lanes
    with _threads_for(b * n * T if G > 1 else 0):
        kernel(s, Jl, Js, lay.js_index, shared, lay.to_lanes(_np64(h)), Il, tb, cl, T,
               chain_rng, group_rng, given, o, u, embodied, e, packed, sensors, motors,
               *sums.args(), lay.lane_row, behaviour, sums.sum_height, sums.max_height,
               layout is not None, layout.units if layout else _I2,
               layout.sizes if layout else _I1, layout.offsets if layout else _I1, counts,
               False, _I1, _I3, trajectory, traj)
    out = LaneRun(torch.from_numpy(lay.from_lanes(s)).to(state.dtype), T)
    if env is not None:
        out.env_state = torch.from_numpy(e[lay.slot]).to(env_state.dtype)
        out.field = torch.from_numpy(lay.from_lanes(Il)).to(field.dtype)
    sums.into(out)
    if layout is not None:
        out.hist = torch.from_numpy(counts)
    if trajectory:
        rows = np.moveaxis(traj, -1, 2).reshape(T, G * LANES, n)[:, :b]  # (T, B, N)
        out.trajectory = torch.from_numpy(rows.copy()).to(state.dtype)
    return out


def lane_sweeps(state: torch.Tensor, J: torch.Tensor, h: torch.Tensor,
                beta: torch.Tensor | float, n_sweeps: int, seed: int | torch.Generator, *,
                field: torch.Tensor | None = None, clamped: torch.Tensor | None = None,
                moments: bool = False, correlations: bool = True,
                hist_groups=None, trajectory: bool = False) -> LaneRun:
    """``n_sweeps`` isolated lane sweeps of B chains.

    state (B, N) spins; J (B, N, N) per chain or (N, N) shared by all chains; h (B, N);
    beta scalar or (B,); field (B, N) external input or None; clamped (N,) bool or None.
    ``moments``: keep sum_s / sum_ss (``correlations``) / energy sums; ``hist_groups``: unit
    groups for dense histograms (as ``numba_cpu.HistogramLayout``); ``trajectory``: keep the
    state after every sweep. Inputs are not modified.
    """
    return _run(state, J, h, beta, n_sweeps, seed, None, None, field, clamped, moments,
                correlations, hist_groups, trajectory)


def lane_sweeps_with_randomness(state: torch.Tensor, J: torch.Tensor, h: torch.Tensor,
                                beta: torch.Tensor | float, order: torch.Tensor,
                                uniforms: torch.Tensor, *, field: torch.Tensor | None = None,
                                clamped: torch.Tensor | None = None, moments: bool = False,
                                correlations: bool = True, hist_groups=None,
                                trajectory: bool = False) -> LaneRun:
    """The lane kernel on given draws: order (T, G, N) int64 group orders (each row a
    permutation), uniforms (T, B, N); other arguments as [`lane_sweeps`][]."""
    b, n = state.shape
    G = -(-b // LANES)
    if order.shape[1:] != (G, n) or uniforms.shape != (order.shape[0], b, n):
        raise ValueError(f"order must be (T, {G}, {n}) and uniforms (T, {b}, {n}); got "
                         f"{tuple(order.shape)} and {tuple(uniforms.shape)}")
    if order.numel() and not torch.equal(order.sort(-1).values,
                                         torch.arange(n).expand_as(order)):
        raise ValueError(f"every order row must be a permutation of 0..{n - 1}")
    return _run(state, J, h, beta, 0, 0, order, uniforms, field, clamped, moments,
                correlations, hist_groups, trajectory)


def lane_embodied_sweeps(state: torch.Tensor, env_state: torch.Tensor, field: torch.Tensor,
                         J: torch.Tensor, h: torch.Tensor, beta: torch.Tensor | float,
                         n_sweeps: int, seed: int | torch.Generator, embodiment, *,
                         order: torch.Tensor | None = None,
                         uniforms: torch.Tensor | None = None, moments: bool = False,
                         correlations: bool = True, behaviour: bool = False,
                         hist_groups=None, trajectory: bool = False) -> LaneRun:
    """Embodied lane sweeps (N + 1 slots, slot N = the environment step) of a registered body
    with a compiled form (``numba_cpu.kernel_environment``).

    state (B, N), env_state (B, D), field (B, N) current sensor input; J, h, beta as in
    [`lane_sweeps`][]; given draws (optional) order (T, G, N + 1), uniforms (T, B, N + 1).
    ``behaviour``: keep sum_height / max_height. Raises ValueError without a compiled form.
    """
    env = kernel_environment(embodiment, env_state)
    if env is None:
        raise ValueError(f"embodiment {embodiment.name!r} has no compiled form (kernel)")
    sensors = np.asarray(embodiment.sensor_units, dtype=np.int64)
    motors = np.asarray(embodiment.motor_units, dtype=np.int64)
    return _run(state, J, h, beta, n_sweeps, seed, order, uniforms, field, None, moments,
                correlations, hist_groups, trajectory, env, env_state, sensors, motors,
                behaviour)


# ----- the lane backend in the sampler core ------------------------------------------------
class LaneSession:
    """The lane kernel on persistent lane-layout arrays, with the interface of
    [`KernelSession`][torch_ising.sampler.backends.sessions.KernelSession] (``call``, ``step``,
    ``zeros``, ``array``, ``state`` / ``env_state`` / ``field``, ``height_ok``): what the sampler
    core drives for ``backend="numba-lanes"``.

    The layout comes from the couplings ([`LaneLayout.of`][]): the betas or replicas of one
    model share J in their own groups (a beta sweep), distinct models run one per lane. One
    draw of the generator seeds the chain and group streams (`_streams`); they carry
    over between calls, so a run split over calls is the run in one call. ``state``,
    ``env_state`` and ``field`` are (B, ...) copies taken from the lanes when read.
    """

    @classmethod
    def create(cls, params, beta: torch.Tensor, embodiment, state: torch.Tensor,
               env: torch.Tensor | None, field: torch.Tensor | None,
               generator: torch.Generator, clamped: torch.Tensor | None = None
               ) -> LaneSession | None:
        """The session, or None when the chains are not on the CPU or (embodied) the lane
        embodiment has no compiled form (``kernel``)."""
        if state.device.type != "cpu":
            return None
        self = cls()
        b, n = state.shape
        if embodiment is None:
            self.kenv, self.height_ok = None, False
            self._env = _NO_ENV
            self.sensors = self.motors = _I1
        else:
            kenv, self.height_ok = kernel_form(embodiment, env)
            if kenv is None:
                return None
            self.kenv = kenv
            self._env = (True, None, kenv.packed, kenv.kernels.run_lanes)
            self.sensors = np.asarray(embodiment.sensor_units, dtype=np.int64)
            self.motors = np.asarray(embodiment.motor_units, dtype=np.int64)
        self.layout = lay = LaneLayout.of(params.J)
        self.batch, self.n = b, n
        self.J, self.Js = lay.couplings(_np64(params.J))
        self.h = lay.to_lanes(_np64(params.h))
        self.tb = lay.to_lanes(_np64(2.0 * beta.to(torch.float64).expand(b)), 2.0)
        self.clamped = (np.zeros(n, dtype=np.bool_) if clamped is None else
                        np.ascontiguousarray(clamped.detach().cpu().numpy().astype(np.bool_)))
        self._dtypes = (state.dtype, None if env is None else env.dtype,
                        None if field is None else field.dtype)
        self.chain_rng, self.group_rng = _streams(stream_seed(generator), lay.groups)
        self._load(state, env, field)
        start = (state, env, field, self.chain_rng.copy(), self.group_rng.copy())
        self.step()  # compiles and checks the signature now; then undone
        self._load(*start[:3])
        self.chain_rng[:], self.group_rng[:] = start[3], start[4]
        return self

    def _load(self, state, env, field) -> None:
        lay = self.layout
        self.s = lay.to_lanes(_np64(state), 1.0)
        self.I = lay.to_lanes(np.zeros((self.batch, self.n)) if field is None
                              else _np64(field))
        self.e = self._env[1] if env is None else lay.rows(_np64(env))

    # the recording's arrays live on the CPU, as the one-chain session's
    zeros = staticmethod(KernelSession.zeros)
    array = staticmethod(KernelSession.array)

    @property
    def state(self) -> torch.Tensor:
        """(B, N) float64 spins (a copy)."""
        return torch.from_numpy(self.layout.from_lanes(self.s))

    @property
    def env_state(self) -> torch.Tensor | None:
        """(B, D) float64 environment states (a copy), None for isolated chains."""
        return None if self.kenv is None else torch.from_numpy(self.e[self.layout.slot])

    @property
    def field(self) -> torch.Tensor:
        """(B, N) float64 input field (a copy)."""
        return torch.from_numpy(self.layout.from_lanes(self.I))

    def step(self) -> None:
        """One sweep of every chain (on one thread, as ``KernelSession.step``)."""
        with _threads_for(0):
            self._kernel(1, _Sums(self.layout, self.batch, self.n, False, False, False))

    def call(self, n_sweeps: int, sum_height: torch.Tensor | None = None,
             max_height: torch.Tensor | None = None, recording: tuple | None = None) -> None:
        """As [`KernelSession.call`][]: ``n_sweeps`` sweeps, heights added to sum_height /
        max_height (B,) float64, states recorded through the one-chain kernel's trailing
        ``do_hist ... codes`` arguments (chain-layout arrays from
        [`array`][torch_ising.sampler.backends.sessions.KernelSession.array])."""
        sums = _Sums(self.layout, self.batch, self.n, False, False, False)
        if sum_height is not None:
            sums.behaviour, sums.sum_height = True, sum_height.numpy()
            sums.max_height = max_height.numpy()
        with _threads_for(self.batch * self.n * n_sweeps if self.layout.groups > 1 else 0):
            self._kernel(n_sweeps, sums, recording)

    def sweeps(self, n_sweeps: int, statistics: SweepStatistics | None = None,
               behaviour=None, progress: bool = False) -> None:
        """``n_sweeps`` sweeps folding moments and energy into ``statistics`` and heights
        into ``behaviour`` (a BehaviourStatistics), in ~100 calls behind a tqdm bar when
        ``progress`` (same trajectory)."""
        from torch_ising.sampler.backends.numba_cpu import _chunks
        for size in _chunks(n_sweeps, progress):
            sums = _Sums(self.layout, self.batch, self.n, statistics is not None,
                         statistics is not None and statistics.sum_ss is not None,
                         behaviour is not None)
            with _threads_for(self.batch * self.n * size if self.layout.groups > 1 else 0):
                self._kernel(size, sums)
            out = LaneRun(self.state, size)
            sums.into(out)
            if statistics is not None:
                out.fold_into(statistics)
            if behaviour is not None:
                behaviour.merge_sums(size, out.sum_height, out.max_height)

    def _kernel(self, n_sweeps: int, sums: _Sums, recording: tuple | None = None) -> None:
        from torch_ising.sampler.backends.numba_cpu import NO_RECORDING
        embodied, _, packed, kernel = self._env
        lay = self.layout
        kernel(self.s, self.J, self.Js, lay.js_index, lay.shared, self.h, self.I, self.tb,
               self.clamped, n_sweeps, self.chain_rng, self.group_rng, False, _I3, _E4,
               embodied, self.e, packed, self.sensors, self.motors, *sums.args(),
               lay.lane_row, sums.behaviour, sums.sum_height, sums.max_height,
               *(NO_RECORDING if recording is None else recording), False, _E4)

    def chains_out(self) -> tuple:
        """(state, env_state, field) in the dtypes the session was opened with."""
        ds, de, df = self._dtypes
        env = self.env_state
        return (self.state.to(ds), None if env is None else env.to(de),
                self.field.to(df if df is not None else ds))


def lanes_backend(state: torch.Tensor, params, beta: torch.Tensor, generator: torch.Generator,
                  n_sweeps: int, field: torch.Tensor | None, clamped: torch.Tensor | None,
                  statistics: SweepStatistics | None, progress: bool = False) -> torch.Tensor:
    """The ``"numba-lanes"`` isolated form (the ``"glauber"`` rule)."""
    if state.device.type != "cpu":
        raise ValueError(f"the lane kernel runs on CPU tensors, got one on {state.device}")
    if n_sweeps == 0:
        return state.clone()
    session = LaneSession.create(params, beta, None, state, None, field, generator, clamped)
    session.sweeps(n_sweeps, statistics, None, progress)
    return session.chains_out()[0]


def lanes_embodied_backend(state: torch.Tensor, env_state: torch.Tensor, field: torch.Tensor,
                           params, beta: torch.Tensor, generator: torch.Generator,
                           n_sweeps: int, embodiment, statistics: SweepStatistics | None,
                           behaviour, progress: bool = False):
    """The ``"numba-lanes"`` embodied form; NotImplemented for a body without a lane-kernel
    form (or whose kernel height is not the embodiment's, when heights are recorded)."""
    if state.device.type != "cpu":
        raise ValueError(f"the lane kernel runs on CPU tensors, got one on {state.device}")
    session = LaneSession.create(params, beta, embodiment, state, env_state, field, generator)
    if session is None or (behaviour is not None and not session.height_ok):
        return NotImplemented
    if n_sweeps:
        session.sweeps(n_sweeps, statistics, behaviour, progress)
    return session.chains_out()
