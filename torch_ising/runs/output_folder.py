"""Guarded output folders: one lock, one manifest, and checks made before any computation.

Every long command writes into a folder it guards with [`OutputFolder`][] (a command whose
``--out`` is a file guards that file's folder):

* **Lock.** ``fcntl.flock`` on ``FOLDER/.torch-ising.lock``, non-blocking, held for the whole
  run ([`torch_ising.runs.folder_lock`][]). A second run on the same folder stops at once with
  [`FolderLockedError`][torch_ising.runs.errors.FolderLockedError], naming the holder (pid, host,
  command line, start time). The
  kernel drops a ``flock`` when its process dies, so a run killed with ``kill -KILL`` never
  leaves a stale lock; the lock file itself is removed on a clean exit.
* **Writability.** The folder is created and a probe file written and removed before the lock
  is taken, so a read-only or otherwise unwritable folder fails before any computation.
* **Manifest.** ``FOLDER/.torch-ising-manifest.json`` records, for each output file (key: its
  path relative to the folder, POSIX spelling), the command and settings that produced it and
  the sha256 of each input it was made from (and, once written, the file's own sha256).
  [`OutputFolder.check`][] refuses to touch a file recorded with other settings, naming
  each setting that differs with its old and new value; ``overwrite=True`` (``--overwrite``)
  or a new folder is the way out.
* **Inputs are not outputs.** An output path that is an input (same path after resolving
  symlinks, or the same file through a hard link) is refused.

This module's one job is the guard itself (the folder, its manifest and what may be written
there). [`check_memory`][torch_ising.runs.memory.check_memory], the other preflight check (arrays
larger than the machine's
memory give a clear error before computing), lives in [`torch_ising.runs.memory`][], the lock in
[`torch_ising.runs.folder_lock`][], the errors in [`torch_ising.runs.errors`][].

The API is general (file names relative to the folder, plain-JSON settings, labelled inputs)
so that any stage writer can share the same lock and manifest.
"""

from __future__ import annotations

import hashlib
import json
import os
import shlex
import sys
import tempfile
from pathlib import Path
from typing import Any
from collections.abc import Callable, Iterable, Mapping

from torch_ising.runs.folder_lock import (
    LOCK_NAME,
    acquire_folder_lock,
    release_folder_lock,
    timestamp,
)
from torch_ising.runs.errors import (
    OutputGuardError,
    SettingsConflictError,
)
from torch_ising._utils.io import write_text_atomic

__all__ = ["OutputFolder", "MANIFEST_NAME", "MANIFEST_FORMAT", "file_sha256", "same_file",
           "command_line", "DEFAULT_HINT"]

MANIFEST_NAME = ".torch-ising-manifest.json"
MANIFEST_FORMAT = "torch-ising output manifest v1"
# What the command-line user can do about a conflict; library callers pass their own hint.
DEFAULT_HINT = "pass --overwrite to replace it, or use another --out folder"


# ----- small helpers ------------------------------------------------------------------------
def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """Hex sha256 of a file's content, read in chunks (inputs may be large)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether two paths name one file: equal after resolving symlinks and ``..``, or (both
    existing) the same inode, which also catches hard links."""
    pa, pb = Path(a), Path(b)
    if pa.resolve() == pb.resolve():
        return True
    try:
        return os.path.samefile(pa, pb)
    except OSError:            # one of them does not exist (yet): not the same file
        return False


def command_line(args: Any = None) -> str:
    """The command line to name in a lock: ``args.argv`` (set by the CLI) or ``sys.argv``."""
    argv = getattr(args, "argv", None)
    if argv is not None:
        return "torch-ising " + shlex.join(str(a) for a in argv)
    return shlex.join(sys.argv)


