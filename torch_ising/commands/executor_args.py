"""The options every long command shares for where its shards run ([`torch_ising.runs.shards`][]):
in this process (default), ``--workers N`` (a Dask ``LocalCluster`` of N processes) or
``--scheduler ADDRESS`` (an existing Dask cluster). Results are the same whichever runs them."""

from __future__ import annotations

import argparse

from torch_ising._utils.bounds import cli_flag
from torch_ising.runs.shards import check_scheduler_address




def _scheduler(text: str) -> str:

    try:
        return check_scheduler_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--workers`` and ``--scheduler`` (mutually exclusive) to ``parser``."""
    group = parser.add_argument_group(
        "where the shards run (results do not depend on it; Dask: pip install "
        "'torch-ising[cluster]')").add_mutually_exclusive_group()
    group.add_argument("--workers", **cli_flag(
        "workers", metavar="N",
        help="run the shards on a Dask LocalCluster of N worker processes"))
    group.add_argument("--scheduler", type=_scheduler, default=None, metavar="ADDRESS",
                       help="run the shards on the Dask cluster whose scheduler is at ADDRESS "
                            "(e.g. tcp://10.0.0.1:8786)")
