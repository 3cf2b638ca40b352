"""Peaks read from the spline between grid points, against a known heat capacity."""

import numpy as np
import pytest
from scipy.optimize import brentq

from torch_ising.analysis.beta_sweep import log_betas
from torch_ising.analysis.curve_peaks import curve_peak_summary, fine_betas, heat_capacity_curves


def _two_level(betas):
    """One spin in a unit field: H(beta) = log(2 cosh beta) - beta tanh beta (nats) and
    C(beta) = beta^2 / cosh^2 beta, which peaks where beta tanh beta = 1."""
    return np.log(2 * np.cosh(betas)) - betas * np.tanh(betas)


BETA_STAR = brentq(lambda b: b * np.tanh(b) - 1.0, 0.5, 2.0)  # 1.19968...


def test_peak_between_grid_points_matches_the_exact_heat_capacity():
    betas = log_betas(41, 0.1, 10.0)  # grid spacing x1.12: the nearest point is 1.26 or 1.12
    h = np.tile(_two_level(betas), (5, 1))
    fine, c = heat_capacity_curves(betas, h, smoothing=None)
    s = curve_peak_summary(fine, c)
    # an interpolating cubic spline of a smooth curve on this grid: error well below 1%
    assert s["beta_peak"] == pytest.approx(BETA_STAR, rel=5e-3)
    assert s["peak"] == pytest.approx(BETA_STAR ** 2 / np.cosh(BETA_STAR) ** 2, rel=5e-3)
    assert s["interior"]
    # identical agents: the bootstrap interval collapses onto the estimate
    assert s["beta_peak_ci"][0] == s["beta_peak_ci"][1] == s["beta_peak"]
    grid_peak = betas[np.argmin(np.abs(betas - BETA_STAR))]
    assert abs(s["beta_peak"] - BETA_STAR) < abs(grid_peak - BETA_STAR)


def test_noisy_agents_give_an_interval_that_covers_the_true_peak():
    betas = log_betas(41, 0.1, 10.0)
    rng = np.random.default_rng(3)
    # each agent's peak shifted by a factor exp(N(0, 0.05)): the population peak is BETA_STAR
    shifts = np.exp(rng.normal(0, 0.05, size=12))
    h = np.stack([_two_level(betas / f) for f in shifts])
    fine, c = heat_capacity_curves(betas, h)
    s = curve_peak_summary(fine, c)
    lo, hi = s["beta_peak_ci"]
    assert lo < hi
    # 12 agents with 5% spread: the mean curve's peak lies within a few % of BETA_STAR
    assert lo < BETA_STAR * 1.05 and hi > BETA_STAR * 0.95


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="columns"):
        curve_peak_summary(np.linspace(1, 2, 5), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="betas"):
        fine_betas(np.array([1.0]))
    with pytest.raises(ValueError, match="smoothing"):
        heat_capacity_curves(log_betas(11, 0.1, 10.0), np.zeros((2, 11)), smoothing="paper")
