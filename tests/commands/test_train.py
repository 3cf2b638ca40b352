"""``torch-ising train`` (torch_ising.commands.train)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.cli import main
from torch_ising._utils.io import load_npz, save_npz_atomic, settings_of
from tests._support.cli_args import with_flag

ARGS = ["train", "--env", "acrobot", "--hidden", "1", "2", "--agents", "2", "--sweeps", "11",
        "--seed", "5", "--backend", "torch", "--checkpoint-every", "2", "--quiet"]


@pytest.fixture()
def reference_file(tmp_path):
    path = tmp_path / "ref.npz"
    save_npz_atomic(path, {"correlations": np.linspace(0.47, 0.71, 101)})
    return str(path)


def _load(out, nh):
    return EmbodiedAgents.load(sorted(out.glob(f"nh{nh:02d}-agent*.npz")))


def test_train_writes_one_file_per_agent_and_checkpoints(tmp_path, reference_file):
    out = tmp_path / "run"
    rc = main(ARGS + ["--trials", "3", "--out", str(out), "--reference", reference_file])
    assert rc == 0
    names = sorted(p.name for p in out.glob("*.npz"))
    assert names == ["nh01-agent0.npz", "nh01-agent1.npz", "nh02-agent0.npz", "nh02-agent1.npz"]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["nh01.npz", "nh02.npz"]
    agents = _load(out, 2)
    assert agents.env == "acrobot" and agents.n_units == 8 and agents.n_agents == 2
    assert agents.logs["fit_error"].shape == (3, 2)
    assert agents.settings["training"]["sweeps"] == 11


def test_rerun_without_resume_is_refused_and_resume_extends(tmp_path, reference_file, capsys):
    out = tmp_path / "run"
    common = ["--out", str(out), "--reference", reference_file]
    assert main(ARGS + ["--trials", "2"] + common) == 0
    ckpt = out / "checkpoints" / "nh02.npz"
    before = ckpt.read_bytes()
    assert main(ARGS + ["--trials", "2"] + common) == 2
    assert "--resume" in capsys.readouterr().err
    assert ckpt.read_bytes() == before
    # Another seed on resume: a different configuration, refused, checkpoint untouched.
    other_seed = [("6" if prev == "--seed" else a) for prev, a in zip([""] + ARGS, ARGS)]
    assert main(other_seed + ["--trials", "2", "--resume"] + common) == 2
    assert "another training configuration" in capsys.readouterr().err
    assert ckpt.read_bytes() == before
    assert main(ARGS + ["--trials", "4", "--resume"] + common) == 0
    fresh = tmp_path / "fresh"
    assert main(ARGS + ["--trials", "4", "--out", str(fresh), "--reference",
                        reference_file]) == 0
    a, b = _load(out, 2), _load(fresh, 2)
    assert torch.equal(a.params.J, b.params.J)
    assert torch.equal(a.logs["fit_error"], b.logs["fit_error"])


def test_unknown_env_is_an_argument_error(tmp_path):
    with pytest.raises(SystemExit):
        main(["train", "--env", "pendulum", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_:   # the declared bound of --hidden
        main(["train", "--env", "acrobot", "--hidden", "0", "--out", str(tmp_path), "--quiet"])
    assert exit_.value.code == 2


def _agent_bytes(out):
    return {p.name: p.read_bytes() for p in sorted(out.glob("nh*-agent*.npz"))}


def test_resume_without_checkpoints_keeps_agents_of_other_settings(tmp_path, reference_file,
                                                                   capsys):
    # Issue 15, defect 5: --resume with the checkpoints gone retrained with the new settings
    # and overwrote the finished agents of the old ones.
    out = tmp_path / "run"
    common = ["--trials", "2", "--out", str(out), "--reference", reference_file]
    assert main(ARGS + common) == 0
    before = _agent_bytes(out)
    shutil.rmtree(out / "checkpoints")
    for flag, value, said in (("--seed", "6", "seed: 5 then, 6 now"),
                              ("--sweeps", "12", "sweeps: 11 then, 12 now"),
                              ("--trials", "1", "trials: 2 then, 1 now")):
        assert main(with_flag(ARGS + common, flag, value) + ["--resume"]) == 2
        err = capsys.readouterr().err
        assert said in err and "nh01-agent0.npz" in err and "--overwrite" in err, err
        assert _agent_bytes(out) == before
        assert not (out / "checkpoints").exists()
    # The same settings are allowed: training from the start gives the same agents, bit for
    # bit (the files differ only in the recorded wall time).
    old = _load(out, 2)
    assert main(ARGS + common + ["--resume"]) == 0
    new = _load(out, 2)
    assert torch.equal(old.params.J, new.params.J) and torch.equal(old.params.h, new.params.h)
    assert torch.equal(old.logs["fit_error"], new.logs["fit_error"])
    # --overwrite starts afresh with the new settings (never together with --resume).
    assert main(with_flag(ARGS + common, "--seed", "6") + ["--overwrite", "--resume"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(with_flag(ARGS + common, "--seed", "6") + ["--overwrite"]) == 0
    assert _load(out, 1).settings["training"]["seed"] == 6


def test_two_runs_on_one_folder_the_second_stops_at_once(tmp_path, reference_file,
                                                         start_command, capsys):
    # Issue 15, defect 3: train --seed 3 and --seed 4 on one --out both exited 0.
    out = tmp_path / "run"
    common = ["--out", str(out), "--reference", reference_file]
    first = start_command(with_flag(ARGS, "--seed", "3") + ["--trials", "100000"] + common, out)
    assert main(with_flag(ARGS, "--seed", "4") + ["--trials", "2"] + common) == 2
    err = capsys.readouterr().err
    assert "in use by another run" in err and f"pid {first.pid}" in err, err
    assert "--seed 3" in err
    assert first.poll() is None
    assert start_command.interrupt(first, out / "checkpoints", "nh*.npz") == 130
    assert not list(out.glob("nh*-agent*.npz"))
    for ckpt in (out / "checkpoints").glob("nh*.npz"):        # only the first run's
        assert settings_of(load_npz(ckpt))["config"]["seed"] == 3


def test_unwritable_out_device_and_memory_fail_before_computing(unwritable_dir, tmp_path,
                                                                reference_file, monkeypatch,
                                                                capsys):
    from torch_ising.agents import training as embodied_training

    def computing(*args, **kwargs):
        raise AssertionError("computation started")

    monkeypatch.setattr(embodied_training, "train_embodied", computing)
    common = ["--trials", "2", "--reference", reference_file]
    assert main(ARGS + common + ["--out", str(unwritable_dir)]) == 2
    assert str(unwritable_dir) in capsys.readouterr().err
    out = tmp_path / "run"
    assert main(with_flag(ARGS, "--agents", "10000") + ["--hidden", "10000"] + common
                + ["--out", str(out)]) == 2
    assert "of memory for its arrays" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exit_:  # argparse refuses the device
        main(ARGS + common + ["--out", str(out), "--device", "cuda"])
    assert exit_.value.code == 2
    assert "CUDA is not available here" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(SystemExit) as exit_:
        main(ARGS + ["--checkpoint-every", "0", "--out", str(tmp_path / "r")])
    assert exit_.value.code == 2


def test_huge_runs_fail_at_once_with_what_to_do(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(ARGS + ["--agents", "10000", "--hidden", "10000", "--trials", "1",
                        "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "10000 agents (--agents) of N_h = 10000 (--hidden): needs about" in err
    assert "use fewer --agents" in err
    assert not out.exists()


def test_edited_checkpoint_is_refused_naming_the_file(tmp_path, reference_file, capsys):
    from torch_ising._utils.io import load_npz, settings_of
    out = tmp_path / "run"
    args = ARGS + ["--trials", "2", "--reference", reference_file, "--out", str(out)]
    args[args.index("--hidden") + 1:args.index("--hidden") + 3] = ["1"]
    assert main(args) == 0
    for p in out.glob("nh*-agent*.npz"):
        p.unlink()
    ckpt = out / "checkpoints" / "nh01.npz"
    data = dict(load_npz(ckpt))
    settings = settings_of(data)
    data.pop("settings_json")
    data["field"][0, 0] = np.inf
    save_npz_atomic(ckpt, data, settings=settings)
    args[args.index("--trials") + 1] = "3"
    assert main(args + ["--resume"]) == 2
    err = capsys.readouterr().err
    assert "nh01.npz: field contains NaN or inf" in err and "delete it" in err


def test_a_body_registered_before_the_parser_trains_from_the_command_line(tmp_path,
                                                                          monkeypatch,
                                                                          reference_file):
    import importlib

    from torch_ising.envs import registry
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    cp = importlib.import_module("torch_ising.envs.cartpole")
    registry.register_env(cp.SPEC, replace=True)
    out = tmp_path / "cp"
    assert main(["train", "--env", "cart_pole", "--hidden", "3", "--agents", "2", "--trials",
                 "3", "--sweeps", "7", "--backend", "torch", "--quiet", "--reference",
                 reference_file, "--out", str(out)]) == 0
    agents = _load(out, 3)
    assert agents.env == "cartpole" and agents.preset == "swing_up" and agents.n_units == 9
    assert agents.logs["fit_error"].shape == (3, 2)
