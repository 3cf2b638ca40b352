"""Paper Fig. 1: the distribution P(c) of the 79,800 correlations of the critical 20 x 20 lattice.

Usage:  python scripts/fig1_correlations.py --out figures/
Draws the shipped default distribution (torch_ising/data/lattice_L20_critical.npz) or --values
FILE, overlaying the authors' two runs when their data folder is present.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis.correlations import plot_correlation_distribution  # noqa: E402
from torch_ising.lattice import nearest_neighbour_correlation_exact  # noqa: E402
from torch_ising.reference import ReferenceCorrelations  # noqa: E402


def authors_folder() -> Path:
    env = os.environ.get("TORCH_ISING_REFERENCE_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "reference-data"
    return root / "lattice-correlations"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="figures", help="output folder")
    parser.add_argument("--values", default=None, help=".npz/.npy of correlations (default: shipped)")
    parser.add_argument("--bins", type=int, default=120)
    args = parser.parse_args()

    ref = ReferenceCorrelations.default() if args.values is None else \
        ReferenceCorrelations.from_file(args.values)
    others = {}
    for tag in ("a", "b"):
        path = authors_folder() / f"run-{tag}.npy"
        if path.is_file():
            others[f"authors, run {tag}"] = np.load(path, allow_pickle=False)
    size = int(ref.settings.get("size", 20))
    exact = nearest_neighbour_correlation_exact(size, float(ref.settings.get("beta", 1.0)))

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    plot_correlation_distribution(ref, ax=ax, others=others, bins=args.bins,
                                  label=f"torch-ising ({int(ref.settings.get('sweeps', 0)):,} sweeps)",
                                  nearest_neighbour=exact)
    ax.set_title(f"{size}x{size} periodic lattice at $\\beta_c$", fontsize=10)
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for ext in ("png", "pdf"):
        fig.savefig(out / f"fig1_correlations.{ext}", dpi=150)
    print(f"wrote {out / 'fig1_correlations.png'} and .pdf")


if __name__ == "__main__":
    main()
