"""``torch-ising report RUN_OR_ARRAYS_DIR --out DIR``: rebuild a reproduction's report and
figures from the arrays it kept, with no sampling.

A finished ``torch-ising reproduce --out RUN`` keeps, under ``RUN/arrays/``, what its figures
are drawn from (one ``.npz`` per figure stage: ``fig-lattice``, ``fig-isolated``,
``fig-correlations``, ``figures``) and ``report-inputs.json`` (every stage's summary, the
preset, the stage times, the machine, the provenance): a few MB for the paper preset. This
command redraws every figure (PNG and PDF) into ``DIR/figures/`` and rewrites
``DIR/report.md`` and ``DIR/results.json`` from those files alone, in seconds; the result
equals the run's own report apart from ``results.json["this_run_seconds"]``.

RUN_OR_ARRAYS_DIR is the run folder or its ``arrays/`` folder (e.g. copied elsewhere).
``DIR`` may not be a run folder. Arrays written by another schema version are refused
(rerun the reproduction with this version).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch_ising.reproduction.rebuild import rebuild_report

COMMAND = "report"


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising report`` from parsed arguments; returns 0."""
    rebuild_report(args.source, args.out)
    if not args.quiet:
        print(f"wrote {Path(args.out) / 'report.md'} from {args.source}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="rebuild a reproduction's report and figures from "
                                            "its arrays (no sampling)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="RUN_OR_ARRAYS_DIR", type=Path,
                   help="a finished reproduction's folder (--out of reproduce) or its arrays/")
    p.add_argument("--out", required=True, help="folder for report.md, results.json and "
                                                "figures/ (not a run folder)")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run)
