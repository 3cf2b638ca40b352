"""Paper Fig. 6: rank-ordered probability of full network states at beta = 1, against 1/rank.

Usage:  python scripts/fig6_zipf.py --agents runs/agents --out figures/ --sweeps 1000000
Each agent runs at beta = 1 for ``--sweeps`` sweeps (paper: 10^8), network and environment
reset every ``--reset-every`` (5*10^4), counting every full network state. ``--agents DIR``
holds ours as ``DIR/<env>/nhNN-agentK.npz``; the authors' agents are added when
``--reference-data PATH`` is given or ../shared/reference-data exists.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.beta_sweep import load_agents, zipf_counts
from analysis.figures import fig_zipf, save_figure
from analysis.zipf import zipf_deviation
from torch_ising.authors import reference_data_dir

ENVS = ("mountain-car", "acrobot")


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=Path, default=Path("runs/agents"), help="our agents' root")
    p.add_argument("--reference-data", type=Path, default=None, help="the authors' data folder")
    p.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16], help="N_h")
    p.add_argument("--sweeps", type=int, default=10 ** 6)
    p.add_argument("--reset-every", type=int, default=5 * 10 ** 4)
    p.add_argument("--out", type=Path, default=Path("figures"))
    return p.parse_args()


def main() -> None:
    args = parse_args()
    sources = [("ours", args.agents, False)]
    ref = args.reference_data or reference_data_dir()
    if ref is not None:
        sources.append(("authors", ref, True))
    for who, root, authors in sources:
        data = {}
        for env in ENVS:
            folder = root / env
            for nh in args.sizes:
                if not any(folder.glob(f"nh{nh:02d}-agent*.npz")):
                    continue
                agents = load_agents(root if authors else folder, env, nh, authors)
                counts = zipf_counts(agents, args.sweeps, args.reset_every, progress=True)
                data.setdefault(env, {})[nh] = counts
                slopes = [zipf_deviation(c).slope for c in counts]
                print(f"{who} {env} N_h={nh}: Zipf slope {sum(slopes) / len(slopes):.3f} "
                      f"(min {min(slopes):.3f}, max {max(slopes):.3f})")
        if not data:
            print(f"{who}: no agents found under {root}")
            continue
        title = " (ours)" if who == "ours" else " (authors' agents)"
        stem = "fig6_zipf" + ("" if who == "ours" else "_authors")
        print("wrote", *save_figure(fig_zipf(data, title), args.out, stem))


if __name__ == "__main__":
    main()
