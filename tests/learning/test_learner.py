"""Tests of the critical learning rule (torch_ising.learning.learner, SPEC 3)."""

from __future__ import annotations

import pytest
import torch

from torch_ising.model.exact import exact_statistics
from torch_ising.learning.learner import (
    CriticalLearner,
    fit_error,
    learn_critical,
    rank_matched_targets,
    sorted_partner_correlations,
)
from torch_ising.model.params import IsingParams
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.model.topology import embodied, fully_connected


def critical_learning_update(params, means, correlations, references, m_target=None,
                             learning_rate=0.01, clip=None):
    """One step of the paper's rule, as the learner takes it."""
    from torch_ising.learning.rules import CriticalRule, boltzmann_update
    return boltzmann_update(params, means, correlations, CriticalRule(references, m_target),
                            learning_rate, clip)


def _random_correlations(b: int, n: int, gen: torch.Generator) -> torch.Tensor:
    """Symmetric (B, N, N) with distinct off-diagonal values in (-1, 1), diagonal 1."""
    c = 2 * torch.rand(b, n, n, generator=gen, dtype=torch.float64) - 1
    c = 0.5 * (c + c.transpose(1, 2))
    c.diagonal(dim1=1, dim2=2).fill_(1.0)
    return c


def _sorted_refs(b: int, n: int, gen: torch.Generator, low: float = -1.0,
                 high: float = 1.0) -> torch.Tensor:
    r = low + (high - low) * torch.rand(b, n, n - 1, generator=gen, dtype=torch.float64)
    return r.sort(dim=-1, descending=True).values


