"""The lattice-correlations command (end to end, bad input) and the P(c) histogram/plot."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.analysis.correlations import (
    correlation_histogram,
    plot_correlation_distribution,
)
from torch_ising import cli
from torch_ising._utils.io import load_npz, settings_of
from torch_ising.lattice.exact import CRITICAL_COUPLING, nearest_neighbour_correlation_exact

KEYS = ("correlations", "nearest_neighbour", "nearest_neighbour_exact", "energy_per_site",
        "heat_capacity_per_site")


def test_command_end_to_end(tmp_path):
    out = tmp_path / "lattice.npz"
    rc = cli.main(["lattice-correlations", "--size", "4", "--sweeps", "300", "--warmup", "20",
                   "--replicas", "3", "--seed", "5", "--out", str(out), "--quiet"])
    assert rc == 0
    data = load_npz(out, required=KEYS)
    assert data["correlations"].shape == (16 * 15 // 2,)
    assert data["correlations"].dtype == np.float64
    assert np.all(np.abs(data["correlations"]) <= 1.0)
    for key in KEYS[1:]:
        assert data[key].shape == ()
    assert float(data["nearest_neighbour_exact"]) == pytest.approx(
        nearest_neighbour_correlation_exact(4, 1.0))
    settings = settings_of(data)
    assert settings["size"] == 4 and settings["sweeps"] == 300 and settings["warmup"] == 20
    assert settings["replicas"] == 3 and settings["seed"] == 5 and settings["beta"] == 1.0
    assert settings["coupling"] == pytest.approx(CRITICAL_COUPLING)
    assert "checkerboard" in settings["sampler"]
    assert settings["wall_time_s"] >= 0 and settings["torch_version"]


def test_command_odd_lattice_and_same_seed_same_file(tmp_path):
    paths = [tmp_path / f"r{i}.npz" for i in range(2)]
    for p in paths:
        assert cli.main(["lattice-correlations", "--size", "3", "--sweeps", "20", "--warmup",
                         "2", "--seed", "9", "--out", str(p), "--quiet"]) == 0
    a, b = (load_npz(p) for p in paths)
    assert a["correlations"].shape == (36,)
    np.testing.assert_array_equal(a["correlations"], b["correlations"])
    assert "sequential" in settings_of(a)["sampler"]


@pytest.mark.parametrize("args,message", [(["--size", "1"], "--size"),
                                          (["--sweeps", "0"], "--sweeps"),
                                          (["--replicas", "0"], "--replicas"),
                                          (["--beta", "nan"], "--beta"),
                                          (["--beta", "inf"], "--beta"),
                                          (["--beta", "-1"], "--beta"),
                                          (["--checkpoint-every", "0"], "--checkpoint-every"),
                                          (["--size", "100000"], "--size"),
                                          (["--size", "40000"], "--size 40000")])
def test_command_bad_input(tmp_path, capsys, args, message):
    out = tmp_path / "never.npz"
    try:    # the declared bounds refuse at parse time (SystemExit), the preflights later
        rc = cli.main(["lattice-correlations", "--out", str(out), "--quiet"] + args)
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_histogram_is_a_density():
    values = np.random.default_rng(0).uniform(0.4, 0.8, size=997)
    density, edges = correlation_histogram(values, bins=13)
    assert density.shape == (13,) and edges.shape == (14,)
    assert float((density * np.diff(edges)).sum()) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="bins"):
        correlation_histogram(values, bins=0)
    with pytest.raises(ValueError, match="NaN"):
        correlation_histogram(np.array([0.1, np.nan]))


def test_plot_draws_histogram_and_overlays():
    import matplotlib

    matplotlib.use("Agg")
    rng = np.random.default_rng(1)
    values = rng.uniform(0.48, 0.73, size=79_800)
    ax = plot_correlation_distribution(values, others={"a": values[::-1], "b": values[:500]},
                                       bins=31)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["this work", "a", "b"]
    assert any("nearest neighbours" in t.get_text() and "800 pairs" in t.get_text()
               for t in ax.texts)
    import matplotlib.pyplot as plt

    plt.close(ax.figure)


LATTICE = ["lattice-correlations", "--size", "3", "--sweeps", "20", "--warmup", "2", "--quiet"]


def test_command_rerun_with_other_settings_is_refused(tmp_path, capsys):
    out = tmp_path / "pc.npz"
    assert cli.main(LATTICE + ["--out", str(out)]) == 0
    assert cli.main(LATTICE + ["--out", str(out)]) == 0            # same settings: fine
    content = out.read_bytes()
    assert cli.main(LATTICE + ["--seed", "1", "--out", str(out)]) == 2
    assert "seed: 0 then, 1 now" in capsys.readouterr().err
    assert out.read_bytes() == content
    assert cli.main(LATTICE + ["--seed", "1", "--overwrite", "--out", str(out)]) == 0
    assert settings_of(load_npz(out))["seed"] == 1


def test_command_unwritable_out_device_and_memory_fail_before_computing(
        unwritable_dir, tmp_path, monkeypatch, capsys):
    from torch_ising.lattice import correlations as lattice_correlations

    def computing(*args, **kwargs):
        raise AssertionError("computation started")

    monkeypatch.setattr(lattice_correlations, "simulate", computing)
    assert cli.main(LATTICE + ["--out", str(unwritable_dir / "pc.npz")]) == 2
    assert str(unwritable_dir) in capsys.readouterr().err
    out = tmp_path / "pc.npz"
    assert cli.main(LATTICE + ["--size", "40000", "--out", str(out)]) == 2
    assert "of memory for its arrays" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exit_:  # argparse refuses the device
        cli.main(LATTICE + ["--device", "cuda", "--out", str(out)])
    assert exit_.value.code == 2
    assert "CUDA is not available here" in capsys.readouterr().err
    assert not out.exists()
# --- resuming an interrupted run -----------------------------------------------------------

import os
import subprocess
import sys
import time

from torch_ising.lattice import correlations as lc

RUN = ["lattice-correlations", "--size", "4", "--sweeps", "3500", "--warmup", "250",
       "--replicas", "2", "--seed", "3", "--checkpoint-every", "100", "--quiet"]


def _same_result(a, b):
    da, db = load_npz(a), load_npz(b)
    assert sorted(da) == sorted(db)
    for key in KEYS:
        assert da[key].tobytes() == db[key].tobytes(), key  # bit for bit
    sa, sb = settings_of(da), settings_of(db)
    sa.pop("wall_time_s"), sb.pop("wall_time_s")
    assert sa == sb


def test_interrupted_run_resumes_bit_identically(tmp_path, monkeypatch, capsys):
    full, cut = tmp_path / "full.npz", tmp_path / "cut.npz"
    assert cli.main(RUN + ["--out", str(full)]) == 0
    real_save, saves = lc._save_checkpoint, []

    def save_then_stop(*args, **kwargs):
        real_save(*args, **kwargs)
        saves.append(1)
        if len(saves) == 3:  # warm-up sweeps 100 and 200, then the first measured chunk
            raise KeyboardInterrupt

    monkeypatch.setattr(lc, "_save_checkpoint", save_then_stop)
    assert cli.main(RUN + ["--out", str(cut)]) == 130
    assert "rerun the same command" in capsys.readouterr().err
    monkeypatch.setattr(lc, "_save_checkpoint", real_save)
    ckpt = lc.checkpoint_path(cut)
    assert ckpt.name == "cut.checkpoint.npz" and not cut.exists()
    data = load_npz(ckpt)
    assert (int(data["warmup_done"]), int(data["count"])) == (250, 1000)
    assert data["spins"].dtype == np.int8 and data["generator_state"].dtype == np.uint8

    content = ckpt.read_bytes()
    other = RUN.copy()
    other[other.index("--seed") + 1] = "4"
    assert cli.main(other + ["--out", str(cut)]) == 2  # other settings: refused, untouched
    err = capsys.readouterr().err
    assert "cut.checkpoint.npz" in err and "seed: checkpoint 3 vs now 4" in err
    assert ckpt.read_bytes() == content

    assert cli.main(RUN + ["--out", str(cut)]) == 0
    assert not ckpt.exists()
    _same_result(full, cut)


_SLOW_AFTER_FIRST_CHECKPOINT = """
import sys, time
from torch_ising import cli
from torch_ising.lattice import correlations as lc
real = lc._save_checkpoint
def save(*args, **kwargs):
    real(*args, **kwargs)
    print("checkpoint", flush=True)
    time.sleep(120)  # stands for a long run: the test kills the process here
