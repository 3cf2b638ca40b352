"""The ``torch-ising`` command line: one subcommand per stage of the paper.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds an
``argparse`` parser whose ``func`` attribute runs the command. Modules are listed here.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

# One module per subcommand; each defines ``register(subparsers) -> None``.
COMMAND_MODULES: list[str] = [
    "torch_ising.commands.train",
    "torch_ising.commands.lattice_correlations",
    "torch_ising.commands.learn_networks",
    "torch_ising.commands.heat_capacity",
    "torch_ising.commands.reproduce",
    "torch_ising.commands.authors_data",
]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per module in COMMAND_MODULES."""
    parser = argparse.ArgumentParser(
        prog="torch-ising",
        description="Batched Ising / Boltzmann-machine controllers that adapt to criticality "
                    "(Aguilera & Bedia 2018).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 on bad input, with the reason)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    # The exact command line, for the lock of an output folder to name its holder.
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"torch-ising {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
