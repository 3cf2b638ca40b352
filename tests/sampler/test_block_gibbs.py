"""The block-Gibbs (colour-class) backend against exact enumeration, like the sequential sweep.

Check: C = 4001 chains of one model (bipartite 3 + 4 units, fields, optionally an external
input and clamped units), 40 warm-up sweeps, then one sample each: i.i.d. draws. Pearson's
chi-square against the exact probabilities (bins of expected count < 5 pooled) must not reject
at p < 1e-3 (a correct sampler passes with probability 0.999; fixed seed, deterministic).
Mutation: the same counts are rejected against the distribution at 1.5 beta.
"""

from __future__ import annotations

import pytest
import scipy.stats
import torch

from torch_ising.sampler.rules.block_gibbs import block_gibbs_sweep, colour_classes
from torch_ising.model.exact import exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.sampler.core import Chains, run
from torch_ising.model.topology import bipartite, fully_connected

CHAINS = 4001


def _model(seed: int = 5) -> IsingParams:
    g = torch.Generator().manual_seed(seed)
    return IsingParams.random(1, bipartite(3, 4), g, field_scale=0.6, coupling_scale=0.6)


def _codes(s: torch.Tensor) -> torch.Tensor:
    n = s.shape[1]
    return ((s > 0).long() * 2 ** torch.arange(n - 1, -1, -1)).sum(1)


def _p_value(counts: torch.Tensor, p: torch.Tensor) -> float:
    exp = p * counts.sum()
    small = exp < 5
    obs = torch.cat([counts[~small], counts[small].sum().reshape(1)]).double()
    exp = torch.cat([exp[~small], exp[small].sum().reshape(1)])
    keep = exp > 0
    return float(scipy.stats.chisquare(obs[keep].numpy(), exp[keep].numpy()).pvalue)


def test_colour_classes_of_bipartite_fully_connected_and_layered():
    assert [c.tolist() for c in colour_classes(bipartite(3, 4))] == [[0, 1, 2], [3, 4, 5, 6]]
    assert len(colour_classes(fully_connected(5))) == 5
    topo = bipartite(2, 3)
    for units in colour_classes(topo):
        assert not bool(topo.coupling_mask[units][:, units].any())


@pytest.mark.parametrize("with_field", [False, True])
def test_block_gibbs_matches_exact_enumeration(with_field):
    model = _model()
    n = model.n_units
    params = model.repeat(CHAINS)
    field = None
    if with_field:
        field = torch.linspace(-0.5, 0.5, n, dtype=torch.float64).expand(CHAINS, n).clone()
    gen = torch.Generator().manual_seed(1)
    out = run(Chains(Chains.start(params, gen).spins, gen, field=field), params, 1.0, 40,
              rule="block-gibbs")
    counts = torch.bincount(_codes(out.spins), minlength=2 ** n)
    f1 = None if field is None else field[:1]
    exact = exact_statistics(model, 1.0, field=f1, return_probabilities=True).probabilities[0]
    assert _p_value(counts, exact) > 1e-3
    wrong = exact_statistics(model, 1.5, field=f1, return_probabilities=True).probabilities[0]
    assert _p_value(counts, wrong) < 1e-3  # mutation: the check can fail


def test_clamped_units_keep_their_values_and_the_rest_is_conditional():
    model = _model(7)
    n = model.n_units
    clamped = torch.zeros(n, dtype=torch.bool)
    clamped[[0, 4]] = True
    params = model.repeat(CHAINS)
    gen = torch.Generator().manual_seed(2)
    start = Chains.start(params, gen).spins
    start[:, 0], start[:, 4] = 1.0, -1.0
    out = run(Chains(start, gen), params, 1.0, 40, clamped=clamped, rule="block-gibbs")
    assert bool((out.spins[:, 0] == 1).all()) and bool((out.spins[:, 4] == -1).all())
    exact = exact_statistics(model, 1.0, clamped=clamped, clamped_state=start[:1],
                             return_probabilities=True).probabilities[0]
    free = (~clamped).nonzero().flatten()
    counts = torch.bincount(_codes(out.spins[:, free]), minlength=2 ** len(free))
    assert _p_value(counts, exact) > 1e-3


def test_same_seed_same_result_and_the_function_matches_the_backend():
    params = _model().repeat(3)
    beta = torch.full((3,), 0.9, dtype=torch.float64)
    s0 = Chains.start(params, torch.Generator().manual_seed(4)).spins
    a = run(Chains(s0, torch.Generator().manual_seed(9)), params, beta, 6,
            rule="block-gibbs").spins
    g = torch.Generator().manual_seed(9)
    b = s0
    for _ in range(6):
        b = block_gibbs_sweep(b, params, beta, g)
    assert torch.equal(a, b) and not torch.equal(a, s0)


def test_a_sweep_of_more_chains_than_models_names_the_fix():
    g = torch.Generator().manual_seed(0)
    params = IsingParams.random(1, bipartite(3, 4), g)
    with pytest.raises(ValueError, match=r"state must have shape \(B, N\) = \(1, 7\).*params.repeat"):
        block_gibbs_sweep(torch.ones(20, 7, dtype=torch.float64), params,
                          torch.ones(1, dtype=torch.float64), g)