lc._save_checkpoint = save
sys.exit(cli.main(sys.argv[1:]))
"""


def test_run_killed_after_its_first_checkpoint_resumes_bit_identically(tmp_path):
    full, cut = tmp_path / "full.npz", tmp_path / "cut.npz"
    assert cli.main(RUN + ["--out", str(full)]) == 0
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_AFTER_FIRST_CHECKPOINT] + RUN
                            + ["--out", str(cut)], stdout=subprocess.PIPE, env=dict(os.environ))
    try:
        assert proc.stdout.readline() == b"checkpoint\n"
    finally:
        proc.kill()
        proc.wait()
    assert lc.checkpoint_path(cut).is_file() and not cut.exists()
    assert cli.main(RUN + ["--out", str(cut)]) == 0
    assert not lc.checkpoint_path(cut).exists()
    _same_result(full, cut)


@pytest.mark.parametrize("change,message", [
    ({"spins": lambda a: np.where(a > 0, 2, a).astype(np.int8)}, "spins must be -1 or"),
    ({"sum_ss": lambda a: a + 1.0}, "running sums do not fit"),
    ({"sum_s": lambda a: a.astype(complex)}, "real numbers"),
    ({"sum_bond": lambda a: a * np.nan}, "NaN or inf"),
    ({"count": lambda a: np.float64(a)}, "integer scalar"),
    ({"generator_state": lambda a: a.astype(np.int64)}, "uint8"),
    ({"generator_state": lambda a: a[:10]}, "cannot be restored"),
])
def test_impossible_checkpoints_are_refused(tmp_path, monkeypatch, capsys, change, message):
    cut = tmp_path / "cut.npz"
    real_save = lc._save_checkpoint

    def save_then_stop(*args, **kwargs):
        real_save(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(lc, "_save_checkpoint", save_then_stop)
    assert cli.main(RUN + ["--out", str(cut)]) == 130
    monkeypatch.undo()
    ckpt = lc.checkpoint_path(cut)
    data = dict(load_npz(ckpt))
    for key, fn in change.items():
        data[key] = fn(data[key])
    np.savez(ckpt, **data)
    capsys.readouterr()
    assert cli.main(RUN + ["--out", str(cut)]) == 2
    err = capsys.readouterr().err
    assert "cut.checkpoint.npz" in err and message in err and not cut.exists()


def test_output_that_is_a_folder_is_refused_before_running(tmp_path, capsys):
    assert cli.main(RUN + ["--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
