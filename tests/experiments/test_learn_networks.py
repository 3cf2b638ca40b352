"""End-to-end tests of ``torch-ising learn-networks`` (torch_ising.commands.learn_networks)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_ising.learning import learner as learning
from torch_ising.authors.networks import load_authors_npz
from torch_ising.cli import main
from torch_ising._utils.io import load_npz, settings_of
from torch_ising.runs.output_folder import MANIFEST_NAME, OutputFolder
from torch_ising.runs.folder_lock import LOCK_NAME
from tests._support.cli_args import with_flag

FILES = [f"n0{n}-net{k}.npz" for n in (3, 5) for k in (0, 1)]


@pytest.fixture
def reference(tmp_path) -> Path:
    path = tmp_path / "pc.npy"
    np.save(path, np.linspace(0.45, 0.7, 97))
    return path


def _args(out: Path, reference: Path, *extra: str) -> list[str]:
    return ["learn-networks", "--sizes", "3", "5", "--networks", "2", "--steps", "6",
            "--sweeps-per-unit", "20", "--checkpoint-every", "2", "--seed", "4", "--quiet",
            "--backend", "torch", "--reference", str(reference), "--out", str(out), *extra]


def _arrays(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    return {name: load_npz(folder / name) for name in FILES}


def test_tiny_run_writes_networks_readable_like_authors(tmp_path, reference):
    out = tmp_path / "run"
    assert main(_args(out, reference)) == 0
    # Checkpoints removed, the lock released (its file gone); the manifest says what made each.
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES + [MANIFEST_NAME])
    manifest = OutputFolder(out, command="learn-networks")
    with manifest:
        assert sorted(manifest.entries()) == FILES
        assert manifest.entry("n05-net1.npz")["settings"]["networks"] == 2
        assert all(manifest.verify(name) for name in FILES)
    data = load_npz(out / "n05-net1.npz", required=("h", "J", "references", "fit_error",
                                                    "means", "correlations"))
    assert data["h"].shape == (5,) and data["J"].shape == (5, 5)
    assert np.all(np.tril(data["J"]) == 0) and np.any(data["J"] != 0)   # upper-triangular
    assert data["references"].shape == (5, 4)
    assert np.all(np.diff(data["references"], axis=1) <= 0)
    assert data["fit_error"].shape == (6,)
    s = settings_of(data)
    assert s["n_units"] == 5 and s["network"] == 1 and s["steps"] == 6
    model = load_authors_npz(out / "n05-net1.npz")
    np.testing.assert_array_equal(model.params.J[0].numpy(), data["J"] + data["J"].T)
    # Rerunning a finished command recomputes nothing.
    before = (out / "n03-net0.npz").stat().st_mtime_ns
    assert main(_args(out, reference)) == 0
    assert (out / "n03-net0.npz").stat().st_mtime_ns == before


def test_resume_after_interruption_equals_uninterrupted_run(tmp_path, reference, monkeypatch):
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main(_args(full, reference)) == 0

    real_step = learning.CriticalLearner.step
    calls = {"n": 0}

    def interrupted_step(self):
        calls["n"] += 1
        if calls["n"] == 10:          # N = 3 done (6 steps), N = 5 dies in its 4th step
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(learning.CriticalLearner, "step", interrupted_step)
    assert main(_args(cut, reference)) == 130  # Ctrl-C: a sentence, not a traceback
    monkeypatch.setattr(learning.CriticalLearner, "step", real_step)
    ckpt = cut / "checkpoint-n05.npz"
    assert ckpt.is_file() and int(load_npz(ckpt)["step"]) == 2
    assert (cut / "n03-net1.npz").is_file() and not (cut / "n05-net0.npz").exists()

    assert main(_args(cut, reference)) == 0
    assert not ckpt.exists()
    a, b = _arrays(full), _arrays(cut)
    for name in FILES:
        for key in ("h", "J", "references", "fit_error", "means", "correlations"):
            np.testing.assert_array_equal(a[name][key], b[name][key], err_msg=f"{name}:{key}")


def test_foreign_or_corrupt_checkpoint_is_a_clear_error(tmp_path, reference, monkeypatch,
                                                        capsys):
    out = tmp_path / "run"
    real_step = learning.CriticalLearner.step
    calls = {"n": 0}

    def interrupted_step(self):
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(learning.CriticalLearner, "step", interrupted_step)
    assert main(_args(out, reference)) == 130
    monkeypatch.setattr(learning.CriticalLearner, "step", real_step)
    ckpt = out / "checkpoint-n03.npz"
    content = ckpt.read_bytes()

    args = _args(out, reference)
    args[args.index("--steps") + 1] = "9"
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "checkpoint-n03.npz" in err and "steps" in err
    assert ckpt.read_bytes() == content                      # untouched

    ckpt.write_bytes(b"garbage, not an npz")
    assert main(_args(out, reference)) == 2
    assert "checkpoint-n03.npz" in capsys.readouterr().err
    assert ckpt.read_bytes() == b"garbage, not an npz"


def test_bad_arguments(tmp_path, reference, capsys):
    out = tmp_path / "run"
    for flag, value, word in (("--sizes", "1", "--sizes"),
                              ("--learning-rate", "0", "--learning-rate"),
                              ("--learning-rate", "inf", "--learning-rate: must be a finite"),
                              ("--steps", "0", "--steps")):
        args = _args(out, reference, flag, value)   # argparse keeps the last value given
        with pytest.raises(SystemExit) as exit_:    # the declared bounds, at parse time
            main(args)
        assert exit_.value.code == 2
        assert word in capsys.readouterr().err
    outside = tmp_path / "outside.npy"
    np.save(outside, np.array([0.5, 1.5, 0.2]))
    few = tmp_path / "few.npy"
    np.save(few, np.array([0.5]))
    for bad, word in ((outside, "[-1, 1]"), (few, "at least 2")):
        args = _args(out, reference)
        args[args.index("--reference") + 1] = str(bad)
        assert main(args) == 2
        assert word in capsys.readouterr().err
    args = _args(out, reference, "--exact")
    args[args.index("--sizes") + 1:args.index("--sizes") + 3] = ["21"]
    assert main(args) == 2
    assert "exact" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def _small(out: Path, reference: Path, *extra: str) -> list[str]:
    return ["learn-networks", "--sizes", "4", "--networks", "2", "--steps", "3",
            "--sweeps-per-unit", "5", "--seed", "5", "--quiet", "--backend", "torch",
            "--reference", str(reference), "--out", str(out), *extra]


def test_finished_networks_of_other_settings_are_left_untouched(tmp_path, reference, capsys):
    # Issue 15, defect 1: --networks 2 then --networks 3 rewrote n04-net0/1 (rc 0).
    out = tmp_path / "run"
    assert main(_small(out, reference)) == 0
    before = {p.name: p.read_bytes() for p in out.glob("n04-net*.npz")}
    assert sorted(before) == ["n04-net0.npz", "n04-net1.npz"]
    for flag, value, said in (("--networks", "3", "networks: 2 then, 3 now"),
                              ("--learning-rate", "0.02", "learning_rate: 0.01 then, 0.02 now"),
                              ("--seed", "6", "seed: 5 then, 6 now")):
        assert main(with_flag(_small(out, reference), flag, value)) == 2
        err = capsys.readouterr().err
        assert said in err and "n04-net0.npz" in err and "--overwrite" in err, err
        assert {p.name: p.read_bytes() for p in out.glob("n04-net*.npz")} == before
        assert not list(out.glob("checkpoint-*"))
    # Files from before the manifest existed are judged by the settings they record.
    (out / MANIFEST_NAME).unlink()
    assert main(with_flag(_small(out, reference), "--networks", "3")) == 2
    assert "networks: 2 then, 3 now" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.glob("n04-net*.npz")} == before
    # Identical settings: still skipped (nothing recomputed, nothing rewritten).
    assert main(_small(out, reference)) == 0
    assert {p.name: p.read_bytes() for p in out.glob("n04-net*.npz")} == before
    # --overwrite is the documented way out: three networks of the new settings.
    assert main(with_flag(_small(out, reference), "--networks", "3") + ["--overwrite"]) == 0
    assert sorted(p.name for p in out.glob("n04-net*.npz")) == [f"n04-net{k}.npz"
                                                                for k in range(3)]
    assert settings_of(load_npz(out / "n04-net0.npz"))["networks"] == 3


def test_overwrite_replaces_a_checkpoint_of_other_settings(tmp_path, reference, monkeypatch):
    out = tmp_path / "run"
    real_step = learning.CriticalLearner.step
    calls = {"n": 0}

    def interrupted_step(self):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(learning.CriticalLearner, "step", interrupted_step)
    assert main(_small(out, reference, "--checkpoint-every", "1")) == 130  # Ctrl-C
    monkeypatch.setattr(learning.CriticalLearner, "step", real_step)
    assert (out / "checkpoint-n04.npz").is_file()
    other = with_flag(_small(out, reference), "--seed", "7")
    assert main(other) == 2                                      # the checkpoint is seed 5
    assert main(other + ["--overwrite"]) == 0
    fresh = tmp_path / "fresh"
    assert main(with_flag(_small(fresh, reference), "--seed", "7")) == 0
    for k in range(2):
        np.testing.assert_array_equal(load_npz(out / f"n04-net{k}.npz")["J"],
                                      load_npz(fresh / f"n04-net{k}.npz")["J"])


def test_two_runs_on_one_folder_the_second_stops_at_once(tmp_path, reference, start_command,
                                                         capsys):
    # Issue 15, defect 3: --seed 5 and --seed 6 on one --out both ran; one's results were gone.
    out = tmp_path / "run"
    first = start_command(with_flag(_small(out, reference), "--steps", "100000"), out)
    assert main(with_flag(_small(out, reference), "--seed", "6")) == 2
    err = capsys.readouterr().err
    assert "in use by another run" in err and f"pid {first.pid}" in err, err
    assert "--seed 5" in err                                   # the holder's command line
    assert first.poll() is None                               # the first goes on
    assert not list(out.glob("n04-net*.npz")) and not (out / MANIFEST_NAME).exists()
    assert start_command.interrupt(first, out, "checkpoint-*.npz") == 130  # as a user would
    assert not (out / LOCK_NAME).exists()                     # released on the way out
    for ckpt in out.glob("checkpoint-*.npz"):                 # only the first run's
        assert settings_of(load_npz(ckpt))["seed"] == 5


def test_unwritable_out_fails_before_computing(unwritable_dir, reference, monkeypatch, capsys):
    from torch_ising.experiments import isolated_learning as learn_networks

    def computing(*args, **kwargs):
        raise AssertionError("computation started")

    monkeypatch.setattr(learn_networks, "learn_shard", computing)
    assert main(_small(unwritable_dir, reference)) == 2
    assert str(unwritable_dir) in capsys.readouterr().err


def test_impossible_sizes_and_devices_are_refused_before_computing(tmp_path, reference,
                                                                  monkeypatch, capsys):
    out = tmp_path / "run"
    assert main(with_flag(_small(out, reference), "--sizes", "1000000")) == 2
    assert "of memory for its arrays" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exit_:  # argparse refuses the device
        main(_small(out, reference, "--device", "cuda"))
    assert exit_.value.code == 2
    assert "CUDA is not available here" in capsys.readouterr().err
    assert not out.exists()
def test_huge_sizes_fail_at_once_with_what_to_do(tmp_path, reference, capsys):
    args = _args(tmp_path / "run", reference)
    args[args.index("--sizes") + 1:args.index("--sizes") + 3] = ["100000"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "2 networks (--networks) of N = 100000 (--sizes): needs about" in err
    assert "use smaller --sizes" in err
    assert not (tmp_path / "run").exists()


def test_diverging_learning_is_reported_with_what_to_do(tmp_path, reference, capsys):
    out = tmp_path / "run"
    # past the declared bound: refused before anything runs
    with pytest.raises(SystemExit) as exit_:
        main(_args(out, reference, "--learning-rate", "1e20", "--steps", "40"))
    assert exit_.value.code == 2
    assert "argument --learning-rate: must be in > 0 .. 10^3" in capsys.readouterr().err
    # within it but exploding: the divergence guard stops the run, naming the flag and step
    assert main(_args(out, reference, "--learning-rate", "1000", "--steps", "40")) == 2
    err = capsys.readouterr().err
    assert "exceed 1000" in err and "--learning-rate" in err and re.search(r"step \d+:", err)
    assert "new --out" in err and "Traceback" not in err
    assert not list(out.glob("n0*-net*.npz"))  # nothing diverged was written as a result
    for ckpt in out.glob("checkpoint-*.npz"):   # the last good state: finite, within bounds
        data = np.load(ckpt)
        assert np.isfinite(data["J"]).all() and np.abs(data["J"]).max() <= 1000
