"""The lattice-correlations command (end to end, bad input) and the P(c) histogram/plot."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from analysis.correlations import correlation_histogram, plot_correlation_distribution
from torch_ising import cli
from torch_ising.io import load_npz, settings_of
from torch_ising.lattice import CRITICAL_COUPLING, nearest_neighbour_correlation_exact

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
                                          (["--beta", "-1"], "--beta")])
def test_command_bad_input(tmp_path, capsys, args, message):
    out = tmp_path / "never.npz"
    rc = cli.main(["lattice-correlations", "--out", str(out), "--quiet"] + args)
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
    from torch_ising.commands import lattice_correlations

    def computing(*args, **kwargs):
        raise AssertionError("computation started")

    monkeypatch.setattr(lattice_correlations, "simulate", computing)
    assert cli.main(LATTICE + ["--out", str(unwritable_dir / "pc.npz")]) == 2
    assert str(unwritable_dir) in capsys.readouterr().err
    out = tmp_path / "pc.npz"
    assert cli.main(LATTICE + ["--size", "100000", "--out", str(out)]) == 2
    assert "GiB of memory" in capsys.readouterr().err
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert cli.main(LATTICE + ["--device", "cuda", "--out", str(out)]) == 2
    assert "no usable CUDA GPU" in capsys.readouterr().err
    assert not out.exists()
