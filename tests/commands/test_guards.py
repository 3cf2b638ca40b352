"""The hostile cases of release 0.1's guards review, one test each: a rerun verifies what it
reuses, no result is replaced unasked, counts are bounded where they are declared, errors
name the flag or the path, and a bug is told apart from bad input."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_ising.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _code(argv: list[str]) -> int:
    """The exit status of ``torch-ising argv`` run in this process (argparse's refusals raise
    SystemExit(2), the others return it)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.fixture
def reference(tmp_path) -> Path:
    path = tmp_path / "pc.npy"
    np.save(path, np.linspace(0.45, 0.7, 97))
    return path


def _learn(out: Path, reference: Path, *extra: str) -> list[str]:
    return ["learn-networks", "--sizes", "3", "--networks", "1", "--steps", "2",
            "--sweeps-per-unit", "5", "--quiet", "--backend", "torch", "--reference",
            str(reference), "--out", str(out), *extra]


def _last_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line.strip()]
    return lines[-1] if lines else ""


# --- a rerun verifies what it reuses ----------------------------------------------------------

def test_learn_networks_rerun_refuses_an_edited_network_file(tmp_path, reference, capsys):
    out = tmp_path / "run"
    assert main(_learn(out, reference)) == 0
    net = out / "n03-net0.npz"
    data = dict(np.load(net))
    data["J"] = data["J"] * 2                       # an edit after the run wrote the file
    np.savez(net, **data)
    edited = net.read_bytes()
    capsys.readouterr()
    assert main(_learn(out, reference)) == 2        # was: "N=3: already done", exit 0
    err = capsys.readouterr().err
    assert str(net) in err and "changed after it was written" in err and "--overwrite" in err
    assert net.read_bytes() == edited               # left untouched
    # heat-capacity, reading it, refuses too (it was the changed file that it would serve)
    assert main(_learn(out, reference, "--overwrite")) == 0   # recomputed
    assert net.read_bytes() != edited
    assert main(_learn(out, reference)) == 0        # and now it is the recorded one again


@pytest.mark.filterwarnings("ignore:reference data .*no authors' agents:UserWarning")
def test_reproduce_refuses_results_of_another_preset_unless_overwrite(tmp_path, monkeypatch,
                                                                       capsys):
    from torch_ising.reproduction import PRESETS, pipeline
    from torch_ising.runs.errors import SettingsConflictError

    out = tmp_path / "R"
    (out / "stages").mkdir(parents=True)
    # a finished stage of a --preset smoke run, as the stage cache records it
    record = {"settings": {"preset": dataclasses.asdict(PRESETS["smoke"]), "upstream": {}},
              "summary": {"source": "shipped"}, "outputs": {}, "seconds": 1.0}
    text = json.dumps(record)
    (out / "stages" / "lattice.json").write_text(text)
    ran = []
    monkeypatch.setattr(pipeline, "_walk", lambda r: ran.append(r) or {})
    empty = tmp_path / "no-data"
    empty.mkdir()
    with pytest.raises(SettingsConflictError, match="other settings.*preset name.*lattice"):
        pipeline.reproduce("quick", out, reference_data=empty, quiet=True)
    assert not ran and (out / "stages" / "lattice.json").read_text() == text
    assert _code(["reproduce", "--preset", "quick", "--out", str(out), "--quiet",
                  "--reference-data", str(empty)]) == 2
    assert "--overwrite" in capsys.readouterr().err and not ran
    # the same preset continues; --overwrite lets the stage cache replace the old results
    pipeline.reproduce("smoke", out, reference_data=empty, quiet=True)
    pipeline.reproduce("quick", out, reference_data=empty, quiet=True, overwrite=True)
    assert len(ran) == 2


def test_reproduce_checks_the_backend_before_any_stage(tmp_path, capsys):
    out = tmp_path / "R"
    assert _code(["reproduce", "--preset", "smoke", "--out", str(out), "--backend", "bogus",
                  "--quiet"]) == 2
    assert "--backend: unknown backend 'bogus'" in capsys.readouterr().err
    assert not out.exists()                          # was: two stages and 11 files first


