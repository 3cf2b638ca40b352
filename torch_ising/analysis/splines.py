"""Derivatives of beta-sweep curves by smoothing cubic B-splines (paper Methods, Figs. 4-5, 8).

The heat capacity of a group of units is C(beta) = -beta dH/dbeta = -dH/dlog(beta), and the
behavioural susceptibility is chi_y(beta) = beta d<y>/dbeta = d<y>/dlog(beta). The betas of a
sweep are log-spaced, so the curve is fitted against log(beta) (evenly spaced abscissae) with
``scipy.interpolate.splrep`` and differentiated analytically with ``splev``.

Smoothing: ``smoothing`` is splrep's ``s``, an upper bound on sum_k (w_k (y_k - g(x_k)))^2, the
weighted squared residuals of the fit g. The default 1.0 is the paper's choice ("a smoothing
coefficient of 1", applied to the per-unit entropy over 101 betas). Because s bounds a *sum*, its
effect scales with the number of points K and the noise variance sigma^2: without weights, a
fit that leaves residuals at the noise level needs s of about K sigma^2. s = 1 over 101 points
allows an rms residual of about 0.1, which is heavy smoothing for a per-unit entropy between 0
and log 2: sharp peaks of C come out lower and wider. Pass the noise level through ``weights``
(w = 1 / standard error) to make s dimensionless; then s near K (scipy's recommended range is
K +- sqrt(2K)) leaves residuals at the noise level. ``smoothing=None`` means scipy's default:
s = K - sqrt(2K) when weights are given, and s = 0 (an interpolating spline, no smoothing) when
they are not. Every function here takes and returns numpy float64 arrays (torch tensors are
accepted as input).
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import splev, splrep

__all__ = ["SplineFit", "spline_fit", "heat_capacity_from_entropy", "susceptibility",
           "DEFAULT_SMOOTHING"]

DEFAULT_SMOOTHING = 1.0  # the paper's splrep s (Methods, "Curve interpolation")


def _as_array(name: str, x: object) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a real array or tensor, got {type(x).__name__}") from err
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _check_betas(name: str, betas: object) -> np.ndarray:
    b = _as_array(name, betas)
    if b.ndim != 1:
        raise ValueError(f"{name} must be 1-D (K,), got shape {b.shape}")
    if np.any(b <= 0):
        raise ValueError(f"{name} must be > 0 (the fit is against log beta), got min {b.min()}")
    return b


@dataclass(frozen=True)
class SplineFit:
    """Cubic smoothing splines of M curves against log(beta).

    Attributes:
        tcks: one splrep (knots, coefficients, degree) tuple per curve, M of them.
        batch_shape: leading shape of the fitted y (``()`` for a single curve).
        betas: (K,) the fitted betas.
    """

    tcks: tuple
    batch_shape: tuple
    betas: np.ndarray

    def evaluate(self, betas: object | None = None, derivative: int = 0) -> np.ndarray:
        """The fitted curves (derivative 0) or their ``derivative``-th derivative in log(beta).

        Args:
            betas: (K',) positive betas to evaluate at; None means the fitted betas.
            derivative: 0, 1 or 2; derivative 1 is dy/dlog(beta) = beta dy/dbeta.

        Returns:
            (*batch_shape, K') float64.
        """
        at = self.betas if betas is None else _check_betas("betas", betas)
        if derivative not in (0, 1, 2):
            raise ValueError(f"derivative must be 0, 1 or 2, got {derivative!r}")
        x = np.log(at)
        rows = [splev(x, tck, der=derivative) for tck in self.tcks]
        return np.asarray(rows, dtype=np.float64).reshape(*self.batch_shape, x.size)


def spline_fit(betas: object, y: object, smoothing: float | None = DEFAULT_SMOOTHING, *,
               weights: object | None = None) -> SplineFit:
    """Fit smoothing cubic B-splines to y against log(beta), one per curve.

    Args:
        betas: (K,) positive, strictly increasing, K >= 4.
        y: (..., K) curves sampled at ``betas`` (e.g. (agents, K) entropies per unit).
        smoothing: splrep's s >= 0 (see the module docstring), or None for scipy's default.
        weights: optional (K,) or (..., K) positive weights, 1 / standard error of y.

    Returns:
        [`SplineFit`][].
    """
    b = _check_betas("betas", betas)
    k = b.size
    if k < 4:
        raise ValueError(f"a cubic spline needs at least 4 betas, got {k}")
    if np.any(np.diff(b) <= 0):
        raise ValueError("betas must be strictly increasing")
    values = _as_array("y", y)
    if values.ndim < 1 or values.shape[-1] != k:
        raise ValueError(f"y must have shape (..., {k}) to match betas, got {values.shape}")
    if smoothing is not None:
        if isinstance(smoothing, bool) or not isinstance(smoothing, numbers.Real):
            raise TypeError(f"smoothing must be a float or None, got {type(smoothing).__name__}")
        if not np.isfinite(smoothing) or smoothing < 0:
            raise ValueError(f"smoothing must be finite and >= 0, got {smoothing}")
    batch_shape = values.shape[:-1]
    rows = values.reshape(-1, k)
    if weights is None:
        w_rows = [None] * rows.shape[0]
    else:
        w = _as_array("weights", weights)
        if w.shape != (k,) and w.shape != values.shape:
            raise ValueError(f"weights must have shape ({k},) or {values.shape}, got {w.shape}")
        if np.any(w <= 0):
            raise ValueError("weights must be > 0")
        w_rows = list(np.broadcast_to(w, values.shape).reshape(-1, k))
    x = np.log(b)
    tcks = tuple(splrep(x, row, w=wr, k=3, s=smoothing)
                 for row, wr in zip(rows, w_rows, strict=True))
    return SplineFit(tcks, tuple(batch_shape), b)


def heat_capacity_from_entropy(betas: object, entropy: object,
                               smoothing: float | None = DEFAULT_SMOOTHING, *,
                               weights: object | None = None,
                               at: object | None = None) -> np.ndarray:
    """C(beta) = -beta dH/dbeta = -dH/dlog(beta) from a spline fit of the entropy.

    Args:
        betas: (K,) positive, strictly increasing.
        entropy: (..., K) entropies (per unit, as the paper fits them) at ``betas``.
        smoothing: splrep's s, default 1.0 as the paper; None for scipy's default.
        weights: optional (K,) or (..., K), 1 / standard error of the entropy.
        at: optional (K',) betas to evaluate C at (default: ``betas``).

    Returns:
        (..., K') float64 heat capacity (per unit if the entropy was).
    """
    return -spline_fit(betas, entropy, smoothing, weights=weights).evaluate(at, derivative=1)


def susceptibility(betas: object, y: object, smoothing: float | None = DEFAULT_SMOOTHING, *,
                   weights: object | None = None, at: object | None = None) -> np.ndarray:
    """chi_y(beta) = beta d<y>/dbeta = d<y>/dlog(beta) from a spline fit of the mean <y>.

    Args:
        betas: (K,) positive, strictly increasing.
        y: (..., K) means (e.g. mean height <y>) at ``betas``.
        smoothing: splrep's s, default 1.0 as the paper; None for scipy's default.
        weights: optional (K,) or (..., K), 1 / standard error of y.
        at: optional (K',) betas to evaluate chi at (default: ``betas``).

    Returns:
        (..., K') float64 susceptibility.
    """
    return spline_fit(betas, y, smoothing, weights=weights).evaluate(at, derivative=1)
