"""The distribution of reference correlations P(c) (paper Fig. 1): histogram and plot."""

from __future__ import annotations

from typing import Any
from collections.abc import Mapping

import numpy as np

__all__ = ["correlation_histogram", "plot_correlation_distribution"]


def _as_values(values: Any, name: str = "values") -> np.ndarray:
    if hasattr(values, "values") and not isinstance(values, np.ndarray):
        values = values.values  # a ReferenceCorrelations
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1 or arr.size < 2:
        raise ValueError(f"{name} must be a 1-D array of >= 2 correlations, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def correlation_histogram(values: Any, bins: int | np.ndarray = 100,
                          range: tuple[float, float] | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Density histogram of correlations: (density (B,), edges (B + 1,)); integrates to 1.

    ``values`` (M,) array, tensor or ``ReferenceCorrelations``; ``bins`` a count or edges.
    """
    arr = _as_values(values)
    if isinstance(bins, (int, np.integer)) and bins < 1:
        raise ValueError(f"bins must be >= 1, got {bins}")
    density, edges = np.histogram(arr, bins=bins, range=range, density=True)
    return density, edges


def plot_correlation_distribution(values: Any, ax: Any = None,
                                  others: Mapping[str, Any] | None = None,
                                  bins: int = 120, label: str = "this work",
                                  nearest_neighbour: float | None = None) -> Any:
    """Draw P(c) as in paper Fig. 1: density histogram, with optional overlays.

    ``others`` maps labels to further (M,) value sets drawn as outlines on the same bins.
    ``nearest_neighbour`` (e.g. the exact bond correlation) marks the nearest-neighbour
    cluster at the top of the range; without it the top 2 L^2 / M share is annotated.
    Returns the matplotlib Axes.
    """
    import matplotlib.pyplot as plt

    arr = _as_values(values)
    others = {k: _as_values(v, name=f"others[{k!r}]") for k, v in (others or {}).items()}
    lo = min([arr.min()] + [v.min() for v in others.values()])
    hi = max([arr.max()] + [v.max() for v in others.values()])
    pad = 0.01 * (hi - lo)
    edges = np.linspace(lo - pad, hi + pad, bins + 1)
    if ax is None:
        _, ax = plt.subplots(figsize=(5.0, 3.4))
    density, _ = correlation_histogram(arr, bins=edges)
    ax.stairs(density, edges, fill=True, color="0.55", alpha=0.8, label=label)
    colours = ("tab:red", "tab:blue", "tab:green")   # at most three others are drawn
    for (name, other), colour in zip(others.items(), colours, strict=False):
        d, _ = correlation_histogram(other, bins=edges)
        ax.stairs(d, edges, color=colour, linewidth=1.0, label=name)
    # Nearest neighbours: the 2 L^2 bonds of an L x L lattice among M = L^2 (L^2 - 1) / 2 pairs
    # form the isolated cluster at the top of the range.
    n_sites = (1.0 + np.sqrt(1.0 + 8.0 * arr.size)) / 2.0
    n_bonds = int(round(2 * n_sites))
    top = np.sort(arr)[-n_bonds:] if n_bonds < arr.size else arr
    nn = float(top.mean()) if nearest_neighbour is None else float(nearest_neighbour)
    ymax = ax.get_ylim()[1]
    ax.annotate(f"nearest neighbours\n({n_bonds} pairs, c ≈ {nn:.3f})",
                xy=(nn, 0.04 * ymax), xytext=(nn - 0.09 * (hi - lo) * 3, 0.45 * ymax),
                ha="center", fontsize=8, arrowprops={"arrowstyle": "->", "lw": 0.8})
    ax.set_xlabel(r"$c_{ij}$")
    ax.set_ylabel(r"$P(c_{ij})$")
    ax.legend(frameon=False, fontsize=8)
    return ax
