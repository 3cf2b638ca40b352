"""Replica exchange (parallel tempering) between neighbouring inverse temperatures.

K replicas of each of C independent chains sit at betas beta_0, ..., beta_{K-1} (any order;
usually decreasing from 1). A swap of the states of neighbours k and k + 1 is accepted with the
Metropolis probability

    min(1, exp((beta_k - beta_{k+1}) (E_k - E_{k+1}))),

which leaves the product of the K Boltzmann distributions exp(-beta_k E) stationary. One call
tries the even pairs (0, 1), (2, 3), ... and then the odd pairs (1, 2), (3, 4), ... (with the
energies carried along by the first round's swaps), so every neighbour pair is tried once.
The function knows nothing of the model: any state laid out as (K, C, N) with its energies
works (an RBM's visible and hidden units concatenated, an Ising network's spins).
"""

from __future__ import annotations

import torch

__all__ = ["replica_exchange"]


def replica_exchange(states: torch.Tensor, energies: torch.Tensor, betas: torch.Tensor,
                     generator: torch.Generator | None = None
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """One round of swaps between neighbouring betas.

    Args:
        states: (K, C, N) state of chain c at beta k (any float dtype and values).
        energies: (K, C) energies E(states[k, c]) (not multiplied by beta).
        betas: (K,) inverse temperatures.
        generator: draws the 2 x (K - 1) x C uniforms (None: torch's global generator).

    Returns:
        (new states (K, C, N), n_accepted (K - 1,) int64: swaps accepted between betas k and
        k + 1, summed over the C chains). The inputs are not modified.
    """
    if not isinstance(states, torch.Tensor) or states.ndim != 3:
        raise ValueError(f"states must have shape (K, C, N), got "
                         f"{tuple(getattr(states, 'shape', ()))}")
    k, c, _ = states.shape
    if not isinstance(energies, torch.Tensor) or tuple(energies.shape) != (k, c):
        raise ValueError(f"energies must have shape ({k}, {c}), got "
                         f"{tuple(getattr(energies, 'shape', ()))}")
    if not isinstance(betas, torch.Tensor) or tuple(betas.shape) != (k,):
        raise ValueError(f"betas must have shape ({k},), got "
                         f"{tuple(getattr(betas, 'shape', ()))}")
    n_accepted = torch.zeros(max(k - 1, 0), dtype=torch.int64, device=states.device)
    if k < 2:
        return states.clone(), n_accepted
    states = states.clone()
    energies = energies.to(betas.dtype).clone()
    for parity in (0, 1):
        lo = torch.arange(parity, k - 1, 2, device=states.device)
        if lo.numel() == 0:
            continue
        hi = lo + 1
        log_ratio = (betas[lo] - betas[hi]).unsqueeze(1) * (energies[lo] - energies[hi])
        u = torch.rand(log_ratio.shape, generator=generator, dtype=log_ratio.dtype,
                       device=log_ratio.device)
        # log u < log_ratio accepts with probability min(1, exp(log_ratio)); log(0) = -inf
        accept = torch.log(u) < log_ratio                                   # (P, C)
        n_accepted[lo] += accept.sum(1)
        a3 = accept.unsqueeze(2)
        s_lo, s_hi = states[lo], states[hi]
        states[lo] = torch.where(a3, s_hi, s_lo)
        states[hi] = torch.where(a3, s_lo, s_hi)
        e_lo, e_hi = energies[lo], energies[hi]
        energies[lo] = torch.where(accept, e_hi, e_lo)
        energies[hi] = torch.where(accept, e_lo, e_hi)
    return states, n_accepted
