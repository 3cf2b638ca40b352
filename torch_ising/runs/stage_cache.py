"""A cache of named stages, each keyed by what made it and checked against what it wrote.

[`Stages`][] runs a stage's function once and caches its JSON summary in
``DIR/stages/<name>.json`` with its key (the preset, the stage's settings, the digests of the
stages it reads) and the sha256 of every file it wrote; a rerun with the same key and intact
outputs takes the summary from the cache. Used by ``torch-ising reproduce``
([`torch_ising.reproduction`][]); it knows nothing of what the stages compute, so any
multi-stage run over one output folder can use it.
"""

from __future__ import annotations

import logging
import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
from torch_ising._utils.io import write_text_atomic
from torch_ising.runs.output_folder import file_sha256
import shutil
import hashlib
import threading
import os

logger = logging.getLogger(__name__)

__all__ = ["Stages", "finished_under_other_settings"]


class Stages:
    """Runs named stages, caching each one's summary in ``DIR/stages/<name>.json`` together
    with everything that made it and everything it wrote.

    ``preset``: a dataclass (its fields go into every key, its ``name`` into the log), for
    instance a [`torch_ising.reproduction.presets.Preset`][].

    A stage's cache key is the preset, the stage's own settings (backend, the reference data's
    content hash, ...) and the output digests of the stages it reads (``after``), so a stage
    whose inputs changed reruns, and so does everything downstream of it. The cache records the
    sha256 of every file under the stage's ``outputs`` (paths or glob patterns relative to DIR;
    a folder means every file in it): a missing or changed output reruns the stage (a changed
    file is removed first, so the stage's own resume cannot pick it up). A stage whose key
    changed (or that was interrupted under another key) has its outputs removed before it
    reruns, so nothing made with other settings is mixed in.
    """

    def __init__(self, out: Path, preset: Any, quiet: bool) -> None:

        self.out, self.preset, self.quiet = out, preset, quiet
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.log_path = out / "stage-log.txt"
        self._write = write_text_atomic
        self.events: list[tuple[str, str, float]] = []
        self._digests: dict[str, str] = {}
        self._log(f"run start preset={preset.name}")

    def _log(self, line: str) -> None:
        with open(self.log_path, "a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}\n")

    def log(self, line: str) -> None:
        """Append ``line``, timestamped, to ``DIR/stage-log.txt`` (for the caller's own events)."""
        self._log(line)

    def _say(self, line: str) -> None:
        if not self.quiet:
            logger.info(line)

    def _files(self, outputs: tuple[str, ...]) -> list[Path]:
        """Every file under the output patterns (dot files: locks and manifests, skipped)."""
        found: set[Path] = set()
        for pattern in outputs:
            for path in self.out.glob(pattern):
                if path.is_dir():
                    found.update(f for f in path.rglob("*") if f.is_file())
                elif path.is_file():
                    found.add(path)
        return sorted(f for f in found if not any(part.startswith(".")
                                                  for part in f.relative_to(self.out).parts))

    def _hashes(self, outputs: tuple[str, ...]) -> dict[str, str]:

        return {f.relative_to(self.out).as_posix(): file_sha256(f) for f in self._files(outputs)}

    def _clear(self, outputs: tuple[str, ...]) -> None:

        for pattern in outputs:
            for path in self.out.glob(pattern):
                if path.is_dir():
                    shutil.rmtree(path)
                elif path.exists():
                    path.unlink()

    def _stale_outputs(self, recorded: dict[str, str]) -> list[str]:
        """Recorded outputs that are missing or changed (changed ones are removed)."""

        stale = []
        for rel, digest in recorded.items():
            path = self.out / rel
            if not path.is_file():
                stale.append(f"{rel} missing")
            elif file_sha256(path) != digest:
                stale.append(f"{rel} changed")
                path.unlink()
        return stale

    def digest(self, name: str) -> str:
        """Content digest of stage ``name``'s outputs and summary (what downstream reads)."""
        return self._digests[name]

    def run(self, name: str, fn: Callable[[], dict], settings: dict | None = None,
            outputs: tuple[str, ...] = (), after: tuple[str, ...] = ()) -> dict:
        """The summary of stage ``name``: from the cache when its key and outputs still hold,
        else ``fn()`` (then cached). ``after``: stages (already run) whose results it reads."""

        path = self.dir / f"{name}.json"
        key = {"preset": asdict(self.preset), **(settings or {}),
               "upstream": {u: self.digest(u) for u in after}}
        key = json.loads(json.dumps(key, default=str))
        stored: dict = {}
        if path.is_file():
            try:
                stored = json.loads(path.read_text())
            except json.JSONDecodeError:
                stored = {}
        summary = None
        if stored.get("settings") == key and stored.get("summary") is not None:
            stale = self._stale_outputs(stored.get("outputs", {}))
            if not stale:
                summary = stored["summary"]
                self.events.append((name, "cached", 0.0))
                self._log(f"stage {name} cached")
                self._say(f"[{name}] cached")
            else:
                shown = ", ".join(stale[:3]) + (f" and {len(stale) - 3} more"
                                                if len(stale) > 3 else "")
                self._log(f"stage {name} outputs stale: {shown}")
                self._say(f"[{name}] outputs stale ({shown}): rerunning")
        elif stored and stored.get("settings") != key:
            # Made (or begun) under other settings: its files must not feed this run.
            self._clear(outputs)
            what = ", ".join(_changed(stored.get("settings") or {}, key))
            self._log(f"stage {name} changed ({what}): outputs removed")
            self._say(f"[{name}] changed since it last ran ({what}): rerunning")
        if summary is None:
            earlier = _earlier_seconds(path, stored, key)
            self._write(path, json.dumps({"settings": key, "summary": None,
                                          "status": "running", "started_at": time.time(),
                                          "earlier_seconds": earlier}))
            self._say(f"[{name}] running ...")
            start = time.perf_counter()
            with _Heartbeat(path):
                summary = json.loads(json.dumps(fn(), default=_jsonable))
            seconds = time.perf_counter() - start
            stored = {"settings": key, "summary": summary, "outputs": self._hashes(outputs),
                      "seconds": round(earlier + seconds, 2),
                      "this_run_seconds": round(seconds, 2)}
            self._write(path, json.dumps(stored))
            self.events.append((name, "ran", seconds))
            self._log(f"stage {name} ran {seconds:.1f} s")
            self._say(f"[{name}] done in {seconds:.1f} s")
        self._digests[name] = hashlib.sha256(json.dumps(
            [stored.get("outputs", {}), summary], sort_keys=True).encode()).hexdigest()
        return summary

    def seconds(self, name: str) -> float:
        """Wall seconds the stage ``name`` took (read from its cache file; 0 when it has not
        run): its last run, plus the runs of it that were interrupted under the same key
        (each counted to its last heartbeat, within [`HEARTBEAT_SECONDS`][])."""
        path = self.dir / f"{name}.json"
        return float(json.loads(path.read_text()).get("seconds", 0.0)) if path.is_file() else 0.0


