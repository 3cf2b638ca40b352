"""The ``torch-ising`` command line: one subcommand per stage of the paper.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds an
``argparse`` parser whose ``func`` attribute runs the command. Modules are listed here.

Values every command shares are checked here, once, at parse time (so no command can forget
them): ``--seed`` must be an integer in 0 .. 2^63 - 1, ``--device`` a device this machine has,
and path arguments (``--out``, ``--reference``, input files, ...) must not be empty (an
empty string would otherwise mean the current folder). Before a command runs, the temporary
files that interrupted runs left in its output folder are swept
(`torch_ising._utils.io.sweep_temporary_files`), and SIGTERM is turned into an orderly exit.

Exit status: 0 done; 2 the command could not run as asked, with one line that says why and
what to do (bad value, unusable path or file, too little memory; also ``torch-ising`` with no
subcommand, which prints the usage); 1 an unexpected error (a bug): its traceback and a
one-line note asking for a report; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).
``TORCH_ISING_TRACEBACK=1`` adds the full traceback to the exit-2 messages too.

Bad input is what the library refuses on purpose: its own error types (all ValueErrors:
[`OutputGuardError`][torch_ising.runs.errors.OutputGuardError], ``FileFormatError``,
[`LearningDivergedError`][torch_ising.learning.rules.LearningDivergedError], ...) and any
ValueError or TypeError raised by a ``raise`` statement of the library itself (its argument
checks). The same exception types raised from inside torch, numpy or Python itself, or by a
call with wrong arguments, are bugs of the library and exit 1.

Logging: the library reports progress and information through the ``torch_ising`` loggers;
each run configures them for its duration, to standard error: ``--quiet`` shows warnings and
errors only, the default adds information, ``-v`` debug messages. What a command computes
(tables, summaries) goes to standard output. Help texts are plain text: the docstrings' markup
is removed ([`plain_text`][]).
"""

from __future__ import annotations

import argparse
import ast
import errno
import functools
import importlib
import logging
import os
import re
import sys
import traceback
from pathlib import Path
from types import TracebackType
from typing import Any
from collections.abc import Callable, Sequence

from torch_ising._utils.version import __version__
from torch_ising._utils.io import sigterm_raises_system_exit, sweep_temporary_files
from torch_ising._utils.validation import check_device, check_seed
from torch_ising._utils.io import FileFormatError
from torch_ising._utils.validation import InputError
from torch_ising.learning.rules import LearningDivergedError
from torch_ising.runs.errors import OutputGuardError

logger = logging.getLogger(__name__)

# One module per subcommand; each defines ``register(subparsers) -> None``.
COMMAND_MODULES: list[str] = [
    "torch_ising.commands.train",
    "torch_ising.commands.lattice_correlations",
    "torch_ising.commands.learn_networks",
    "torch_ising.commands.heat_capacity",
    "torch_ising.commands.reproduce",
    "torch_ising.commands.report",
    "torch_ising.commands.authors_data",
    "torch_ising.commands.beyond",
]

#: Argument destinations that name files or folders (checked to be non-empty).
PATH_DESTS = frozenset({"out", "reference", "reference_data", "files", "resume_from"})
#: How deep below an output folder leftover temporary files are swept.
SWEEP_DEPTH = 3


