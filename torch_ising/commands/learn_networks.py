"""``torch-ising learn-networks``: critical learning of isolated networks
([protocol: critical learning][critical-learning], paper Fig. 2).

An argument parser over [`torch_ising.experiments.isolated_learning.learn_networks`][].

For each size N in ``--sizes``, ``--networks`` fully connected networks start at h = J = 0 and
learn for ``--steps`` steps; each step is estimated from ``--sweeps-per-unit`` * N sweeps of one
persistent chain per network (``--exact``: exact enumeration instead, N <= 20, a noise-free
variant the paper does not use). References (N, N-1) per network are drawn once from P(c)
(``--reference FILE``, default: the shipped lattice distribution).

Output, one file per network, ``OUT/nNN-netK.npz``:
  ``h`` (N,), ``J`` (N, N) upper-triangular (J[i, j] for i < j, the authors' storage; the
  symmetric coupling is J + J^T), ``references`` (N, N-1) rows sorted decreasing,
  ``fit_error`` (steps,) the fit error
  ([`torch_ising.learning.learner.fit_error`][torch_ising.learning.rules.fit_error]) of the
  statistics measured at each step, ``means`` (N,) and ``correlations`` (N, N) raw, from the last
  step's measurement (of the parameters before the last update), and the settings.

Shards: each size's networks learn in shards of ``--per-shard`` networks (default: all of a
size in one), each with its own seed from ``--seed`` and the shard's key, run in this process
or with ``--workers N`` / ``--scheduler ADDRESS`` on Dask workers: the files are the same
whichever runs them. Finished shards wait in ``OUT/shards/`` until their size's files are
written, so a rerun after a crash continues from them.

Resuming: every ``--checkpoint-every`` steps each shard run in this process saves its state
(parameters, chain state, generator state, errors so far) atomically to
``OUT/checkpoint-nNN.npz`` (``OUT/checkpoint-nNN-netA-B.npz`` for a shard of networks A..B).
Rerunning the same command continues from there; finished sizes (all network files present) are
skipped. A checkpoint or network file written with other settings is an error and is left untouched;
all of them are checked before anything is computed. The folder is guarded
(torch_ising.runs.output_folder): one run at a time, and its manifest
``OUT/.torch-ising-manifest.json`` records the settings and input hashes behind each network
file. ``--overwrite`` replaces files (and deletes checkpoints) made with other settings.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch_ising._utils.bounds import cli_flag
from torch_ising.commands.executor_args import add_executor_arguments
from torch_ising.model.exact import MAX_EXACT_UNITS
from torch_ising.experiments.isolated_learning import COMMAND, DTYPES, learn_networks
from torch_ising.runs.output_folder import command_line


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``learn-networks`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="critical learning of isolated networks (Fig. 2)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", nargs="+", **cli_flag(
        "sizes", default=[4, 8, 16, 32, 64], help="network sizes N (default: 4 8 16 32 64)"))
    p.add_argument("--networks", **cli_flag("networks", default=10,
                                            help="networks per size (default 10)"))
    p.add_argument("--steps", **cli_flag("steps", default=1000,
                                         help="learning steps (default 1000)"))
    p.add_argument("--sweeps-per-unit", **cli_flag(
        "sweeps-per-unit", default=1000,
        help="sweeps per learning step, per unit: N * this (default 1000)"))
    p.add_argument("--learning-rate", **cli_flag("learning-rate", default=0.01,
                                                 help="mu (default 0.01)"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--exact", action="store_true",
                   help=f"exact statistics by enumeration (N <= {MAX_EXACT_UNITS})")
    p.add_argument("--reference", type=Path, default=None,
                   help="P(c) file (.npz from lattice-correlations or .npy); default: shipped")
    p.add_argument("--checkpoint-every", **cli_flag(
        "checkpoint-every", default=10, help="steps between checkpoints (default 10)"))
    p.add_argument("--dtype", choices=sorted(DTYPES), default="float64")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--backend", default="auto", help="sweep backend (default auto)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace network files and checkpoints made with other settings "
                        "(without it they are an error and left untouched)")
    p.add_argument("--per-shard", **cli_flag(
        "per-shard", metavar="K",
        help="networks per shard (default: all of a size in one shard); each shard has its "
             "own seed, so the files depend on this, not on --workers"))
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_executor_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising learn-networks`` from parsed arguments; returns 0."""
    learn_networks(args.out, sizes=args.sizes, networks=args.networks, steps=args.steps,
                   sweeps_per_unit=args.sweeps_per_unit, learning_rate=args.learning_rate,
                   seed=args.seed, exact=args.exact, reference=args.reference,
                   checkpoint_every=args.checkpoint_every, dtype=args.dtype,
                   device=args.device, backend=args.backend, overwrite=args.overwrite,
                   progress=not args.quiet, argv=command_line(args),
                   report=None if args.quiet else print, per_shard=args.per_shard,
                   workers=args.workers, scheduler=args.scheduler)
    return 0
