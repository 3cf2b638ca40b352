"""The critical-lattice sampler (torch_ising.lattice.critical) against Kaufman's exact solution."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torch_ising.lattice import critical as lattice
from torch_ising.lattice import exact as lattice_exact
from torch_ising.lattice.critical import LatticeStatistics, sample_lattice
from torch_ising.lattice.exact import CRITICAL_COUPLING, energy_per_site, heat_capacity_per_site


def _grouped_estimates(stats: LatticeStatistics, groups: int):
    """Energy per site and C/N per group of replicas, shapes (groups,), (groups,)."""
    e1, e2 = stats.energy_moments()
    n = stats.size ** 2
    e1 = e1.reshape(groups, -1).mean(1)
    e2 = e2.reshape(groups, -1).mean(1)
    return (e1 / n).numpy(), (stats.beta ** 2 * (e2 - e1 ** 2) / n).numpy()


@pytest.mark.parametrize("size,sampler", [(4, "checkerboard"), (6, "checkerboard"),
                                          (5, "sequential")])
@pytest.mark.parametrize("beta", [0.6, 1.0, 1.4])
def test_sampler_matches_exact_solution(size, sampler, beta):
    replicas, groups = (600, 20) if sampler == "checkerboard" else (200, 20)
    sweeps = 300 if sampler == "checkerboard" else 60
    g = torch.Generator().manual_seed(1000 * size + int(10 * beta))
    stats = sample_lattice(size, sweeps, 200 if sampler == "checkerboard" else 60, replicas, g,
                           beta=beta, sampler=sampler)
    e, c = _grouped_estimates(stats, groups)
    # Batch means over independent groups of replicas: the group estimates are iid and close to
    # normal (each averages >= 600 correlated samples), so (mean - exact) / (std / sqrt(G)) is
    # ~ Student t with G - 1 = 19 dof; |t| > 5 has probability < 1e-4 per check. The bias of a
    # group's variance (its own mean used, ~ tau / n_samples) and of the finite warm-up (>= 10
    # autocorrelation times at these sizes) are far below 5 standard errors.
    for est, exact in ((e, energy_per_site(size, beta)), (c, heat_capacity_per_site(size, beta))):
        se = est.std(ddof=1) / math.sqrt(groups)
        assert abs(est.mean() - exact) < 5 * se, (est.mean(), exact, se)
        assert se < 0.05 * abs(exact)  # the test has power: errors are a few % at most


def test_checkerboard_refuses_odd_lattice():
    g = torch.Generator().manual_seed(0)
    with pytest.raises(ValueError, match="even"):
        sample_lattice(5, 2, 0, 3, g, sampler="checkerboard")
    with pytest.raises(ValueError, match="sampler"):
        sample_lattice(4, 2, 0, 3, g, sampler="metropolis")


@pytest.mark.parametrize("kwargs,match", [({"size": 1}, "size"), ({"sweeps": 0}, "sweeps"),
                                          ({"replicas": 0}, "replicas"),
                                          ({"beta": float("nan")}, "beta"),
                                          ({"beta": -1.0}, "beta"), ({"warmup": -1}, "warmup")])
def test_sample_lattice_rejects_bad_input(kwargs, match):
    args = {"size": 4, "sweeps": 2, "warmup": 0, "replicas": 2}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        sample_lattice(generator=torch.Generator().manual_seed(0), **args)


def test_streaming_statistics_match_stored_samples():
    # Sums over chunks must equal the direct computation from all samples at once.
    g = torch.Generator().manual_seed(7)
    size, replicas, t = 4, 3, 11
    samples = (2 * torch.randint(0, 2, (t, replicas, size, size), generator=g) - 1).float()
    stats = LatticeStatistics(size=size, replicas=replicas, coupling=CRITICAL_COUPLING, beta=1.0)
    stats.add(samples[:5])
    stats.add(samples[5:])
    x = samples.reshape(t * replicas, -1).double().numpy()
    m = x.mean(0)
    expected = x.T @ x / len(x) - np.outer(m, m)
    np.testing.assert_allclose(stats.correlation_matrix().numpy(), expected, atol=1e-12)
    bonds = lattice.bond_sum(samples.double())  # (t, R)
    np.testing.assert_allclose(stats.energy_moments()[0].numpy(),
                               -CRITICAL_COUPLING * bonds.mean(0).numpy(), atol=1e-12)


def test_sampler_reproducible_and_device_of_generator():
    runs = [sample_lattice(4, 20, 5, 7, torch.Generator().manual_seed(3)) for _ in range(2)]
    assert torch.equal(runs[0].sum_ss, runs[1].sum_ss)
    other = sample_lattice(4, 20, 5, 7, torch.Generator().manual_seed(4))
    assert not torch.equal(runs[0].sum_ss, other.sum_ss)


def test_float64_spins_give_same_chain_statistics_type():
    stats = sample_lattice(4, 10, 0, 2, torch.Generator().manual_seed(0), dtype=torch.float64)
    assert stats.sum_ss.dtype == torch.float64
    c = stats.correlation_matrix()
    assert c.shape == (16, 16)
    assert torch.allclose(c, c.T)


def _copy_chain(chain: lattice.LatticeChain) -> lattice.LatticeChain:
    st = chain.stats
    return lattice.LatticeChain(chain.spins.clone(), chain.warmup_done, LatticeStatistics(
        size=st.size, replicas=st.replicas, coupling=st.coupling, beta=st.beta, count=st.count,
        sum_s=st.sum_s.clone(), sum_ss=st.sum_ss.clone(), sum_bond=st.sum_bond.clone(),
        sum_bond2=st.sum_bond2.clone()))


@pytest.mark.parametrize("size,replicas", [(4, 3), (3, 2)])  # checkerboard, sequential
def test_resume_from_any_checkpoint_is_bit_identical(size, replicas):
    kwargs = dict(size=size, sweeps=70, warmup=9, replicas=replicas, chunk=20)
    full = sample_lattice(generator=torch.Generator().manual_seed(11), **kwargs)
    gen = torch.Generator().manual_seed(11)
    saved = []
    again = sample_lattice(generator=gen, checkpoint_every=4,
                           checkpoint=lambda c: saved.append((_copy_chain(c), gen.get_state())),
                           **kwargs)
    assert torch.equal(again.sum_ss, full.sum_ss)  # checkpoints do not change the run
    # Cut points: warm-up sweeps 4 and 8, then the ends of the 20-sweep chunks (not the last).
    assert [(c.warmup_done, c.stats.count) for c, _ in saved] == [(4, 0), (8, 0), (9, 20),
                                                                  (9, 40), (9, 60)]
    for chain, state in saved:
        gen = torch.Generator().manual_seed(999)
        gen.set_state(state)
        out = sample_lattice(generator=gen, resume=chain, **kwargs)
        for key in ("sum_s", "sum_ss", "sum_bond", "sum_bond2"):
            assert torch.equal(getattr(out, key), getattr(full, key)), key
        assert out.count == full.count == 70


def test_resume_refuses_a_chain_of_another_run():
    gen = torch.Generator().manual_seed(0)
    saved = []
    sample_lattice(4, 40, 0, 2, gen, chunk=10, checkpoint_every=10,
                   checkpoint=lambda c: saved.append(_copy_chain(c)))
    chain = saved[0]
    with pytest.raises(ValueError, match="shape"):
        sample_lattice(4, 40, 0, 3, gen, chunk=10, resume=_copy_chain(chain))
    with pytest.raises(ValueError, match="multiple of the chunk"):
        sample_lattice(4, 40, 0, 2, gen, chunk=7, resume=_copy_chain(chain))
    with pytest.raises(ValueError, match="measured sweeps"):
        sample_lattice(4, 5, 0, 2, gen, chunk=10, resume=_copy_chain(chain))
    bad = _copy_chain(chain)
    bad.spins[0, 0, 0] = 0.5
    with pytest.raises(ValueError, match="-1 or \\+1"):
        sample_lattice(4, 40, 0, 2, gen, chunk=10, resume=bad)