def _seed_arg(text: str) -> int:
    try:
        value = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"invalid seed {text!r}: give a whole number in 0 .. 2^63 - 1") from None
    try:
        return check_seed(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _device_arg(text: str) -> str:
    # The string itself is passed on (commands record it in their settings as given).
    try:
        check_device(text, name=None)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _non_empty(convert: Callable[[str], Any] | None) -> Callable[[str], Any]:
    def path_arg(text: str) -> Any:
        if not text.strip():
            raise argparse.ArgumentTypeError(
                "empty path: give a file or folder name (use . for the current folder)")
        return convert(text) if convert is not None else text
    path_arg.__name__ = getattr(convert, "__name__", "path")  # argparse names it in errors
    return path_arg


_AUTOREF = re.compile(r"\[([^\]]+)\]\[[^\]]*\]")   # [shown][target] -> shown
_CODE = re.compile(r"``([^`]+)``|`([^`]+)`")           # ``x`` or `x` -> x


def plain_text(text: str | None) -> str | None:
    """``text`` without the docstrings' markup: cross references and code spans become their
    plain words, so help texts read as plain text (``[`run`][torch_ising.sampler.core.run]``
    reads "run", a double-backquoted name its name)."""
    if text is None:
        return None
    text = _AUTOREF.sub(lambda m: m.group(1), text)
    return _CODE.sub(lambda m: m.group(1) or m.group(2), text)


def _harden(parser: argparse.ArgumentParser) -> None:
    """Put the shared checks on one subcommand's ``--seed``, ``--device`` and path arguments,
    its logging options, and plain-text help."""
    parser.description = plain_text(parser.description)
    parser.epilog = plain_text(parser.epilog)
    dests = {a.dest for a in parser._actions}
    if "quiet" not in dests:
        parser.add_argument("--quiet", action="store_true")
    if "verbose" not in dests:
        parser.add_argument("-v", "--verbose", action="count", default=0,
                            help="also log debug messages")
    for action in parser._actions:
        action.help = plain_text(action.help)
        if action.dest == "quiet":
            action.help = (f"{action.help}; " if action.help else "") + \
                "log only warnings and errors"
    for action in parser._actions:
        if action.dest == "seed" and action.type in (None, int):
            action.type = _seed_arg
        elif action.dest == "device" and action.type in (None, str):
            action.type = _device_arg
        elif action.dest in PATH_DESTS or action.type is Path:
            convert = action.type
            if not (convert is None or callable(convert)):
                raise TypeError(f"argument {action.dest}: type must be callable, got {convert!r}")
            action.type = _non_empty(convert)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one subparser per module in COMMAND_MODULES."""
    parser = argparse.ArgumentParser(
        prog="torch-ising",
        description="Batched Ising / Boltzmann-machine controllers that adapt to criticality "
                    "(Aguilera & Bedia 2018).",
    )
    parser.add_argument("--version", action="version",
                        version=f"torch-ising {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for choice in sub._choices_actions:
        choice.help = plain_text(choice.help)
    for subparser in sub.choices.values():
        _harden(subparser)
    return parser


def _sweep_output(args: argparse.Namespace) -> None:
    """Remove what dead runs left in the output location (folder, or a file's folder)."""
    out = getattr(args, "out", None)
    if out is None:
        return
    out = Path(out)
    try:       # a loop of symbolic links, a file where a folder should be, no permission
        os.stat(out)
    except FileNotFoundError:
        pass   # to be made (a dangling link's own error comes when it is written)
    removed = (sweep_temporary_files(out, depth=SWEEP_DEPTH) if out.is_dir()
               else sweep_temporary_files(out.parent))
    if removed:
        logger.info("torch-ising %s: removed %d temporary file(s) left by an interrupted run",
                    args.command, len(removed))


_OS_HINTS = {
    errno.EACCES: "check the permissions, or choose another --out",
    errno.EPERM: "check the permissions, or choose another --out",
    errno.EROFS: "that file system is read-only; choose another --out",
    errno.ENOSPC: "the disk is full; free some space or choose another --out",
    errno.EDQUOT: "the disk quota is exhausted; free some space or choose another --out",
    errno.EISDIR: "that is a folder; give a file name",
    errno.ENOTDIR: "a part of that path is a file, not a folder",
    errno.EEXIST: "a part of that path exists and is not a folder",
    errno.ENAMETOOLONG: "use a shorter name",
    errno.ELOOP: "a loop of symbolic links; point the link at a real file or folder",
}


def _describe_os_error(exc: OSError) -> str:
    where = f": {exc.filename}" if exc.filename else ""
    what = f"{exc.strerror}{where}" if exc.strerror else str(exc)
    default = "check the path and that it can be read or written"
    hint = _OS_HINTS.get(exc.errno, default) if exc.errno is not None else default
    return f"{what} ({hint})"


def _is_allocation_failure(exc: BaseException) -> bool:
    # torch reports a failed CPU allocation as a plain RuntimeError and a CUDA one as
    # torch.OutOfMemoryError (a RuntimeError); neither is a bug in the command.
    if isinstance(exc, MemoryError):
        return True
    if not isinstance(exc, RuntimeError):
        return False
    text = str(exc)
    return ("can't allocate memory" in text or "out of memory" in text
            or type(exc).__name__ == "OutOfMemoryError")


def _report(command: str, message: str, exc: BaseException) -> None:
    print(f"torch-ising {command}: error: {message}", file=sys.stderr)
    if os.environ.get("TORCH_ISING_TRACEBACK"):
        traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)


def _report_bug(command: str | None, exc: BaseException) -> None:
    traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    where = f"torch-ising {command}" if command else "torch-ising"
    print(f"{where}: unexpected {type(exc).__name__}: this is a bug, please report it "
          f"(torch-ising {__version__}, with the command line and the traceback "
          f"above)", file=sys.stderr)


_PACKAGE_DIR = Path(__file__).resolve().parent  # the torch_ising package


@functools.lru_cache(maxsize=256)
def _raise_lines(filename: str) -> frozenset[int]:
    """The lines of ``filename`` inside a ``raise`` statement (empty when it cannot be read)."""
    try:
        tree = ast.parse(Path(filename).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError):
        return frozenset()
    return frozenset(line for node in ast.walk(tree) if isinstance(node, ast.Raise)
                     for line in range(node.lineno, (node.end_lineno or node.lineno) + 1))


def is_bad_input(exc: BaseException) -> bool:
    """Whether ``exc`` is the library refusing its input (exit 2) rather than a bug (exit 1).

    The library's own error types always are (an
    ``InputError``: the declared bounds of
    ``torch_ising._utils.bounds``, file formats, output folders, memory). Any other ValueError or
    TypeError is when the
    innermost frame of its traceback is a ``raise`` statement in the torch_ising package (an
    argument check); raised inside torch, numpy or Python, or by a call with wrong arguments,
    it is a bug.
    """

    if isinstance(exc, (InputError, OutputGuardError, FileFormatError, LearningDivergedError)):
        return True
    if not isinstance(exc, (ValueError, TypeError)):
        return False
    tb: TracebackType | None = exc.__traceback__
    if tb is None:
        return False
    while tb.tb_next is not None:
        tb = tb.tb_next
    filename = tb.tb_frame.f_code.co_filename
    try:
        inside = Path(filename).resolve().is_relative_to(_PACKAGE_DIR)
    except (OSError, ValueError):
        inside = False
    return inside and tb.tb_lineno in _raise_lines(filename)


class _LogFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        message = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"{record.levelname.lower()}: {message}"
        if record.levelno < logging.INFO:
            return f"debug: {record.name}: {message}"
        return message


def log_level(quiet: bool, verbose: int) -> int:
    """The level of the ``torch_ising`` loggers for ``--quiet`` / ``-v`` (INFO by default)."""
    return logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO


def _start_logging(level: int) -> logging.Handler:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_LogFormatter())
    package = logging.getLogger("torch_ising")
    package.addHandler(handler)
    package.setLevel(level)
    return handler


