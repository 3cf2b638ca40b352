"""The NSB estimator: its closed-form moments, the well-sampled and undersampled regimes."""

import math

import pytest
import torch

from torch_ising.analysis.entropy import miller_madow_entropy, plugin_entropy
from torch_ising.analysis.nsb import _moments, coincidences, nsb_entropy, nsb_trusted


def _counts(probs: torch.Tensor, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    draws = torch.multinomial(probs, n, replacement=True, generator=g)
    _, c = torch.unique(draws, return_counts=True)
    return c[None].to(torch.float64)


def test_moments_given_the_concentration_match_dirichlet_draws():
    # The posterior given a is Dirichlet(n + a): draw it and compare mean and variance of the
    # entropy. 2e5 draws: the sd of the sampled mean is ~0.3/sqrt(2e5) ~ 7e-4, so 4e-3 is > 5 sd.
    counts = torch.tensor([7.0, 3.0, 1.0, 1.0, 0.0, 0.0], dtype=torch.float64)
    a, states = 0.3, counts.numel()
    values, mult = torch.unique(counts[counts > 0], return_counts=True)
    m1, m2 = _moments(torch.tensor([math.log(a * states)], dtype=torch.float64), values,
                      mult.to(torch.float64), float(counts.sum()), 1.0 / states)
    torch.manual_seed(0)
    p = torch.distributions.Dirichlet(counts + a).sample((200_000,))
    s = -(torch.xlogy(p, p)).sum(1)
    assert float(m1) == pytest.approx(float(s.mean()), abs=4e-3)
    assert float(m2 - m1 ** 2) == pytest.approx(float(s.var()), rel=0.03)


def test_well_sampled_agrees_with_exact_plugin_and_miller_madow():
    # 64 states, 10^5 samples (T >> A): all three estimators are within a few of NSB's sd of
    # the exact entropy (tolerance 4 sd: a fixed seed, and NSB's sd ~ 2.4e-3 here).
    g = torch.Generator().manual_seed(1)
    p = torch.rand(64, generator=g, dtype=torch.float64) ** 3
    p = p / p.sum()
    exact = float(-(p * p.log()).sum())
    c = _counts(p, 100_000, seed=2)
    est = nsb_entropy(c, 64)
    sd = float(est.std[0])
    assert 0 < sd < 0.01
    assert float(est.entropy[0]) == pytest.approx(exact, abs=4 * sd)
    assert float(est.entropy[0]) == pytest.approx(float(plugin_entropy(c)[0]), abs=4 * sd)
    assert float(est.entropy[0]) == pytest.approx(float(miller_madow_entropy(c)[0]), abs=4 * sd)
    assert bool(nsb_trusted(c)[0])


def test_undersampled_uniform_is_far_better_than_plugin():
    # 2^20 equally likely states, 10^4 samples (~50 coincidences): plug-in is ~4.7 nats low;
    # NSB is within 0.25 nats (its known slight low bias here is ~0.1) and within 3 sd.
    a_states, n = 2 ** 20, 10_000
    g = torch.Generator().manual_seed(3)
    _, c = torch.unique(torch.randint(0, a_states, (n,), generator=g), return_counts=True)
    c = c[None].to(torch.float64)
    exact = 20 * math.log(2)
    est = nsb_entropy(c, a_states)
    nsb_error = abs(float(est.entropy[0]) - exact)
    plugin_error = abs(float(plugin_entropy(c)[0]) - exact)
    assert plugin_error > 4.0
    assert nsb_error < 0.25 and nsb_error < 3 * float(est.std[0])
    assert nsb_error < plugin_error / 10
    assert bool(nsb_trusted(c)[0])


def test_padding_is_unobserved_and_rows_are_independent():
    c = torch.tensor([[5.0, 3.0, 1.0, 0.0, 0.0], [2.0, 2.0, 2.0, 2.0, 1.0]])
    both = nsb_entropy(c, 2 ** 10)
    alone = nsb_entropy(c[:1, :3], 2 ** 10)
    assert float(both.entropy[0]) == pytest.approx(float(alone.entropy[0]), rel=1e-12)
    assert coincidences(c).tolist() == [6.0, 4.0]


def test_stable_at_two_to_the_thirty_states():
    c = torch.tensor([[5.0, 3.0, 1.0, 1.0, 1.0, 0.0]])
    est = nsb_entropy(c, 2 ** 30)
    assert bool(torch.isfinite(est.entropy).all()) and bool(torch.isfinite(est.std).all())
    assert 0 < float(est.entropy[0]) < 30 * math.log(2) and float(est.std[0]) > 0
    # 6 coincidences only: flagged as prior-driven
    assert not bool(nsb_trusted(c)[0])


def test_no_coincidences_is_not_trusted():
    c = torch.ones(1, 50, dtype=torch.float64)
    assert not bool(nsb_trusted(c)[0])
    est = nsb_entropy(c, 2 ** 16)
    assert float(est.std[0]) > 0.3  # the prior's width, not a measurement


@pytest.mark.parametrize("bad, match", [(torch.tensor([1.0, 2.0]), "B, K"),
                                        (torch.tensor([[1.5, 2.0]]), "integers"),
                                        (torch.tensor([[0.0, 0.0]]), "at least one"),
                                        (torch.tensor([[-1.0, 2.0]]), "non-negative")])
def test_bad_counts_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        nsb_entropy(bad, 16)


def test_bad_alphabet_is_refused():
    with pytest.raises(ValueError, match="n_states"):
        nsb_entropy(torch.ones(1, 4), 1)
    with pytest.raises(ValueError, match="n_states"):
        nsb_entropy(torch.ones(1, 4), 3)
    with pytest.raises(ValueError, match="n_states"):
        nsb_entropy(torch.ones(1, 4), float("nan"))
    with pytest.raises(ValueError, match="min_coincidences"):
        nsb_trusted(torch.ones(1, 4), 0)


def test_ndd_oracle():
    ndd = pytest.importorskip("ndd")
    c = _counts(torch.full((2 ** 12,), 1.0 / 2 ** 12, dtype=torch.float64), 3000, seed=4)
    ours = nsb_entropy(c, 2 ** 12)
    theirs, err = ndd.entropy(c[0].long().tolist(), k=2 ** 12, return_std=True)
    assert float(ours.entropy[0]) == pytest.approx(theirs, abs=0.02)
    assert float(ours.std[0]) == pytest.approx(err, rel=0.2)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu():
    c = torch.tensor([[5.0, 3.0, 1.0, 1.0, 0.0], [9.0, 1.0, 1.0, 1.0, 1.0]])
    cpu, gpu = nsb_entropy(c, 64), nsb_entropy(c.cuda(), 64)
    assert gpu.entropy.device.type == "cuda"
    torch.testing.assert_close(gpu.entropy.cpu(), cpu.entropy, rtol=1e-9, atol=1e-12)


def test_lgamma_ratio_is_accurate_on_both_branches():
    from torch_ising.analysis.nsb import _lgamma_ratio
    x = torch.tensor([0.3, 50.0, 2e4, 1e6, 1e9], dtype=torch.float64)
    for n in (0.0, 1.0, 37.0, 5000.0):
        want = torch.tensor([math.lgamma(v + n) - math.lgamma(v) for v in x.tolist()],
                            dtype=torch.float64)
        # math.lgamma's own round-off at x = 1e9 is ~ 2e10 * 1e-16: absolute 1e-5 there
        torch.testing.assert_close(_lgamma_ratio(x, n), want, rtol=1e-12, atol=1e-5)
    # far beyond where the direct difference cancels: lgamma(x + 1) - lgamma(x) = log x
    huge = torch.tensor([1e25], dtype=torch.float64)
    assert float(_lgamma_ratio(huge, 1.0)) == pytest.approx(math.log(1e25), rel=1e-14)


def test_huge_alphabets_give_the_same_answer_on_a_well_sampled_source():
    # 2e4 samples of a geometric source (entropy ~ 7.9 nats, thousands of coincidences): the
    # alphabet size barely matters, up to 2^200 (before the cancellation-free evidence, 2^64
    # returned log A with sd 0)
    torch.manual_seed(0)
    x = torch.distributions.Geometric(probs=torch.tensor(0.001)).sample((20_000,)).long()
    _, c = torch.unique(x, return_counts=True)
    c = c[None].to(torch.float64)
    ref = nsb_entropy(c, 2.0 ** 30)
    for bits in (64, 200, 1024, 2048):
        est = nsb_entropy(c, 2 ** bits)
        assert float(est.entropy[0]) == pytest.approx(float(ref.entropy[0]),
                                                      abs=2 * float(ref.std[0]))
        assert 0 < float(est.std[0]) < 0.05
    limit = nsb_entropy(c, math.inf)
    assert float(limit.entropy[0]) == pytest.approx(float(ref.entropy[0]),
                                                    abs=2 * float(ref.std[0]))
