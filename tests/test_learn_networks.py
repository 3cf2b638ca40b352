"""End-to-end tests of ``torch-ising learn-networks`` (torch_ising.commands.learn_networks)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from torch_ising import learning
from torch_ising.authors import load_authors_npz
from torch_ising.cli import main
from torch_ising.io import load_npz, settings_of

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
    assert sorted(p.name for p in out.iterdir()) == FILES      # checkpoints removed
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
    for flag, value, word in (("--sizes", "1", "sizes"), ("--learning-rate", "0", "learning-rate"),
                              ("--learning-rate", "inf", "--learning-rate must be finite"),
                              ("--steps", "0", "steps")):
        args = _args(out, reference, flag, value)   # argparse keeps the last value given
        assert main(args) == 2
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


def test_huge_sizes_fail_at_once_with_what_to_do(tmp_path, reference, capsys):
    args = _args(tmp_path / "run", reference)
    args[args.index("--sizes") + 1:args.index("--sizes") + 3] = ["100000"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--sizes 100000 with --networks 2 needs about" in err and "use smaller --sizes" in err
    assert not (tmp_path / "run").exists()


def test_diverging_learning_is_reported_with_what_to_do(tmp_path, reference, capsys):
    out = tmp_path / "run"
    assert main(_args(out, reference, "--learning-rate", "1e308", "--steps", "40")) == 2
    err = capsys.readouterr().err
    assert "non-finite" in err and "smaller learning rate" in err and "new --out" in err
    assert not list(out.glob("n0*-net*.npz"))  # nothing non-finite was written as a result
