import subprocess
import sys

import pytest

from torch_ising.cli import COMMAND_MODULES, build_parser, main


def test_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for name in build_parser()._subparsers._group_actions[0].choices:
        assert name in out
    assert len(COMMAND_MODULES) == len(build_parser()._subparsers._group_actions[0].choices)


def test_python_dash_m_entry_point():
    res = subprocess.run([sys.executable, "-m", "torch_ising", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "usage: torch-ising" in res.stdout


# --- values every command shares, and how failures are reported ----------------------------

import errno
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_ising import cli
from torch_ising._utils.io import TEMP_TAG

LATTICE = ["lattice-correlations", "--size", "4", "--sweeps", "10", "--warmup", "0", "--quiet"]


def _net(tmp_path: Path) -> str:
    path = tmp_path / "net.npz"
    np.savez(path, h=np.zeros(3), J=np.triu(np.full((3, 3), 0.2), 1))
    return str(path)


def _commands(tmp_path: Path) -> dict[str, list[str]]:
    """One small valid invocation per command, without --out/--seed/--device."""
    return {
        "train": ["train", "--env", "mountain-car", "--hidden", "1", "--agents", "1",
                  "--trials", "1", "--sweeps", "2", "--backend", "torch", "--quiet"],
        "lattice-correlations": LATTICE,
        "learn-networks": ["learn-networks", "--sizes", "3", "--networks", "1", "--steps", "1",
                           "--sweeps-per-unit", "2", "--quiet"],
        "heat-capacity": ["heat-capacity", _net(tmp_path), "--exact", "--betas", "2", "--quiet"],
    }


@pytest.mark.parametrize("seed,word", [("-1", "0 .. 2^63 - 1"), (str(2 ** 64), "0 .. 2^63 - 1"),
                                       (str(2 ** 63), "0 .. 2^63 - 1"), ("1.5", "whole number"),
                                       ("1e3", "whole number"), ("", "whole number")])
def test_seeds_must_be_integers_within_the_generator_range(tmp_path, capsys, seed, word):
    for name, args in _commands(tmp_path).items():
        with pytest.raises(SystemExit) as exit_:
            cli.main(args + ["--seed", seed, "--out", str(tmp_path / "never")])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "argument --seed" in err and word in err, (name, err)
    assert not (tmp_path / "never").exists()


def test_largest_seed_is_accepted(tmp_path):
    assert cli.main(LATTICE + ["--seed", str(2 ** 63 - 1), "--out", str(tmp_path / "a.npz")]) == 0


@pytest.mark.parametrize("flag", ["--out", "--reference"])
def test_empty_paths_are_refused(tmp_path, capsys, monkeypatch, flag):
    monkeypatch.chdir(tmp_path)  # an empty --out used to write into the current folder
    for name, args in _commands(tmp_path).items():
        if flag == "--reference" and name not in ("train", "learn-networks"):
            continue
        extra = [flag, ""] + ([] if flag == "--out" else ["--out", "o"])
        with pytest.raises(SystemExit) as exit_:
            cli.main(args + extra)
        assert exit_.value.code == 2
        assert f"argument {flag}: empty path" in capsys.readouterr().err, name
    with pytest.raises(SystemExit):
        cli.main(["heat-capacity", "", "--out", "x.npz"])
    assert "empty path" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.npz"]


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
@pytest.mark.parametrize("device,word", [("cuda", "CUDA is not available"),
                                         ("cuda:0", "CUDA is not available"),
                                         ("nonsense", "not a torch device"),
                                         ("meta", "only cpu, cuda and mps")])
def test_unavailable_devices_are_refused_before_running(tmp_path, capsys, device, word):
    for name, args in _commands(tmp_path).items():
        with pytest.raises(SystemExit) as exit_:
            cli.main(args + ["--device", device, "--out", str(tmp_path / "never")])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "argument --device" in err and word in err, (name, err)


def test_os_errors_are_one_line_with_what_to_do(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(LATTICE + ["--out", str(blocker / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(blocker) in err and "not a folder" in err


def test_memory_errors_and_ctrl_c_are_one_line(tmp_path, capsys, monkeypatch):
    from torch_ising.lattice import correlations as lc

    def out_of_memory(*args, **kwargs):
        raise RuntimeError("[enforce fail at alloc_cpu.cpp:127] DefaultCPUAllocator: can't "
                           "allocate memory: you tried to allocate 80000000000 bytes.")

    monkeypatch.setattr(lc, "simulate", out_of_memory)
    assert cli.main(LATTICE + ["--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "ran out of memory" in err and "smaller sizes" in err and "Traceback" not in err
    monkeypatch.setenv("TORCH_ISING_TRACEBACK", "1")  # for bug reports: the traceback too
    assert cli.main(LATTICE + ["--out", str(tmp_path / "x.npz")]) == 2
    assert "Traceback" in capsys.readouterr().err
    monkeypatch.delenv("TORCH_ISING_TRACEBACK")

    def bug(*args, **kwargs):
        raise RuntimeError("an internal bug")

    monkeypatch.setattr(lc, "simulate", bug)
    # real bugs exit 1 with their traceback and a line saying it is a bug
    assert cli.main(LATTICE + ["--out", str(tmp_path / "x.npz")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "internal bug" in err and "this is a bug" in err

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(lc, "simulate", interrupted)
    assert cli.main(LATTICE + ["--out", str(tmp_path / "x.npz")]) == 130
    assert "interrupted; rerun the same command" in capsys.readouterr().err


def test_every_command_sweeps_leftovers_of_dead_runs_before_writing(tmp_path, capsys):
    for name, args in _commands(tmp_path).items():
        is_folder = name in ("train", "learn-networks")
        out = tmp_path / name / ("run" if is_folder else "x.npz")
        where = out / "checkpoints" if is_folder else out.parent
        where.mkdir(parents=True)
        stale = where / f".y.npz{TEMP_TAG}999999999-abcd.tmp"
        stale.write_bytes(b"half")
        assert cli.main(args[:-1] + ["--out", str(out)]) == 0, name
        assert not stale.exists(), name
        assert "removed 1 temporary file" in capsys.readouterr().err
