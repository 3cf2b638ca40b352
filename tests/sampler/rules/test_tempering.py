"""replica_exchange (torch_ising.sampler.rules.tempering): the product of Boltzmann
distributions stays stationary, acceptance follows the Metropolis rule, shapes are checked.

Stationarity test: 4 betas of one 3-unit Ising model, 40000 chains whose states are drawn
exactly from each beta's distribution; after a round of swaps each beta's histogram over the
8 states must still match its exact probabilities within 0.012 (one probability's sampling
sd is <= 0.5 / sqrt(40000) = 0.0025, so this is ~5 sd). Swapping always (or never) would move
the hottest and coldest histograms by > 0.05 here.
"""

from __future__ import annotations

import pytest
import torch

from torch_ising.model.energy import energy
from torch_ising.model.exact import all_states, exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected
from torch_ising.sampler.rules.tempering import replica_exchange


def test_swaps_keep_every_beta_at_its_distribution():
    g = torch.Generator().manual_seed(0)
    params = IsingParams.random(1, fully_connected(3), g, field_scale=0.5, coupling_scale=1.5)
    betas = torch.tensor([1.0, 0.7, 0.4, 0.1], dtype=torch.float64)
    probs = exact_statistics(params.repeat(4), betas, return_probabilities=True).probabilities
    states = all_states(3)
    c = 40000
    idx = torch.stack([torch.multinomial(probs[k], c, replacement=True, generator=g)
                       for k in range(4)])                               # (4, C)
    x = states[idx]                                                       # (4, C, 3)
    e = energy(x.reshape(-1, 3), params.repeat(4 * c)).reshape(4, c)
    new, accepted = replica_exchange(x, e, betas, g)
    assert accepted.shape == (3,) and bool((accepted > 0).all())
    codes = ((new > 0).long() * torch.tensor([4, 2, 1])).sum(2)
    for k in range(4):
        hist = torch.bincount(codes[k], minlength=8).double() / c
        assert (hist - probs[k]).abs().max() < 0.012, k


def test_acceptance_is_the_metropolis_rule():
    # beta 1 holds the high energy, beta 0.5 the low: the swap lowers the total action,
    # accepted always; the reverse is accepted with probability exp(-0.5 * 2) = e^-1.
    states = torch.tensor([[[1.0]], [[-1.0]]]).expand(2, 20000, 1).contiguous()
    betas = torch.tensor([1.0, 0.5])
    energies = torch.tensor([[1.0], [-1.0]]).expand(2, 20000).contiguous()
    new, accepted = replica_exchange(states, energies, betas, torch.Generator().manual_seed(1))
    assert int(accepted[0]) == 20000 and bool((new[0] == -1).all())
    _, accepted = replica_exchange(states, -energies, betas, torch.Generator().manual_seed(2))
    rate = int(accepted[0]) / 20000
    assert abs(rate - torch.exp(torch.tensor(-1.0)).item()) < 0.015  # sd 0.0034


def test_inputs_are_not_modified_and_shapes_are_named():
    states = torch.zeros(3, 2, 4)
    energies = torch.zeros(3, 2)
    betas = torch.tensor([1.0, 0.8, 0.6])
    before = states.clone()
    replica_exchange(states, energies, betas)
    assert torch.equal(states, before)
    with pytest.raises(ValueError, match=r"energies must have shape \(3, 2\)"):
        replica_exchange(states, energies[:, :1], betas)
    with pytest.raises(ValueError, match=r"betas must have shape \(3,\)"):
        replica_exchange(states, energies, betas[:2])
    with pytest.raises(ValueError, match=r"states must have shape \(K, C, N\)"):
        replica_exchange(states[0], energies, betas)
