"""``torch-ising authors-data``: the authors' published data, from their own repository.

PATH (``--from``) is a clone of the paper's public repository, or a zip / tar(.gz) archive of
it. The command checks every data file in it (keys, shapes, finite values, J upper-triangular,
the agents' coupling mask and sensor fields, sorted reference correlations; never with
pickles) and writes, into ``--out``, the layout that ``TORCH_ISING_REFERENCE_DATA`` and
``reproduce --reference-data`` read:

  lattice-correlations/run-a.npy   Network/correlations-ising2D-size400.npy (= Acrobot's copy)
  lattice-correlations/run-b.npy   Mountain-Car/correlations-ising2D-size400.npy (second run)
  isolated-networks/nNN-netK.npz   Network/files/mode_MonteCarlo-size_{N}-ind_{K}.npz
  mountain-car/nhNN-agentK.npz     Mountain-Car/files/network-size_{N}-sensors_4-motors_2-
                                   T_5000-Iterations_1000-ind_{K}.npz (N_h = N - 6)
  acrobot/nhNN-agentK.npz          the same under Acrobot/files/

Nothing is written unless every file passes. An ``--out`` that already holds other data is
refused unless ``--overwrite``; rerunning into the same folder is a no-op (or finishes an
interrupted run).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch_ising.authors.convert import convert_authors_repository
from torch_ising.runs.output_folder import OutputFolder, command_line

COMMAND = "authors-data"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``authors-data`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="convert the paper's public repository into the "
                                            "reference-data layout",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--from", dest="source", required=True, metavar="PATH",
                   help="a clone of the paper's public repository, or a zip / tar(.gz) of it")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder (then: export TORCH_ISING_REFERENCE_DATA=DIR)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace files in --out that hold other data")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising authors-data`` from parsed arguments; returns 0.

    Errors ([`AuthorsDataError`][torch_ising.authors.archive.AuthorsDataError], a ValueError) reach
    [`torch_ising.cli.main`][], which prints them and exits with status 2.
    """
    # Checked as strings: Path("") would silently mean the current folder.
    for flag, value in (("--from", args.source), ("--out", args.out)):
        if not value.strip():
            raise ValueError(f"{flag} must not be empty")
    # One conversion at a time into a folder, and an unwritable --out fails before reading.
    with OutputFolder(args.out, command=COMMAND, argv=command_line(args)):
        summary = convert_authors_repository(Path(args.source), Path(args.out),
                                             overwrite=args.overwrite)
    print(summary.format())
    return 0
