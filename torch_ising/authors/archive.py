"""Reading the authors' repository safely: its regular files, from a folder or an archive.

One job: give [`torch_ising.authors.convert`][] the files of the source, whatever it is (a
clone, a zip, a tar(.gz, .bz2, .xz) archive), as [`ArchiveEntry`][] objects read on
demand, and read ``.npz``/``.npy`` contents with ``allow_pickle=False``: a file that would
need pickles is refused by name and never unpickled. Nothing is extracted to disk; archive
members that are links or devices are skipped, and so are hidden folders (a clone's
``.git``). Every error is an [`AuthorsDataError`][] naming the file.
"""

from __future__ import annotations

import contextlib
import io
import os
import tarfile
import zipfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from collections.abc import Callable, Iterator

import numpy as np

from torch_ising._utils.io import FileFormatError

__all__ = ["AuthorsDataError", "ArchiveEntry", "source_entries", "folder_entries",
           "zip_entries", "tar_entries", "load_arrays", "load_array", "needs_pickles"]


class AuthorsDataError(FileFormatError):
    """The source cannot be converted, or the output folder cannot take the result; the
    message names every offending file. (Defined here, the lowest of the
    three modules.)"""


@dataclass(frozen=True)
class ArchiveEntry:
    """One regular file of the source: its path inside the source and how to read it."""

    parts: tuple[str, ...]          # path components relative to the source's top
    display: str                    # how messages name it (a path, or ARCHIVE:member)
    read: Callable[[], bytes]


def folder_entries(folder: Path, exclude: Path | None) -> Iterator[ArchiveEntry]:
    """The regular files under ``folder`` in sorted order, less hidden folders and
    ``exclude``."""
    # Hidden folders (.git of a clone) are the clone's own bookkeeping, not its content.
    for dirpath, dirnames, filenames in os.walk(folder):
        here = Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames if not d.startswith(".")
                             and (exclude is None or (here / d).resolve() != exclude))
        for name in sorted(filenames):
            path = here / name
            if path.is_file():
                yield ArchiveEntry(path.relative_to(folder).parts, str(path), path.read_bytes)


def zip_entries(archive: Path, zf: zipfile.ZipFile) -> Iterator[ArchiveEntry]:
    """The files of an open zip archive (read while ``zf`` is open), less hidden folders."""
    for info in zf.infolist():
        if info.is_dir():
            continue
        parts = PurePosixPath(info.filename).parts
        if any(p.startswith(".") for p in parts[:-1]):
            continue
        yield ArchiveEntry(parts, f"{archive}:{info.filename}",
                     lambda info=info: zf.read(info))


def tar_entries(archive: Path, tf: tarfile.TarFile) -> Iterator[ArchiveEntry]:
    """The regular files of an open tar archive (read while ``tf`` is open), less hidden
    folders."""
    for member in tf.getmembers():
        # Regular files only: links and devices could point anywhere; nothing is extracted.
        if not member.isfile():
            continue
        parts = PurePosixPath(member.name).parts
        parts = parts[1:] if parts and parts[0] == "." else parts
        if any(p.startswith(".") for p in parts[:-1]):
            continue
        yield ArchiveEntry(parts, f"{archive}:{member.name}",
                     lambda member=member: tf.extractfile(member).read())  # type: ignore


@contextlib.contextmanager
def source_entries(source: Path, exclude: Path | None = None
                   ) -> Iterator[tuple[str, list[ArchiveEntry]]]:
    """``(kind, entries)`` of ``source``: "folder", "zip" or "tar", and its regular files.

    Archives stay open (entries read from them) until the ``with`` block ends. ``exclude``:
    a folder inside a source folder to leave out (the output, when it lies in the source).
    Damaged archives raise what zipfile / tarfile raise; anything else is an
    [`AuthorsDataError`][].
    """
    if source.is_dir():
        yield "folder", list(folder_entries(source, exclude))
    elif zipfile.is_zipfile(source):
        with zipfile.ZipFile(source) as zf:
            yield "zip", list(zip_entries(source, zf))
    elif tarfile.is_tarfile(source):
        with tarfile.open(source, "r:*") as tf:
            yield "tar", list(tar_entries(source, tf))
    else:
        raise AuthorsDataError(f"--from {source}: neither a folder nor a zip or tar archive")


def load_arrays(entry: ArchiveEntry, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``keys`` of an ``.npz`` entry, read with ``allow_pickle=False``.

    Raises [`AuthorsDataError`][] naming the file when it is unreadable, lacks a key, or
    a key would need pickles (object arrays): nothing is ever unpickled.
    """
    try:
        data = np.load(io.BytesIO(entry.read()), allow_pickle=False)
        if isinstance(data, np.ndarray):
            raise AuthorsDataError(f"{entry.display}: a single .npy array, not an .npz archive")
        with data:
            missing = [k for k in keys if k not in data.files]
            if missing:
                raise AuthorsDataError(f"{entry.display}: missing array(s) {missing}; found "
                                       f"{sorted(data.files)}")
            return {k: data[k] for k in keys}
    except AuthorsDataError:
        raise
    except ValueError as exc:
        if "pickle" in str(exc):
            raise AuthorsDataError(f"{entry.display}: needs pickles to be read (refused, "
                                   f"never unpickled): {exc}") from None
        raise AuthorsDataError(f"{entry.display}: not a readable .npz archive ({exc})") from None
    except (zipfile.BadZipFile, OSError, EOFError, KeyError, tarfile.TarError) as exc:
        raise AuthorsDataError(f"{entry.display}: not a readable .npz archive ({exc})") from None


def load_array(entry: ArchiveEntry) -> np.ndarray:
    """The one array of an ``.npy`` entry, read with ``allow_pickle=False``."""
    try:
        arr = np.load(io.BytesIO(entry.read()), allow_pickle=False)
    except ValueError as exc:
        if "pickle" in str(exc):
            raise AuthorsDataError(f"{entry.display}: needs pickles to be read (refused, "
                                   f"never unpickled): {exc}") from None
        raise AuthorsDataError(f"{entry.display}: not a readable .npy array ({exc})") from None
    except (OSError, EOFError, tarfile.TarError, zipfile.BadZipFile) as exc:
        raise AuthorsDataError(f"{entry.display}: not a readable .npy array ({exc})") from None
    if not isinstance(arr, np.ndarray):
        arr.close()
        raise AuthorsDataError(f"{entry.display}: an .npz archive, expected one .npy array")
    return arr


def needs_pickles(entry: ArchiveEntry) -> bool:
    """Whether ``allow_pickle=False`` refuses the file (read only as far as that refusal)."""
    try:
        data = np.load(io.BytesIO(entry.read()), allow_pickle=False)
        if not isinstance(data, np.ndarray):
            with data:
                for key in data.files:
                    data[key]
    except ValueError as exc:
        return "pickle" in str(exc)
    except Exception:   # unreadable in other ways: it is skipped either way
        return False
    return False
