"""The ``--env`` option of every command and figure script that takes a body.

A body is named by any spelling of a registered name (``mountain_car`` is ``mountain-car``),
which includes the built-ins (Mountain Car, Acrobot, CartPole) and the bodies of installed
packages' ``torch_ising.envs`` entry points, or by a reference ``package.module:NAME`` (the
module is imported and its EnvSpec ``NAME`` registered for this run). The name is checked
when the arguments are parsed, against the registry as it is then (not a list fixed when the
parser was built, which would miss entry points), and an unknown one is a one-line argparse
error listing the known bodies.
"""

from __future__ import annotations

import argparse
from typing import Any

from torch_ising.envs.registry import ENTRY_POINT_GROUP, get_env, registered_specs

__all__ = ["env_argument", "add_env_argument", "ENV_HELP"]

#: the help text of ``--env`` (the built-ins named; installed bodies are not loaded for it)
ENV_HELP = ("a registered body, any spelling (built in: "
            + ", ".join(s.name for s in registered_specs(entry_points=False))
            + f"; installed packages add theirs through the {ENTRY_POINT_GROUP!r} entry-point "
              "group), or package.module:NAME (an EnvSpec NAME in an importable module, "
              "registered for this run)")


def env_argument(text: str) -> str:
    """``--env``: the canonical name of the body ``text`` names (registering a
    ``package.module:NAME`` reference); an unknown or unloadable body is an
    ``argparse.ArgumentTypeError`` whose one line lists the known bodies."""
    try:
        return get_env(text).name
    except (ValueError, TypeError) as exc:
        raise argparse.ArgumentTypeError(" ".join(str(exc).split())) from None


def add_env_argument(parser: argparse.ArgumentParser, **kwargs: Any) -> argparse.Action:
    """Add ``--env`` (checked by [`env_argument`][]) to ``parser``; ``kwargs`` go to
    ``add_argument`` (e.g. ``required=True``, ``nargs="+"``, ``help=``)."""
    kwargs.setdefault("help", f"environment: {ENV_HELP}")
    kwargs.setdefault("metavar", "ENV")
    return parser.add_argument("--env", type=env_argument, **kwargs)
