"""One run per output folder: an exclusive, non-blocking ``flock`` on ``FOLDER/.torch-ising.lock``.

One job: the lock [`torch_ising.runs.output_folder.OutputFolder`][] takes for the whole of a
run. A second run on the same folder stops at once with [`FolderLockedError`][], naming
the holder (pid, host, command line, start time, which the holder writes into the lock
file). The kernel drops a ``flock`` when its process dies, so a run killed with ``kill -KILL``
never leaves a stale lock; the lock file itself is removed on a clean exit. Within one
process the lock of a folder is shared (counted), so a guarded stage may call a guarded
command on its own folder. Without ``fcntl`` (not POSIX) the folder is used unlocked, with a
warning.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import socket
import threading
import warnings
from pathlib import Path

try:  # POSIX only; elsewhere the folder is used without a lock (see acquire_folder_lock).
    import fcntl
except ImportError:  # pragma: no cover - not on the platforms we test
    fcntl = None  # type: ignore[assignment]

from torch_ising.runs.errors import FolderLockedError, OutputGuardError

__all__ = ["LOCK_NAME", "acquire_folder_lock", "release_folder_lock", "timestamp"]

LOCK_NAME = ".torch-ising.lock"


def timestamp() -> str:
    """Now, local time with its UTC offset, to the second (what the lock and manifest record)."""
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")


class _HeldLock:
    """One open, flock-ed lock file and how many OutputFolder contexts of this process use it."""

    def __init__(self, fd: int | None, path: Path):
        self.fd, self.path, self.count = fd, path, 1


# Locks this process holds, by resolved folder. A flock conflicts even between two open files
# of one process, so a nested guard of the same folder (a pipeline stage calling a command in
# its own folder) shares the outer lock instead of failing against itself.
_HELD: dict[str, _HeldLock] = {}
_HELD_GUARD = threading.Lock()


def _read_holder(fd: int) -> str:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        raw = os.read(fd, 1 << 16).decode("utf-8", "replace")
        info = json.loads(raw)
    except (OSError, ValueError):
        return "holder not recorded yet (it has just started)"
    return (f"pid {info.get('pid')} on host {info.get('host')}, started {info.get('started')}: "
            f"{info.get('command')}")


def acquire_folder_lock(folder: Path, argv: str) -> str:
    """Take the lock of ``folder`` (which must exist), or share the one this process holds.

    ``argv``: the command line the lock file names for a second run. Returns the key to
    pass to [`release_folder_lock`][]. Raises [`FolderLockedError`][] when another
    process holds it, [`OutputGuardError`][] when the lock file cannot be created.
    """
    key = str(folder.resolve())
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None:
            held.count += 1
            return key
        if fcntl is None:  # pragma: no cover - no flock on this platform
            warnings.warn(f"no fcntl on this platform: {folder} is used without a lock",
                          stacklevel=2)
        fd = _lock_file(folder, argv) if fcntl is not None else None
        _HELD[key] = _HeldLock(fd, folder / LOCK_NAME)
        return key


def _lock_file(folder: Path, argv: str) -> int:
    path = folder / LOCK_NAME
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputGuardError(f"cannot create the lock file {path} "
                                   f"({exc.strerror or exc})") from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise FolderLockedError(
                f"{folder} is in use by another run ({holder}); two runs writing one "
                f"folder would mix their files: wait for it to finish or use another --out"
            ) from None
        # The holder removes the lock file as it leaves; if that happened between our
        # open and our flock, we locked an unlinked file: start again on the new one.
        try:
            same = os.path.samestat(os.stat(path), os.fstat(fd))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    info = {"pid": os.getpid(), "host": socket.gethostname(), "started": timestamp(),
            "command": argv, "folder": str(folder)}
    os.ftruncate(fd, 0)
    os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
    return fd


def release_folder_lock(key: str) -> None:
    """Give back one use of the lock ``key`` (from [`acquire_folder_lock`][]); the last use
    removes the lock file and drops the ``flock``."""
    with _HELD_GUARD:
        held = _HELD[key]
        held.count -= 1
        if held.count == 0:
            del _HELD[key]
            if held.fd is not None:
                # Unlink while still holding the lock, so no one can lock the old inode
                # and believe it holds the folder (see _lock_file).
                try:
                    os.unlink(held.path)
                except FileNotFoundError:
                    pass
                os.close(held.fd)
