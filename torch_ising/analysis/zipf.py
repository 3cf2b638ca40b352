"""Zipf's law check: rank-ordered state probabilities against 1/rank (paper Fig. 6).

At beta = 1 the paper counts every full network state over a long run and plots the probability
of the r-th most frequent state against r on log-log axes, next to P proportional to 1/rank.
Counts come from [`torch_ising.sampler.histograms.state_counts`][] (one chain's row; zero padding is
dropped). Everything here is numpy on the CPU (torch tensors are accepted as input).
"""

from __future__ import annotations

import numbers
from typing import NamedTuple
from collections.abc import Sequence

import numpy as np

__all__ = ["rank_frequency", "ZipfSummary", "zipf_deviation", "plot_zipf", "DEFAULT_MIN_COUNT"]

# A rank seen n times has a relative sd of about 1/sqrt(n) in its probability; n >= 10 keeps it
# below ~0.14 in log10, and excludes the flat tail of states seen once or twice, which would
# dominate an unweighted log-log fit (there are many more ranks in the tail).
DEFAULT_MIN_COUNT = 10


def _as_counts(counts: object) -> np.ndarray:
    if hasattr(counts, "detach"):
        counts = counts.detach().cpu().numpy()
    try:
        c = np.asarray(counts, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise TypeError(f"counts must be a 1-D array or tensor, got {type(counts).__name__}") \
            from err
    if c.ndim != 1:
        raise ValueError(f"counts must be 1-D (K,), one chain's histogram, got shape {c.shape}")
    if not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError("counts must be finite and non-negative")
    if not np.any(c > 0):
        raise ValueError("counts has no positive entry")
    return c


def rank_frequency(counts: object) -> tuple[np.ndarray, np.ndarray]:
    """Ranks and rank-ordered probabilities of one histogram.

    Args:
        counts: (K,) non-negative counts (zeros, e.g. padding, are dropped).

    Returns:
        ranks (K_pos,) int64 = 1, 2, ..., and probabilities (K_pos,) float64, decreasing and
        summing to 1, where K_pos is the number of positive counts.
    """
    c = _as_counts(counts)
    c = np.sort(c[c > 0])[::-1]
    return np.arange(1, c.size + 1, dtype=np.int64), c / c.sum()


class ZipfSummary(NamedTuple):
    """How far a rank-frequency curve is from Zipf's law over ranks 1..n_ranks.

    Attributes:
        slope: least-squares slope of log10 P(r) against log10 r (Zipf: -1).
        intercept: its intercept, log10 of the fitted P(1).
        max_deviation: max_r |log10 P(r) - log10(P(1) / r)|, decades from the 1/rank line
            through the observed P(1).
        n_ranks: number of ranks used.
    """

    slope: float
    intercept: float
    max_deviation: float
    n_ranks: int


def zipf_deviation(counts: object, max_rank: int | None = None,
                   min_count: int = DEFAULT_MIN_COUNT) -> ZipfSummary:
    """Fit log10 P(r) = intercept + slope log10 r over the well-sampled ranks.

    Args:
        counts: (K,) non-negative counts of one histogram.
        max_rank: use ranks 1..max_rank at most (None: no limit).
        min_count: use only ranks whose count is >= min_count (default 10, see the source).

    Returns:
        [`ZipfSummary`][]. The fit is unweighted in log10 r, so higher ranks, being more
        numerous, weigh more.
    """
    for name, value in (("max_rank", max_rank), ("min_count", min_count)):
        if value is not None and (isinstance(value, bool)
                                  or not isinstance(value, numbers.Integral) or value < 1):
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    c = _as_counts(counts)
    ranks, p = rank_frequency(c)
    n = int(np.sum(np.sort(c[c > 0])[::-1] >= min_count))
    if max_rank is not None:
        n = min(n, int(max_rank))
    if n < 2:
        raise ValueError(f"need at least 2 ranks with count >= min_count={min_count} to fit a "
                         f"slope, got {n}")
    x, y = np.log10(ranks[:n].astype(np.float64)), np.log10(p[:n])
    slope, intercept = np.polyfit(x, y, 1)
    deviation = np.abs(y - (y[0] - x)).max()
    return ZipfSummary(float(slope), float(intercept), float(deviation), n)


def plot_zipf(counts_list: Sequence[object], labels: Sequence[str] | None = None, ax=None,
              reference: bool = True):
    """Rank-frequency curves on log-log axes with the 1/rank reference line, as paper Fig. 6.

    Args:
        counts_list: histograms, each (K_i,) counts.
        labels: optional legend label per histogram.
        ax: matplotlib Axes to draw on; None makes a new Agg-backed figure (no pyplot, so no
            display is needed and the global backend is left alone).
        reference: draw P(1) / rank (dash-dotted), P(1) the geometric mean over the curves.

    Returns:
        The Axes.
    """
    if isinstance(counts_list, np.ndarray) or hasattr(counts_list, "detach") \
            or not isinstance(counts_list, Sequence) or len(counts_list) == 0:
        raise TypeError("counts_list must be a non-empty list of 1-D count arrays")
    if labels is not None and len(labels) != len(counts_list):
        raise ValueError(f"labels has {len(labels)} entries for {len(counts_list)} histograms")
    curves = [rank_frequency(c) for c in counts_list]
    if ax is None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        fig = Figure()
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    for i, (r, p) in enumerate(curves):
        ax.loglog(r, p, label=None if labels is None else labels[i])
    if reference:
        p1 = float(np.exp(np.mean([np.log(p[0]) for _, p in curves])))
        r_max = max(int(r[-1]) for r, _ in curves)
        r = np.unique(np.geomspace(1, max(r_max, 2), 200).round())
        ax.loglog(r, p1 / r, "k-.", label="1 / rank")
    ax.set_xlabel("rank")
    ax.set_ylabel("P(s)")
    if labels is not None or reference:
        ax.legend()
    return ax
