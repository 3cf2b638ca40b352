"""Safe file input/output: plain ``.npz`` archives, atomic writes, never pickles.

Every file the library writes is a NumPy ``.npz`` archive of plain numeric/string arrays.
Settings travel as a JSON string under the key ``settings_json``. Files are written to a
temporary name in the same folder and renamed into place, so an interrupted run never leaves
a half-written file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import IO, Any, Iterator, Mapping

import numpy as np

__all__ = ["save_npz_atomic", "load_npz", "settings_of", "atomic_write", "write_text_atomic",
           "FileFormatError"]


class FileFormatError(ValueError):
    """A file is missing, corrupt, or not in the format this library expects."""


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success it is flushed, synced and renamed to
    ``path``, on any error it is removed, so ``path`` is either the old file or the whole new
    one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write`)."""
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
        np.savez_compressed(fh, **payload)
    return Path(path)


def load_npz(path: str | os.PathLike, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read a ``.npz`` file with pickles disabled; check that ``required`` keys are present.

    Raises :class:`FileFormatError` naming the file for anything missing, corrupt or foreign.
    """
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            out = {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise FileFormatError(f"{path}: not a readable .npz archive ({exc})") from exc
    missing = [key for key in required if key not in out]
    if missing:
        raise FileFormatError(f"{path}: missing array(s) {missing}; found {sorted(out)}")
    return out


def settings_of(data: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Decode the ``settings_json`` entry of a loaded archive ({} when absent)."""
    if "settings_json" not in data:
        return {}
    try:
        return json.loads(str(data["settings_json"]))
    except json.JSONDecodeError as exc:
        raise FileFormatError(f"settings_json is not valid JSON ({exc})") from exc
