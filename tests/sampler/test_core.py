"""The one sampler core (torch_ising.sampler.core): every route against exact enumeration or the
tensor-level functions it replaces, backend choice, and named errors.

Statistical check: C = 3001 chains of one N = 5 model, each warmed up 40 sweeps, then one
recorded sweep, so the pooled state counts are C i.i.d. draws. Pearson's chi-square against
the exact probabilities (bins of expected count < 5 pooled) must not reject at p < 1e-3 (a
correct sampler passes with probability 0.999; the seed is fixed, so the outcome is
deterministic). Mutation: the same counts are rejected against the distribution at 1.6 beta,
so the check can fail. Couplings in [-0.5, 0.5]: five units decorrelate within a few sweeps.
"""

from __future__ import annotations

import dataclasses

import pytest
import scipy.stats
import torch

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.model.exact import exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import (
    Behaviour,
    EnergyMoments,
    Moments,
    Recording,
    StateCounts,
)
from torch_ising.sampler.core import Chains, Sampler, run
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import fully_connected

CHAINS, N = 3001, 5


def _model(seed: int = 3) -> IsingParams:
    g = torch.Generator().manual_seed(seed)
    return IsingParams.random(1, fully_connected(N), g, field_scale=0.5, coupling_scale=0.5)


def _chi2_p(counts: torch.Tensor, p: torch.Tensor) -> float:
    expected = p * counts.sum()
    small = expected < 5
    obs = torch.cat([counts[~small], counts[small].sum().reshape(1)]).double()
    exp = torch.cat([expected[~small], expected[small].sum().reshape(1)])
    if exp[-1] == 0:
        obs, exp = obs[:-1], exp[:-1]
    return float(scipy.stats.chisquare(obs.numpy(), exp.numpy()).pvalue)


@pytest.mark.parametrize("backend", ["torch", "numba", "numba-lanes"])
def test_state_counts_of_isolated_chains_match_exact_enumeration(backend):
    model = _model()
    params = model.repeat(CHAINS)
    gen = torch.Generator().manual_seed(0)
    units = tuple(range(N))
    rec = Recording.of([StateCounts({"all": units})], CHAINS, N)
    run(Chains.start(params, gen), params, 1.0, 1, warmup=40, recording=rec, backend=backend)
    assert rec.backend == backend and rec.counted_by == "torch"
    hist = rec.histograms["all"].result()
    pooled = torch.zeros(2 ** N, dtype=torch.int64)
    pooled.index_add_(0, hist.codes[:, :, 0][hist.counts > 0], hist.counts[hist.counts > 0])
    assert int(pooled.sum()) == CHAINS
    exact = exact_statistics(model, 1.0, return_probabilities=True).probabilities[0]
    assert _chi2_p(pooled, exact) > 1e-3
    wrong = exact_statistics(model, 1.6, return_probabilities=True).probabilities[0]
    assert _chi2_p(pooled, wrong) < 1e-3  # mutation: the check can fail


def test_auto_records_what_it_chose_and_user_bodies_run_eagerly():
    agents = EmbodiedAgents.new("mountain-car", 3, 2, torch.Generator().manual_seed(2))
    params, body = agents.params, agents.embodiment
    rec = Recording.of([Behaviour()], 2, params.n_units)
    run(Chains.start(params, torch.Generator().manual_seed(0), body), params, 1.0, 5,
        embodiment=body, recording=rec)
    assert rec.backend == "numba"
    user = dataclasses.replace(body, kernel=None, name="user body")
    rec = Recording.of([Behaviour()], 2, params.n_units)
    run(Chains.start(params, torch.Generator().manual_seed(0), user), params, 1.0, 5,
        embodiment=user, recording=rec)
    assert rec.backend == "torch" and rec.behaviour.count == 5
    with pytest.raises(ValueError, match="cannot run embodiment 'user body'"):
        run(Chains.start(params, torch.Generator().manual_seed(0), user), params, 1.0, 5,
            embodiment=user, backend="numba")
    with pytest.raises(ValueError, match="cannot run embodiment 'user body'"):
        Sampler(params, 1.0, embodiment=user, backend="numba").start(
            Chains.start(params, torch.Generator().manual_seed(0), user))


