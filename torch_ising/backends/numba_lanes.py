"""Lane sweeps on the CPU: groups of L chains share each sweep's order and run in SIMD lanes.

Chains are grouped L = :data:`LANES` at a time (chain b = g * L + lane, G = ceil(B / L));
the chains of a group visit the slots of a sweep in one shared random order, while each
keeps its own uniforms, spins, local fields, couplings (or one shared J, e.g. the betas of one
agent) and environment. :mod:`.lanes_reference` is the eager form of that sweep; the kernel is
:mod:`._lane_kernels` (its docstring gives the layout and the exact draw order). Each chain's
law is that of :func:`torch_ising.glauber.run_sweeps`; chains of one group are correlated
through their shared orders, so statistics are kept per chain.

Random numbers: one seed (an int, or one draw of a torch generator) gives the chain streams
``seed_states(seed, G * L)`` (row b for chain b) and the group streams
``seed_states(splitmix64(seed ^ GROUP_SALT), G)``, so a chain's trajectory depends on the seed,
its index and its group's order only: adding chains (or groups) leaves the others' unchanged.
:func:`lane_draws` returns the draws a run makes, to feed the eager reference.

Not wired into :func:`~torch_ising.glauber.run_sweeps`, sessions or the backend registry yet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..statistics import SweepStatistics
from ._lane_kernels import LANES, draws, run_lanes
from ._rng import seed_states, splitmix64
from .numba_cpu import HistogramLayout, _threads_for, kernel_environment

__all__ = ["LANES", "LaneRun", "lane_sweeps", "lane_sweeps_with_randomness", "lane_draws",
           "lane_embodied_sweeps", "GROUP_SALT"]

GROUP_SALT = 0x6C616E65_67726F75  # "lanegrou"
_E1, _E2, _E4 = np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0, 0, 0))
_I1, _I2, _I3 = (np.zeros((0,) * k, dtype=np.int64) for k in (1, 2, 3))


@dataclass
class LaneRun:
    """What a lane run returns (B chains, N units, T sweeps).

    state (B, N); env_state (B, D) / field (B, N) for embodied runs (else None); count = T;
    sum_s (B, N) and sum_ss (B, N, N) float64 (diagonal = count) when moments were asked;
    e_shift, sum_e, sum_e2 (B,): energy sums relative to e_shift (the energy before the first
    sweep), as :meth:`SweepStatistics.merge_sums` takes them; sum_height / max_height (B,)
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


def _to_lanes(x: np.ndarray, groups: int, fill: float = 0.0) -> np.ndarray:
    """(B, ...) -> (G, ..., L): pad to G * L chains with ``fill``, lane axis last."""
    b = x.shape[0]
    pad = np.full((groups * LANES - b,) + x.shape[1:], fill, dtype=x.dtype)
    y = np.concatenate([x, pad]).reshape((groups, LANES) + x.shape[1:])
    return np.ascontiguousarray(np.moveaxis(y, 1, -1))


