import numpy as np
import pytest

from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of


def test_round_trip_with_settings(tmp_path):
    path = save_npz_atomic(tmp_path / "sub" / "a.npz", {"x": np.arange(5), "names": np.array(["a", "b"])},
                           settings={"seed": 3, "sizes": [4, 8]})
    data = load_npz(path, required=("x",))
    assert data["x"].tolist() == [0, 1, 2, 3, 4]
    assert settings_of(data) == {"seed": 3, "sizes": [4, 8]}
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temporary left behind


def test_refuses_object_arrays_and_reports_corrupt_files(tmp_path):
    with pytest.raises(TypeError, match="object"):
        save_npz_atomic(tmp_path / "b.npz", {"x": np.array([{}], dtype=object)})
    assert not (tmp_path / "b.npz").exists()
    bad = tmp_path / "c.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(FileFormatError, match="not a readable"):
        load_npz(bad)
    with pytest.raises(FileFormatError, match="no such file"):
        load_npz(tmp_path / "missing.npz")
    save_npz_atomic(tmp_path / "d.npz", {"x": np.zeros(2)})
    with pytest.raises(FileFormatError, match="missing array"):
        load_npz(tmp_path / "d.npz", required=("h", "J"))


def test_pickled_content_is_never_loaded(tmp_path):
    path = tmp_path / "p.npz"
    np.savez(path, x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FileFormatError):
        load_npz(path)


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    from torch_ising._utils.io import atomic_write, write_text_atomic
    path = write_text_atomic(tmp_path / "r.md", "old")
    with pytest.raises(RuntimeError):
        with atomic_write(path, "w") as fh:
            fh.write("half of the new")
            raise RuntimeError("interrupted")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.md"]


# --- temporary files: names, permissions, cleanup on every exit path, sweeping ------------

import os
import signal
import subprocess
import sys
import time

from torch_ising._utils.io import (
    TEMP_TAG,
    atomic_write,
    is_temporary_file,
    require_real,
    sweep_temporary_files,
    temporary_path,
)

# A writer that stops half-way through a write and waits to be killed.
_WRITER = """
import sys, time
from torch_ising._utils.io import atomic_write
with atomic_write(sys.argv[1]) as fh:
    fh.write(b"half of the file")
    fh.flush()
    print("writing", flush=True)
    time.sleep(120)
"""


def _start_writer(target):
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(target)], stdout=subprocess.PIPE,
                            env=dict(os.environ))  # inherits PYTHONPATH: the same library
    assert proc.stdout.readline() == b"writing\n"
    return proc


def test_temporary_names_are_recognised_and_carry_the_pid(tmp_path):
    tmp = temporary_path(tmp_path / "a.npz")
    assert tmp.parent == tmp_path and tmp.name.startswith(".a.npz" + TEMP_TAG)
    assert f"-{os.getpid()}-" in tmp.name and tmp.name.endswith(".tmp")  # *.tmp ignore rules
    assert is_temporary_file(tmp) and not is_temporary_file(tmp_path / "a.npz")


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640)])
def test_new_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = save_npz_atomic(tmp_path / "u.npz", {"x": np.zeros(2)})
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == mode  # mkstemp made 0600 whatever the umask


def test_kill_mid_write_leaves_a_temporary_that_the_next_run_sweeps(tmp_path):
    target = tmp_path / "out.npz"
    proc = _start_writer(target)
    try:
        (tmp,) = list(tmp_path.iterdir())
        assert is_temporary_file(tmp) and f"-{proc.pid}-" in tmp.name
        assert sweep_temporary_files(tmp_path) == []  # a live writer's file is kept
    finally:
        proc.kill()
        proc.wait()
    assert tmp.exists() and not target.exists()  # SIGKILL: nothing could clean up
    # The next run of a command on that folder sweeps it before writing.
    from torch_ising.cli import main
    net = tmp_path / "in" / "net.npz"
    net.parent.mkdir()
    np.savez(net, h=np.zeros(3), J=np.triu(np.full((3, 3), 0.1), 1))
    assert main(["heat-capacity", str(net), "--exact", "--betas", "2", "--out", str(target),
                 "--quiet"]) == 0
    # left: the input, the result and the folder guard's manifest (no temporary file)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".torch-ising-manifest.json", "in",
                                                          "out.npz"]


def test_sigterm_mid_write_removes_the_temporary(tmp_path):
    proc = _start_writer(tmp_path / "out.npz")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []


def test_keyboard_interrupt_mid_write_removes_the_temporary(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(tmp_path / "k.npz") as fh:
            fh.write(b"x")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_sweep_rules(tmp_path):
    dead = tmp_path / ".a.npz.torch-ising-tmp-999999999-0011aabb.tmp"  # no such pid
    mine = tmp_path / f".b.npz.torch-ising-tmp-{os.getpid()}-00aa.tmp"  # same pid, not live
    legacy_old, legacy_new = tmp_path / "c.npz.ab_cd123.tmp", tmp_path / "d.npz.xy_zz999.tmp"
    user = tmp_path / "notes.tmp"
    nested = tmp_path / "sub" / "deeper" / ".e.md.torch-ising-tmp-999999999-ff.tmp"
    nested.parent.mkdir(parents=True)
    for p in (dead, mine, legacy_old, legacy_new, user, nested):
        p.write_bytes(b"")
    two_hours_ago = time.time() - 7200
    os.utime(legacy_old, (two_hours_ago, two_hours_ago))
    assert sorted(sweep_temporary_files(tmp_path)) == sorted([dead, mine, legacy_old])
    assert legacy_new.exists() and user.exists() and nested.exists()
    assert sweep_temporary_files(tmp_path, depth=1) == []  # nested is two levels down
    assert sweep_temporary_files(tmp_path, depth=2) == [nested]
    assert sweep_temporary_files(tmp_path / "missing") == []
    with atomic_write(tmp_path / "live.npz") as fh:  # our own write in progress is kept
        assert sweep_temporary_files(tmp_path) == []
        fh.write(b"done")
    assert (tmp_path / "live.npz").read_bytes() == b"done"


def test_atomic_write_refuses_a_folder_or_an_empty_name(tmp_path):
    with pytest.raises(IsADirectoryError):
        save_npz_atomic(tmp_path, {"x": np.zeros(1)})
    with pytest.raises(ValueError, match="file name"):
        save_npz_atomic("", {"x": np.zeros(1)})
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bad,word", [(np.array([1 + 2j]), "complex"),
                                      (np.array(["0.5"]), "strings"),
                                      (np.array([True]), "booleans")])
def test_arrays_that_must_be_real_refuse_complex_strings_and_booleans(tmp_path, bad, word):
    path = tmp_path / "f.npz"
    np.savez(path, h=bad, names=np.array(["a"]))
    with pytest.raises(FileFormatError, match=rf"f\.npz: h must hold real numbers.*{word}"):
        load_npz(path, real=("h",))
    with pytest.raises(FileFormatError, match="h must hold real"):
        load_npz(path, real=True)
    assert load_npz(path, real=("absent",))["h"].shape == (1,)  # only named keys are checked
    assert require_real("x", np.arange(3)).dtype.kind == "i"