def test_sampler_kernel_and_loop_paths_count_the_same_states():
    """A kernel session and the stepwise torch backend differ in streams, but the session's
    fused counts equal its own stepwise counts (same streams), and the chains it returns keep
    the input dtype."""
    agents = EmbodiedAgents.new("acrobot", 5, 3, torch.Generator().manual_seed(4))
    params, body = agents.params, agents.embodiment
    groups = {"hidden": tuple(range(4, 9)), "all": tuple(range(11))}
    out = {}
    for fuse in (True, False):
        rec = Recording.of([StateCounts(groups), Behaviour()], 3, 11)
        s = Sampler(params, 0.7, embodiment=body).start(
            Chains.start(params, torch.Generator().manual_seed(9), body))
        assert s.path == "kernel"
        s.sweep(97, rec, warmup=4, fuse=fuse, chunk=29)
        out[fuse] = rec.counts(), rec.counted_by, s.chains
    assert out[True][1] == "kernel" and out[False][1] == "torch"
    for g in groups:
        assert torch.equal(out[True][0][g], out[False][0][g])
        assert int(out[True][0][g].sum()) == 3 * 97
    assert torch.equal(out[True][2].spins, out[False][2].spins)
    assert out[True][2].spins.dtype == params.dtype



def test_sampler_records_heights_alone_in_the_kernel_with_the_stepwise_result():
    """Behaviour without state counts goes through the session's kernel in chunks (it used
    to step one kernel call per sweep): same heights and spins as stepping, readable without
    calling counts()."""
    agents = EmbodiedAgents.new("mountain-car", 3, 2, torch.Generator().manual_seed(5))
    params, body = agents.params, agents.embodiment
    mask = params.topology.coupling_mask.to(params.dtype)
    params = dataclasses.replace(params, J=0.3 * mask.expand_as(params.J).clone())
    out = {}
    for fuse in (True, False):
        rec = Recording.of([Behaviour()], 2, 9)
        s = Sampler(params, 1.3, embodiment=body).start(
            Chains.start(params, torch.Generator().manual_seed(2), body))
        s.sweep(61, rec, fuse=fuse, chunk=17)
        s.sweep(13, rec, fuse=fuse, chunk=17)
        out[fuse] = (rec.behaviour.mean_height.clone(), rec.behaviour.max_height.clone(),
                     s.chains.spins, rec.counted_by)
    # the kernel adds heights sweep by sweep, the stepwise path chunk by chunk: the sums
    # differ in rounding only
    torch.testing.assert_close(out[True][0], out[False][0], rtol=1e-12, atol=0)
    assert torch.equal(out[True][1], out[False][1])
    assert torch.equal(out[True][2], out[False][2])
    assert out[True][3] == "" and float(out[True][0].abs().sum()) > 0  # heights were added

def test_same_seed_same_result_and_inputs_untouched():
    params = _model().repeat(4)
    start = Chains.start(params, torch.Generator().manual_seed(3))
    before, drawn = start.spins.clone(), start.generator.get_state()
    a = run(start, params, 1.0, 20, backend="torch")
    start.generator.set_state(drawn)
    b = run(Chains(before.clone(), start.generator), params, 1.0, 20, backend="torch")
    assert not torch.equal(a.spins, before)  # it moved: the comparison can fail
    assert torch.equal(a.spins, b.spins) and torch.equal(start.spins, before)


def test_bad_requests_are_named():
    params = _model().repeat(2)
    gen = torch.Generator().manual_seed(0)
    chains = Chains.start(params, gen)
    agents = EmbodiedAgents.new("mountain-car", 2, 2, torch.Generator().manual_seed(2))
    body = agents.embodiment
    with pytest.raises(TypeError, match="chains must be Chains"):
        run(chains.spins, params, 1.0, 1)
    with pytest.raises(ValueError, match="n_sweeps must be an int >= 0"):
        run(chains, params, 1.0, -1)
    with pytest.raises(ValueError, match="warmup must be an int >= 0"):
        run(chains, params, 1.0, 1, warmup=1.5)
    with pytest.raises(ValueError, match="beta must be > 0"):
        run(chains, params, -1.0, 1)
    with pytest.raises(ValueError, match="Behaviour recorder needs an embodied run"):
        run(chains, params, 1.0, 1, recording=Recording.of([Behaviour()], 2, N))
    with pytest.raises(ValueError, match="another batch size"):
        run(chains, params, 1.0, 1, recording=Recording.of([Moments()], 3, N))
    ep = agents.params
    with pytest.raises(ValueError, match="clamped units are for isolated networks"):
        run(Chains.start(ep, gen, body), ep, 1.0, 1, embodiment=body,
            clamped=torch.zeros(ep.n_units, dtype=torch.bool))
    with pytest.raises(ValueError, match="env_state must have shape"):
        run(Chains(chains.spins, gen), params, 1.0, 1, embodiment=body)
    with pytest.raises(ValueError, match="call start"):
        Sampler(params, 1.0).spins
    with pytest.raises(ValueError, match="unknown backend 'nope'"):
        run(chains, params, 1.0, 1, backend="nope")