def _jsonable(value: Any) -> Any:
    """The value as it reads back from JSON, so stored and fresh settings compare alike
    (tuples become lists, paths strings)."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


def _show(value: Any, limit: int = 80) -> str:
    text = "absent" if value is None else repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


# ----- the guard ----------------------------------------------------------------------------
class OutputFolder:
    """Context manager guarding one output folder for the length of a run.

    ``with OutputFolder(path, command="train", overwrite=False) as folder:`` creates the
    folder, checks it is writable, takes its lock (or raises
    [`FolderLockedError`][torch_ising.runs.errors.FolderLockedError]), and
    gives access to the manifest:

    * [`check`][] before computing: for each file the run will write, raises
      [`SettingsConflictError`][] if the file exists and was made by other settings, or
      is one of the run's inputs;
    * [`claim`][] just before writing files (records what makes them) and [`written`][]
      just after (records their sha256).

    Args:
        path: the folder (created with its parents).
        command: what is writing (recorded with each file, and a difference if it changes).
        overwrite: replace files made by other settings instead of refusing.
        argv: the command line to name in the lock (default: this process's).
        hint: what the user can do about a conflict, appended to its message.
    """

    def __init__(self, path: str | os.PathLike, *, command: str, overwrite: bool = False,
                 argv: str | None = None, hint: str = DEFAULT_HINT):
        self.path = Path(path)
        self.command = command
        self.overwrite = bool(overwrite)
        self.argv = argv if argv is not None else shlex.join(sys.argv)
        self.hint = hint
        self._key: str | None = None
        self._hash_cache: dict[tuple[str, int, int], str] = {}

    # -- entering and leaving ---------------------------------------------------------------
    @property
    def lock_path(self) -> Path:
        return self.path / LOCK_NAME

    @property
    def manifest_path(self) -> Path:
        return self.path / MANIFEST_NAME

    def __enter__(self) -> OutputFolder:
        self._prepare()
        self._acquire()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._release()

    def _prepare(self) -> None:
        """Create the folder and prove a file can be written there, before any computation."""
        folder = self.path
        if folder.exists() and not folder.is_dir():
            raise OutputGuardError(f"output folder {folder} exists and is not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputGuardError(f"cannot create output folder {folder}: "
                                   f"{exc.strerror or exc}; choose a --out you can write to"
                                   ) from exc
        try:
            fd, probe = tempfile.mkstemp(prefix=".torch-ising-probe-", suffix=".tmp",
                                         dir=folder)
            try:
                os.write(fd, b"probe")
            finally:
                os.close(fd)
                os.unlink(probe)
        except OSError as exc:
            raise OutputGuardError(f"output folder {folder} is not writable "
                                   f"({exc.strerror or exc}); choose a --out you can write to"
                                   ) from exc

    def _acquire(self) -> None:
        self._key = acquire_folder_lock(self.path, self.argv)

    def _release(self) -> None:
        if self._key is not None:
            release_folder_lock(self._key)
            self._key = None

    def _require_lock(self) -> None:
        if self._key is None:
            raise RuntimeError("use OutputFolder as a context manager (with ... as folder:)")

    # -- the manifest -----------------------------------------------------------------------
    def file(self, name: str) -> Path:
        """The path of output ``name`` (relative to the folder)."""
        return self.path / name

    def entries(self) -> dict[str, dict[str, Any]]:
        """The manifest's records, read from disk each time (a nested guard of this folder
        may have added some)."""
        path = self.manifest_path
        if not path.is_file():
            return {}
        try:
            doc = json.loads(path.read_text())
            if not isinstance(doc, dict) or doc.get("format") != MANIFEST_FORMAT \
                    or not isinstance(doc.get("files"), dict):
                raise ValueError(f"format is not {MANIFEST_FORMAT!r}")
        except (OSError, ValueError) as exc:
            if self.overwrite:          # asked to replace what is here: start a new record
                return {}
            raise OutputGuardError(
                f"{path} is not a readable torch-ising manifest ({exc}); it records which "
                f"settings made the files in {self.path}: restore it, remove it, or pass "
                f"--overwrite") from exc
        return doc["files"]

    def entry(self, name: str) -> dict[str, Any] | None:
        """The record of output ``name``, or None."""
        return self.entries().get(name)

    def _save(self, files: Mapping[str, Any]) -> None:
        doc = {"format": MANIFEST_FORMAT, "folder_note": "written by torch-ising; records "
               "what made each file here", "files": dict(sorted(files.items()))}
        write_text_atomic(self.manifest_path, json.dumps(doc, indent=1, sort_keys=True) + "\n")

    def input_hashes(self, inputs: Mapping[str, str | os.PathLike] | None
                     ) -> dict[str, dict[str, str]]:
        """``{label: {"path", "sha256"}}`` for labelled input files (hashes cached by path,
        size and mtime, since a command checks and then records the same inputs)."""
        out: dict[str, dict[str, str]] = {}
        for label, p in (inputs or {}).items():
            path = Path(p)
            try:
                st = path.stat()
            except OSError as exc:
                raise FileNotFoundError(f"{label} {path}: {exc.strerror or exc}") from exc
            key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
            if key not in self._hash_cache:
                self._hash_cache[key] = file_sha256(path)
            out[label] = {"path": str(path), "sha256": self._hash_cache[key]}
        return out

    def _refuse_input_as_output(self, name: str,
                                inputs: Mapping[str, str | os.PathLike] | None) -> None:
        target = self.file(name)
        for label, p in (inputs or {}).items():
            if same_file(p, target):
                raise OutputGuardError(f"output {target} is also the input {label} ({p}): the "
                                       f"run would replace its own input; choose another --out")

    @staticmethod
    def differences(old: Mapping[str, Any], new: Mapping[str, Any], *,
                    old_inputs: Mapping[str, Any] | None = None,
                    new_inputs: Mapping[str, Any] | None = None,
                    only_old_keys: bool = False,
                    tolerate: Mapping[str, Callable[[Any, Any], bool]] | None = None
                    ) -> list[tuple[str, Any, Any]]:
        """``(setting, old value, new value)`` for each difference between two records.

        Inputs compare by sha256 only (the same content under another path is the same
        input). ``only_old_keys``: compare only the settings ``old`` knows (an older file
        records fewer). ``tolerate[key](old, new)`` True lets that difference pass.
        """
        old, new = _jsonable(dict(old)), _jsonable(dict(new))
        keys = sorted(old) if only_old_keys else sorted(set(old) | set(new))
        out = []
        for k in keys:
            a, b = old.get(k), new.get(k)
            if a != b and not (tolerate and k in tolerate and tolerate[k](a, b)):
                out.append((k, a, b))
        if old_inputs is not None and new_inputs is not None:
            for label in sorted(set(old_inputs) | set(new_inputs)):
                a = (old_inputs.get(label) or {}).get("sha256")
                b = (new_inputs.get(label) or {}).get("sha256")
                if a != b:
                    out.append((f"input {label} (sha256)", a, b))
        return out

    def check(self, name: str, settings: Mapping[str, Any],
              inputs: Mapping[str, str | os.PathLike] | None = None, *,
              legacy: Callable[[Path], Mapping[str, Any] | None] | None = None,
              tolerate: Mapping[str, Callable[[Any, Any], bool]] | None = None) -> str:
        """May this run write output ``name``? Call before computing.

        Returns "absent" (no such file), "same" (made by these settings and inputs, and its
        content still the sha256 recorded when it was written) or "replace" (made otherwise,
        changed since, or unrecorded, and ``overwrite`` is set). Raises
        [`SettingsConflictError`][] naming each differing setting otherwise, and
        [`OutputGuardError`][] if an input is this output.

        ``legacy(path)``: the settings a file records itself, for a file the manifest does not
        know (written before manifests existed); None if it cannot tell, and the file is then
        treated as foreign.
        """
        self._require_lock()
        self._refuse_input_as_output(name, inputs)
        path = self.file(name)
        new_inputs = self.input_hashes(inputs)
        if path.is_dir():
            raise OutputGuardError(f"output {path} is a folder, not a file")
        if not path.exists():
            return "absent"          # a record whose file is gone protects nothing
        record = self.entry(name)
        if record is None:
            found = legacy(path) if legacy is not None else None
            if found is None:
                if self.overwrite:
                    return "replace"
                raise SettingsConflictError(
                    f"{path} exists, but {self.manifest_path.name} in that folder has no "
                    f"record of what made it, so this run leaves it untouched: {self.hint}")
            diffs = self.differences(found, settings, only_old_keys=True, tolerate=tolerate)
        else:
            diffs = self.differences(record.get("settings", {}), settings,
                                     old_inputs=record.get("inputs", {}), new_inputs=new_inputs,
                                     tolerate=tolerate)
            if record.get("command") != self.command:
                diffs.insert(0, ("command", record.get("command"), self.command))
        if not diffs and record is not None and record.get("sha256") \
                and file_sha256(path) != record["sha256"]:
            # Same settings, but the file is not what this command wrote: a rerun must not
            # count it as done (nor serve it to the commands that read it).
            if self.overwrite:
                return "replace"
            raise SettingsConflictError(
                f"{path} was changed after it was written (its sha256 is not the one "
                f"{self.manifest_path.name} recorded); it is left untouched. To go on: "
                f"restore it, delete it to compute it again, or pass --overwrite to replace it",
                [("sha256", record["sha256"], file_sha256(path))])
        if not diffs:
            return "same"
        if self.overwrite:
            return "replace"
        detail = "; ".join(f"{k}: {_show(a)} then, {_show(b)} now" for k, a, b in diffs)
        raise SettingsConflictError(f"{path} was made with other settings ({detail}); it is "
                                    f"left untouched. To go on: rerun with the same settings, "
                                    f"{self.hint}", diffs)

    def claim(self, names: Iterable[str], settings: Mapping[str, Any],
              inputs: Mapping[str, str | os.PathLike] | None = None) -> None:
        """Record that this run is about to write ``names`` with ``settings`` from ``inputs``.

        Recorded *before* writing, so every file a guarded run writes is in the manifest,
        even if the run dies between the file and the record of its hash.
        """
        self._require_lock()
        files = dict(self.entries())
        record = {"command": self.command, "settings": _jsonable(dict(settings)),
                  "inputs": self.input_hashes(inputs), "sha256": None, "written": None}
        for name in names:
            files[name] = dict(record)
        self._save(files)

    def written(self, names: Iterable[str]) -> None:
        """Record the sha256 and time of files just written (after [`claim`][])."""
        self._require_lock()
        files = dict(self.entries())
        for name in names:
            if name not in files:
                raise KeyError(f"{name} was not claimed before being written")
            files[name] = dict(files[name], sha256=file_sha256(self.file(name)),
                               written=timestamp())
        self._save(files)

    def verify(self, name: str) -> bool:
        """Whether output ``name`` exists with the content recorded for it (for caches)."""
        record = self.entry(name)
        path = self.file(name)
        return bool(record and record.get("sha256") and path.is_file()
                    and file_sha256(path) == record["sha256"])

    def forget(self, names: Iterable[str]) -> None:
        """Drop the records of ``names`` (files the caller has removed)."""
        self._require_lock()
        files = dict(self.entries())
        for name in names:
            files.pop(name, None)
        self._save(files)