# --- counts bounded where they are declared -------------------------------------------------

@pytest.mark.parametrize("argv,flag", [
    (["lattice-correlations", "--size", "4", "--sweeps", str(2 ** 63)], "--sweeps"),
    (["lattice-correlations", "--size", "4", "--warmup", str(2 ** 64)], "--warmup"),
    (["train", "--env", "acrobot", "--hidden", "1", "--trials", str(2 ** 63)], "--trials"),
    (["train", "--env", "acrobot", "--hidden", "1", "--sweeps", str(10 ** 30)], "--sweeps"),
    (["train", "--env", "acrobot", "--hidden", str(10 ** 20)], "--hidden"),
    (["learn-networks", "--sizes", "3", "--steps", str(10 ** 19)], "--steps"),
    (["learn-networks", "--sizes", "3", "--sweeps-per-unit", str(2 ** 70)], "--sweeps-per-unit"),
    (["learn-networks", "--sizes", "3", "--learning-rate", "1e20"], "--learning-rate"),
    (["lattice-correlations", "--size", "4", "--beta", "1e400"], "--beta"),
    (["lattice-correlations", "--size", "4", "--beta", "nan"], "--beta"),
    (["train", "--env", "acrobot", "--hidden", "1", "--trials", "0"], "--trials"),
    (["learn-networks", "--sizes", "3", "--steps", "0"], "--steps"),
    (["reproduce", "--plan", "--cores", "0"], "--cores"),
    (["reproduce", "--plan", "--cores", "-4"], "--cores"),
])
def test_counts_past_their_declared_bounds_are_refused_naming_the_flag(tmp_path, capsys, argv,
                                                                        flag):
    out = tmp_path / "o"
    start = time.monotonic()
    code = _code(argv + ["--out", str(out / "x.npz" if "lattice" in argv[0] else out)])
    assert code == 2 and time.monotonic() - start < 10
    err = capsys.readouterr().err
    assert f"argument {flag}:" in _last_line(err) and "Traceback" not in err
    assert not out.exists()


def test_totals_that_cannot_finish_are_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert _code(["train", "--env", "acrobot", "--hidden", "1", "--trials", str(10 ** 7),
                  "--sweeps", str(10 ** 7), "--out", str(out), "--quiet"]) == 2
    assert "--trials 10000000 x --sweeps 10000000" in capsys.readouterr().err
    assert _code(["learn-networks", "--sizes", "64", "--steps", str(10 ** 6),
                  "--sweeps-per-unit", str(10 ** 6), "--out", str(out), "--quiet"]) == 2
    assert "sweeps in all, more than the 10^12" in capsys.readouterr().err
    assert not out.exists()


def test_bounds_are_one_declaration_for_the_flags_and_the_api():
    from torch_ising._utils.bounds import BOUNDS, MAX_SWEEPS, bounds_table
    from torch_ising._utils.validation import InputError
    from torch_ising.agents.training import TrainingConfig
    from torch_ising.cli import build_parser
    from torch_ising.lattice.correlations import simulate

    with pytest.raises(InputError, match=r"^--trials must be in 1 \.\. 10\^12"):
        TrainingConfig(env="acrobot", sizes=(1,), trials=0)
    with pytest.raises(InputError, match=r"^n_agents \(--agents\) must be a whole number"):
        TrainingConfig(env="acrobot", sizes=(1,), n_agents=2.5)
    with pytest.raises(InputError, match=r"--sweeps must be in 1 \.\. 10\^12"):
        simulate(4, sweeps=MAX_SWEEPS + 1, warmup=0, quiet=True)
    helps = {a.dest: a.help for p in build_parser()._subparsers._group_actions[0].choices.values()
             for a in p._actions}
    assert "[1 .. 10^12]" in helps["sweeps_per_unit"] and "[> 0 .. 10^3]" in helps["learning_rate"]
    assert all(f"`{b.flag}`" in bounds_table() for b in BOUNDS.values())


