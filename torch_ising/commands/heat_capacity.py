"""``torch-ising heat-capacity``: C/N against beta for isolated networks
([protocol: measurements][measurements], paper Fig. 2A).

An argument parser over [`torch_ising.experiments.heat_capacity.write_heat_capacity`][].

For every network file and each of ``--betas`` log-spaced values of beta in
[``--beta-min``, ``--beta-max``]: a chain from a random state, ``--warmup`` sweeps, then
``--sweeps`` measured sweeps; C/N = beta^2 Var(E) / N. All networks of one size and all betas
run as one batch of chains (network m at beta k is chain m * K + k). ``--exact`` computes the
same quantity by enumeration (N <= 20).

Reads our ``learn-networks`` files and the authors' ``.npz`` files alike (``h`` (N,), ``J``
(N, N) upper-triangular). Writes ``betas`` (K,), ``heat_capacity`` (M, K) = C/N,
``names`` (M,) unicode, ``sizes`` (M,) and the settings; rows follow the order of FILES.

``--out`` may not be one of FILES. Its folder is guarded (torch_ising.runs.output_folder): one run
at a time, and the folder's manifest records the settings and the inputs' hashes behind the
file; a rerun with other settings or inputs stops before computing unless ``--overwrite``.

The networks of each size run in shards of 2 (each seeded from ``--seed`` and its key), in
this process or, with ``--workers N`` / ``--scheduler ADDRESS``, on Dask workers: the file is
the same either way. Finished shards wait in ``OUT_FOLDER/shards/``; a rerun after an
interruption continues from them.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch_ising._utils.bounds import cli_flag
from torch_ising.commands.executor_args import add_executor_arguments
from torch_ising.model.exact import MAX_EXACT_UNITS
from torch_ising.experiments.heat_capacity import COMMAND, write_heat_capacity
from torch_ising.runs.output_folder import command_line
from torch_ising.runs.shards import make_executor


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``heat-capacity`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="heat capacity C/N against beta (Fig. 2A)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", type=Path, nargs="+", help="network .npz files (h, J upper-tri.)")
    p.add_argument("--betas", **cli_flag("betas", default=101,
                                         help="number of betas (default 101)"))
    p.add_argument("--beta-min", **cli_flag("beta-min", default=0.1,
                                            help="smallest beta (default 0.1)"))
    p.add_argument("--beta-max", **cli_flag("beta-max", default=10.0,
                                            help="largest beta (default 10)"))
    p.add_argument("--sweeps", **cli_flag("sweeps", default=10 ** 5,
                                          help="measured sweeps (default 1e5)"))
    p.add_argument("--warmup", **cli_flag("warmup", default=10 ** 4,
                                          help="warm-up sweeps (default 1e4)"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output .npz")
    p.add_argument("--exact", action="store_true",
                   help=f"exact enumeration instead of sampling (N <= {MAX_EXACT_UNITS})")
    p.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    p.add_argument("--device", default="cpu")
    p.add_argument("--backend", default="auto", help="sweep backend (default auto)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out made with other settings or inputs")
    p.add_argument("--quiet", action="store_true")
    add_executor_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising heat-capacity`` from parsed arguments; returns 0."""

    with make_executor(args.workers, args.scheduler) as executor:
        _run(args, executor)
    return 0


def _run(args: argparse.Namespace, executor) -> None:
    write_heat_capacity(args.files, args.out, betas=args.betas, beta_min=args.beta_min,
                        beta_max=args.beta_max, sweeps=args.sweeps, warmup=args.warmup,
                        seed=args.seed, exact=args.exact, dtype=args.dtype, device=args.device,
                        backend=args.backend, overwrite=args.overwrite,
                        progress=not args.quiet, argv=command_line(args),
                        report=None if args.quiet else print, executor=executor)
