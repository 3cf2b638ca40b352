"""Block-Gibbs (colour-class) sweeps for sparse topologies: the ``"block-gibbs"`` rule.

Units with no coupling between them are conditionally independent given the rest, so a whole
class of mutually uncoupled units can be updated at once with the heat-bath rule
P(s_i = +1) = sigmoid(2 beta H_i): exactly a sequential update of its units in any order. A
sweep updates the colour classes one after another, so each class update leaves the Boltzmann
distribution stationary (the same equilibrium as the random-order sweep of
[`torch_ising.sampler.rules.glauber`][]; a different Markov chain, with another autocorrelation).
For a bipartite graph (an RBM) there are two classes, visible and hidden: one batched
matrix-vector product per class instead of N dependent single-unit updates.

Classes come from [`colour_classes`][], a greedy colouring of the topology's coupling mask
(unit order; a bipartite or layered mask gets its natural two colours). Draws per sweep, from
the generator, one ``rand(B, N)`` per class in class order; unit i of class c uses entry
``[b, i]`` of class c's draw.
"""

from __future__ import annotations

import torch
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import Topology

__all__ = ["colour_classes", "block_gibbs_sweep", "class_blocks", "block_sweep"]


def colour_classes(topology: Topology) -> list[torch.Tensor]:
    """Greedy colouring of the coupling graph: a list of int64 unit-index tensors, no two
    units of one class coupled. Bipartite and layered masks get two classes."""
    mask = topology.coupling_mask.cpu()
    n = mask.shape[0]
    colour = [-1] * n
    for i in range(n):
        taken = {colour[j] for j in mask[i].nonzero().flatten().tolist() if colour[j] >= 0}
        c = 0
        while c in taken:
            c += 1
        colour[i] = c
    return [torch.tensor([i for i in range(n) if colour[i] == c], dtype=torch.int64)
            for c in range(max(colour) + 1)]


def class_blocks(params: IsingParams, field: torch.Tensor | None, classes: list[torch.Tensor],
            device: torch.device) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """Per class: (units, coupling rows (B, n_c, N), fields (B, n_c)), gathered once per call
    rather than once per sweep."""
    base = params.h if field is None else params.h + field
    out = []
    for units in classes:
        units = units.to(device)
        out.append((units, params.J[:, units, :].contiguous(), base[:, units]))
    return out


def block_sweep(s: torch.Tensor, two_beta: torch.Tensor, generator: torch.Generator,
           blocks: list, clamped: torch.Tensor | None) -> torch.Tensor:
    """One sweep over the precomputed ``blocks`` of [`class_blocks`][]; ``two_beta`` (B, 1).
    Returns the new state (B, N); the input is not modified."""
    s = s.clone()
    for units, rows, h in blocks:
        H = h + torch.bmm(rows, s.unsqueeze(2)).squeeze(2)
        u = torch.rand(s.shape, generator=generator, dtype=s.dtype, device=s.device)
        new = torch.where(u[:, units] < torch.sigmoid(two_beta * H), 1.0, -1.0).to(s.dtype)
        if clamped is not None:
            new = torch.where(clamped[units], s[:, units], new)
        s[:, units] = new
    return s


def block_gibbs_sweep(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                      generator: torch.Generator, classes: list[torch.Tensor] | None = None,
                      *, field: torch.Tensor | None = None,
                      clamped: torch.Tensor | None = None) -> torch.Tensor:
    """One colour-class sweep of B chains (no validation; [`torch_ising.sampler.core.run`][]
    checks requests).

    Shapes: state (B, N), beta (B,), field (B, N) or None, clamped (N,) bool or None;
    ``classes`` from [`colour_classes`][] (default: the topology's; units of one class must
    be uncoupled). Returns the new state (B, N); the input is not modified.
    """
    if state.ndim != 2 or tuple(state.shape) != (params.batch_size, params.n_units):
        raise ValueError(f"state must have shape (B, N) = ({params.batch_size}, "
                         f"{params.n_units}) for these params (one chain per model), got "
                         f"{tuple(state.shape)}; for many chains of one model pass "
                         f"params.repeat(chains)")
    if classes is None:
        classes = colour_classes(params.topology)
    blocks = class_blocks(params, field, classes, state.device)
    return block_sweep(state, (2.0 * beta).unsqueeze(1), generator, blocks, clamped)
