"""Tests of ``torch-ising heat-capacity`` (torch_ising.commands.heat_capacity, SPEC 5)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_ising.cli import main
from torch_ising.experiments.heat_capacity import heat_capacity_curves, log_betas
from torch_ising.model.exact import exact_statistics
from torch_ising._utils.io import load_npz, save_npz_atomic
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected


def _reference_dir() -> Path | None:
    env = os.environ.get("TORCH_ISING_REFERENCE_DATA")
    d = Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "reference-data"
    return d if (d / "isolated-networks").is_dir() else None


def _write_network(path: Path, h: np.ndarray, J_upper: np.ndarray) -> Path:
    save_npz_atomic(path, {"h": h, "J": J_upper})
    return path


def test_log_betas():
    b = log_betas(101, 0.1, 10.0)
    assert b.shape == (101,) and b[0] == pytest.approx(0.1) and b[-1] == pytest.approx(10.0)
    assert b[50] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="beta"):
        log_betas(5, 0.0, 1.0)


def test_independent_spins_match_formula(tmp_path):
    # Independent spins: C = beta^2 sum_i h_i^2 sech^2(beta h_i) exactly. Each unit is then
    # a fresh independent draw every sweep, so 4000 sweeps give Var E to about
    # sqrt(2/4000) ~ 2.2% relative (plus a kurtosis term); 10% is > 4 sigma.
    h = np.array([0.3, -0.7, 1.1, 0.5, -0.2])
    f = _write_network(tmp_path / "free.npz", h, np.zeros((5, 5)))
    out = tmp_path / "hc.npz"
    assert main(["heat-capacity", str(f), "--betas", "7", "--beta-min", "0.3",
                 "--beta-max", "3", "--sweeps", "4000", "--warmup", "10", "--quiet",
                 "--backend", "torch", "--out", str(out)]) == 0
    data = load_npz(out, required=("betas", "heat_capacity", "names", "sizes"))
    betas = data["betas"]
    expected = betas ** 2 * (h[None] ** 2 / np.cosh(betas[:, None] * h[None]) ** 2).sum(1) / 5
    assert data["heat_capacity"].shape == (1, 7)
    np.testing.assert_allclose(data["heat_capacity"][0], expected, rtol=0.10)
    assert data["sizes"].tolist() == [5] and data["names"].dtype.kind == "U"
    # The same --out with other settings is refused (the manifest knows what made it) unless
    # --overwrite says to replace it.
    exact = ["heat-capacity", str(f), "--betas", "7", "--beta-min", "0.3", "--beta-max", "3",
             "--exact", "--quiet", "--out", str(out)]
    assert main(exact) == 2
    assert main(exact + ["--overwrite"]) == 0
    np.testing.assert_allclose(load_npz(out)["heat_capacity"][0], expected, rtol=1e-10)


def test_mc_matches_enumeration_coupled_batch():
    # 3 coupled models of 7 units at 3 betas in one batch (chain m*K + k): the per-chain
    # beta must be wired to the right model. 3000 sweeps: C/N within 15% (observed < 6%).
    gen = torch.Generator().manual_seed(19)
    params = IsingParams.random(3, fully_connected(7), gen, field_scale=0.3,
                                coupling_scale=0.4)
    betas = torch.tensor([0.5, 1.0, 1.5], dtype=torch.float64)
    mc = heat_capacity_curves(params, betas, sweeps=3000, warmup=50, generator=gen,
                              backend="torch")
    ex = heat_capacity_curves(params, betas, sweeps=1, warmup=0, exact=True)
    direct = torch.stack([exact_statistics(params, float(b)).heat_capacity / 7
                          for b in betas], dim=1)
    torch.testing.assert_close(ex, direct)
    torch.testing.assert_close(mc, ex, rtol=0.15, atol=0.0)


def test_mc_and_exact_agree_on_authors_networks(tmp_path):
    ref = _reference_dir()
    if ref is None:
        pytest.skip("authors' reference data folder absent")
    files = [str(ref / "isolated-networks" / f"n0{n}-net{k}.npz") for n in (4, 8)
             for k in (0, 1)]
    common = ["--betas", "5", "--beta-min", "0.5", "--beta-max", "2", "--quiet"]
    assert main(["heat-capacity", *files, *common, "--sweeps", "3000", "--warmup", "100",
                 "--backend", "torch", "--seed", "3", "--out", str(tmp_path / "mc.npz")]) == 0
    assert main(["heat-capacity", *files, *common, "--exact",
                 "--out", str(tmp_path / "ex.npz")]) == 0
    mc, ex = load_npz(tmp_path / "mc.npz"), load_npz(tmp_path / "ex.npz")
    assert mc["sizes"].tolist() == [4, 4, 8, 8]
    # Over beta in [0.5, 2] these networks mix within a few sweeps (C/N <= ~0.6); 3000
    # sweeps estimate Var E to ~5% for N = 4 and ~8% for N = 8 near the peak (integrated
    # autocorrelation time measured at a few sweeps). 20% is > 2.5 sigma per point; with an
    # absolute floor of 0.01 for the small values at beta = 0.5.
    np.testing.assert_allclose(mc["heat_capacity"], ex["heat_capacity"], rtol=0.20, atol=0.01)
    assert float(ex["heat_capacity"].max()) > 0.2   # the curves are not trivially small


def test_bad_files_give_clear_errors(tmp_path, capsys):
    nan = _write_network(tmp_path / "nan.npz", np.array([0.0, np.nan, 0.0]), np.zeros((3, 3)))
    shape = _write_network(tmp_path / "shape.npz", np.zeros(3), np.zeros((3, 4)))
    lower = _write_network(tmp_path / "lower.npz", np.zeros(3), np.tril(np.ones((3, 3)), -1))
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    for bad in (nan, shape, lower, junk):
        assert main(["heat-capacity", str(bad), "--betas", "3", "--sweeps", "5",
                     "--quiet", "--out", str(tmp_path / "x.npz")]) == 2
        err = capsys.readouterr().err
        assert bad.name in err, err
    big = _write_network(tmp_path / "big.npz", np.zeros(21), np.zeros((21, 21)))
    assert main(["heat-capacity", str(big), "--exact", "--quiet",
                 "--out", str(tmp_path / "x.npz")]) == 2
    assert "big.npz" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def _no_computing(monkeypatch):
    from torch_ising.experiments import heat_capacity

    def computing(*args, **kwargs):
        raise AssertionError("computation started")

    monkeypatch.setattr(heat_capacity, "heat_capacity_curves", computing)


HC = ["--betas", "3", "--sweeps", "5", "--warmup", "1", "--quiet", "--backend", "torch"]


def test_out_equal_to_an_input_is_refused_before_computing(tmp_path, monkeypatch, capsys):
    # Issue 15, defect 2: heat-capacity net.npz --out net.npz replaced its own input.
    net = _write_network(tmp_path / "net.npz", np.array([0.1, 0.2, 0.3]), np.zeros((3, 3)))
    other = _write_network(tmp_path / "other.npz", np.zeros(3), np.zeros((3, 3)))
    content = net.read_bytes()
    link = tmp_path / "link.npz"
    link.symlink_to(net)
    hard = tmp_path / "hard.npz"
    os.link(net, hard)
    _no_computing(monkeypatch)
    for out in (net, link, hard, tmp_path / "sub" / ".." / "net.npz"):
        assert main(["heat-capacity", str(other), str(net), *HC, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "its own input" in err and "net.npz" in err, err
        assert net.read_bytes() == content
    assert not (tmp_path / "sub").exists()


def test_rerun_with_other_inputs_or_settings_is_refused(tmp_path, capsys):
    net = _write_network(tmp_path / "net.npz", np.array([0.1, 0.2, 0.3]), np.zeros((3, 3)))
    out = tmp_path / "results" / "hc.npz"
    assert main(["heat-capacity", str(net), *HC, "--out", str(out)]) == 0
    assert main(["heat-capacity", str(net), *HC, "--out", str(out)]) == 0    # same: fine
    content = out.read_bytes()
    _write_network(net, np.array([0.5, 0.2, 0.3]), np.zeros((3, 3)))      # input changed
    assert main(["heat-capacity", str(net), *HC, "--out", str(out)]) == 2
    assert "input FILES[0] (sha256)" in capsys.readouterr().err
    assert main(["heat-capacity", str(net), *HC, "--seed", "1", "--out", str(out)]) == 2
    assert "seed: 0 then, 1 now" in capsys.readouterr().err
    assert out.read_bytes() == content
    assert main(["heat-capacity", str(net), *HC, "--seed", "1", "--overwrite",
                 "--out", str(out)]) == 0
    assert out.read_bytes() != content


def test_unwritable_out_device_and_memory_fail_before_computing(unwritable_dir, tmp_path,
                                                                monkeypatch, capsys):
    net = _write_network(tmp_path / "net.npz", np.zeros(3), np.zeros((3, 3)))
    _no_computing(monkeypatch)
    out = unwritable_dir / "hc.npz"
    assert main(["heat-capacity", str(net), *HC, "--out", str(out)]) == 2
    assert str(unwritable_dir) in capsys.readouterr().err
    ok = tmp_path / "hc.npz"
    with pytest.raises(SystemExit) as exit_:   # past the declared bound of --betas
        main(["heat-capacity", str(net), *HC, "--betas", str(10 ** 12), "--out", str(ok)])
    assert exit_.value.code == 2
    assert "argument --betas: must be in 1 .. 10^6" in capsys.readouterr().err
    big = _write_network(tmp_path / "big.npz", np.zeros(500), np.zeros((500, 500)))
    assert main(["heat-capacity", str(big), *HC, "--betas", str(10 ** 6),
                 "--out", str(ok)]) == 2
    assert "networks (FILES) of up to N = 500" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(SystemExit) as exit_:  # argparse refuses the device
        main(["heat-capacity", str(net), *HC, "--device", "cuda", "--out", str(ok)])
    assert exit_.value.code == 2
    assert "CUDA is not available here" in capsys.readouterr().err
    assert main(["heat-capacity", str(net), *HC, "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    assert not ok.exists()
def test_one_beta_needs_equal_bounds(tmp_path, capsys):
    assert log_betas(1, 0.5, 0.5).tolist() == [0.5]
    with pytest.raises(ValueError, match="--betas 1 takes a single beta"):
        log_betas(1, 0.1, 10.0)  # used to give [0.1] and drop --beta-max silently
    net = _write_network(tmp_path / "net.npz", np.zeros(3), np.triu(np.full((3, 3), 0.2), 1))
    out = tmp_path / "x.npz"
    assert main(["heat-capacity", str(net), "--betas", "1", "--exact", "--quiet",
                 "--out", str(out)]) == 2
    assert "--beta-min 0.1 and --beta-max 10.0 differ" in capsys.readouterr().err
    assert main(["heat-capacity", str(net), "--betas", "1", "--beta-min", "2", "--beta-max", "2",
                 "--exact", "--quiet", "--out", str(out)]) == 0
    assert load_npz(out)["betas"].tolist() == [2.0]


@pytest.mark.parametrize("kind", ["complex", "string", "bool"])
def test_non_numeric_files_are_refused_naming_the_file(tmp_path, capsys, kind):
    h, J = np.zeros(3), np.triu(np.full((3, 3), 0.2), 1)
    cast = {"complex": lambda a: a + 1j, "string": lambda a: a.astype(str),
            "bool": lambda a: a > 0}[kind]
    path = tmp_path / f"{kind}.npz"
    np.savez(path, h=cast(h), J=cast(J))
    assert main(["heat-capacity", str(path), "--exact", "--quiet",
                 "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert f"{kind}.npz: h must hold real numbers" in err  # complex J was cast with a warning
    assert not (tmp_path / "x.npz").exists()


def test_huge_beta_counts_and_folder_outputs_fail_before_running(tmp_path, capsys):
    net = _write_network(tmp_path / "net.npz", np.zeros(3), np.triu(np.full((3, 3), 0.2), 1))
    with pytest.raises(SystemExit) as exit_:   # not a numpy MemoryError
        main(["heat-capacity", str(net), "--betas", str(10 ** 12), "--quiet",
              "--out", str(tmp_path / "x.npz")])
    assert exit_.value.code == 2 and "--betas" in capsys.readouterr().err
    assert main(["heat-capacity", str(net), "--quiet", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
