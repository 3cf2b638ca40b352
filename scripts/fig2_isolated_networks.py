"""Paper Fig. 2 (isolated networks) from a heat-capacity file and a folder of learned networks.

    python scripts/fig2_isolated_networks.py --heat-capacity hc.npz --networks runs/isolated \
        [--compare hc_authors.npz] [--size 64] [--network 0] [--reference P(c) file] --out fig2.png

Panels: (A) C/N against beta for each N: mean over networks, min-max band, log beta axis
(``--compare``: a second set of curves, dashed, e.g. the authors' networks); (B) the coupling
matrix of one N = ``--size`` network ordered by hierarchical clustering, diverging colours
centred at 0; (C) the learned pair correlations of all networks of that size against the
reference distribution P(c) (Fig. S2-like).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torch_ising.analysis.couplings import (
    learned_correlations,
    network_files,
    plot_learned_against_reference,
    plot_coupling_matrix,
    symmetric_couplings,
)
from torch_ising.analysis.heat_capacity import load_heat_capacity, plot_heat_capacity  # noqa: E402
from torch_ising.lattice.reference import ReferenceCorrelations  # noqa: E402


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--heat-capacity", type=Path, required=True, help="heat-capacity .npz")
    p.add_argument("--compare", type=Path, default=None, help="second heat-capacity .npz")
    p.add_argument("--compare-label", default="authors")
    p.add_argument("--networks", type=Path, required=True, help="learn-networks output folder")
    p.add_argument("--size", type=int, default=64, help="N of the network shown in B and C")
    p.add_argument("--network", type=int, default=0, help="which network of that size in B")
    p.add_argument("--reference", type=Path, default=None, help="P(c) file (default: shipped)")
    p.add_argument("--ymax", type=float, default=None, help="upper limit of C/N in panel A")
    p.add_argument("--out", type=Path, default=Path("fig2_isolated_networks.png"))
    return p.parse_args()


def main() -> None:
    args = parse_args()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))

    # (A) heat capacity per unit against beta
    hc = load_heat_capacity(args.heat_capacity)
    plot_heat_capacity(axes[0], hc.betas, hc.heat_capacity, hc.sizes)
    if args.compare is not None:
        other = load_heat_capacity(args.compare)
        plot_heat_capacity(axes[0], other.betas, other.heat_capacity, other.sizes,
                           label=f"N = {{n}} ({args.compare_label})", band=False,
                           linestyle="--")
    if args.ymax is not None:
        axes[0].set_ylim(0, args.ymax)
    axes[0].legend(frameon=False, fontsize=7, ncol=2)
    axes[0].set_title("A  heat capacity")

    # (B) coupling matrix of one network, clustered
    files = network_files(args.networks, args.size)
    if not files:
        raise SystemExit(f"no n{args.size:02d}-net*.npz files in {args.networks}")
    J = symmetric_couplings(files[min(args.network, len(files) - 1)])
    im = plot_coupling_matrix(axes[1], J)
    fig.colorbar(im, ax=axes[1], fraction=0.046, label=r"$J_{ij}$")
    axes[1].set_title(f"B  couplings, N = {args.size} (clustered)")

    # (C) learned correlations against P(c)
    ref = (ReferenceCorrelations.default() if args.reference is None
           else ReferenceCorrelations.from_file(args.reference))
    plot_learned_against_reference(axes[2], learned_correlations(files), ref.values,
                                  label=f"learned, N = {args.size} ({len(files)} networks)")
    axes[2].set_title("C  correlations after learning")

    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=130)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
