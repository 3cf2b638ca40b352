"""Spline derivatives of beta-sweep curves against analytic curves."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.analysis.splines import (
    DEFAULT_SMOOTHING,
    heat_capacity_from_entropy,
    spline_fit,
    susceptibility,
)

K = 101  # the paper's sweep: 101 log-spaced betas in [0.1, 10]
BETAS = np.logspace(-1, 1, K)
X = np.log(BETAS)
SIGMA = 1e-3  # noise sd added to the curves
INNER = (BETAS >= 0.2) & (BETAS <= 5)  # away from the ends, where splines lose accuracy
# Tolerance: differencing the raw samples turns noise sigma into derivative noise of sd
# sqrt(2) sigma / dx ~ 0.031 (dx = log(100)/100); a smoothing fit with residuals at the noise
# level (s = K sigma^2, since s bounds the sum of squared residuals) must beat that everywhere
# inside. It does by ~2x (chi) to ~3-9x (C) over seeds; an interpolating spline (s = 0),
# whose errors are ~0.05-0.07 here, does not.
TOL = np.sqrt(2) * SIGMA / (X[1] - X[0])
S_NOISE = K * SIGMA ** 2


def noisy(curve: np.ndarray, seed: int) -> np.ndarray:
    return curve + SIGMA * np.random.default_rng(seed).standard_normal(curve.shape)


def test_heat_capacity_of_tanh_entropy():
    # H = tanh(log beta): C = -dH/dlog(beta) = -sech^2(log beta)
    entropy = noisy(np.tanh(X), seed=0)
    exact = -1 / np.cosh(X) ** 2
    c = heat_capacity_from_entropy(BETAS, entropy, smoothing=S_NOISE)
    assert c.shape == (K,)
    assert np.abs(c - exact)[INNER].max() < TOL
    interpolated = heat_capacity_from_entropy(BETAS, entropy, smoothing=None)
    assert np.abs(interpolated - exact)[INNER].max() > TOL  # smoothing is what makes it work


def test_susceptibility_of_sharper_step():
    # <y> = tanh(2 (log beta - 0.3)) / 2: chi = sech^2(2 (log beta - 0.3)), peak 1 at beta=e^0.3
    shift = X - 0.3
    y = noisy(0.5 * np.tanh(2 * shift), seed=1)
    chi = susceptibility(BETAS, y, smoothing=S_NOISE)
    assert np.abs(chi - 1 / np.cosh(2 * shift) ** 2)[INNER].max() < TOL
    # on a finer grid too (``at``), including the peak
    fine = np.exp(np.linspace(np.log(0.2), np.log(5), 333))
    chi_fine = susceptibility(BETAS, y, smoothing=S_NOISE, at=fine)
    assert chi_fine.shape == (333,)
    assert np.abs(chi_fine - 1 / np.cosh(2 * (np.log(fine) - 0.3)) ** 2).max() < TOL


def test_batched_rows_match_single_fits_and_accept_torch():
    rng = np.random.default_rng(2)
    y = np.tanh(X * rng.uniform(0.5, 2, (2, 3, 1))) + SIGMA * rng.standard_normal((2, 3, K))
    batched = heat_capacity_from_entropy(torch.from_numpy(BETAS), torch.from_numpy(y), S_NOISE)
    assert batched.shape == (2, 3, K) and batched.dtype == np.float64
    for i in range(2):
        for j in range(3):
            single = heat_capacity_from_entropy(BETAS, y[i, j], S_NOISE)
            assert np.array_equal(batched[i, j], single)


def test_smoothing_bounds_the_squared_residuals():
    y = noisy(np.tanh(X), seed=3)
    residual = {}
    for s in (1e-5, S_NOISE, 1e-2, DEFAULT_SMOOTHING):
        fit = spline_fit(BETAS, y, smoothing=s)
        residual[s] = float(((fit.evaluate() - y) ** 2).sum())
        assert residual[s] <= s * (1 + 1e-3)  # splrep's definition of s
    assert residual[1e-5] < residual[S_NOISE] < residual[1e-2] < residual[DEFAULT_SMOOTHING]
    # with weights 1/sigma and s = None, scipy uses s = K - sqrt(2K): residuals ~ noise level
    fit = spline_fit(BETAS, y, smoothing=None, weights=np.full(K, 1 / SIGMA))
    chi2 = float((((fit.evaluate() - y) / SIGMA) ** 2).sum())
    assert chi2 <= (K - np.sqrt(2 * K)) * (1 + 1e-3)
    assert np.abs(fit.evaluate(derivative=1) - 1 / np.cosh(X) ** 2)[INNER].max() < TOL


def test_bad_input_is_refused():
    y = np.tanh(X)
    with pytest.raises(ValueError, match="strictly increasing"):
        spline_fit(BETAS[::-1], y)
    with pytest.raises(ValueError, match="> 0"):
        spline_fit(BETAS - 1, y)
    with pytest.raises(ValueError, match="shape \\(\\.\\.\\., 101\\)"):
        spline_fit(BETAS, y[:-1])
    with pytest.raises(ValueError, match="at least 4"):
        spline_fit(BETAS[:3], y[:3])
    with pytest.raises(ValueError, match="smoothing"):
        spline_fit(BETAS, y, smoothing=-1.0)
    with pytest.raises(ValueError, match="NaN"):
        spline_fit(BETAS, np.full(K, np.nan))
    with pytest.raises(ValueError, match="weights"):
        spline_fit(BETAS, y, weights=np.zeros(K))
    with pytest.raises(ValueError, match="derivative"):
        spline_fit(BETAS, y).evaluate(derivative=4)
