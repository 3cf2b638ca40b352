"""Paper Fig. 6: rank-ordered probability of full network states at beta = 1, against 1/rank.

Usage:  python scripts/fig6_zipf.py --agents runs/agents --out figures/ --sweeps 1000000
Each agent runs at beta = 1 for ``--sweeps`` sweeps (paper: 10^8), network and environment
reset every ``--reset-every`` (5*10^4), counting every full network state. ``--agents DIR``
holds ours as ``DIR/<env>/nhNN-agentK.npz``; the authors' agents are added when
``--reference-data PATH`` is given or ../shared/reference-data exists.
"""

from __future__ import annotations

from torch_ising.analysis.agent_runs import zipf_counts
from torch_ising.commands.figure_args import agent_sources, figure_parser, selected_envs
from torch_ising.analysis.figures import fig_zipf, save_figure
from torch_ising.analysis.zipf import zipf_deviation


def main() -> None:
    parser = figure_parser(__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16], help="N_h")
    parser.add_argument("--sweeps", type=int, default=10 ** 6)
    parser.add_argument("--reset-every", type=int, default=5 * 10 ** 4)
    args = parser.parse_args()
    for source in agent_sources(args):
        data = {}
        for env in selected_envs(args):
            for nh in args.sizes:
                if not source.has(env, nh):
                    continue
                counts = zipf_counts(source.load(env, nh), args.sweeps, args.reset_every,
                                     progress=True)
                data.setdefault(env, {})[nh] = counts
                slopes = [zipf_deviation(c).slope for c in counts]
                print(f"{source.who} {env} N_h={nh}: Zipf slope "
                      f"{sum(slopes) / len(slopes):.3f} (min {min(slopes):.3f}, "
                      f"max {max(slopes):.3f})")
        if not data:
            print(f"{source.who}: no agents found under {source.root}")
            continue
        print("wrote", *save_figure(fig_zipf(data, source.title), args.out,
                                    source.stem("fig6_zipf")))


if __name__ == "__main__":
    main()