def _brute_force_targets(c: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    b, n, _ = c.shape
    t = torch.zeros_like(c)
    for k in range(b):
        for i in range(n):
            partners = [j for j in range(n) if j != i]
            ranked = sorted(partners, key=lambda j: -float(c[k, i, j]))
            for rank, j in enumerate(ranked):
                t[k, i, j] = ref[k, i, rank]
    return 0.5 * (t + t.transpose(1, 2))


def test_rank_matched_targets_matches_brute_force_loop():
    gen = torch.Generator().manual_seed(3)
    c, ref = _random_correlations(3, 7, gen), _sorted_refs(3, 7, gen)
    got = rank_matched_targets(c, ref)
    torch.testing.assert_close(got, _brute_force_targets(c, ref), rtol=0, atol=1e-15)
    assert torch.equal(got, got.transpose(1, 2))
    assert float(got.diagonal(dim1=1, dim2=2).abs().max()) == 0.0


def test_rank_matched_targets_ignores_diagonal_and_keeps_dtype():
    gen = torch.Generator().manual_seed(5)
    c, ref = _random_correlations(2, 5, gen).float(), _sorted_refs(2, 5, gen)
    c2 = c.clone()
    c2.diagonal(dim1=1, dim2=2).fill_(-7.0)      # the diagonal is no partner
    out = rank_matched_targets(c2, ref)
    assert out.dtype == torch.float32
    torch.testing.assert_close(out, rank_matched_targets(c, ref))


def test_update_moves_h_and_J_by_mu_times_error():
    gen = torch.Generator().manual_seed(7)
    topo = fully_connected(5)
    params = IsingParams.random(2, topo, gen, field_scale=0.3, coupling_scale=0.3)
    m = 0.4 * (2 * torch.rand(2, 5, generator=gen, dtype=torch.float64) - 1)
    c, ref = _random_correlations(2, 5, gen), _sorted_refs(2, 5, gen)
    new = critical_learning_update(params, m, c, ref, learning_rate=0.03)
    torch.testing.assert_close(new.h, params.h - 0.03 * m)
    off = ~torch.eye(5, dtype=torch.bool)
    expected = params.J + 0.03 * (rank_matched_targets(c, ref) - c) * off
    torch.testing.assert_close(new.J, expected)


def test_masks_respected_ranking_over_all_partners():
    gen = torch.Generator().manual_seed(11)
    topo = embodied(3)                           # N = 4 + 3 + 2 = 9
    n = topo.n_units
    params = IsingParams.zeros(2, topo)
    c, ref = _random_correlations(2, n, gen), _sorted_refs(2, n, gen)
    m = torch.full((2, n), 0.5, dtype=torch.float64)
    new = critical_learning_update(params, m, c, ref, learning_rate=0.1)
    forbidden = ~topo.coupling_mask
    assert float(new.J[:, forbidden].abs().max()) == 0.0
    assert float(new.h[:, ~topo.field_mask].abs().max()) == 0.0
    assert float(new.h[:, topo.field_mask].abs().min()) > 0.0
    # Allowed pairs get the target ranked over all N-1 partners, forbidden ones included.
    brute = _brute_force_targets(c, ref)
    allowed = topo.coupling_mask
    torch.testing.assert_close(new.J[:, allowed], 0.1 * (brute - c)[:, allowed])


def test_clip_holds():
    gen = torch.Generator().manual_seed(13)
    topo = fully_connected(5)
    params = IsingParams.random(2, topo, gen, field_scale=1.9, coupling_scale=1.9)
    c, ref = -_random_correlations(2, 5, gen).abs(), torch.ones(2, 5, 4, dtype=torch.float64)
    m = -torch.ones(2, 5, dtype=torch.float64)
    new = critical_learning_update(params, m, c, ref, m_target=torch.ones(5),
                                   learning_rate=1.0, clip=2.0)
    assert float(new.h.abs().max()) <= 2.0 and float(new.J.abs().max()) <= 2.0
    assert float(new.J.max()) == 2.0             # the clip was actually needed


def test_fit_error_known_values_and_mask():
    n = 5
    c = torch.full((2, n, n), 0.3, dtype=torch.float64)
    ref = torch.full((2, n, n - 1), 0.5, dtype=torch.float64)
    torch.testing.assert_close(fit_error(c, ref), torch.full((2,), 0.2, dtype=torch.float64))
    ref[:, 0] = 0.3                              # unit 0 now fits exactly
    mask = torch.zeros(n, dtype=torch.bool)
    mask[0] = True
    assert float(fit_error(c, ref, mask).abs().max()) < 1e-15
    torch.testing.assert_close(fit_error(c, ref), torch.full((2,), 0.16, dtype=torch.float64))
    assert sorted_partner_correlations(c).shape == (2, n, n - 1)


@pytest.mark.parametrize("n", [5, 7])
def test_exact_learning_reaches_attainable_references(n):
    # Equal references c0 for every pair are met exactly by a uniform ferromagnet, so the
    # noise-free rule must converge to the fixed point (error -> 0, here < 1e-8).
    ref = torch.full((2, n, n - 1), 0.5, dtype=torch.float64)
    learner = CriticalLearner(IsingParams.zeros(2, fully_connected(n)), ref, exact=True,
                              learning_rate=0.1)
    errors = learner.run(200)
    assert float(errors[0].min()) == pytest.approx(0.5)
    assert float(errors[-1].max()) < 1e-8
    ex = exact_statistics(learner.params)
    assert float(ex.means.abs().max()) < 1e-8


@pytest.mark.parametrize("n", [5, 7])
def test_exact_learning_converges_for_narrow_band(n):
    # References drawn from [0.45, 0.55]: different units want slightly different profiles
    # and the symmetrised targets cannot all be met, so the fixed point keeps a residual
    # (measured 0.006-0.014 for these seeds). 0.02 is a fifth of the band and 1/25 of the
    # starting error 0.5: a rule that does not converge fails it.
    gen = torch.Generator().manual_seed(n)
    ref = _sorted_refs(3, n, gen, 0.45, 0.55)
    learner = CriticalLearner(IsingParams.zeros(3, fully_connected(n)), ref, exact=True,
                              learning_rate=0.1)
    errors = learner.run(300)
    assert float(errors[0].min()) > 0.44
    assert float(errors[-1].max()) < 0.02
    # Converged: the last steps change nothing any more.
    assert float((errors[-1] - errors[-20]).abs().max()) < 1e-4


def test_mc_learning_reduces_fit_error():
    # 200 sweeps per step give correlations to about +-0.1 (autocorrelated samples), much
    # less than the starting error 0.5; 12 steps at mu = 0.1 move J by ~0.5 toward the
    # references, so the error must at least halve (observed: 0.5 -> 0.05).
    gen = torch.Generator().manual_seed(17)
    ref = ReferenceCorrelations.from_array(0.45 + 0.1 * torch.rand(1000, generator=gen,
                                                                   dtype=torch.float64))
    refs = ref.sample_sorted(3, 5, gen)
    learner = CriticalLearner(IsingParams.zeros(3, fully_connected(5)), refs,
                              sweeps_per_step=200, learning_rate=0.1, generator=gen,
                              backend="torch")
    errors = learner.run(12)
    assert errors.shape == (12, 3)
    assert float(errors[-2:].mean()) < 0.5 * float(errors[:2].mean())
    assert learner.step_count == 12


def test_learn_critical_loops_over_sizes_float32():
    ref = ReferenceCorrelations.from_array(torch.linspace(0.4, 0.6, 50))
    out = learn_critical([3, 5], 2, 3, lambda n, g: ref.sample_sorted(2, n, g),
                         sweeps_per_unit=10, dtype=torch.float32, seed=2, backend="torch")
    assert sorted(out) == [3, 5]
    params, refs, errors = out[5]
    assert params.dtype == torch.float32 and params.h.shape == (2, 5)
    assert refs.shape == (2, 5, 4) and errors.shape == (3, 2)
    again = learn_critical([5], 2, 3, lambda n, g: ref.sample_sorted(2, n, g),
                           sweeps_per_unit=10, dtype=torch.float32, seed=2, backend="torch")
    assert torch.equal(again[5][0].J, params.J)  # a size's result does not depend on others


def test_bad_input_raises_clear_errors():
    topo = fully_connected(5)
    params = IsingParams.zeros(2, topo)
    c = torch.eye(5, dtype=torch.float64).expand(2, 5, 5).clone()
    m = torch.zeros(2, 5, dtype=torch.float64)
    good = torch.full((2, 5, 4), 0.5, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"\[-1, 1\]"):
        critical_learning_update(params, m, c, good * 3)
    with pytest.raises(ValueError, match="N-1"):
        critical_learning_update(params, m, c, good[:, :, :3])
    with pytest.raises(ValueError, match="NaN"):
        critical_learning_update(params, m, c, good * float("nan"))
    with pytest.raises(ValueError, match="learning_rate"):
        critical_learning_update(params, m, c, good, learning_rate=0.0)
    with pytest.raises(ValueError, match="learning_rate"):
        CriticalLearner(params, good, learning_rate=-1.0)
    with pytest.raises(ValueError, match="means"):
        critical_learning_update(params, m[:, :3], c, good)
    with pytest.raises(ValueError, match="sizes"):
        learn_critical([1, 4], 2, 1, lambda n, g: good)
    with pytest.raises(ValueError, match="exceeds"):
        CriticalLearner(IsingParams.zeros(1, fully_connected(21)),
                        torch.zeros(1, 21, 20, dtype=torch.float64), exact=True)
