"""Train embodied agents at a chosen scale and compare them with the authors' agents.

For each environment and N_h: trains ``--agents`` agents (``torch-ising train``'s loop), then
prints per size
  * our fit error: mean over agents of the fit error averaged over the last ``--window``
    trials (one reset period at the paper's settings);
  * the authors' fit error, measured the same way: their agents run from a reset for
    ``--window`` windows of ``--sweeps`` sweeps each, fit error per window against their own
    c_reference, averaged (skipped when their data are absent);
  * mean |J| over the allowed couplings (ours and theirs), our mean height over the same
    trials, and wall times (training per size; the authors' measurement).

    python scripts/report_embodied.py --hidden 1 2 4 --agents 10 --trials 200 --sweeps 5000

``--out DIR`` keeps agent files and checkpoints (``DIR/<env>/``); rerunning with the same
arguments resumes from them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.authors.networks import reference_data_dir
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.recorders import Behaviour, Moments, Recording
from torch_ising.agents.training import TrainingConfig, train_embodied
from torch_ising.commands.env_args import ENV_HELP, env_argument
from torch_ising.learning.learner import fit_error
from torch_ising.lattice.reference import ReferenceCorrelations


def measure_fit(agents: EmbodiedAgents, sweeps: int, windows: int, seed: int,
                backend: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(B,) fit error averaged over ``windows`` consecutive windows of ``sweeps`` sweeps from
    one random reset, and (B,) mean height over all of them."""
    b, n = agents.n_agents, agents.n_units
    gen = torch.Generator(device=agents.params.device).manual_seed(seed)
    emb = agents.embodiment
    chains = Chains.start(agents.params, gen, emb)
    errors, heights = [], []
    for _ in range(windows):
        window = Recording.of([Moments(), Behaviour()], b, n)
        chains = run(chains, agents.params, 1.0, sweeps, embodiment=emb, recording=window,
                     backend=backend)
        errors.append(fit_error(window.statistics.correlations, agents.references))
        heights.append(window.behaviour.mean_height)  # windows of equal length
    return torch.stack(errors).mean(0), torch.stack(heights).mean(0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--envs", nargs="+", type=env_argument, default=["acrobot", "mountain-car"],
                   metavar="ENV", help=f"bodies (default: the paper's two): each {ENV_HELP}")
    p.add_argument("--hidden", type=int, nargs="+", default=[1, 2, 4])
    p.add_argument("--agents", type=int, default=10)
    p.add_argument("--trials", type=int, default=100)
    p.add_argument("--sweeps", type=int, default=5000)
    p.add_argument("--window", type=int, default=10, help="trials averaged for the final fit")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", default="auto")
    p.add_argument("--out", default=None, help="keep agents and checkpoints here (resumable)")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    reference = ReferenceCorrelations.default()
    authors_dir = reference_data_dir()
    rows = []
    for env in args.envs:
        config = TrainingConfig(env, tuple(args.hidden), n_agents=args.agents,
                                trials=args.trials, sweeps=args.sweeps, seed=args.seed,
                                backend=args.backend)
        ckpt = Path(args.out) / env / "checkpoints" if args.out else None
        resume = bool(ckpt and ckpt.is_dir() and any(ckpt.glob("nh*.npz")))
        save = (lambda nh, a, env=env: a.save(Path(args.out) / env)) if args.out else None
        trained = train_embodied(config, checkpoint_dir=ckpt, resume=resume,
                                 reference=reference, progress=not args.quiet,
                                 on_size_done=save)
        for nh, ours in trained.items():
            w = min(args.window, ours.logs["fit_error"].shape[0])
            row = {"env": env, "N_h": nh,
                   "fit": ours.logs["fit_error"][-w:].mean(0),
                   "height": ours.logs["mean_height"][-w:].mean(0),
                   "J": ours.mean_abs_coupling(),
                   "wall": ours.settings.get("wall_time_s", float("nan"))}
            if authors_dir is not None and (authors_dir / env).is_dir():
                try:
                    theirs = EmbodiedAgents.from_authors(authors_dir, env, n_hidden=nh)
                except FileNotFoundError:
                    theirs = None
                if theirs is not None:
                    start = time.perf_counter()
                    fit, height = measure_fit(theirs, args.sweeps, w, args.seed, args.backend)
                    row.update(a_fit=fit, a_height=height, a_J=theirs.mean_abs_coupling(),
                               a_wall=time.perf_counter() - start)
            rows.append(row)
    print(f"\nscale: {args.agents} agents/size, {args.trials} trials x {args.sweeps} sweeps, "
          f"seed {args.seed}, backend {args.backend}; fit and height over the last "
          f"{args.window} trials (mean +- sd over agents); torch {torch.__version__}")
    head = (f"{'env':13s} {'N_h':>3s} | {'fit ours':>15s} {'fit authors':>15s} | "
            f"{'|J| ours':>8s} {'|J| auth':>8s} | {'height ours':>11s} {'height auth':>11s} | "
            f"{'train s':>8s} {'auth s':>6s}")
    print(head)
    print("-" * len(head))

    def ms(x):
        return f"{x.mean().item():.4f}+-{x.std().item() if x.numel() > 1 else 0:.4f}"

    for r in rows:
        na = "n/a"
        print(f"{r['env']:13s} {r['N_h']:3d} | {ms(r['fit']):>15s} "
              f"{ms(r['a_fit']) if 'a_fit' in r else na:>15s} | {r['J'].mean().item():8.4f} "
              f"{r['a_J'].mean().item() if 'a_J' in r else float('nan'):8.4f} | "
              f"{r['height'].mean().item():11.4f} "
              f"{r['a_height'].mean().item() if 'a_height' in r else float('nan'):11.4f} | "
              f"{r['wall']:8.1f} {r.get('a_wall', float('nan')):6.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
