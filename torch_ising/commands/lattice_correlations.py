"""``torch-ising lattice-correlations``: the reference correlations of the critical lattice.

An argument parser over [`torch_ising.lattice.correlations.write_correlations`][].

Paper protocol ([protocol: reference correlations][reference-correlations]): L x L periodic lattice,
h = 0, J = log(1 + sqrt 2) / 2, beta = 1, random initial state, ``--warmup`` sweeps, then
``--sweeps`` measured sweeps (default 10^6).

Warm-up default: 10^5 *sweeps*. The paper says "an initial run of 10^5 updates"; read as
single-spin updates that would be only 250 sweeps of the 20 x 20 lattice, less than a few
autocorrelation times at criticality, so we take the safe reading (it costs 10% of the run).

Replicas: with ``--replicas R`` each of R independent chains runs its own warm-up and S
measured sweeps; <s_i> and <s_i s_j> pool over all R * S samples.

No ``--workers`` / ``--scheduler`` (unlike the other long commands): the paper's protocol is
one Markov chain, whose sweeps follow one another, so there is nothing independent to cut into
shards; the replicas of ``--replicas R`` run together as one batch on this machine's cores. It
takes minutes, and ``reproduce`` runs it once in the client.

Writes an ``.npz`` with ``correlations`` (L^2 (L^2 - 1) / 2,) float64 (C_ij, i < j row-major,
site = x + L y), ``nearest_neighbour`` (mean C over the 2 L^2 bonds), ``nearest_neighbour_exact``
(Kaufman), ``energy_per_site``, ``heat_capacity_per_site`` (sampled) and the settings.

The folder of ``--out`` is guarded (torch_ising.runs.output_folder): one run at a time, and its
manifest records the settings behind the file; a rerun with other settings stops before
computing unless ``--overwrite``.

Resuming: every ``--checkpoint-every`` sweeps the run's state (spins, running sums, sweep
counts, the generator's state and the settings) goes atomically to ``OUT``'s checkpoint,
``x.checkpoint.npz`` beside ``x.npz`` (a plain .npz, no pickles). Rerunning the same command
continues from there, bit-identically to an uninterrupted run; other settings are refused
(the checkpoint is left untouched). The checkpoint is removed once ``OUT`` is written.
"""

from __future__ import annotations

import argparse

from torch_ising._utils.bounds import cli_flag
from torch_ising.lattice.correlations import (
    DEFAULT_CHECKPOINT_EVERY,
    DEFAULT_SWEEPS,
    DEFAULT_WARMUP,
    write_correlations,
)
from torch_ising.runs.output_folder import command_line


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising lattice-correlations`` from parsed arguments; returns 0."""
    write_correlations(args.out, size=args.size, sweeps=args.sweeps, warmup=args.warmup,
                       replicas=args.replicas, seed=args.seed, beta=args.beta,
                       sampler=args.sampler, device=args.device, overwrite=args.overwrite,
                       checkpoint_every=args.checkpoint_every, quiet=args.quiet,
                       argv=command_line(args), report=None if args.quiet else print)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``lattice-correlations`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "lattice-correlations",
        help="connected correlations of the critical L x L periodic lattice (paper Fig. 1)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", **cli_flag("size", default=20, help="lattice side L (default 20)"))
    p.add_argument("--sweeps", **cli_flag("sweeps", default=DEFAULT_SWEEPS,
                                          help="measured sweeps per replica (default 10^6)"))
    p.add_argument("--warmup", **cli_flag("warmup", default=DEFAULT_WARMUP,
                                          help="warm-up sweeps per replica (default 10^5)"))
    p.add_argument("--replicas", **cli_flag("replicas", default=1,
                                            help="independent chains (default 1)"))
    p.add_argument("--seed", type=int, default=0, help="torch.Generator seed (default 0)")
    p.add_argument("--beta", **cli_flag("beta", default=1.0,
                                        help="inverse temperature (default 1)"))
    p.add_argument("--sampler", choices=("auto", "checkerboard", "sequential"), default="auto",
                   help="auto: checkerboard for even L, random-order sequential for odd L")
    p.add_argument("--device", default=None, help="torch device (default cpu)")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out made with other settings")
    p.add_argument("--checkpoint-every", **cli_flag(
        "checkpoint-every", default=DEFAULT_CHECKPOINT_EVERY,
        help="sweeps between checkpoints (default 10^5)"))
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)
