"""Numbers with intervals: percentile-bootstrap intervals, curve peaks, and their formatting.

What the report, the figures and the finite-size fits share: [`bootstrap_interval`][] (any
statistic of the rows of a sample), [`mean_interval`][] (the mean of each column, one
vectorised call), [`peak_summary`][] (where a curve peaks and how high) and the short number
formats of tables ([`fmt`][], [`fmt_ci`][]). Every interval is a 95% percentile bootstrap
with [`BOOTSTRAP_RESAMPLES`][] resamples and a fixed seed, so reports are reproducible.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import warnings
from scipy import stats

__all__ = ["BOOTSTRAP_RESAMPLES", "bootstrap_interval", "mean_interval", "peak_summary", "fmt",
           "fmt_ci"]


def fmt_ci(ci: Any, digits: int = 3) -> str:
    """" [low, high]" of a 95% interval, or "" when there is none."""
    if not ci:
        return ""
    return f" [{fmt(ci[0], digits)}, {fmt(ci[1], digits)}]"


def fmt(x: Any, digits: int = 3) -> str:
    """A number as short text ('-' for None/NaN)."""
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return ", ".join(fmt(v, digits) for v in x)
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


BOOTSTRAP_RESAMPLES = 999  # 95% percentile intervals; seed 0, so reports are reproducible


def bootstrap_interval(samples: np.ndarray, statistic, *, seed: int = 0
                       ) -> list[float] | None:
    """95% percentile-bootstrap interval of ``statistic(rows)`` over resampled rows of
    ``samples`` (agents or networks), by ``scipy.stats.bootstrap``; None with fewer than 3
    rows (no meaningful resampling)."""


    samples = np.asarray(samples, dtype=np.float64)
    if samples.shape[0] < 3:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate resamples (every row alike) warn
        res = stats.bootstrap((np.arange(samples.shape[0]),),
                              lambda idx: statistic(samples[idx.astype(int)]),
                              vectorized=False, n_resamples=BOOTSTRAP_RESAMPLES,
                              confidence_level=0.95, method="percentile",
                              rng=np.random.default_rng(seed))
    low, high = res.confidence_interval
    return [float(low), float(high)]


def peak_summary(betas: np.ndarray, values: np.ndarray, signed: bool = False
                 ) -> dict[str, Any]:
    """Where the agent-mean curve (A, K) -> (K,) peaks: ``beta_peak``, ``peak`` (its value).

    ``signed``: the extremum of |mean| (with its sign), for curves such as chi_y that may
    swing either way at a transition; else the maximum. Also: ``interior`` (False when the
    extremum is the first or last beta of the grid: no peak inside it), ``min`` and
    ``beta_min`` of the mean curve (a negative heat capacity shows there), and 95% bootstrap
    intervals over agents ``beta_peak_ci``, ``peak_ci`` (None below 3 agents).
    """
    betas = np.asarray(betas, dtype=np.float64)
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))

    def where(rows: np.ndarray) -> int:
        v = rows.mean(0)
        return int(np.argmax(np.abs(v) if signed else v))

    v = values.mean(0)
    k = where(values)
    lo = int(np.argmin(v))
    return {"beta_peak": float(betas[k]), "peak": float(v[k]),
            "interior": bool(0 < k < betas.size - 1),
            "min": float(v[lo]), "beta_min": float(betas[lo]),
            "beta_peak_ci": bootstrap_interval(values, lambda r: betas[where(r)]),
            "peak_ci": bootstrap_interval(values, lambda r: r.mean(0)[where(r)])}


def mean_interval(values: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray] | None:
    """95% percentile-bootstrap interval (low (K,), high (K,)) of the mean over the rows of
    ``values`` (A, K) at every column, by one vectorised ``scipy.stats.bootstrap`` call
    (the report's resamples and seed); None with fewer than 3 rows."""


    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if v.shape[0] < 3:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # columns where every row is alike warn
        res = stats.bootstrap((v,), np.mean, axis=0, vectorized=True,
                              n_resamples=BOOTSTRAP_RESAMPLES, confidence_level=0.95,
                              method="percentile", rng=np.random.default_rng(seed))
    low, high = res.confidence_interval
    return np.asarray(low), np.asarray(high)