def _stop_logging(handler: logging.Handler) -> None:
    package = logging.getLogger("torch_ising")
    package.removeHandler(handler)
    package.setLevel(logging.NOTSET)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 on bad input, with the reason; 1 on a
    bug, with its traceback)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    # The exact command line, for the lock of an output folder to name its holder.
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    handler = _start_logging(log_level(args.quiet, args.verbose))
    try:
        return _run(args)
    finally:
        _stop_logging(handler)


def _run(args: argparse.Namespace) -> int:
    try:
        with sigterm_raises_system_exit():
            _sweep_output(args)
            return int(args.func(args) or 0)
    except (ValueError, TypeError) as exc:
        if not is_bad_input(exc):
            _report_bug(args.command, exc)
            return 1
        _report(args.command, str(exc), exc)
        return 2
    except OSError as exc:  # FileNotFoundError, PermissionError, a full disk, ...
        _report(args.command, _describe_os_error(exc), exc)
        return 2
    except KeyboardInterrupt as exc:
        _report(args.command, "interrupted; rerun the same command to continue from its last "
                              "checkpoint (train: add --resume)", exc)
        return 130
    except (MemoryError, RuntimeError) as exc:
        if not _is_allocation_failure(exc):
            _report_bug(args.command, exc)
            return 1
        _report(args.command, f"ran out of memory ({str(exc).splitlines()[0][:200] or 'no detail'}"
                              f"); use smaller sizes or fewer agents, networks or betas, or a "
                              f"machine with more memory", exc)
        return 2
    except Exception as exc:
        _report_bug(args.command, exc)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
