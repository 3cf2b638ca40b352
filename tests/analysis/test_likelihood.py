"""Scores (torch_ising.analysis.likelihood): AIS against exact enumeration within the error
it reports, exact log Z against brute force, normalised log-likelihoods, pseudo-likelihood
against its definition, reconstruction error.

AIS tolerance: |log Z_hat - log Z| < 4 stderr + 0.02. The stderr is the delta-method sd of
log Z_hat over the runs (module docstring); 4 sd makes a false failure rare (< 1e-4 for a
Gaussian), and the 0.02 floor covers the residual annealing bias (log Z_hat is a stochastic
lower bound), which the spread of the weights does not measure. A wrong weight increment
(e.g. a missing hidden term) misses by whole nats.
"""

from __future__ import annotations

import pytest
import torch

from torch_ising.analysis.likelihood import (ais_log_partition, binary_states,
                                             exact_log_partition, log_likelihood,
                                             pseudo_log_likelihood, reconstruction_error)
from torch_ising.learning.fully_visible import fit_pseudo_likelihood
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.machines.rbm import RBM
from torch_ising.model.exact import exact_statistics


def _rbm(seed: int, nv: int = 10, nh: int = 6, scale: float = 1.0) -> RBM:
    g = torch.Generator().manual_seed(seed)
    rbm = RBM(nv, nh, weight_scale=scale, generator=g, dtype=torch.float64)
    with torch.no_grad():
        rbm.visible_bias.normal_(0, 1, generator=g)
        rbm.hidden_bias.normal_(0, 1, generator=g)
    return rbm


def test_exact_log_partition_against_brute_force_and_the_ising_form():
    rbm = _rbm(0, nv=5, nh=7)   # enumerates the visible layer here, the hidden one below
    x = binary_states(12, torch.float64, torch.device("cpu"))
    brute = float(torch.logsumexp(-rbm.energy(x[:, :5], x[:, 5:]).detach(), 0))
    assert exact_log_partition(rbm) == pytest.approx(brute, abs=1e-10)
    # Z_01 = exp(-c) Z_ising (E_01 = E_ising + c)
    ising = float(exact_statistics(rbm.to_ising()).log_partition[0])
    assert exact_log_partition(rbm) == pytest.approx(ising - float(rbm.energy_offset()),
                                                     abs=1e-10)
    wide = _rbm(1, nv=7, nh=5)
    x = binary_states(12, torch.float64, torch.device("cpu"))
    brute = float(torch.logsumexp(-0.5 * wide.energy(x[:, :7], x[:, 7:]).detach(), 0))
    assert exact_log_partition(wide, beta=0.5) == pytest.approx(brute, abs=1e-10)


@pytest.mark.parametrize("seed, scale", [(2, 0.5), (3, 1.0), (4, 1.5)])
def test_ais_agrees_with_exact_log_z_within_its_error(seed, scale):
    rbm = _rbm(seed, scale=scale)
    exact = exact_log_partition(rbm)
    g = torch.Generator().manual_seed(seed + 10)
    data = rbm.sample(500, 50, generator=g)
    for base in ({}, {"data": data}):
        est = ais_log_partition(rbm, n_runs=100, n_betas=500, generator=g, **base)
        assert est.stderr > 0 and est.log_weights.shape == (100,)
        assert abs(est.log_z - exact) < 4 * est.stderr + 0.02, (est, exact, base)


def test_log_likelihood_is_normalised_and_carries_the_ais_error():
    rbm = _rbm(5, nv=8, nh=4)
    v = binary_states(8, torch.float64, torch.device("cpu"))
    exact = log_likelihood(rbm, v)
    assert exact.stderr_log_z == 0.0
    logp = -rbm.free_energy(v).detach() - exact_log_partition(rbm)
    assert float(torch.logsumexp(logp, 0)) == pytest.approx(0.0, abs=1e-10)
    assert exact.mean == pytest.approx(float(logp.mean()), abs=1e-10)
    est = ais_log_partition(rbm, n_runs=50, n_betas=200, generator=torch.Generator()
                            .manual_seed(6))
    scored = log_likelihood(rbm, v, est)
    assert scored.stderr_log_z == est.stderr
    assert scored.mean == pytest.approx(exact.mean - (est.log_z - exact_log_partition(rbm)))


def test_pseudo_log_likelihood_of_an_rbm_and_of_a_fully_visible_model():
    rbm = _rbm(7, nv=6, nh=3)
    v = binary_states(6, torch.float64, torch.device("cpu"))
    want = []
    for row in v:
        total = 0.0
        for i in range(6):
            flip = row.clone()
            flip[i] = 1 - flip[i]
            a = -rbm.free_energy(row[None]).detach()[0]
            b = -rbm.free_energy(flip[None]).detach()[0]
            total += float(a - torch.logaddexp(a, b))
        want.append(total)
    assert pseudo_log_likelihood(rbm, v) == pytest.approx(sum(want) / len(want), abs=1e-10)
    # a fully visible model scores through the Ising conditionals log sigmoid(2 s_i H_i)
    data = v[torch.randperm(64, generator=torch.Generator().manual_seed(8))[:40]]
    model = fit_pseudo_likelihood(data, steps=30).model
    assert isinstance(model, BoltzmannMachine)
    s = 2 * data - 1
    H = model.fields()[0] + s @ model.couplings()[0]
    want = torch.nn.functional.logsigmoid(2 * s * H).sum(1).mean()
    assert pseudo_log_likelihood(model, data) == pytest.approx(float(want.detach()), abs=1e-10)


def test_reconstruction_error():
    rbm = _rbm(9, nv=4, nh=2, scale=0.0)
    with torch.no_grad():
        rbm.visible_bias.zero_()
    # with W = 0 and a = 0 every reconstruction is 1/2: error = 4 * 1/4 per sample
    assert reconstruction_error(rbm, torch.ones(3, 4)) == pytest.approx(1.0)
