"""Peaks of beta-sweep curves read from the fitted splines, between the grid points.

[`torch_ising.analysis.intervals.peak_summary`][] reads a peak on the sweep's own betas, so two
populations whose peaks are one grid point apart get intervals like ``[1, 1]`` and cannot be
compared. Here each agent's entropy is fitted by the smoothing spline of
[`torch_ising.analysis.splines`][] (``smoothing="auto"``: noise-scaled per curve, as the
sweeps' stages do), C(beta) = -dH/dlog(beta) is evaluated on a fine log grid
([`FINE_POINTS`][] points over the sweep's range), and the peak of the agent-mean curve is read
there. Its 95% interval is a percentile bootstrap over agents (resampled agents, mean curve,
its peak), with [`torch_ising.analysis.intervals.BOOTSTRAP_RESAMPLES`][] resamples and seed 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from torch_ising.analysis.beta_sweep import smoothed_derivative
from torch_ising.analysis.intervals import BOOTSTRAP_RESAMPLES
from torch_ising.analysis.splines import heat_capacity_from_entropy, susceptibility

__all__ = ["FINE_POINTS", "fine_betas", "heat_capacity_curves", "susceptibility_curves",
           "curve_peak_summary"]

#: points of the fine log grid the splines are evaluated on
FINE_POINTS = 2001


def fine_betas(betas: np.ndarray, points: int = FINE_POINTS) -> np.ndarray:
    """(points,) log-spaced betas over [betas.min(), betas.max()]."""
    b = np.asarray(betas, dtype=np.float64)
    if b.ndim != 1 or b.size < 2 or np.any(b <= 0):
        raise ValueError(f"betas must be a 1-D array of >= 2 positive values, got {b!r}")
    if isinstance(points, bool) or not isinstance(points, int) or points < 2:
        raise ValueError(f"points must be an int >= 2, got {points!r}")
    return np.exp(np.linspace(np.log(b.min()), np.log(b.max()), points))


def heat_capacity_curves(betas: np.ndarray, entropy_per_unit: np.ndarray,
                         smoothing: float | str | None = "auto", points: int = FINE_POINTS
                         ) -> tuple[np.ndarray, np.ndarray]:
    """C(beta) of every agent on the fine grid.

    Args:
        betas: (K,) strictly increasing sweep betas (K >= 4).
        entropy_per_unit: (A, K) entropies per unit at ``betas`` (nats).
        smoothing: splrep's s for every curve, None (interpolation) or "auto"
            ([`torch_ising.analysis.beta_sweep.noise_scaled_smoothing`][], per curve).
        points: points of the fine grid.
    Returns:
        (fine (F,), C (A, F)).
    """
    b = np.asarray(betas, dtype=np.float64)
    h = np.atleast_2d(np.asarray(entropy_per_unit, dtype=np.float64))
    if h.shape[-1] != b.size:
        raise ValueError(f"entropy_per_unit has {h.shape[-1]} columns for {b.size} betas")
    fine = fine_betas(b, points)
    c = smoothed_derivative(heat_capacity_from_entropy, b, h, smoothing, fine)
    return fine, np.atleast_2d(c)


def susceptibility_curves(betas: np.ndarray, height: np.ndarray,
                          smoothing: float | str | None = "auto", points: int = FINE_POINTS
                          ) -> tuple[np.ndarray, np.ndarray]:
    """chi_y(beta) = d<y>/dlog(beta) of every agent on the fine grid: as
    [`heat_capacity_curves`][], from the mean heights (A, K) instead of the entropies.

    Returns:
        (fine (F,), chi_y (A, F)).
    """
    b = np.asarray(betas, dtype=np.float64)
    y = np.atleast_2d(np.asarray(height, dtype=np.float64))
    if y.shape[-1] != b.size:
        raise ValueError(f"height has {y.shape[-1]} columns for {b.size} betas")
    fine = fine_betas(b, points)
    chi = smoothed_derivative(susceptibility, b, y, smoothing, fine)
    return fine, np.atleast_2d(chi)


def _peak_index(mean: np.ndarray, signed: bool) -> np.ndarray:
    return np.argmax(np.abs(mean) if signed else mean, axis=-1)


def curve_peak_summary(betas: np.ndarray, curves: np.ndarray, signed: bool = False,
                       seed: int = 0) -> dict[str, Any]:
    """Where the agent-mean of ``curves`` (A, F) on ``betas`` (F,) peaks, with intervals.

    Keys as [`torch_ising.analysis.intervals.peak_summary`][]: ``beta_peak``, ``peak``,
    ``interior`` (False at either end of the grid), ``min`` and ``beta_min`` of the mean
    curve, and 95% bootstrap intervals over agents ``beta_peak_ci``, ``peak_ci`` (None below
    3 agents). ``signed``: the extremum of |mean| (with its sign) instead of the maximum.
    """
    b = np.asarray(betas, dtype=np.float64)
    v = np.atleast_2d(np.asarray(curves, dtype=np.float64))
    if v.shape[-1] != b.size:
        raise ValueError(f"curves have {v.shape[-1]} columns for {b.size} betas")
    mean = v.mean(0)
    k = int(_peak_index(mean, signed))
    lo = int(np.argmin(mean))
    out: dict[str, Any] = {"beta_peak": float(b[k]), "peak": float(mean[k]),
                           "interior": bool(0 < k < b.size - 1), "min": float(mean[lo]),
                           "beta_min": float(b[lo]), "beta_peak_ci": None, "peak_ci": None}
    a = v.shape[0]
    if a >= 3:
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, a, size=(BOOTSTRAP_RESAMPLES, a))
        where, height = [], []
        for chunk in np.array_split(idx, max(1, BOOTSTRAP_RESAMPLES // 100)):
            m = v[chunk].mean(1)                      # (R', F) resampled mean curves
            kk = _peak_index(m, signed)
            where.append(b[kk])
            height.append(m[np.arange(m.shape[0]), kk])
        w, hgt = np.concatenate(where), np.concatenate(height)
        out["beta_peak_ci"] = [float(np.percentile(w, 2.5)), float(np.percentile(w, 97.5))]
        out["peak_ci"] = [float(np.percentile(hgt, 2.5)), float(np.percentile(hgt, 97.5))]
    return out