def _from_lanes(y: np.ndarray, batch: int) -> np.ndarray:
    """(G, ..., L) -> (B, ...), dropping padding lanes."""
    x = np.moveaxis(y, -1, 1)
    return np.ascontiguousarray(x.reshape((-1,) + x.shape[2:])[:batch])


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
    """The draws of a lane run of ``batch`` chains from ``seed`` (an int): order (T, G, S)
    int64 group orders and uniforms (T, B, S) float64, S = N (isolated) or N + 1 (embodied)."""
    groups = -(-batch // LANES)
    chain_rng, group_rng = _streams(seed, groups)
    order, u = draws(chain_rng, group_rng, n_slots, n_sweeps)
    return torch.from_numpy(order), torch.from_numpy(u[:, :batch])


def _run(state, J, h, beta, n_sweeps, seed, order, uniforms, field, clamped, moments,
         correlations, hist_groups, trajectory, env=None, env_state=None, sensors=_I1,
         motors=_I1, behaviour=False) -> LaneRun:
    for t in (state, J, h, beta, field, env_state):
        if isinstance(t, torch.Tensor) and t.device.type != "cpu":
            raise ValueError(f"the lane kernel runs on CPU tensors, got one on {t.device}")
    b, n = state.shape
    G = -(-b // LANES)
    shared = J.ndim == 2
    if J.shape != ((n, n) if shared else (b, n, n)) or h.shape != (b, n):
        raise ValueError(f"J must be (N, N) or (B, N, N) and h (B, N) for state {(b, n)}; got "
                         f"{tuple(J.shape)} and {tuple(h.shape)}")
    s = _to_lanes(_np64(state), G, 1.0)
    Jl = _E4 if shared else _to_lanes(_np64(J), G)
    Js = _np64(J) if shared else _E2
    I = np.zeros((b, n)) if field is None else _np64(field)
    Il = _to_lanes(I, G)
    tb = _to_lanes(_np64(2.0 * torch.as_tensor(beta, dtype=torch.float64).expand(b)), G, 2.0)
    cl = (np.zeros(n, dtype=np.bool_) if clamped is None
          else np.ascontiguousarray(clamped.detach().cpu().numpy().astype(np.bool_)))
    given = order is not None
    if given:
        T = order.shape[0]
        o = np.ascontiguousarray(order.detach().cpu().numpy().astype(np.int64))
        u = _to_lanes(np.moveaxis(_np64(uniforms), 1, 0), G, 0.5)  # (G, T, S, L)
        u = np.ascontiguousarray(np.moveaxis(u, 0, 1))
        chain_rng, group_rng = np.zeros((G * LANES, 4), np.uint64), np.zeros((G, 4), np.uint64)
    else:
        T, o, u = n_sweeps, _I3, _E4
        chain_rng, group_rng = _streams(_seed_int(seed), G)
    corr = moments and correlations
    sum_s = np.zeros((G, n, LANES) if moments else (0, 0, 0), dtype=np.int64)
    sum_ss = np.zeros((G, n, n, LANES) if corr else (0, 0, 0, 0), dtype=np.int64)
    e_shift, sum_e, sum_e2 = (np.zeros((G, LANES)) for _ in range(3))
    layout = HistogramLayout(hist_groups) if hist_groups else None
    counts = np.zeros((G, LANES, layout.width) if layout else (0, 0, 0), dtype=np.int64)
    traj = np.zeros((T, G, n, LANES) if trajectory else (0, 0, 0, 0))
    sum_height, max_height = np.zeros((G, LANES)), np.full((G, LANES), -np.inf)
    if env is None:
        kind, e, packed, n_bits, edges, off, scale = -1, _E2, _E1, 1, _E1, 0.0, 1.0
    else:
        e = _np64(env_state)
        e = np.ascontiguousarray(np.concatenate([e, np.repeat(e[:1], G * LANES - b, 0)]))
        kind, packed, n_bits, edges = env.kind, env.packed, env.n_bits, env.speed_edges
        off, scale = env.height_offset, env.height_scale
    with _threads_for(b * n * T if G > 1 else 0):
        run_lanes(s, Jl, Js, shared, _to_lanes(_np64(h), G), Il, tb, cl, T, chain_rng,
                  group_rng, given, o, u, kind, e, packed, sensors, motors, n_bits, edges, off,
                  scale, moments, corr, sum_s, sum_ss, e_shift, sum_e, sum_e2, behaviour,
                  sum_height, max_height, layout is not None,
                  layout.units if layout else _I2, layout.sizes if layout else _I1,
                  layout.offsets if layout else _I1, counts, trajectory, traj)
    out = LaneRun(torch.from_numpy(_from_lanes(s, b)).to(state.dtype), T)
    if env is not None:
        out.env_state = torch.from_numpy(e[:b].copy()).to(env_state.dtype)
        out.field = torch.from_numpy(_from_lanes(Il, b)).to(field.dtype)
    if moments:
        out.sum_s = torch.from_numpy(_from_lanes(sum_s, b)).to(torch.float64)
        if corr:
            upper = torch.from_numpy(_from_lanes(sum_ss, b)).to(torch.float64)
            out.sum_ss = upper + upper.transpose(1, 2)
            out.sum_ss.diagonal(dim1=1, dim2=2).fill_(float(T))
        out.e_shift, out.sum_e, out.sum_e2 = (torch.from_numpy(_from_lanes(x, b))
                                              for x in (e_shift, sum_e, sum_e2))
    if behaviour:
        out.sum_height = torch.from_numpy(_from_lanes(sum_height, b))
        out.max_height = torch.from_numpy(_from_lanes(max_height, b))
    if layout is not None:
        out.hist = torch.from_numpy(_from_lanes(np.moveaxis(counts, 1, -1), b))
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
    permutation), uniforms (T, B, N); other arguments as :func:`lane_sweeps`."""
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
    with a kernel form (Mountain Car, Acrobot; ``numba_cpu.kernel_environment``).

    state (B, N), env_state (B, D), field (B, N) current sensor input; J, h, beta as in
    :func:`lane_sweeps`; given draws (optional) order (T, G, N + 1), uniforms (T, B, N + 1).
    ``behaviour``: keep sum_height / max_height. Raises ValueError without a kernel form.
    """
    env = kernel_environment(embodiment, env_state, check_height=behaviour)
    if env is None:
        raise ValueError(f"embodiment {embodiment.name!r} has no kernel form")
    sensors = np.asarray(embodiment.sensor_units, dtype=np.int64)
    motors = np.asarray(embodiment.motor_units, dtype=np.int64)
    return _run(state, J, h, beta, n_sweeps, seed, order, uniforms, field, None, moments,
                correlations, hist_groups, trajectory, env, env_state, sensors, motors,
                behaviour)