#: how often a running stage touches its cache file: an interrupted run's time is counted to
#: the last touch
HEARTBEAT_SECONDS = 30.0


class _Heartbeat:
    """Touches ``path`` every [`HEARTBEAT_SECONDS`][] while a stage runs (a daemon thread),
    so a later run can tell how long an interrupted one worked."""

    def __init__(self, path: Path) -> None:
        self.path, self._stop = path, threading.Event()
        self._thread = threading.Thread(target=self._beat, daemon=True)

    def _beat(self) -> None:
        while not self._stop.wait(HEARTBEAT_SECONDS):
            try:
                os.utime(self.path)
            except OSError:
                pass

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _earlier_seconds(path: Path, stored: dict, key: dict) -> float:
    """Seconds already spent on this stage under ``key`` by runs that were interrupted: the
    stored running record's earlier total plus its start to its last heartbeat."""
    if stored.get("settings") != key or stored.get("status") != "running":
        return 0.0
    earlier = float(stored.get("earlier_seconds", 0.0))
    started = stored.get("started_at")
    if started is None:
        return earlier
    return earlier + max(0.0, path.stat().st_mtime - float(started))


def finished_under_other_settings(out: Path, preset: Any, settings: dict[str, Any]
                                  ) -> dict[str, list[str]]:
    """Stage name -> what differs, for every finished stage cached in ``out/stages/`` (by
    [`Stages`][]) whose key holds another preset or other values of ``settings`` (the
    run-wide choices of the user, e.g. the backend), where its key has them. Reads only:
    the caller decides whether such results may be replaced."""
    found: dict[str, list[str]] = {}
    want = json.loads(json.dumps({"preset": asdict(preset), **settings}, default=str))
    for path in sorted((Path(out) / "stages").glob("*.json")):
        try:
            stored = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        key = stored.get("settings") if isinstance(stored, dict) else None
        if not isinstance(key, dict) or stored.get("summary") is None:
            continue
        old = {k: key[k] for k in want if k in key}
        new = {k: want[k] for k in old}
        if old != new:
            found[path.stem] = _changed(old, new)
    return found


def _changed(old: dict, new: dict) -> list[str]:
    """What differs between two stage keys, named: settings, preset fields, upstream stages."""
    names = []
    for k in sorted(set(old) | set(new)):
        if old.get(k) == new.get(k):
            continue
        if k in ("preset", "upstream") and isinstance(old.get(k), dict) \
                and isinstance(new.get(k), dict):
            inner = sorted(j for j in set(old[k]) | set(new[k]) if old[k].get(j) != new[k].get(j))
            names += [f"{'preset ' if k == 'preset' else 'upstream stage '}{j}" for j in inner]
        else:
            names.append(k)
    return names


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)
