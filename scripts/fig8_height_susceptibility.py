"""Paper Fig. 8: mean height <y> and susceptibility chi_y = beta d<y>/dbeta against beta.

Usage:  python scripts/fig8_height_susceptibility.py --agents runs/agents --out figures/
``--agents DIR`` holds our trained agents as ``DIR/<env>/nhNN-agentK.npz`` (``torch-ising train
--out DIR/<env>``). The authors' agents are drawn too when ``--reference-data PATH`` is given or
../shared/reference-data exists. beta sweeps are cached in ``--cache`` (shared with Figs. 4, 5):
rerunning skips the sizes already swept. Defaults are the paper's protocol (101 betas in
[0.1, 10], 10^6 sweeps, reset every 5*10^4; slow); pass --sweeps 10000 for a quick look.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.beta_sweep import SweepConfig, curves, load_agents, run_beta_sweeps
from analysis.figures import fig_height_susceptibility, save_figure
from torch_ising.authors import reference_data_dir

ENVS = ("mountain-car", "acrobot")


def smoothing(text: str) -> float | str:
    return text if text == "auto" else float(text)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--agents", type=Path, default=Path("runs/agents"), help="our agents' root")
    p.add_argument("--reference-data", type=Path, default=None, help="the authors' data folder")
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 2, 4, 8, 16, 32, 64], help="N_h")
    p.add_argument("--betas", type=int, default=101)
    p.add_argument("--sweeps", type=int, default=10 ** 6)
    p.add_argument("--reset-every", type=int, default=5 * 10 ** 4)
    p.add_argument("--smoothing", type=smoothing, default="auto",
                   help="splrep s: a number (the paper's is 1) or auto (noise-scaled per curve)")
    p.add_argument("--cache", type=Path, default=Path("runs/beta-sweeps"))
    p.add_argument("--out", type=Path, default=Path("figures"))
    return p.parse_args()


def sweep_all(who: str, root: Path, authors: bool, args, config: SweepConfig) -> dict:
    data = {}
    for env in ENVS:
        src = root if authors else root / env
        if not authors and not src.is_dir():
            continue
        folder = src / env if authors else src
        sizes = [nh for nh in args.sizes if any(folder.glob(f"nh{nh:02d}-agent*.npz"))]
        results = run_beta_sweeps(lambda nh: load_agents(src, env, nh, authors), sizes,
                                  config, args.cache / who / env, label=who, progress=True,
                                  log=print)
        data[env] = {nh: curves(r, "sensors", args.smoothing) for nh, r in results.items()}
    return data


def main() -> None:
    args = parse_args()
    config = SweepConfig(n_betas=args.betas, sweeps=args.sweeps, reset_every=args.reset_every)
    sources = [("ours", args.agents, False)]
    ref = args.reference_data or reference_data_dir()
    if ref is not None:
        sources.append(("authors", ref, True))
    for who, root, authors in sources:
        data = sweep_all(who, root, authors, args, config)
        if not data:
            print(f"{who}: no agents found under {root}")
            continue
        title = " (ours)" if who == "ours" else " (authors' agents)"
        fig = fig_height_susceptibility(data, None, title)
        stem = "fig8_height_susceptibility" + ("" if who == "ours" else "_authors")
        print("wrote", *save_figure(fig, args.out, stem))


if __name__ == "__main__":
    main()
