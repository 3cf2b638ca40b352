"""``torch-ising reproduce``: every experiment of the paper, its figures and a report.

    torch-ising reproduce --preset smoke|quick|paper --out DIR [--reference-data PATH]

An argument parser over
[`torch_ising.reproduction.reproduce`][torch_ising.reproduction.pipeline.reproduce] (the stages are
declared in [`torch_ising.reproduction.pipeline`][]; each calls the library, not this command line).

Stages, in order (each caches its outputs in DIR and is skipped on a rerun with the same
preset; outputs are written atomically; ``DIR/stage-log.txt`` says per run which stages ran
and which came from the cache):

1. ``lattice``: the reference distribution P(c) (Fig. 1). smoke/quick reuse the shipped one
   (20x20, 10^6 sweeps, made by ``torch-ising lattice-correlations``); paper reruns it.
2. ``isolated``: critical learning of isolated networks (``learn-networks``) and their heat
   capacity (``heat-capacity``), also on the authors' 50 networks (Fig. 2A).
3. ``train-<env>``: critical learning of embodied agents (``train``), both environments.
4. ``sweeps-<who>-<env>``: beta sweeps: hidden/sensor entropies, heat capacities, mean height
   and susceptibility (Figs. 4, 5, 8), ours and the authors' agents.
5. ``zipf-<who>-<env>``: full-state counts at beta = 1 (Fig. 6).
6. ``behaviour-<who>-<env>``: trajectories at beta = 0.75, 1, 1.2 (Fig. 7).
7. ``task-difficulty``: random controllers' success rates (Methods).
8. ``fig-lattice`` (Fig. 1: P(c), the authors' two runs overlaid), ``fig-isolated`` (Fig. 2A:
   C/N against beta per N, ours and the authors'; Fig. 2B: clustered coupling matrices of our
   largest isolated network and the authors' N = 64 one), ``fig-correlations`` (Fig. S2:
   learned correlations against P(c), isolated networks and agents of both environments).
9. ``figures`` and ``report``: ``DIR/figures/*.png|pdf`` (Figs. 4-8), ``DIR/report.md``,
   ``DIR/results.json``.

Every figure stage keeps the arrays its figures are drawn from in ``DIR/arrays/`` (one
``.npz`` per stage, a few MB in all), beside ``DIR/arrays/report-inputs.json`` (the stage
summaries, preset, times, machine, provenance): ``torch-ising report DIR --out OTHER``
rebuilds the same report and figures from them in seconds, with no sampling.

``<who>`` is ``ours`` or ``authors``; the authors' stages run when their data folder is found
(``--reference-data``, $TORCH_ISING_REFERENCE_DATA or ../shared/reference-data). The presets'
sizes and sweeps are listed in the report (``quick``: minutes on a laptop; ``smoke``: seconds,
for CI).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from torch_ising._utils.bounds import cli_flag
from torch_ising.commands.executor_args import add_executor_arguments
from torch_ising.reproduction import PRESETS, reproduce
from torch_ising.reproduction.pipeline import COMMAND
from torch_ising.runs.output_folder import command_line
from torch_ising.authors.networks import reference_data_dir
from torch_ising.reproduction.plan import plan_text


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising reproduce`` from parsed arguments; returns 0."""

    if args.plan:

        preset = PRESETS[args.preset]
        if args.reference_data and not Path(args.reference_data).is_dir():
            raise FileNotFoundError(f"--reference-data {args.reference_data}: no such folder")
        ref = Path(args.reference_data) if args.reference_data else reference_data_dir()
        whos = ("ours",) + (("authors",) if ref is not None and preset.authors_agents else ())
        print(plan_text(preset, whos, cores=args.cores, workers=args.workers))
        return 0
    if args.out is None:
        raise ValueError("--out is required (the output folder), unless --plan")
    start = time.perf_counter()
    reproduce(args.preset, args.out, args.reference_data, args.backend, args.quiet,
              argv=command_line(args), workers=args.workers, scheduler=args.scheduler,
              overwrite=args.overwrite)
    if not args.quiet:
        print(f"wrote {Path(args.out) / 'report.md'} in {time.perf_counter() - start:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="run every experiment, draw the figures, report",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), default="quick",
                   help="smoke (CI), quick (< 10 min on 2 cores) or paper (full protocol)")
    p.add_argument("--out", default=None, help="output folder (stages cache there; "
                                               "required unless --plan)")
    p.add_argument("--reference-data", default=None,
                   help="the authors' data folder (default: $TORCH_ISING_REFERENCE_DATA or "
                        "../shared/reference-data when present)")
    p.add_argument("--backend", default="auto", help="embodied sweep backend (default auto)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--overwrite", action="store_true",
                   help="replace results in --out made with another preset or --backend "
                        "(without it they are an error and left untouched)")
    add_executor_arguments(p)
    p.add_argument("--plan", action="store_true",
                   help="print the shards, updates per shard and the expected wall time on W "
                        "workers of C cores (from a short timed slice here); write nothing")
    p.add_argument("--cores", **cli_flag(
        "cores", metavar="C", help="with --plan: cores per worker (default this machine's)"))
    p.set_defaults(func=run)
