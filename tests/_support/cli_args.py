"""Argument-list helpers shared by the command tests."""

from __future__ import annotations


def with_flag(args: list[str], flag: str, value: str) -> list[str]:
    """A copy of ``args`` with ``flag``'s value set to ``value`` (appended when absent)."""
    args = list(args)
    if flag in args:
        args[args.index(flag) + 1] = value
    else:
        args += [flag, value]
    return args
