"""``torch-ising train``: critical learning of embodied agents (SPEC 4, paper Figs. 3-6).

For each N_h in ``--hidden``, ``--agents`` agents (one batch) learn for ``--trials`` trials of
``--sweeps`` embodied sweeps each (paper: 10 agents, 1000 trials, 5000 sweeps, mu = 0.01,
clip 2, reset every 10 trials). When a size finishes, each agent is written to
``OUT/nhNN-agentK.npz`` (h, J upper-triangular, references, m_target, per-trial logs
fit_error, mean_height, max_height, settings). Checkpoints go to ``OUT/checkpoints/`` every
``--checkpoint-every`` trials; ``--resume`` continues an interrupted run bit-identically
(same seed, same device and backend). Without ``--resume`` an existing checkpoint is an error.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from torch_ising.agents import ENVIRONMENTS
from torch_ising.validation import check_memory

PAPER_SIZES = (1, 2, 4, 8, 16, 32, 64)


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising train`` from parsed arguments; returns 0."""
    from torch_ising.embodied_training import TrainingConfig, train_embodied
    from torch_ising.reference import ReferenceCorrelations

    config = TrainingConfig(env=args.env, sizes=tuple(args.hidden), n_agents=args.agents,
                            trials=args.trials, sweeps=args.sweeps, seed=args.seed,
                            reset_every=args.reset_every, preset=args.preset,
                            dtype=args.dtype, backend=args.backend)
    if args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    for n_hidden in config.sizes:
        n = n_hidden + 6  # 4 sensors, N_h hidden, 2 motors
        # About 8 float64 (agents, N, N) arrays at once: J, pair sums, correlations, targets.
        check_memory(8.0 * 8 * config.n_agents * n * n,
                     f"--hidden {n_hidden} with --agents {config.n_agents}",
                     "use fewer --agents or smaller --hidden (the paper's largest N_h is 64)")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    existing = sorted(out.glob("nh*-agent*.npz")) if out.is_dir() else []
    if existing and not args.resume:
        raise ValueError(f"--out {out} already holds agent files ({existing[0].name}, ...); "
                         f"pass --resume to continue that run or choose another folder")
    reference = (ReferenceCorrelations.from_file(args.reference) if args.reference
                 else ReferenceCorrelations.default())

    def write(n_hidden, agents):
        paths = agents.save(out)
        if not args.quiet:
            fit = agents.logs["fit_error"][-1].mean().item() if agents.logs["fit_error"].numel() \
                else float("nan")
            print(f"N_h={n_hidden}: wrote {len(paths)} agents to {out} "
                  f"(final fit error {fit:.4f}, mean |J| "
                  f"{agents.mean_abs_coupling().mean().item():.4f})")

    start = time.perf_counter()
    train_embodied(config, checkpoint_dir=out / "checkpoints", resume=args.resume,
                   checkpoint_every=args.checkpoint_every, reference=reference,
                   device=args.device, progress=not args.quiet, on_size_done=write)
    if not args.quiet:
        print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "train", help="critical learning of embodied agents (Mountain Car, Acrobot)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, choices=sorted(ENVIRONMENTS), help="environment")
    p.add_argument("--hidden", type=int, nargs="+", default=list(PAPER_SIZES),
                   help="hidden-layer sizes N_h (default 1 2 4 8 16 32 64)")
    p.add_argument("--agents", type=int, default=10, help="agents per size (default 10)")
    p.add_argument("--trials", type=int, default=1000, help="learning steps (default 1000)")
    p.add_argument("--sweeps", type=int, default=5000, help="sweeps per trial (default 5000)")
    p.add_argument("--reset-every", type=int, default=10,
                   help="trials between resets of network and environment (default 10)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--preset", choices=("paper", "classic"), default="paper",
                   help="environment constants (default: the paper's)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--backend", default="auto",
                   help="embodied sweep backend: auto, torch, numba, ... (default auto)")
    p.add_argument("--device", default=None, help="torch device (default cpu)")
    p.add_argument("--reference", default=None,
                   help="reference correlations file (.npz/.npy; default: the shipped P(c))")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints/")
    p.add_argument("--checkpoint-every", type=int, default=10,
                   help="trials between checkpoints (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary")
    p.set_defaults(func=run)
