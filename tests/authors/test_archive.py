"""Reading the authors' repository (torch_ising.authors.archive): entries of folders, zip and
tar archives, and pickle-free loading; the conversion itself is tested in test_authors_data.py."""

from __future__ import annotations

import io
import pickle
import tarfile
import zipfile

import numpy as np
import pytest

from torch_ising.authors.archive import (
    AuthorsDataError,
    load_array,
    load_arrays,
    needs_pickles,
    source_entries,
)

FILES = {"Network/files/a.npz": None, "Network/readme.txt": b"seven", ".git/HEAD": b"ref"}


def _npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, h=np.arange(3.0), J=np.eye(3))
    return buf.getvalue()


def _tree(tmp_path):
    root = tmp_path / "repo"
    for rel, content in FILES.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(_npz() if content is None else content)
    return root


def _names(entries):
    return sorted("/".join(e.parts) for e in entries)


def test_folder_zip_and_tar_give_the_same_entries_without_hidden_folders(tmp_path):
    root = _tree(tmp_path)
    zpath, tpath = tmp_path / "repo.zip", tmp_path / "repo.tar.gz"
    with zipfile.ZipFile(zpath, "w") as zf:
        for rel in FILES:
            zf.write(root / rel, rel)
    with tarfile.open(tpath, "w:gz") as tf:
        for rel in FILES:
            tf.add(root / rel, rel)
        link = tarfile.TarInfo("Network/link.npz")        # a symlink member: skipped
        link.type, link.linkname = tarfile.SYMTYPE, "/etc/passwd"
        tf.addfile(link)
    expected = ["Network/files/a.npz", "Network/readme.txt"]
    for source, kind in ((root, "folder"), (zpath, "zip"), (tpath, "tar")):
        with source_entries(source) as (found, entries):
            assert found == kind and _names(entries) == expected
            arrays = load_arrays(next(e for e in entries if e.parts[-1] == "a.npz"), ("h",))
            np.testing.assert_array_equal(arrays["h"], np.arange(3.0))
            assert str(source) in entries[0].display


def test_a_folder_can_be_left_out(tmp_path):
    root = _tree(tmp_path)
    with source_entries(root, exclude=(root / "Network" / "files").resolve()) as (_, entries):
        assert _names(entries) == ["Network/readme.txt"]


def test_anything_else_is_refused(tmp_path):
    other = tmp_path / "notes.txt"
    other.write_text("neither")
    with pytest.raises(AuthorsDataError, match="neither a folder nor a zip or tar"):
        with source_entries(other):
            pass


def _entry(tmp_path, name, content):
    (tmp_path / name).write_bytes(content)
    with source_entries(tmp_path) as (_, entries):
        return next(e for e in entries if e.parts == (name,))


def test_pickles_are_refused_by_name_never_loaded(tmp_path):
    buf = io.BytesIO()
    np.save(buf, np.array([{"J": 1}], dtype=object), allow_pickle=True)
    entry = _entry(tmp_path, "objects.npy", buf.getvalue())
    assert needs_pickles(entry)
    with pytest.raises(AuthorsDataError, match="objects.npy: needs pickles"):
        load_array(entry)
    raw = _entry(tmp_path, "raw.npz", pickle.dumps({"J": [[0.0]]}))
    with pytest.raises(AuthorsDataError, match="raw.npz: "):
        load_arrays(raw, ("J",))


def test_wrong_kind_or_missing_keys_are_named(tmp_path):
    npz = _entry(tmp_path, "a.npz", _npz())
    assert not needs_pickles(npz)
    with pytest.raises(AuthorsDataError, match=r"a.npz: missing array\(s\) \['m1'\]"):
        load_arrays(npz, ("h", "m1"))
    with pytest.raises(AuthorsDataError, match="an .npz archive, expected one .npy array"):
        load_array(npz)
    buf = io.BytesIO()
    np.save(buf, np.arange(7))
    npy = _entry(tmp_path, "b.npy", buf.getvalue())
    np.testing.assert_array_equal(load_array(npy), np.arange(7))
    with pytest.raises(AuthorsDataError, match="a single .npy array, not an .npz archive"):
        load_arrays(npy, ("h",))
