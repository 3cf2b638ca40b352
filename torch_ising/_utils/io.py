"""Safe file input/output: plain ``.npz`` archives, atomic writes, never pickles.

Every file the library writes is a NumPy ``.npz`` archive of plain numeric/string arrays.
Settings travel as a JSON string under the key ``settings_json``. Files are written to a
temporary name in the same folder and renamed into place, so an interrupted run never leaves
a half-written file under the final name.

Temporary files are named ``.<name>.torch-ising-tmp-<pid>-<random>.tmp`` (hidden, ending in
``.tmp`` so ``*.tmp`` ignore rules match). They are removed on every exit path Python sees
(an exception, KeyboardInterrupt, and SIGTERM, which `sigterm_raises_system_exit`
turns into ``SystemExit``); what a ``kill -KILL`` or a power cut leaves behind carries the
writer's pid, so `sweep_temporary_files` can tell a dead writer's leftovers from a
running one's and remove them (every command does so before it writes). New files get the
usual permissions, ``0o666 & ~umask``.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import json
import os
import re
import secrets
import signal
import sys
import threading
import time
import zipfile
from pathlib import Path
from typing import IO, Any
from collections.abc import Iterable, Iterator, Mapping

import numpy as np

from torch_ising._utils.validation import InputError
from numpy.lib import format as npy_format
import stat as stat_

__all__ = ["save_npz_atomic", "load_npz", "settings_of", "atomic_write", "write_text_atomic",
           "FileFormatError", "require_real", "sweep_temporary_files", "temporary_path",
           "is_temporary_file", "sigterm_raises_system_exit", "TEMP_TAG",
           "check_input_file"]

#: Marks the library's temporary files: ``.<name>.torch-ising-tmp-<pid>-<hex>.tmp``.
TEMP_TAG = ".torch-ising-tmp-"
_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.torch-ising-tmp-(?P<pid>\d+)-(?P<tag>[0-9a-f]+)\.tmp$")
# Versions up to 0.1.0 used tempfile.mkstemp: "<name>.<8 random chars>.tmp", without a pid.
# Such a file is only swept once it is old enough that no writer can still be busy with it.
_LEGACY_RE = re.compile(r"^.+\.(npz|npy|md|json|png|pdf|svg)\.[a-z0-9_]{8}\.tmp$")
_LEGACY_AGE_S = 3600.0
_MAX_NAME = 255 - 64  # room for the tag, pid and suffix within a 255-byte file name
# Temporary files this process has open, so a sweep never removes its own live writes and an
# exit that skips the `except` below (a thread still writing at interpreter exit) cleans up.
_LIVE: set[str] = set()
_LIVE_LOCK = threading.Lock()


class FileFormatError(InputError):
    """A file is missing, corrupt, or not in the format this library expects."""


class NoSuchFileError(FileFormatError, FileNotFoundError):
    """An input file does not exist (both a FileFormatError and a FileNotFoundError, so
    callers catching either keep working)."""


def temporary_path(path: str | os.PathLike) -> Path:
    """A fresh temporary name beside ``path`` that `sweep_temporary_files` recognises."""
    path = Path(path)
    name = path.name[:_MAX_NAME]
    return path.parent / f".{name}{TEMP_TAG}{os.getpid()}-{secrets.token_hex(4)}.tmp"


def is_temporary_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is named like one of this library's temporary files."""
    return bool(_TEMP_RE.match(Path(path).name))


