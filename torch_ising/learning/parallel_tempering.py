"""Parallel tempering for RBMs (PT-PCD): persistent chains at a ladder of betas that swap.

[`TemperedChains`][] keeps C chains at each of K inverse temperatures beta_0 = 1 > beta_1 >
... > beta_{K-1} > 0. An [`TemperedChains.advance`][] does k block-Gibbs steps at every beta
(p_beta(h | v) = sigmoid(beta (b + v W)), p_beta(v | h) = sigmoid(beta (a + W h))), then one
round of [`replica_exchange`][torch_ising.sampler.rules.tempering.replica_exchange] on the joint
states
(v, h) with their energies E(v, h). The beta = 1 replicas are the model's samples: their
statistics are the negative phase of a PCD step ([`torch_ising.learning.data.pcd_step`][]
takes a [`TemperedChains`][] in place of plain chains). Hot replicas mix fast and hand their
states down the ladder, so the negative phase escapes modes where plain PCD chains stick.
"""

from __future__ import annotations

import torch

from torch_ising.machines.rbm import (RBM, bernoulli, check_generator_for,
                                      check_positive_int)
from torch_ising.sampler.rules.tempering import replica_exchange

__all__ = ["TemperedChains", "default_betas"]


def default_betas(n_temperatures: int, lowest: float = 0.5,
                  dtype: torch.dtype = torch.float32,
                  device: torch.device | str | None = None) -> torch.Tensor:
    """(K,) betas 1 = beta_0 > ... > beta_{K-1} = ``lowest``, evenly spaced."""
    check_positive_int("n_temperatures", n_temperatures, minimum=2)
    if not 0 < lowest < 1:
        raise ValueError(f"lowest must be in (0, 1), got {lowest!r}")
    return torch.linspace(1.0, lowest, n_temperatures, dtype=dtype, device=device)


class TemperedChains:
    """C persistent chains at each of K betas for one [`RBM`][torch_ising.machines.rbm.RBM].

    Args:
        model: the RBM (its current parameters are read at every advance).
        n_chains: C chains per beta.
        betas: (K,) inverse temperatures, betas[0] = 1 (the model itself), all in (0, 1].
        generator: the starting states' draws (None: torch's global generator).

    Attributes:
        v: (K, C, n_visible), h: (K, C, n_hidden) binary states.
        n_accepted: (K - 1,) int64 swaps accepted so far per neighbour pair;
        n_tried: swaps tried so far per pair (C per advance).
    """

    def __init__(self, model: RBM, n_chains: int, betas: torch.Tensor,
                 generator: torch.Generator | None = None) -> None:
        if not isinstance(model, RBM):
            raise TypeError(f"model must be an RBM, got {type(model).__name__}")
        check_positive_int("n_chains", n_chains)
        betas = torch.as_tensor(betas, dtype=model.dtype, device=model.device)
        if betas.ndim != 1 or betas.numel() < 2:
            raise ValueError(f"betas must have shape (K,) with K >= 2, got "
                             f"{tuple(betas.shape)}")
        if float(betas[0]) != 1.0 or bool((betas <= 0).any()) or bool((betas > 1).any()):
            raise ValueError("betas must start at 1 and lie in (0, 1]")
        g = check_generator_for(generator, model.weight)
        k = betas.numel()
        self.betas = betas
        self._beta3 = betas.view(k, 1, 1)
        half_v = torch.full((k, n_chains, model.n_visible), 0.5, dtype=model.dtype,
                            device=model.device)
        half_h = torch.full((k, n_chains, model.n_hidden), 0.5, dtype=model.dtype,
                            device=model.device)
        self.v = bernoulli(half_v, generator=g)
        self.h = bernoulli(half_h, generator=g)
        self.n_accepted = torch.zeros(k - 1, dtype=torch.int64, device=model.device)
        self.n_tried = 0

    @property
    def n_chains(self) -> int:
        return int(self.v.shape[1])

    def acceptance_rates(self) -> torch.Tensor:
        """(K - 1,) fraction of accepted swaps per neighbour pair so far."""
        return self.n_accepted.to(torch.float64) / max(self.n_tried, 1)

    @torch.no_grad()
    def advance(self, model: RBM, k: int, generator: torch.Generator | None
                ) -> list[torch.Tensor]:
        """k Gibbs steps at every beta, one exchange round; returns the beta = 1 replicas'
        negative-phase states [v (C, n_visible), p(h | v) (C, n_hidden)] (no validation:
        called per minibatch)."""
        w, a, b = model.weight, model.visible_bias, model.hidden_bias
        beta3 = self._beta3
        v, h = self.v, self.h
        for _ in range(k):
            v = bernoulli(torch.sigmoid(beta3 * (torch.matmul(h, w.t()) + a)),
                                generator=generator)
            h = bernoulli(torch.sigmoid(beta3 * (torch.matmul(v, w) + b)),
                                generator=generator)
        energy = -(v @ a) - (h @ b) - (torch.matmul(v, w) * h).sum(2)          # (K, C)
        nv = v.shape[2]
        joint, accepted = replica_exchange(torch.cat([v, h], 2), energy, self.betas,
                                           generator)
        self.v, self.h = joint[:, :, :nv].contiguous(), joint[:, :, nv:].contiguous()
        self.n_accepted += accepted
        self.n_tried += self.n_chains
        v1 = self.v[0]
        return [v1, torch.sigmoid(torch.addmm(b, v1, w))]

    def samples(self) -> torch.Tensor:
        """(C, n_visible) the beta = 1 replicas' visible states."""
        return self.v[0]
