"""Rank-frequency curves and the Zipf slope on counts drawn from known laws."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.analysis.zipf import plot_zipf, rank_frequency, zipf_deviation

N_STATES, N_SAMPLES = 997, 10 ** 6


def power_law_counts(exponent: float, seed: int) -> np.ndarray:
    p = np.arange(1, N_STATES + 1, dtype=np.float64) ** -exponent
    counts = np.random.default_rng(seed).multinomial(N_SAMPLES, p / p.sum())
    return np.random.default_rng(seed + 1).permutation(counts)  # order must not matter


def test_rank_frequency_sorted_and_normalised():
    counts = torch.tensor([3, 0, 7, 1, 0, 7, 2])
    ranks, p = rank_frequency(counts)
    assert np.array_equal(ranks, [1, 2, 3, 4, 5])
    assert np.allclose(p, np.array([7, 7, 3, 2, 1]) / 20)
    assert np.all(np.diff(p) <= 0) and p.sum() == pytest.approx(1.0, abs=1e-15)
    ranks, p = rank_frequency(power_law_counts(1.0, seed=0))
    assert np.all(np.diff(p) <= 0) and p.sum() == pytest.approx(1.0, abs=1e-12)
    assert ranks[-1] == N_STATES  # with ~130 expected counts at the last rank, all are seen


def test_zipf_slope_of_exact_one_over_rank():
    """Counts ~ Multinomial(10^6, p_r proportional to 1/r), 997 states.

    The least rank still has ~135 expected counts, so every rank passes min_count. With
    independent noise sd 0.434 / sqrt(n_r) in log10 P(r), the fitted slope has sd ~0.0014; rank
    ordering by the observed counts steepens the tail a little (-0.001 to -0.005 over seeds). A
    tolerance of 0.02 covers both with room, while a 1/r^2 or 1/sqrt(r) law is ~0.5-1 off.
    """
    summary = zipf_deviation(power_law_counts(1.0, seed=0))
    assert summary.n_ranks == N_STATES
    assert summary.slope == pytest.approx(-1.0, abs=0.02)
    # the largest gap from the 1/rank line through P(1): P(1) has ~134,000 counts (0.3% sd),
    # the last ranks ~134 counts (8.6% sd, 0.037 decades); the max over ~1000 ranks of such
    # noise is < 4 sd = 0.15 decades (observed 0.05-0.09 over seeds), so 0.2 holds
    assert summary.max_deviation < 0.2
    for exponent in (0.5, 2.0):
        other = zipf_deviation(power_law_counts(exponent, seed=1))
        assert abs(other.slope + 1.0) > 0.4
        assert other.max_deviation > 0.5


def test_zipf_rank_limits_and_errors():
    counts = power_law_counts(1.0, seed=2)
    assert zipf_deviation(counts, max_rank=50).n_ranks == 50
    # only ranks seen >= min_count times: rank r has ~ 10^6 / (7.48 r) counts
    assert zipf_deviation(counts, min_count=10 ** 4).n_ranks < 20
    with pytest.raises(ValueError, match="at least 2 ranks"):
        zipf_deviation([5, 3], min_count=10)
    with pytest.raises(ValueError, match="max_rank"):
        zipf_deviation(counts, max_rank=0)
    with pytest.raises(ValueError, match="1-D"):
        rank_frequency(np.ones((2, 3)))
    with pytest.raises(ValueError, match="non-negative"):
        rank_frequency([1, -2])
    with pytest.raises(ValueError, match="no positive"):
        rank_frequency([0, 0])


def test_plot_zipf_draws_curves_and_reference(tmp_path):
    a, b = power_law_counts(1.0, seed=3), power_law_counts(1.2, seed=4)
    ax = plot_zipf([a, torch.from_numpy(b)], labels=["Zipf", "steeper"])
    lines = ax.get_lines()
    assert len(lines) == 3  # two curves and the 1/rank line
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    ref_x, ref_y = lines[2].get_xdata(), lines[2].get_ydata()
    assert np.allclose(ref_x * ref_y, ref_y[0] * ref_x[0])  # P proportional to 1/rank
    ax.figure.savefig(tmp_path / "zipf.png")
    assert (tmp_path / "zipf.png").stat().st_size > 0
    with pytest.raises(ValueError, match="labels"):
        plot_zipf([a], labels=["x", "y"])
    with pytest.raises(TypeError, match="list"):
        plot_zipf(a)
