"""The output-folder guard (torch_ising.runs.output_folder): lock, writability, manifest."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from torch_ising.runs import output_folder as of
from torch_ising.runs.output_folder import (
    MANIFEST_FORMAT,
    MANIFEST_NAME,
    OutputFolder,
    file_sha256,
    same_file,
)
from torch_ising.runs.folder_lock import LOCK_NAME
from torch_ising.runs.errors import FolderLockedError, OutputGuardError, SettingsConflictError

SETTINGS = {"seed": 3, "steps": 10, "sizes": [4, 8]}


def _holder(folder: Path) -> subprocess.Popen:
    """A second process that takes the folder's lock, says so, and holds it until stdin
    closes (flock conflicts only between processes here: one process shares its own)."""
    code = textwrap.dedent(f"""
        import sys
        from torch_ising.runs.output_folder import OutputFolder
        with OutputFolder({str(folder)!r}, command="holder", argv="holder --test"):
            print("held", flush=True)
            sys.stdin.read()
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))
    assert proc.stdout.readline().strip() == "held", proc.stderr.read()
    return proc


def _write(folder: OutputFolder, name: str, settings=SETTINGS, inputs=None, text="data"):
    folder.claim([name], settings, inputs)
    folder.file(name).write_text(text)
    folder.written([name])


