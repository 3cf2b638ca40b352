"""Learned couplings and correlations of isolated networks (paper Fig. 2B, Fig. S2-like).

Network files are those of ``torch-ising learn-networks`` (``J`` upper-triangular, ``correlations``
(N, N) raw from the last learning step) or the authors' (``h``, ``J`` only).
"""

from __future__ import annotations

import os
from pathlib import Path

from collections.abc import Mapping

import numpy as np

from torch_ising._utils.io import load_npz
from scipy.cluster.hierarchy import leaves_list, linkage
from scipy.spatial.distance import pdist

__all__ = ["symmetric_couplings", "cluster_order", "plot_coupling_matrix",
           "learned_correlations", "plot_learned_against_reference", "network_files"]


def symmetric_couplings(path: str | os.PathLike) -> np.ndarray:
    """J + J^T (N, N) from a network file storing J upper-triangular."""
    J = load_npz(path, required=("J",), real=("J",))["J"]
    if J.ndim != 2 or J.shape[0] != J.shape[1]:
        raise ValueError(f"{path}: J must be (N, N), got {J.shape}")
    return np.triu(J, 1) + np.triu(J, 1).T


def cluster_order(J: np.ndarray, method: str = "average") -> np.ndarray:
    """Unit order (N,) from hierarchical clustering of the rows of the coupling matrix.

    Units with similar coupling profiles end up adjacent (scipy ``linkage`` with optimal
    leaf ordering, Euclidean distance between rows), as for paper Fig. 2B.
    """

    J = np.asarray(J, dtype=np.float64)
    if J.shape[0] < 3:
        return np.arange(J.shape[0])
    return leaves_list(linkage(pdist(J), method=method, optimal_ordering=True))


def plot_coupling_matrix(ax, J: np.ndarray, order: np.ndarray | None = None,
                         cmap: str = "RdBu_r"):
    """The coupling matrix (N, N) reordered by ``order`` (default: clustering), colour centred
    at 0 with symmetric limits; returns the image (for a colour bar)."""
    order = cluster_order(J) if order is None else np.asarray(order)
    M = np.asarray(J)[np.ix_(order, order)]
    vmax = float(np.abs(M).max()) or 1.0
    im = ax.imshow(M, cmap=cmap, vmin=-vmax, vmax=vmax, interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def learned_correlations(files: list[str | os.PathLike], connected: bool = False) -> np.ndarray:
    """All pair correlations (i < j) of learned networks, pooled: (sum_k N_k (N_k - 1) / 2,).

    Uses each file's ``correlations`` (raw) and ``means`` from the last learning step. The
    default is the raw <s_i s_j>, which is what the rule matches to P(c). ``connected``
    subtracts m_i m_j; beware that one step's window (1000 N sweeps, or fewer at reduced
    scale) is short next to the time a large ordered network takes to flip its overall
    sign, so the measured m_i can be far from the equilibrium 0 and the connected values
    then drop well below P(c) although the raw ones fit.
    """
    values = []
    for f in files:
        data = load_npz(f, required=("correlations", "means"), real=("correlations", "means"))
        c, m = data["correlations"], data["means"]
        if connected:
            c = c - np.outer(m, m)
        i, j = np.triu_indices(c.shape[0], k=1)
        values.append(c[i, j])
    if not values:
        raise ValueError("no network files given")
    return np.concatenate(values)


def plot_learned_against_reference(ax, learned: np.ndarray | Mapping[str, np.ndarray],
                                   reference: np.ndarray, bins: int = 60,
                                   label: str = "learned") -> None:
    """Densities of learned correlations (outlines) over the reference P(c) (grey), on common
    bins spanning all values. ``learned``: (M,) values (labelled ``label``), or a mapping
    label -> (M,) values to overlay several sets; empty sets are skipped."""
    sets = dict(learned) if isinstance(learned, Mapping) else {label: learned}
    ref = np.asarray(reference, dtype=np.float64)
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in sets.items()}
    lo = min([ref.min()] + [a.min() for a in arrays.values() if a.size])
    hi = max([ref.max()] + [a.max() for a in arrays.values() if a.size])
    edges = np.linspace(lo, hi, bins + 1)
    ax.hist(ref, bins=edges, density=True, color="0.6", alpha=0.6, label="P(c) lattice")
    for (name, a), colour in zip(arrays.items(), ("tab:blue", "tab:red", "tab:green",
                                                   "tab:purple"), strict=False):
        if a.size:
            ax.hist(a, bins=edges, density=True, histtype="step", linewidth=1.4,
                    color=colour, label=name)
    ax.set_xlabel(r"correlation $c_{ij} = \langle s_i s_j \rangle$")
    ax.set_ylabel("density")
    ax.legend(frameon=False, fontsize=7)


def network_files(folder: str | os.PathLike, n_units: int) -> list[Path]:
    """``folder/nNN-net*.npz`` for one size, sorted by network index."""
    files = Path(folder).glob(f"n{n_units:02d}-net*.npz")
    return sorted(files, key=lambda p: int(p.stem.split("net")[-1]))
