"""BoltzmannMachine (torch_ising.machines.boltzmann_machine): exact, differentiable likelihood against exact
enumeration; fitting a teacher by exact maximum likelihood (Adam) and by persistent
contrastive divergence; state_dict; no autograd graph from sampling; IsingParams from
tensors that require grad.

Fitting tolerances. The data are D = 20000 i.i.d. states of a teacher with N = 5 units drawn
from its exact distribution. The maximum-likelihood estimate then has standard errors of
order 1 / sqrt(D * Fisher information) ~ 0.01 per parameter here; exact-likelihood Adam must
recover every teacher coupling within 0.05 (about 5 standard errors: it fails if the
likelihood or its gradient is wrong, e.g. a missing factor 1/2 in the pair energy). PCD adds
the sampling noise of 600 persistent chains averaged over the last 100 steps: within 0.1.
"""

from __future__ import annotations

import warnings

import pytest
import torch

from torch_ising.model.energy import energy
from torch_ising.model.exact import all_states, exact_statistics
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import bipartite, fully_connected
from tests._support.sampling import sweeps

N = 5


def _teacher(seed: int = 1, batch: int = 1) -> IsingParams:
    g = torch.Generator().manual_seed(seed)
    return IsingParams.random(batch, fully_connected(N), g, field_scale=0.5,
                              coupling_scale=0.5)


def _data(teacher: IsingParams, count: int, seed: int = 2) -> torch.Tensor:
    """(1, count, N) i.i.d. states of the teacher, from its exact probabilities."""
    p = exact_statistics(teacher, 1.0, return_probabilities=True).probabilities[0]
    idx = torch.multinomial(p, count, replacement=True,
                            generator=torch.Generator().manual_seed(seed))
    return all_states(N)[idx].unsqueeze(0)


def test_exact_likelihood_and_its_gradient_match_enumeration():
    teacher = _teacher(batch=3)
    bm = BoltzmannMachine.from_params(teacher)
    ex = exact_statistics(teacher, 0.7)
    logz = bm.log_partition(0.7)
    torch.testing.assert_close(logz, ex.log_partition)
    probs = bm.log_prob(all_states(N).expand(3, -1, -1), 0.7).exp()
    torch.testing.assert_close(probs.sum(1), torch.ones(3, dtype=torch.float64))
    states = all_states(N)[[3, 17, 30]].expand(3, -1, -1)
    torch.testing.assert_close(bm.energy(states)[:, 0], energy(states[:, 0], teacher))
    logz.sum().backward()
    # d log Z / d h_i = beta <s_i>; through J = (W + W^T) / 2: d log Z / d W_ij =
    # beta <s_i s_j> / 2 on allowed pairs
    torch.testing.assert_close(bm.field_weight.grad, 0.7 * ex.means)
    want = 0.5 * 0.7 * ex.correlations * bm.coupling_mask
    torch.testing.assert_close(bm.coupling_weight.grad, want)


def test_adam_on_exact_likelihood_recovers_the_teacher():
    teacher = _teacher()
    data = _data(teacher, 20000)
    bm = BoltzmannMachine(fully_connected(N))
    opt = torch.optim.Adam(bm.parameters(), lr=0.05)
    for _ in range(400):
        opt.zero_grad()
        loss = -bm.log_prob(data).mean()
        loss.backward()
        opt.step()
    err = (bm.couplings() - teacher.J).abs().max().item()
    assert err < 0.05, err
    assert (bm.fields() - teacher.h).abs().max().item() < 0.05


def test_persistent_contrastive_divergence_recovers_the_teacher():
    teacher = _teacher()
    data = _data(teacher, 20000)
    bm = BoltzmannMachine(fully_connected(N))
    opt = torch.optim.Adam(bm.parameters(), lr=0.02)
    gen = torch.Generator().manual_seed(3)
    chains, batch = None, 600
    tail = []
    for step in range(500):
        # 600 persistent chains of the current model
        chains = bm.sample(2, chains=chains, generator=gen, replicas=batch, backend="numba")
        model_states = chains.spins.reshape(1, batch, N)
        opt.zero_grad()
        # the gradient of mean E(data) - mean E(model) is <ss>_model - <ss>_data
        loss = bm.energy(data[:, step * 40 % 20000:][:, :2000]).mean() \
            - bm.energy(model_states).mean()
        loss.backward()
        opt.step()
        if step >= 400:
            tail.append(bm.couplings().detach().clone())
    err = (torch.stack(tail).mean(0) - teacher.J).abs().max().item()
    assert err < 0.1, err
    assert not chains.spins.requires_grad


def test_state_dict_round_trip_and_masks_are_buffers():
    topo = bipartite(3, 2)
    g = torch.Generator().manual_seed(4)
    bm = BoltzmannMachine.from_params(IsingParams.random(2, topo, g))
    names = dict(bm.named_buffers())
    assert set(names) == {"coupling_mask", "field_mask"}
    assert {n for n, _ in bm.named_parameters()} == {"field_weight", "coupling_weight"}
    other = BoltzmannMachine(topo, 2)
    other.load_state_dict(bm.state_dict())
    assert torch.equal(other.couplings(), bm.couplings())
    assert torch.equal(other.params().J, bm.params().J)
    with torch.no_grad():  # a weight step outside the mask does not leave the topology
        other.coupling_weight.add_(1.0)
    J = other.couplings()
    assert torch.equal(J, J.transpose(1, 2)) and not bool(J[:, ~topo.coupling_mask].any())


def test_params_from_tensors_that_require_grad_warn_not_and_keep_the_leaf():
    teacher = _teacher()
    h = teacher.h.clone().requires_grad_(True)
    J = (teacher.J + 1e-14 * torch.triu(torch.ones(N, N), 1)).requires_grad_(True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        params = IsingParams(h, J, fully_connected(N))
    assert params.J is J and params.h is h
    stats = SweepStatistics(1, N)
    state = torch.ones(1, N, dtype=torch.float64)
    out = sweeps(state, params, 1.0, torch.Generator().manual_seed(0), 20,
                     statistics=stats, backend="torch")
    assert not out.requires_grad and not stats.sum_ss.requires_grad


def test_bad_input_is_named():
    bm = BoltzmannMachine(fully_connected(N), 2)
    with pytest.raises(ValueError, match=r"states must have shape \(2, S, 5\)"):
        bm.energy(torch.ones(2, N))
    with pytest.raises(ValueError, match="states must be -1 or \\+1"):
        bm.energy(torch.zeros(2, 3, N))
    with pytest.raises(ValueError, match="beta must be a positive finite number"):
        bm.log_partition(0.0)
    with pytest.raises(ValueError, match="another topology"):
        BoltzmannMachine(fully_connected(N), params=IsingParams.zeros(1, bipartite(3, 2)))
    with pytest.raises(ValueError, match="exceeds 20"):
        BoltzmannMachine(fully_connected(21)).log_partition()