def _open_new(path: Path) -> tuple[int, Path]:
    """Create a new temporary file beside ``path``: (fd, name).

    ``os.open(..., 0o666)`` lets the kernel apply the umask (and any default ACL), so the file
    gets the permissions any new file there would get. ``tempfile.mkstemp`` would force 0600,
    and reading the umask with ``os.umask`` means setting it, which races with other threads.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) \
        | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = temporary_path(path)
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
        except OSError as exc:  # name the file the caller asked for, not our temporary
            raise type(exc)(exc.errno, exc.strerror, str(path)) from exc
    raise FileExistsError(errno.EEXIST, "could not find a free temporary name", str(path))


def _remove_quietly(path: str | os.PathLike) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


@atexit.register
def _remove_live_temporaries() -> None:  # pragma: no cover - runs at interpreter exit
    with _LIVE_LOCK:
        for tmp in list(_LIVE):
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        _LIVE.clear()


#: Seconds a SIGTERM'd process gets for its orderly exit before it is ended outright.
SIGTERM_GRACE_S = 1.5


def _watchdog(read_fd: int, done: threading.Event, grace: float) -> None:
    """Wait for the signal numbers Python's C-level handler writes to ``read_fd``; on SIGTERM
    end the process ``grace`` seconds later unless it ended by itself first (``done`` is
    not consulted then: a SIGTERM'd process exits, in order or not)."""
    try:
        _watch(read_fd, done, grace)
    finally:
        os.close(read_fd)


def _watch(read_fd: int, done: threading.Event, grace: float) -> None:
    while True:
        try:
            data = os.read(read_fd, 64)
        except OSError:
            return
        if not data:                       # the write end closed: the context is over
            return
        if signal.SIGTERM in data:
            # The deadline holds whatever the main thread does: stuck in native code (an
            # allocation, a long kernel) where Python signal handlers cannot run, or in the
            # interpreter's own teardown (torch's takes over a second on a loaded machine).
            # Stop then, as SIGTERM's default would; temporary files carry this pid and are
            # swept by the next run.
            time.sleep(grace)
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except (OSError, ValueError, AttributeError):
                    pass
            os._exit(128 + signal.SIGTERM)


@contextlib.contextmanager
def sigterm_raises_system_exit(grace: float = SIGTERM_GRACE_S) -> Iterator[None]:
    """While active, SIGTERM raises ``SystemExit(143)`` instead of killing the process at once,
    and the process ends within ``grace`` seconds of it whatever it is doing.

    The default action of SIGTERM ends the process without running ``finally`` blocks, so a
    write in progress would leave its temporary file behind (and a progress bar unclosed).
    As an exception, the usual cleanup runs on the way out. Python runs signal handlers only
    between bytecodes, so a main thread busy in native code (a huge allocation, one long
    torch kernel) would not see it: a watchdog thread, woken by the signal's C-level handler
    (``signal.set_wakeup_fd``), ends the process with status 143 if it is still running
    ``grace`` seconds later (the ``finally`` blocks of the orderly exit run within
    milliseconds; what the deadline cuts short is native code or the interpreter's teardown). Only
    installed from the main thread and only over the default
    handler: a handler the program set itself is kept.
    """
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def _raise(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    done = threading.Event()
    try:
        previous = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    except ValueError:                     # pragma: no cover - not the main interpreter
        os.close(read_fd)
        os.close(write_fd)
        previous, read_fd = None, -1
    if read_fd >= 0:
        threading.Thread(target=_watchdog, args=(read_fd, done, grace), daemon=True,
                         name="torch-ising SIGTERM watchdog").start()
    signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        done.set()
        if read_fd >= 0:
            signal.set_wakeup_fd(previous if previous is not None else -1)
            os.close(write_fd)             # the watchdog reads EOF and ends (it owns read_fd)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it is flushed, synced and renamed to
    ``path``, on any error (KeyboardInterrupt and SIGTERM included) it is removed, so ``path``
    is either the old file or the whole new one. The new file has mode ``0o666 & ~umask``."""
    path = Path(path)
    if str(path).strip() in ("", "."):
        raise ValueError(f"cannot write to {str(path)!r}: give a file name")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file name", str(path))
    with sigterm_raises_system_exit():
        fd, tmp = _open_new(path)
        with _LIVE_LOCK:
            _LIVE.add(os.path.abspath(tmp))
        try:
            with os.fdopen(fd, mode) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except OSError as exc:
            _remove_quietly(tmp)
            if exc.filename is None:   # a full disk on write(): name the file, not nothing
                raise type(exc)(exc.errno, exc.strerror or str(exc), str(path)) from exc
            raise
        except BaseException:
            _remove_quietly(tmp)
            raise
        finally:
            with _LIVE_LOCK:
                _LIVE.discard(os.path.abspath(tmp))


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (conservatively True when that cannot be told)."""
    if pid <= 0:
        return False
    if os.name != "posix":  # os.kill(pid, 0) would terminate the process on Windows
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists but belongs to someone else
        return True
    return True


def _is_stale(entry: os.DirEntry, now: float) -> bool:
    m = _TEMP_RE.match(entry.name)
    if m is not None:
        pid = int(m.group("pid"))
        if pid == os.getpid():
            # Same pid: ours if we are writing it right now, else left by an earlier process
            # that had the same pid (common in containers, where each run may be pid 1).
            with _LIVE_LOCK:
                return os.path.abspath(entry.path) not in _LIVE
        return not _pid_alive(pid)
    if _LEGACY_RE.match(entry.name):
        try:
            return now - entry.stat(follow_symlinks=False).st_mtime > _LEGACY_AGE_S
        except OSError:
            return False
    return False


def sweep_temporary_files(folder: str | os.PathLike, *, depth: int = 0) -> list[Path]:
    """Remove the temporary files that dead writers left in ``folder``; returns what went.

    A file counts when it has this library's temporary name (see `TEMP_TAG`) and the
    process whose pid it carries no longer runs, or when it is an old-style temporary
    (``<name>.XXXXXXXX.tmp``, no pid) older than an hour. Live writes of other processes are
    left alone, so this is safe while another run writes to the same folder. ``depth``:
    also sweep sub-folders that many levels down (symlinks are not followed). A missing
    folder, or entries that cannot be read or removed, are skipped silently.
    """
    removed: list[Path] = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for entry in entries:
        try:
            if entry.is_dir(follow_symlinks=False):
                if depth > 0:
                    removed += sweep_temporary_files(entry.path, depth=depth - 1)
                continue
            if entry.is_file(follow_symlinks=False) and _is_stale(entry, now):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see `atomic_write`)."""
    with atomic_write(path, "w") as fh:
        fh.write(text)
    return Path(path)


def save_npz_atomic(path: str | os.PathLike, arrays: Mapping[str, Any],
                    settings: Mapping[str, Any] | None = None) -> Path:
    """Write ``arrays`` (and optional JSON-serialisable ``settings``) to ``path`` atomically.

    Arrays must be numeric, boolean or string: object arrays are refused because reading
    them back would need pickle.
    """
    payload: dict[str, np.ndarray] = {}
    for key, value in arrays.items():
        if hasattr(value, "detach"):
            value = value.detach().cpu().numpy()
        arr = np.asarray(value)
        if arr.dtype == object:
            raise TypeError(f"array {key!r} has dtype object; only plain arrays can be saved")
        payload[key] = arr
    if settings is not None:
        payload["settings_json"] = np.asarray(json.dumps(dict(settings), sort_keys=True))
    with atomic_write(path, "wb") as fh:
        _write_npz(fh, payload)
    return Path(path)


#: The time stamp of every member of the archives written here (zip's earliest), so the same
#: arrays always give the same bytes (``np.savez_compressed`` stamps the current time).
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def _write_npz(fh: IO, payload: Mapping[str, np.ndarray]) -> None:
    """``np.savez_compressed`` with fixed member time stamps and order: byte-identical files
    for identical arrays (read back by ``np.load`` as any ``.npz``)."""

    with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_DEFLATED,
                         allowZip64=True) as zf:
        for key, arr in payload.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o600 << 16
            with zf.open(info, "w", force_zip64=True) as member:
                npy_format.write_array(member, np.asanyarray(arr), allow_pickle=False)


def require_real(name: str, array: Any, where: str | os.PathLike | None = None) -> np.ndarray:
    """``array`` as a numpy array of real numbers (integer or floating dtype), else an error.

    Complex, string, boolean, object or structured arrays are refused instead of being cast
    (NumPy or torch would drop imaginary parts with only a warning, or fail later with a
    message about ufuncs). ``where`` (a file) is named in the message.
    """
    arr = np.asarray(array)
    if arr.dtype.kind not in "iuf":
        prefix = f"{where}: " if where is not None else ""
        raise FileFormatError(f"{prefix}{name} must hold real numbers, got dtype {arr.dtype} "
                              f"({_KIND_NAMES.get(arr.dtype.kind, 'not numbers')}); "
                              f"the file is not one this library wrote or expects")
    return arr


_KIND_NAMES = {"c": "complex numbers", "U": "strings", "S": "byte strings", "b": "booleans",
               "O": "Python objects", "V": "structured records", "M": "dates", "m": "durations"}


def check_input_file(path: str | os.PathLike, what: str = "file") -> Path:
    """``path`` as a Path if it is a readable regular file (symbolic links followed); else a
    [`FileFormatError`][] naming it and what is wrong: no such file, a folder, a loop of
    symbolic links, no permission, ... (``what``: the kind of file expected)."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise NoSuchFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise FileFormatError(f"{path}: {exc.strerror or exc} (expected a {what})") from None

    if stat_.S_ISDIR(st.st_mode):
        raise FileFormatError(f"{path}: is a folder, not a {what}")
    if not stat_.S_ISREG(st.st_mode):
        raise FileFormatError(f"{path}: not a regular file (expected a {what})")
    if not os.access(path, os.R_OK):
        raise FileFormatError(f"{path}: permission denied (expected a readable {what})")
    return path


def load_npz(path: str | os.PathLike, required: tuple[str, ...] = (),
             real: Iterable[str] | bool = ()) -> dict[str, np.ndarray]:
    """Read a ``.npz`` file with pickles disabled; check that ``required`` keys are present.

    ``real``: keys whose arrays must hold real numbers (see `require_real`) when they
    are present; ``True`` means every array but ``settings_json``. Raises
    `FileFormatError` naming the file for anything missing, corrupt or foreign.
    """
    path = check_input_file(path, ".npz archive")
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):   # a .npy array: not an archive
            raise FileFormatError(f"{path}: a single .npy array, not a .npz archive of named "
                                  f"arrays; give the .npz file")
        with loaded as data:
            out = {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        if isinstance(exc, FileFormatError):
            raise
        raise FileFormatError(f"{path}: not a readable .npz archive ({exc})") from exc
    missing = [key for key in required if key not in out]
    if missing:
        raise FileFormatError(f"{path}: missing array(s) {missing}; found {sorted(out)}")
    keys = [k for k in out if k != "settings_json"] if real is True else list(real or ())
    for key in keys:
        if key in out:
            require_real(key, out[key], path)
    return out


def settings_of(data: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Decode the ``settings_json`` entry of a loaded archive ({} when absent)."""
    if "settings_json" not in data:
        return {}
    try:
        return json.loads(str(data["settings_json"]))
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"settings_json is not valid JSON ({exc})") from exc
