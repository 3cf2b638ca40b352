"""Paper Fig. 7: one agent's behaviour at beta = 0.75, 1 and 1.2.

Usage:  python scripts/fig7_behaviour.py --agents runs/agents --out figures/
Mountain Car: the (x, v) phase plane; Acrobot: the path of the tip (envs.plotting). Trajectories
come from torch_ising.rollout (``--sweeps`` sweeps from a random start, the same seed at every
beta). ``--agents DIR`` holds ours as ``DIR/<env>/nhNN-agentK.npz``; the authors' agent is
added when ``--reference-data PATH`` is given or ../shared/reference-data exists.
"""

from __future__ import annotations

from torch_ising.analysis.agent_runs import trajectories
from torch_ising.analysis.figure_cli import ENVS, agent_sources, figure_parser
from torch_ising.analysis.figures import fig_behaviour, save_figure

BETAS = (0.75, 1.0, 1.2)


def main() -> None:
    parser = figure_parser(__doc__)
    parser.add_argument("--hidden", type=int, default=64, help="N_h of the agent (paper: 64)")
    parser.add_argument("--agent", type=int, default=0, help="which agent of that size")
    parser.add_argument("--sweeps", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for source in agent_sources(args):
        data = {env: trajectories(source.load(env, args.hidden), BETAS, args.sweeps, args.agent,
                                  args.seed)
                for env in ENVS if source.has(env, args.hidden)}
        if not data:
            print(f"{source.who}: no N_h={args.hidden} agents under {source.root}")
            continue
        print("wrote", *save_figure(fig_behaviour(data, source.title), args.out,
                                    source.stem("fig7_behaviour")))


if __name__ == "__main__":
    main()
