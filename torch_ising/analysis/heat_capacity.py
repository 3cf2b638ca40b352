"""Heat capacity curves of isolated networks (paper Fig. 2A): summaries and the plot.

Input is the file written by ``torch-ising heat-capacity``: ``betas`` (K,), ``heat_capacity``
(M, K) = C/N, ``names`` (M,), ``sizes`` (M,).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from torch_ising.analysis.intervals import mean_interval
from torch_ising._utils.io import load_npz, settings_of

__all__ = ["HeatCapacityCurves", "load_heat_capacity", "peak_table", "format_peak_table",
           "plot_heat_capacity"]


@dataclass(frozen=True)
class HeatCapacityCurves:
    """betas (K,), heat_capacity (M, K) = C/N, names (M,), sizes (M,), settings."""

    betas: np.ndarray
    heat_capacity: np.ndarray
    names: np.ndarray
    sizes: np.ndarray
    settings: dict


def load_heat_capacity(path: str | os.PathLike) -> HeatCapacityCurves:
    """Read a ``torch-ising heat-capacity`` output file."""
    data = load_npz(path, required=("betas", "heat_capacity", "names", "sizes"),
                    real=("betas", "heat_capacity", "sizes"))
    hc = data["heat_capacity"]
    if hc.ndim != 2 or hc.shape != (data["sizes"].size, data["betas"].size):
        raise ValueError(f"{path}: heat_capacity must be (M, K) = "
                         f"({data['sizes'].size}, {data['betas'].size}), got {hc.shape}")
    return HeatCapacityCurves(data["betas"], hc, data["names"], data["sizes"], settings_of(data))


def peak_table(betas: np.ndarray, heat_capacity: np.ndarray,
               sizes: np.ndarray) -> list[dict[str, float]]:
    """Per size N: the peak of the mean curve and the spread of the per-network peaks.

    Returns rows (sorted by N) with ``n``, ``networks``, ``beta_peak`` (argmax of the mean
    C/N over networks), ``peak`` (its value), ``peak_min`` / ``peak_max`` (min and max over
    networks of each network's own maximum of C/N), ``beta_peak_min`` / ``beta_peak_max``
    (range of the per-network argmax), and ``beta_peak_median`` / ``peak_median`` for the
    median curve, which one badly mixed chain (a late jump between energy basins at large
    beta inflates Var E) cannot move.
    """
    rows = []
    for n in sorted(set(np.asarray(sizes).tolist())):
        curves = heat_capacity[np.asarray(sizes) == n]
        mean = curves.mean(0)
        own = curves.max(1)
        own_beta = betas[curves.argmax(1)]
        median = np.median(curves, axis=0)
        rows.append({"n": int(n), "networks": int(curves.shape[0]),
                     "beta_peak": float(betas[mean.argmax()]), "peak": float(mean.max()),
                     "peak_min": float(own.min()), "peak_max": float(own.max()),
                     "beta_peak_min": float(own_beta.min()),
                     "beta_peak_max": float(own_beta.max()),
                     "beta_peak_median": float(betas[median.argmax()]),
                     "peak_median": float(median.max())})
    return rows


def format_peak_table(rows: list[dict[str, float]], title: str = "") -> str:
    """The rows of [`peak_table`][] as a fixed-width text table."""
    lines = [title] if title else []
    lines.append(f"{'N':>4} {'nets':>4} {'beta*':>7} {'C/N*':>7} {'peak min':>9} {'peak max':>9}"
                 f" {'beta* range':>15} {'beta*med':>8} {'C/N*med':>7}")
    for r in rows:
        lines.append(f"{r['n']:>4} {r['networks']:>4} {r['beta_peak']:>7.3f} {r['peak']:>7.3f} "
                     f"{r['peak_min']:>9.3f} {r['peak_max']:>9.3f} "
                     f"{r['beta_peak_min']:>7.3f}-{r['beta_peak_max']:<7.3f} "
                     f"{r['beta_peak_median']:>8.3f} {r['peak_median']:>7.3f}")
    return "\n".join(lines)


def plot_heat_capacity(ax, betas: np.ndarray, heat_capacity: np.ndarray, sizes: np.ndarray,
                       label: str = "N = {n}", cmap: str = "viridis", band: bool = True,
                       linestyle: str = "-") -> None:
    """C/N against beta (log axis): mean over networks per size, min-max band (as Fig. 2A)
    and, inside it, the 95% bootstrap interval of the mean (``intervals.mean_interval``)."""
    import matplotlib.pyplot as plt


    sizes = np.asarray(sizes)
    unique = sorted(set(sizes.tolist()))
    # Colour by log2 N over the paper's range 4..64, so two calls (ours, theirs) agree.
    colour_of = plt.get_cmap(cmap)
    for n in unique:
        color = colour_of(0.85 * float(np.clip((np.log2(n) - 2) / 4, 0, 1)))
        curves = heat_capacity[sizes == n]
        ax.plot(betas, curves.mean(0), color=color, linestyle=linestyle,
                label=label.format(n=n))
        if band:
            ax.fill_between(betas, curves.min(0), curves.max(0), color=color, alpha=0.12,
                            linewidth=0)
            ci = mean_interval(curves)
            if ci is not None:
                ax.fill_between(betas, ci[0], ci[1], color=color, alpha=0.35, linewidth=0)
    ax.set_xscale("log")
    ax.axvline(1.0, color="0.5", linewidth=0.8, linestyle=":")
    ax.set_xlabel(r"$\beta$")
    ax.set_ylabel(r"$C(\beta) / N$")
