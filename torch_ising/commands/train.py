"""``torch-ising train``: critical learning of embodied agents
([protocol: embodied agents][embodied-agents], paper Figs. 3-6).

An argument parser over [`torch_ising.experiments.agent_training.train_agents`][].

For each N_h in ``--hidden``, ``--agents`` agents (one batch) learn for ``--trials`` trials of
``--sweeps`` embodied sweeps each (paper: 10 agents, 1000 trials, 5000 sweeps, mu = 0.01,
clip 2, reset every 10 trials). When a size finishes, each agent is written to
``OUT/nhNN-agentK.npz`` (h, J upper-triangular, references, m_target, per-trial logs
fit_error, mean_height, max_height, settings). Checkpoints go to ``OUT/checkpoints/`` every
``--checkpoint-every`` trials; ``--resume`` continues an interrupted run bit-identically
(same seed, same device and backend). Without ``--resume`` an existing checkpoint is an error.

Shards: each size's agents train in shards of ``--per-shard`` agents (default: all of a size
in one shard); a smaller shard has its own seed from ``--seed`` and its key. They run in this
process (checkpoints ``OUT/checkpoints/nhNN-aA-B/``) or with ``--workers N`` / ``--scheduler
ADDRESS`` on Dask workers (registered bodies, the default controller, CPU): the agent files
are the same whichever runs them. Finished shards wait in ``OUT/shards/`` until their size's
files are written; ``--resume`` continues from them after a crash.

The folder is guarded (torch_ising.runs.output_folder): one run at a time, and its manifest
``OUT/.torch-ising-manifest.json`` records the settings behind each agent file; a run that
would write over agents made with other settings (a resumed run may ask for more trials)
stops before computing. ``--overwrite`` starts afresh instead.
"""

from __future__ import annotations

import argparse
import time

from torch_ising.commands.env_args import ENV_HELP, add_env_argument
from torch_ising.envs.registry import reference_of
from torch_ising._utils.bounds import cli_flag
from torch_ising.experiments.agent_training import train_agents
from torch_ising.agents.training import TrainingConfig
from torch_ising.runs.output_folder import command_line
from torch_ising.commands.executor_args import add_executor_arguments

PAPER_SIZES = (1, 2, 4, 8, 16, 32, 64)


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising train`` from parsed arguments; returns 0."""

    reference = reference_of(args.env)
    if reference is not None and (args.workers is not None or args.scheduler is not None):
        raise ValueError(f"--env {reference}: a body given as package.module:NAME is known to "
                         f"this process only, not to the Dask workers of --workers/--scheduler; "
                         f"declare it as a 'torch_ising.envs' entry point of an installed "
                         f"package (loaded by every process), or train without them")
    config = TrainingConfig(env=args.env, sizes=tuple(args.hidden), n_agents=args.agents,
                            trials=args.trials, sweeps=args.sweeps, seed=args.seed,
                            reset_every=args.reset_every, preset=args.preset,
                            dtype=args.dtype, backend=args.backend)

    start = time.perf_counter()
    train_agents(config, args.out, reference=args.reference, resume=args.resume,
                 overwrite=args.overwrite, checkpoint_every=args.checkpoint_every,
                 device=args.device, progress=not args.quiet, argv=command_line(args),
                 report=None if args.quiet else print, per_shard=args.per_shard,
                 workers=args.workers, scheduler=args.scheduler)
    if not args.quiet:
        print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "train", help="critical learning of embodied agents (Mountain Car, Acrobot, CartPole, "
                      "installed bodies)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_env_argument(p, required=True, help=f"environment: {ENV_HELP}; a body registered "
                                            f"before the arguments are parsed (a script that "
                                            f"calls torch_ising.cli.main) is known too")
    p.add_argument("--hidden", nargs="+", **cli_flag(
        "hidden", default=list(PAPER_SIZES),
        help="hidden-layer sizes N_h (default 1 2 4 8 16 32 64)"))
    p.add_argument("--agents", **cli_flag("agents", default=10,
                                          help="agents per size (default 10)"))
    p.add_argument("--trials", **cli_flag("trials", default=1000,
                                          help="learning steps (default 1000)"))
    p.add_argument("--sweeps", **cli_flag("sweeps", default=5000,
                                          help="sweeps per trial (default 5000)"))
    p.add_argument("--reset-every", **cli_flag(
        "reset-every", default=10,
        help="trials between resets of network and environment (default 10)"))
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    # no choices: each body has its own presets (checked against --env's by TrainingConfig)
    p.add_argument("--preset", default=None,
                   help="environment constants, one of the body's presets (default: its "
                        "default preset: paper for Mountain Car and the Acrobot, swing_up "
                        "for CartPole)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--backend", default="auto",
                   help="embodied sweep backend: auto, torch, numba, ... (default auto)")
    p.add_argument("--device", default=None, help="torch device (default cpu)")
    p.add_argument("--reference", default=None,
                   help="reference correlations file (.npz/.npy; default: the shipped P(c))")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints/")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh: replace agent files made with other settings and "
                        "delete OUT/checkpoints/ (without it such files are an error)")
    p.add_argument("--checkpoint-every", **cli_flag(
        "checkpoint-every", default=10, help="trials between checkpoints (default 10)"))
    p.add_argument("--per-shard", **cli_flag(
        "per-shard", metavar="K",
        help="agents per shard (default: all of a size in one shard, the numbers "
             "of earlier versions); each smaller shard has its own seed, so the "
             "agents depend on this, not on --workers"))
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary")

    add_executor_arguments(p)
    p.set_defaults(func=run)
