"""The ``torch-ising`` command line: one subcommand per stage of the paper.

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds an
``argparse`` parser whose ``func`` attribute runs the command. Modules are listed here.

Values every command shares are checked here, once, at parse time (so no command can forget
them): ``--seed`` must be an integer in 0 .. 2^63 - 1, ``--device`` a device this machine has,
and path arguments (``--out``, ``--reference``, input files, ...) must not be empty (an
empty string would otherwise mean the current folder). Before a command runs, the temporary
files that interrupted runs left in its output folder are swept
(:func:`torch_ising._utils.io.sweep_temporary_files`), and SIGTERM is turned into an orderly exit.

Exit status: 0 done; 2 the command could not run as asked, with one line that says why and
what to do (bad value, unusable path or file, too little memory); 130 interrupted (Ctrl-C),
143 terminated (SIGTERM, within 2 s whatever the run is doing); 1 a bug: an exception the
library did not raise as a check of its input, printed with its traceback and a line saying
so. ``TORCH_ISING_TRACEBACK=1`` adds the full traceback to the one-line messages too.

Bad input is what the library's checks refuse: an
:class:`~torch_ising._utils.validation.InputError` (the declared bounds of
:mod:`torch_ising._utils.bounds`, file formats, output folders, memory), a ValueError or
TypeError raised by torch_ising's own code, or an error of the operating system (naming the
path). The same exception types raised inside numpy, torch or Python itself are bugs.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence

from torch_ising._utils.io import sigterm_raises_system_exit, sweep_temporary_files
from torch_ising._utils.validation import check_device, check_seed

# One module per subcommand; each defines ``register(subparsers) -> None``.
COMMAND_MODULES: list[str] = [
    "torch_ising.commands.train",
    "torch_ising.commands.lattice_correlations",
    "torch_ising.commands.learn_networks",
    "torch_ising.commands.heat_capacity",
    "torch_ising.commands.reproduce",
    "torch_ising.commands.authors_data",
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


def _harden(parser: argparse.ArgumentParser) -> None:
    """Put the shared checks on one subcommand's ``--seed``, ``--device`` and path arguments."""
    for action in parser._actions:
        if action.dest == "seed" and action.type in (None, int):
            action.type = _seed_arg
        elif action.dest == "device" and action.type in (None, str):
            action.type = _device_arg
        elif action.dest in PATH_DESTS or action.type is Path:
            action.type = _non_empty(action.type)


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
    if removed and not getattr(args, "quiet", False):
        print(f"torch-ising {args.command}: removed {len(removed)} temporary file(s) left by an "
              f"interrupted run", file=sys.stderr)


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
    hint = _OS_HINTS.get(exc.errno, "check the path and that it can be read or written")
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


_PACKAGE_DIR = str(Path(__file__).resolve().parent)


def _is_validated(exc: BaseException) -> bool:
    """Whether ``exc`` is a refusal of bad input (exit 2) rather than a bug (exit 1)."""
    from torch_ising._utils.validation import InputError

    if isinstance(exc, InputError):
        return True
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    # A ValueError / TypeError whose raise statement is in this package is one of its checks.
    return tb is not None and str(Path(tb.tb_frame.f_code.co_filename).resolve()).startswith(
        _PACKAGE_DIR)


def _report_bug(command: str, exc: BaseException) -> None:
    traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)
    print(f"torch-ising {command}: this is a bug in torch-ising, not a problem with your "
          f"input ({type(exc).__name__}); please report it with the traceback above",
          file=sys.stderr)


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
        with sigterm_raises_system_exit():
            _sweep_output(args)
            return int(args.func(args) or 0)
    except (ValueError, TypeError) as exc:
        if not _is_validated(exc):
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
    except Exception as exc:  # anything else the library did not raise on purpose
        _report_bug(args.command, exc)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
