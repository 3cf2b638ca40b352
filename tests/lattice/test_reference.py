"""The reference distribution P(c): the shipped default, the authors' runs, sorted sampling."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_ising._utils.io import save_npz_atomic
from torch_ising.lattice.exact import nearest_neighbour_correlation_exact
from torch_ising.lattice.critical import upper_triangle_values
from torch_ising.lattice.reference import ReferenceCorrelations


def reference_data_dir() -> Path:
    env = os.environ.get("TORCH_ISING_REFERENCE_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "reference-data"


def authors_runs() -> tuple[np.ndarray, np.ndarray]:
    folder = reference_data_dir() / "lattice-correlations"
    paths = [folder / "run-a.npy", folder / "run-b.npy"]
    if not all(p.is_file() for p in paths):
        pytest.skip(f"authors' lattice correlations not found in {folder}")
    return tuple(np.load(p, allow_pickle=False) for p in paths)  # type: ignore[return-value]


@pytest.fixture(scope="module")
def default() -> ReferenceCorrelations:
    return ReferenceCorrelations.default()


def _nearest_neighbour_mean(values: np.ndarray, size: int = 20) -> float:
    """Mean C over the 2 L^2 bonds, read from the i < j row-major list (site = x + L y)."""
    n = size * size
    c = np.zeros((n, n))
    i, j = np.triu_indices(n, k=1)
    c[i, j] = values
    c = c + c.T
    site = np.arange(n)
    x, y = site % size, site // size
    return float(np.concatenate([c[site, (x + 1) % size + size * y],
                                 c[site, x + size * ((y + 1) % size)]]).mean())


def test_default_has_all_pairs_of_the_20x20_lattice(default):
    assert default.values.shape == (79_800,)
    assert default.values.dtype == np.float64
    assert default.settings["size"] == 20 and default.settings["sweeps"] == 10 ** 6


def test_default_nearest_neighbour_matches_exact(default):
    # Exact <s_i s_j> of a bond of the 20 x 20 lattice at beta_c (Kaufman): 0.72265. The
    # connected value also subtracts <s_i><s_j>, which is small but not zero after 10^6 sweeps.
    exact = nearest_neighbour_correlation_exact(20, 1.0)
    assert abs(_nearest_neighbour_mean(default.values) - exact) < 0.005


def test_default_close_to_authors_runs(default):
    from scipy.stats import ks_2samp

    run_a, run_b = authors_runs()
    # Two independent 10^6-sweep estimates differ (critical slowing down): their KS distance
    # (0.143) measures the run-to-run noise. Ours must be no further from either than 1.5x that.
    between = ks_2samp(run_a, run_b).statistic
    for run in (run_a, run_b):
        assert ks_2samp(default.values, run).statistic <= 1.5 * between
        assert abs(default.median() - np.median(run)) < 0.01


def test_sample_sorted_shape_order_and_support(default):
    g = torch.Generator().manual_seed(11)
    out = default.sample_sorted(3, 7, g)
    assert out.shape == (3, 7, 6) and out.dtype == torch.float64
    assert bool((out[..., :-1] >= out[..., 1:]).all())
    assert np.isin(out.numpy(), default.values).all()
    out32 = default.sample_sorted(2, 5, torch.Generator().manual_seed(1), dtype=torch.float32)
    assert out32.dtype == torch.float32 and out32.shape == (2, 5, 4)


def test_sample_sorted_draws_with_replacement_uniformly():
    # From {0.1, 0.2, 0.3, 0.4, 0.5}: each value has probability 1/5; 13 * 11 * 10 = 1430 draws
    # give counts with sd sqrt(1430 * 0.16) = 15, so +-6 sd = 90 around 286 cannot fail by chance.
    ref = ReferenceCorrelations.from_array([0.1, 0.2, 0.3, 0.4, 0.5])
    out = ref.sample_sorted(13, 11, torch.Generator().manual_seed(5))
    counts = np.array([(np.isclose(out.numpy(), v)).sum() for v in ref.values])
    assert counts.sum() == 1430
    assert np.all(np.abs(counts - 286) < 90)


def test_sample_sorted_reproducible():
    ref = ReferenceCorrelations.from_array(np.linspace(-0.5, 0.9, 17))
    a = ref.sample_sorted(2, 5, torch.Generator().manual_seed(3))
    b = ref.sample_sorted(2, 5, torch.Generator().manual_seed(3))
    c = ref.sample_sorted(2, 5, torch.Generator().manual_seed(4))
    assert torch.equal(a, b) and not torch.equal(a, c)


@pytest.mark.parametrize("kwargs,error", [({"n_networks": 0}, ValueError),
                                          ({"n_units": 1}, ValueError),
                                          ({"n_units": 2.5}, TypeError),
                                          ({"generator": 3}, TypeError),
                                          ({"dtype": torch.int64}, TypeError)])
def test_sample_sorted_bad_input(kwargs, error):
    ref = ReferenceCorrelations.from_array([0.1, 0.2, 0.3])
    args = {"n_networks": 2, "n_units": 3, "generator": torch.Generator().manual_seed(0)}
    args.update(kwargs)
    with pytest.raises(error):
        ref.sample_sorted(**args)


@pytest.mark.parametrize("values,match", [([0.5, 1.5], r"\[-1, 1\]"), ([0.1, np.nan], "NaN"),
                                          ([0.1, np.inf], "NaN"), ([0.3], "at least 2"),
                                          ([[0.1, 0.2], [0.3, 0.4]], "one-dimensional")])
def test_bad_values_rejected(values, match):
    with pytest.raises(ValueError, match=match):
        ReferenceCorrelations.from_array(values)


def test_from_file_npz_and_npy(tmp_path):
    values = np.array([0.7, 0.5, 0.6])
    save_npz_atomic(tmp_path / "ref.npz", {"correlations": values}, settings={"size": 2})
    np.save(tmp_path / "ref.npy", values)
    from_npz = ReferenceCorrelations.from_file(tmp_path / "ref.npz")
    from_npy = ReferenceCorrelations.from_file(tmp_path / "ref.npy")
    np.testing.assert_array_equal(from_npz.values, values)
    np.testing.assert_array_equal(from_npy.values, values)
    assert from_npz.settings == {"size": 2}
    with pytest.raises(FileNotFoundError):
        ReferenceCorrelations.from_file(tmp_path / "missing.npz")
    save_npz_atomic(tmp_path / "other.npz", {"something": values})
    with pytest.raises(ValueError, match="correlations"):
        ReferenceCorrelations.from_file(tmp_path / "other.npz")


@pytest.mark.filterwarnings("ignore:the lattice at beta")  # L = 4 magnetises in 50 sweeps
def test_from_lattice_small():
    ref = ReferenceCorrelations.from_lattice(size=4, sweeps=50, warmup=10, replicas=3, seed=1)
    assert ref.values.shape == (120,)
    assert ref.settings["size"] == 4


def test_upper_triangle_values_row_major():
    c = np.arange(25.0).reshape(5, 5)
    np.testing.assert_array_equal(upper_triangle_values(c),
                                  [1, 2, 3, 4, 7, 8, 9, 13, 14, 19])
    t = upper_triangle_values(torch.as_tensor(c))
    assert isinstance(t, torch.Tensor) and t.tolist() == [1, 2, 3, 4, 7, 8, 9, 13, 14, 19]
    with pytest.raises(ValueError, match="square"):
        upper_triangle_values(np.zeros((3, 4)))


def test_from_lattice_raw_or_connected_and_a_magnetised_lattice_warns():
    """Above beta_c a small lattice (L = 6, warm) stays in one phase: connected correlations
    near 0, raw near m^2 ~ 1. Asking for the connected ones warns (the rule would learn
    J = 0); the raw ones do not, and say they are raw."""
    with pytest.warns(UserWarning, match="magnetised"):
        conn = ReferenceCorrelations.from_lattice(size=6, sweeps=200, warmup=200, seed=2,
                                                  beta=1.5)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        raw = ReferenceCorrelations.from_lattice(size=6, sweeps=200, warmup=200, seed=2,
                                                 beta=1.5, correlations="raw")
        # at beta_c the magnetisation of a small lattice wanders and flips: pooled over 5000
        # sweeps of 4 replicas the sites' means are near 0
        crit = ReferenceCorrelations.from_lattice(size=6, sweeps=5000, warmup=100, replicas=4,
                                                  seed=2)
    assert conn.kind == "connected" and raw.kind == "raw" and crit.kind == "connected"
    assert abs(conn.median()) < 0.2 < 0.8 < raw.median()
    assert raw.settings["mean_abs_site_magnetization"] > 0.9
    assert "raw" in repr(raw)
    with pytest.raises(ValueError, match="correlations must be one of"):
        ReferenceCorrelations.from_lattice(size=4, sweeps=2, warmup=0, correlations="both")
    with pytest.raises(ValueError, match="kind must be one of"):
        ReferenceCorrelations.from_array([0.1, 0.2], kind="mixed")