# ----- the lock ---------------------------------------------------------------------------
def test_second_process_is_refused_at_once_naming_the_holder(tmp_path):
    out = tmp_path / "out"
    proc = _holder(out)
    try:
        with pytest.raises(FolderLockedError) as info:
            with OutputFolder(out, command="test"):
                pytest.fail("entered a folder another process holds")
        msg = str(info.value)
        assert f"pid {proc.pid}" in msg and "holder --test" in msg and "started" in msg
        assert str(out) in msg and "--out" in msg
        assert isinstance(info.value, ValueError)       # the CLI's exit-status-2 path
    finally:
        proc.stdin.close()
        assert proc.wait(timeout=60) == 0
    assert not (out / LOCK_NAME).exists()                # a clean exit removes the lock file
    with OutputFolder(out, command="test"):              # and the folder is free again
        assert json.loads((out / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (out / LOCK_NAME).exists()


def test_lock_of_a_killed_process_is_free(tmp_path):
    out = tmp_path / "out"
    proc = _holder(out)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    assert (out / LOCK_NAME).exists()          # left behind by kill -KILL, but not held
    with OutputFolder(out, command="test"):
        pass


def test_nested_guard_of_one_folder_in_one_process_shares_the_lock(tmp_path):
    with OutputFolder(tmp_path, command="outer") as outer:
        with OutputFolder(tmp_path / "." , command="inner") as inner:
            _write(inner, "a.txt")
        assert (tmp_path / LOCK_NAME).exists()       # still held by the outer guard
        _write(outer, "b.txt")
        assert sorted(outer.entries()) == ["a.txt", "b.txt"]   # re-read, nothing lost
    assert not (tmp_path / LOCK_NAME).exists()


def test_manifest_needs_the_context(tmp_path):
    with pytest.raises(RuntimeError, match="context manager"):
        OutputFolder(tmp_path, command="x").claim(["a"], {})


# ----- writability --------------------------------------------------------------------------
def test_unwritable_folder_is_refused_naming_it(unwritable_dir):
    with pytest.raises(OutputGuardError) as info:
        with OutputFolder(unwritable_dir, command="test"):
            pytest.fail("entered an unwritable folder")
    assert str(unwritable_dir) in str(info.value)


def test_folder_that_cannot_take_a_file_is_refused(tmp_path, monkeypatch):
    # Works as root too: the probe's write is what fails (as on a read-only file system).
    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(of.tempfile, "mkstemp", refuse)
    with pytest.raises(OutputGuardError, match="is not writable.*Permission denied"):
        with OutputFolder(tmp_path, command="test"):
            pass


def test_out_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputGuardError, match="not a folder"):
        with OutputFolder(f, command="test"):
            pass


# ----- the manifest -------------------------------------------------------------------------
def test_manifest_records_settings_inputs_and_hashes(tmp_path):
    inp = tmp_path / "input.bin"
    inp.write_bytes(b"abc")
    out = tmp_path / "out"
    with OutputFolder(out, command="cmd") as folder:
        assert folder.check("sub/r.txt", SETTINGS, {"--in": inp}) == "absent"
        (out / "sub").mkdir()
        _write(folder, "sub/r.txt", inputs={"--in": inp})
    doc = json.loads((out / MANIFEST_NAME).read_text())
    assert doc["format"] == MANIFEST_FORMAT
    rec = doc["files"]["sub/r.txt"]
    assert rec["command"] == "cmd" and rec["settings"] == SETTINGS
    assert rec["inputs"]["--in"]["sha256"] == file_sha256(inp)
    assert rec["sha256"] == file_sha256(out / "sub" / "r.txt")
    assert not list(out.glob("*.tmp"))               # written atomically: no leftovers
    with OutputFolder(out, command="cmd") as folder:
        assert folder.verify("sub/r.txt")
        (out / "sub" / "r.txt").write_text("changed")
        assert not folder.verify("sub/r.txt")


def test_other_settings_are_refused_naming_each_difference(tmp_path):
    with OutputFolder(tmp_path, command="cmd") as folder:
        _write(folder, "r.txt")
        assert folder.check("r.txt", dict(SETTINGS)) == "same"
        # Tuples and lists read alike from JSON: no false difference.
        assert folder.check("r.txt", dict(SETTINGS, sizes=(4, 8))) == "same"
        with pytest.raises(SettingsConflictError) as info:
            folder.check("r.txt", dict(SETTINGS, seed=4, extra=True))
    msg = str(info.value)
    assert "seed: 3 then, 4 now" in msg and "extra: absent then, True now" in msg
    assert "--overwrite" in msg and "left untouched" in msg
    assert info.value.differences == [("extra", None, True), ("seed", 3, 4)]
    assert (tmp_path / "r.txt").read_text() == "data"


def test_other_command_and_tolerated_differences(tmp_path):
    with OutputFolder(tmp_path, command="cmd") as folder:
        _write(folder, "r.txt")
    with OutputFolder(tmp_path, command="other") as folder:
        with pytest.raises(SettingsConflictError, match="command: 'cmd' then, 'other' now"):
            folder.check("r.txt", SETTINGS)
    with OutputFolder(tmp_path, command="cmd") as folder:
        grow = {"steps": lambda old, new: new >= old}
        assert folder.check("r.txt", dict(SETTINGS, steps=20), tolerate=grow) == "same"
        with pytest.raises(SettingsConflictError, match="steps"):
            folder.check("r.txt", dict(SETTINGS, steps=5), tolerate=grow)


def test_overwrite_replaces_and_missing_files_are_free(tmp_path):
    with OutputFolder(tmp_path, command="cmd") as folder:
        _write(folder, "r.txt")
    with OutputFolder(tmp_path, command="cmd", overwrite=True) as folder:
        assert folder.check("r.txt", dict(SETTINGS, seed=9)) == "replace"
    (tmp_path / "r.txt").unlink()
    with OutputFolder(tmp_path, command="cmd") as folder:   # a record without its file
        assert folder.check("r.txt", dict(SETTINGS, seed=9)) == "absent"


def test_inputs_compare_by_content(tmp_path):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    a.write_bytes(b"same")
    b.write_bytes(b"same")
    with OutputFolder(tmp_path / "out", command="cmd") as folder:
        _write(folder, "r.txt", inputs={"FILES[0]": a})
        assert folder.check("r.txt", SETTINGS, {"FILES[0]": b}) == "same"   # other path
        b.write_bytes(b"different")
        with pytest.raises(SettingsConflictError, match=r"input FILES\[0\] \(sha256\)"):
            folder.check("r.txt", SETTINGS, {"FILES[0]": b})
        with pytest.raises(SettingsConflictError, match=r"FILES\[1\]"):
            folder.check("r.txt", SETTINGS, {"FILES[0]": a, "FILES[1]": a})


def test_unrecorded_file_is_refused_unless_it_says_what_made_it(tmp_path):
    (tmp_path / "old.npz").write_text("from before manifests")
    with OutputFolder(tmp_path, command="cmd") as folder:
        with pytest.raises(SettingsConflictError, match="no record of what made it"):
            folder.check("old.npz", SETTINGS)
        own = lambda path: {"seed": 3}      # noqa: E731 - what the file itself records
        assert folder.check("old.npz", SETTINGS, legacy=own) == "same"
        with pytest.raises(SettingsConflictError, match="seed: 3 then, 5 now"):
            folder.check("old.npz", dict(SETTINGS, seed=5), legacy=own)
    with OutputFolder(tmp_path, command="cmd", overwrite=True) as folder:
        assert folder.check("old.npz", SETTINGS) == "replace"


def test_output_that_is_an_input_is_refused(tmp_path):
    net = tmp_path / "net.npz"
    net.write_bytes(b"input")
    link = tmp_path / "link.npz"
    link.symlink_to(net)
    hard = tmp_path / "hard.npz"
    os.link(net, hard)
    assert same_file(link, net) and same_file(hard, net)
    assert not same_file(tmp_path / "nope.npz", net)
    with OutputFolder(tmp_path, command="cmd") as folder:
        for name, given in (("net.npz", net), ("net.npz", link), ("hard.npz", net),
                            ("net.npz", tmp_path / "sub" / ".." / "net.npz")):
            with pytest.raises(OutputGuardError, match="its own input"):
                folder.check(name, SETTINGS, {"FILES[0]": given})
    assert net.read_bytes() == b"input"


def test_corrupt_manifest_is_a_clear_error(tmp_path):
    (tmp_path / MANIFEST_NAME).write_text("{not json")
    (tmp_path / "r.txt").write_text("x")
    with OutputFolder(tmp_path, command="cmd") as folder:
        with pytest.raises(OutputGuardError, match=MANIFEST_NAME):
            folder.check("r.txt", SETTINGS)
    with OutputFolder(tmp_path, command="cmd", overwrite=True) as folder:
        assert folder.check("r.txt", SETTINGS) == "replace"
        _write(folder, "r.txt")
    assert json.loads((tmp_path / MANIFEST_NAME).read_text())["format"] == MANIFEST_FORMAT
