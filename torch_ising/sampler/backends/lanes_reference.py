"""Eager reference of the shared-order ("lane") sweep of
[`torch_ising.sampler.backends.numba_lanes`][].

B chains are grouped L at a time: chain ``b = g * L + lane`` belongs to group ``g = b // L``
(G = ceil(B / L) groups, the last one possibly partial). The chains of a group visit the
slots of a sweep in the same order ``order[g]`` (one permutation per group per sweep; in an
embodied sweep slot N, the environment step, is part of it), while each chain keeps its own
uniforms, spins, fields, couplings and environment. Sharing the order changes no chain's
law: each chain still sees a uniformly random order every sweep, independent of its past; the
chains of a group are merely no longer independent of one another (the kernel's statistics
are per chain, so nothing mixes them).

The sweeps themselves are the library's eager reference sweeps,
[`torch_ising.sampler.rules.glauber.sweep_with_randomness`][] and
[`torch_ising.sampler.rules.embodied.embodied_sweep_with_randomness`][], fed each chain's row of its
group's order: this module only spreads the orders.
"""

from __future__ import annotations

import torch

from torch_ising.sampler.rules.embodied import Embodiment, embodied_sweep_with_randomness
from torch_ising.sampler.rules.glauber import sweep_with_randomness
from torch_ising.model.params import IsingParams

__all__ = ["chain_orders", "shared_order_sweeps", "shared_order_embodied_sweeps"]


def chain_orders(order: torch.Tensor, batch: int, lanes: int) -> torch.Tensor:
    """Each chain's order: (..., G, S) group orders -> (..., B, S), row b = order[b // lanes]."""
    groups = -(-batch // lanes)
    if order.shape[-2] != groups:
        raise ValueError(f"{batch} chains in groups of {lanes} need {groups} group orders, got "
                         f"{order.shape[-2]}")
    index = torch.arange(batch, device=order.device) // lanes
    return order.index_select(order.ndim - 2, index)


def shared_order_sweeps(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                        order: torch.Tensor, uniforms: torch.Tensor, lanes: int,
                        field: torch.Tensor | None = None,
                        clamped: torch.Tensor | None = None) -> torch.Tensor:
    """T isolated sweeps with group-shared orders; returns the trajectory (T, B, N).

    state (B, N), beta (B,), order (T, G, N) int64 (one permutation per group and sweep),
    uniforms (T, B, N) (``uniforms[t, b, k]`` decides chain b's k-th update of sweep t),
    field (B, N) or None, clamped (N,) bool or None. Row t is the state after sweep t.
    """
    b = state.shape[0]
    orders = chain_orders(order, b, lanes)
    out = []
    s = state
    for t in range(order.shape[0]):
        s = sweep_with_randomness(s, params, beta, orders[t], uniforms[t], field, clamped)
        out.append(s)
    return torch.stack(out) if out else state.new_zeros((0,) + tuple(state.shape))


def shared_order_embodied_sweeps(state: torch.Tensor, env_state: torch.Tensor,
                                 field: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                                 order: torch.Tensor, uniforms: torch.Tensor, lanes: int,
                                 embodiment: Embodiment
                                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """T embodied sweeps with group-shared orders over N + 1 slots (slot N = env step).

    Shapes: state (B, N), env_state (B, D), field (B, N), beta (B,), order (T, G, N + 1),
    uniforms (T, B, N + 1). Returns the trajectories (T, B, N), (T, B, D), (T, B, N).
    """
    b = state.shape[0]
    orders = chain_orders(order, b, lanes)
    s, e, I = state, env_state, field
    ss, es, fs = [], [], []
    for t in range(order.shape[0]):
        s, e, I = embodied_sweep_with_randomness(s, e, I, params, beta, orders[t], uniforms[t],
                                                 embodiment)
        ss.append(s)
        es.append(e)
        fs.append(I)
    return torch.stack(ss), torch.stack(es), torch.stack(fs)
