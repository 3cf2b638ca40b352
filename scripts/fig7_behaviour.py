"""Paper Fig. 7: one agent's behaviour at beta = 0.75, 1 and 1.2.

Usage:  python scripts/fig7_behaviour.py --agents runs/agents --out figures/
Mountain Car: the (x, v) phase plane; Acrobot: the path of the tip (envs.plotting). Trajectories
come from torch_ising.agents.rollout (``--sweeps`` sweeps from a random start, the same seed at every
beta). ``--agents DIR`` holds ours as ``DIR/<env>/nhNN-agentK.npz``; the authors' agent is
added when ``--reference-data PATH`` is given or ../shared/reference-data exists.

Whether one run of 5000 sweeps reaches the top is partly chance. ``--goal-runs K`` also prints,
for every agent of the size, the fraction of K independent runs that reach the body's goal
at each beta (analysis.agent_runs.goal_rate).
"""

from __future__ import annotations

import numpy as np

from torch_ising.analysis.agent_runs import goal_rate, trajectories
from torch_ising.commands.figure_args import agent_sources, figure_parser, selected_envs
from torch_ising.analysis.figures import fig_behaviour, save_figure

BETAS = (0.75, 1.0, 1.2)


def main() -> None:
    parser = figure_parser(__doc__)
    parser.add_argument("--hidden", type=int, default=64, help="N_h of the agent (paper: 64)")
    parser.add_argument("--agent", type=int, default=0, help="which agent of that size")
    parser.add_argument("--sweeps", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--goal-runs", type=int, default=0, metavar="K",
                        help="also print each agent's goal rate over K runs (0: skip)")
    args = parser.parse_args()
    if args.goal_runs < 0:
        parser.error(f"--goal-runs must be >= 0, got {args.goal_runs}")
    for source in agent_sources(args):
        data = {env: trajectories(source.load(env, args.hidden), BETAS, args.sweeps, args.agent,
                                  args.seed)
                for env in selected_envs(args) if source.has(env, args.hidden)}
        if not data:
            print(f"{source.who}: no N_h={args.hidden} agents under {source.root}")
            continue
        print("wrote", *save_figure(fig_behaviour(data, source.title), args.out,
                                    source.stem("fig7_behaviour")))
        if args.goal_runs:
            for env in data:
                print_goal_rates(source.load(env, args.hidden), f"{source.who}, {env}",
                                 args.sweeps, args.goal_runs, args.seed)


def print_goal_rates(agents, title: str, sweeps: int, runs: int, seed: int) -> None:
    """A table: the fraction of ``runs`` runs in which each agent reaches the goal, per beta."""
    rate = goal_rate(agents, BETAS, sweeps, runs=runs, seed=seed, progress=True)
    print(f"\n{title}, N_h = {agents.n_hidden}: fraction of {runs} runs of {sweeps} sweeps "
          f"reaching the goal")
    print("| agent | " + " | ".join(f"beta = {b:g}" for b in BETAS) + " |")
    print("|---|" + "---|" * len(BETAS))
    for name, row in zip(agents.names, rate):
        print(f"| {name} | " + " | ".join(f"{x:.2f}" for x in row) + " |")
    print("| mean | " + " | ".join(f"{x:.3f}" for x in np.mean(rate, axis=0)) + " |")


if __name__ == "__main__":
    main()
