"""torch_ising.analysis.figures: the bootstrap band of the agent mean and the curve bands."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from torch_ising.analysis.figures import mean_interval, new_figure, plot_band  # noqa: E402


def test_mean_interval_covers_the_mean_with_the_normal_width() -> None:
    """13 rows of N(mu_k, 1) at 7 columns: each interval holds the sample mean and is about
    2 x 1.96 / sqrt(13) = 1.09 wide (percentile bootstrap, 999 resamples: within 30%, since
    the bootstrap's width comes from the sample's own spread, here 0.7-1.3 of sigma)."""
    rng = np.random.default_rng(3)
    mu = np.linspace(-2.0, 4.0, 7)
    v = mu + rng.standard_normal((13, 7))
    low, high = mean_interval(v)
    m = v.mean(0)
    assert low.shape == (7,) and np.all(low < m) and np.all(m < high)
    width = (high - low) / (v.std(0, ddof=1) * 2 * 1.96 / np.sqrt(13))
    assert np.all((width > 0.7) & (width < 1.3)), width
    again = mean_interval(v)
    assert np.array_equal(again[0], low)  # seeded: the same band on every draw
    assert mean_interval(v[:2]) is None  # two agents: no meaningful resampling


def test_plot_band_draws_the_interval_inside_the_range() -> None:
    fig, axes = new_figure(1, 1)
    ax = axes[0, 0]
    betas = np.geomspace(0.1, 10, 5)
    rows = np.arange(15.0).reshape(3, 5)
    plot_band(ax, betas, rows, "C0", "three")
    plot_band(ax, betas, rows[:2], "C1", "two")
    bands = ax.collections
    assert len(bands) == 3  # range + interval for three rows, range only for two
    inner = bands[1].get_paths()[0].vertices[:, 1]
    assert inner.min() >= rows.min(0).min() and inner.max() <= rows.max(0).max()
    assert [line.get_label() for line in ax.lines] == ["three", "two"]
