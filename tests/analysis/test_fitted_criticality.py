"""Heat capacity of fitted models (torch_ising.analysis.fitted_criticality): the RBM's exact
C(beta) equals enumeration of its Ising form; the sampled C agrees with it; the fully
visible model's sampled C agrees with exact enumeration; state counts feed entropy and Zipf.

Sampled tolerance: |C_sampled - C_exact| < 4 stderr + 0.05 C_exact (the stderr is the spread
over independent chains; 5 % covers the residual bias of a finite warm-up).
"""

from __future__ import annotations

import numpy as np
import torch

from torch_ising.analysis.fitted_criticality import (ising_heat_capacity,
                                                     rbm_heat_capacity_exact,
                                                     rbm_heat_capacity_sampled,
                                                     visible_state_counts)
from torch_ising.analysis.zipf import zipf_deviation
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.machines.rbm import RBM
from torch_ising.model.exact import exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected

BETAS = np.array([0.3, 0.8, 1.0, 1.6])


def _rbm(seed: int = 0) -> RBM:
    g = torch.Generator().manual_seed(seed)
    rbm = RBM(6, 4, weight_scale=1.0, generator=g, dtype=torch.float64)
    with torch.no_grad():
        rbm.visible_bias.normal_(0, 0.5, generator=g)
        rbm.hidden_bias.normal_(0, 0.5, generator=g)
    return rbm


def test_exact_rbm_heat_capacity_is_its_ising_forms():
    rbm = _rbm()
    hc = rbm_heat_capacity_exact(rbm, BETAS)
    k = len(BETAS)
    want = exact_statistics(rbm.to_ising().repeat(k), torch.as_tensor(BETAS)).heat_capacity
    np.testing.assert_allclose(hc.heat_capacity, want.numpy(), rtol=1e-10)
    assert hc.peak() == (float(BETAS[np.argmax(hc.heat_capacity)]), hc.heat_capacity.max())


def test_sampled_rbm_heat_capacity_agrees_with_exact():
    rbm = _rbm(1)
    exact = rbm_heat_capacity_exact(rbm, BETAS).heat_capacity
    hc = rbm_heat_capacity_sampled(rbm, BETAS, n_chains=64, n_sweeps=1500, warmup=200,
                                   generator=torch.Generator().manual_seed(2))
    np.testing.assert_array_equal(hc.betas, BETAS)
    assert np.all(np.abs(hc.heat_capacity - exact) < 4 * hc.stderr + 0.05 * exact)


def test_sampled_fully_visible_heat_capacity_agrees_with_exact():
    params = IsingParams.random(1, fully_connected(6), torch.Generator().manual_seed(3),
                                field_scale=0.3, coupling_scale=0.4)
    model = BoltzmannMachine.from_params(params)
    exact = ising_heat_capacity(model, BETAS)
    c = exact.heat_capacity
    for exchange, sweeps in ((False, 1500), (True, 400)):
        sampled = ising_heat_capacity(model, BETAS, exact=False, n_chains=32, n_sweeps=sweeps,
                                      warmup=100, exchange=exchange, backend="torch",
                                      generator=torch.Generator().manual_seed(4))
        np.testing.assert_array_equal(sampled.betas, BETAS)
        assert np.all(np.abs(sampled.heat_capacity - c) < 4 * sampled.stderr + 0.05 * c), \
            exchange


def test_state_counts_feed_zipf():
    rbm = _rbm(5)
    samples = rbm.sample(3000, 20, generator=torch.Generator().manual_seed(6))
    counts = visible_state_counts(samples).counts[0]
    assert int(counts.sum()) == 3000
    assert zipf_deviation(counts).n_ranks >= 2