def test_train_hidden_is_preflighted_before_any_topology_is_built(tmp_path, capsys, monkeypatch):
    from torch_ising.model import topology

    def built(*args, **kwargs):
        raise AssertionError("a topology was built before the memory check")

    monkeypatch.setattr(topology, "embodied", built)
    out = tmp_path / "t"
    start = time.monotonic()
    assert main(["train", "--env", "acrobot", "--hidden", "100000", "--agents", "2",
                 "--out", str(out), "--quiet"]) == 2
    assert time.monotonic() - start < 10
    err = capsys.readouterr().err
    assert "--hidden" in err and "of memory for its arrays" in err and not out.exists()


def test_a_huge_replicas_is_reported_as_replicas(tmp_path, capsys):
    assert main(["lattice-correlations", "--size", "20", "--warmup", "0", "--sweeps", "1",
                 "--replicas", str(10 ** 9), "--out", str(tmp_path / "x.npz"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "--replicas 1000000000" in err and "fewer --replicas" in err


# --- divergence guard --------------------------------------------------------------------------

def test_learning_past_the_parameter_bound_stops_naming_the_setting_and_step():
    from torch_ising.learning.learner import CriticalLearner, LearningDivergedError
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import fully_connected

    refs = torch.full((1, 4, 3), 0.6, dtype=torch.float64)
    learner = CriticalLearner(IsingParams.zeros(1, fully_connected(4)), refs,
                              learning_rate=1e4, exact=True)
    before = learner.params
    with pytest.raises(LearningDivergedError, match=r"step 1: .*exceed 1000.*--learning-rate"):
        learner.step()
    assert learner.params is before and learner.step_count == 0   # nothing diverged is kept


# --- files and paths ------------------------------------------------------------------------

def test_reference_data_variable_naming_no_folder_is_an_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("TORCH_ISING_REFERENCE_DATA", str(tmp_path / "nonexistent"))
    out = tmp_path / "R"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]) == 2
    assert "TORCH_ISING_REFERENCE_DATA=" in capsys.readouterr().err and not out.exists()


def test_agents_load_only_as_the_body_they_state(tmp_path):
    from torch_ising.agents.embodied import EmbodiedAgents

    agents = EmbodiedAgents.new("mountain-car", 1, 2, torch.Generator().manual_seed(0))
    mc = tmp_path / "ref" / "mountain-car"
    paths = agents.save(mc)
    with pytest.raises(ValueError, match="trained in 'mountain-car' cannot be loaded as "
                                         "'acrobot'"):
        EmbodiedAgents.load(paths, env="acrobot")
    # the authors' files state their body by their folder (no settings inside)
    for p in paths:
        data = {k: v for k, v in np.load(p).items() if k in ("h", "J")}
        np.savez(p, **data, m_target=np.zeros(7), c_reference=np.zeros((7, 6)))
    with pytest.raises(ValueError, match="'mountain-car' folder cannot be loaded as 'acrobot'"):
        EmbodiedAgents.from_authors(mc, env="acrobot", n_hidden=1)
    assert EmbodiedAgents.from_authors(mc, env="mountain-car", n_hidden=1).n_agents == 2


def test_input_files_name_what_is_wrong_with_them(tmp_path, capsys):
    npy, folder, loop = tmp_path / "a.npy", tmp_path / "x.npz", tmp_path / "loop.npz"
    np.save(npy, np.zeros(3))
    folder.mkdir()
    os.symlink(loop, loop)
    for path, word in ((npy, "a single .npy array, not a .npz archive"),
                       (folder, "is a folder"),
                       (loop, "Too many levels of symbolic links")):
        assert main(["heat-capacity", str(path), "--exact", "--out", str(tmp_path / "o.npz"),
                     "--quiet"]) == 2
        err = capsys.readouterr().err
        assert word in err and str(path) in err and "Traceback" not in err, err
    assert not (tmp_path / "o.npz").exists()


def test_reference_errors_name_the_flag_and_the_file(tmp_path, capsys):
    bad = tmp_path / "nan.npy"
    values = np.linspace(0.4, 0.6, 10)
    values[3] = np.nan
    np.save(bad, values)
    assert main(_learn(tmp_path / "run", bad)) == 2
    err = capsys.readouterr().err
    assert "--reference" in err and str(bad) in err and "NaN" in err


def test_a_symlink_loop_out_names_the_path(tmp_path, capsys):
    loop = tmp_path / "loop"
    os.symlink(loop, loop)
    assert main(["lattice-correlations", "--size", "4", "--sweeps", "2", "--warmup", "0",
                 "--out", str(loop), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "symbolic links" in err and str(loop) in err and "File exists" not in err


def test_a_full_disk_blames_the_output_not_the_source(tmp_path, monkeypatch, capsys):
    from torch_ising._utils import io

    def full(fd, *args, **kwargs):    # every write of the output hits a full disk
        raise OSError(errno.ENOSPC, "No space left on device")

    from tests.authors.test_convert import build_repo

    src = tmp_path / "src"
    build_repo(src)
    monkeypatch.setattr(io.os, "fsync", full)
    out = tmp_path / "out"
    assert main(["authors-data", "--from", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"--out {out}" in err and "No space left on device" in err
    assert f"cannot read or write {src}" not in err


def test_the_os_names_the_path_of_a_failed_write(tmp_path, monkeypatch):
    from torch_ising._utils import io

    monkeypatch.setattr(io.os, "fsync", lambda fd: (_ for _ in ()).throw(
        OSError(errno.ENOSPC, "No space left on device")))
    with pytest.raises(OSError) as info:
        io.write_text_atomic(tmp_path / "x.txt", "data")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(tmp_path / "x.txt")
    assert not list(tmp_path.iterdir())


def test_scheduler_not_a_url_errors_at_once(tmp_path, capsys):
    start = time.monotonic()
    assert _code(_learn(tmp_path / "run", tmp_path / "pc.npy", "--scheduler", "notaurl")) == 2
    assert time.monotonic() - start < 10       # was a Dask traceback after 27 s
    assert "argument --scheduler: --scheduler 'notaurl' is not a scheduler address" in \
        capsys.readouterr().err


# --- bugs are not bad input; SIGTERM in any phase -------------------------------------------

def test_a_bug_exits_1_with_its_traceback_and_a_note(tmp_path, monkeypatch, capsys):
    from torch_ising.lattice import correlations as lc

    def numpy_bug(*args, **kwargs):
        np.zeros(3).reshape(2)       # a ValueError raised inside numpy: a bug, not bad input

    monkeypatch.setattr(lc, "simulate", numpy_bug)
    assert main(["lattice-correlations", "--size", "4", "--sweeps", "2", "--out",
                 str(tmp_path / "x.npz"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "this is a bug, please report it" in err


_NATIVE_PHASE = """
import sys, torch
torch.set_num_threads(1)
from torch_ising._utils.io import sigterm_raises_system_exit
with sigterm_raises_system_exit():
    a = torch.randn(2500, 2500, dtype=torch.float64)
    print("ready", flush=True)
    for _ in range(100):     # long native kernels: Python's handler cannot run inside them
        a = torch.linalg.matrix_exp(a * 1e-4)
"""


def test_sigterm_stops_a_phase_stuck_in_native_code_within_2_s():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", _NATIVE_PHASE], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, env=env)
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.3)
        start = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=30)
        elapsed = time.monotonic() - start
    finally:
        proc.kill()
    assert code == 143 and elapsed < 2.5, (code, elapsed)  # 1.5 s grace; a loaded CI machine
