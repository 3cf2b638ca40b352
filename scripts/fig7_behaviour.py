"""Paper Fig. 7: one agent's behaviour at beta = 0.75, 1 and 1.2.

Usage:  python scripts/fig7_behaviour.py --agents runs/agents --out figures/
Mountain Car: the (x, v) phase plane; Acrobot: the path of the tip (envs.plotting). Trajectories
come from torch_ising.rollout (``--sweeps`` sweeps from a random start, the same seed at every
beta). ``--agents DIR`` holds ours as ``DIR/<env>/nhNN-agentK.npz``; the authors' agent is
added when ``--reference-data PATH`` is given or ../shared/reference-data exists.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.beta_sweep import load_agents, trajectories
from analysis.figures import fig_behaviour, save_figure
from torch_ising.authors import reference_data_dir

ENVS = ("mountain-car", "acrobot")
BETAS = (0.75, 1.0, 1.2)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=Path, default=Path("runs/agents"), help="our agents' root")
    p.add_argument("--reference-data", type=Path, default=None, help="the authors' data folder")
    p.add_argument("--hidden", type=int, default=64, help="N_h of the agent (paper: 64)")
    p.add_argument("--agent", type=int, default=0, help="which agent of that size")
    p.add_argument("--sweeps", type=int, default=5000)
    p.add_argument("--seed", type=int, default=0)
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
            if not any(folder.glob(f"nh{args.hidden:02d}-agent*.npz")):
                continue
            agents = load_agents(root if authors else folder, env, args.hidden, authors)
            data[env] = trajectories(agents, BETAS, args.sweeps, args.agent, args.seed)
        if not data:
            print(f"{who}: no N_h={args.hidden} agents under {root}")
            continue
        title = " (ours)" if who == "ours" else " (authors')"
        stem = "fig7_behaviour" + ("" if who == "ours" else "_authors")
        print("wrote", *save_figure(fig_behaviour(data, title), args.out, stem))


if __name__ == "__main__":
    main()
