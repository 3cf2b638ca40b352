"""Paper Fig. 1: the distribution P(c) of the 79,800 correlations of the critical 20 x 20 lattice.

Usage:  python scripts/fig1_correlations.py --out figures/
Draws the shipped default distribution (torch_ising/data/lattice_L20_critical.npz) or --values
FILE, overlaying the authors' two runs when their data folder is present.
"""

from __future__ import annotations

import argparse

from torch_ising.analysis.figures import fig_lattice_correlations, save_figure
from torch_ising.authors.networks import authors_lattice_runs
from torch_ising.lattice.exact import nearest_neighbour_correlation_exact
from torch_ising.lattice.reference import ReferenceCorrelations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="figures", help="output folder")
    parser.add_argument("--values", default=None, help=".npz/.npy of correlations (default: shipped)")
    parser.add_argument("--bins", type=int, default=120)
    args = parser.parse_args()

    ref = ReferenceCorrelations.default() if args.values is None else \
        ReferenceCorrelations.from_file(args.values)
    others = {f"authors, {tag}": values for tag, values in authors_lattice_runs().items()}
    size = int(ref.settings.get("size", 20))
    exact = nearest_neighbour_correlation_exact(size, float(ref.settings.get("beta", 1.0)))
    fig = fig_lattice_correlations(
        ref.values, others, label=f"torch-ising ({int(ref.settings.get('sweeps', 0)):,} sweeps)",
        nearest_neighbour=exact, bins=args.bins,
        title=f"{size}x{size} periodic lattice at $\\beta_c$")
    png, pdf = save_figure(fig, args.out, "fig1_correlations")
    print(f"wrote {png} and {pdf}")


if __name__ == "__main__":
    main()
