import numpy as np
import pytest
import torch

from torch_ising.authors.networks import load_authors_npz
from torch_ising.model.energy import energy
from torch_ising._utils.io import FileFormatError


def test_isolated_network_loads_with_the_authors_energy(reference_data):
    path = reference_data / "isolated-networks" / "n08-net3.npz"
    raw = np.load(path)
    model = load_authors_npz(path)
    assert model.params.n_units == 8 and model.c_reference is None
    s = torch.tensor([[1, -1, 1, 1, -1, -1, 1, -1]], dtype=torch.float64)
    # E = -sum h s - sum_{i<j} J_ij s_i s_j with the stored upper triangle.
    e = -raw["h"] @ s[0].numpy() - s[0].numpy() @ np.triu(raw["J"], 1) @ s[0].numpy()
    assert float(energy(s, model.params)) == pytest.approx(float(e), abs=1e-12)


def test_agent_loads_with_sensor_hidden_motor_order(reference_data):
    model = load_authors_npz(reference_data / "acrobot" / "nh08-agent2.npz")
    topo = model.params.topology
    assert topo.group("sensors") == (0, 1, 2, 3) and topo.group("motors") == (12, 13)
    assert model.c_reference.shape == (14, 13)
    assert torch.all(model.c_reference[:, :-1] >= model.c_reference[:, 1:])
    assert torch.all(model.params.h[0, :4] == 0)


def test_foreign_and_corrupt_files(tmp_path):
    np.savez(tmp_path / "foreign.npz", weights=np.zeros(3))
    with pytest.raises(FileFormatError, match="missing array"):
        load_authors_npz(tmp_path / "foreign.npz")
    np.savez(tmp_path / "shape.npz", h=np.zeros(3), J=np.zeros((4, 4)))
    with pytest.raises(FileFormatError, match="h must be"):
        load_authors_npz(tmp_path / "shape.npz")
    np.savez(tmp_path / "nan.npz", h=np.array([np.nan, 0, 0]), J=np.zeros((3, 3)))
    with pytest.raises(FileFormatError, match="NaN"):
        load_authors_npz(tmp_path / "nan.npz")
    np.savez(tmp_path / "lower.npz", h=np.zeros(3), J=np.tril(np.ones((3, 3)), -1))
    with pytest.raises(FileFormatError, match="upper-triangular"):
        load_authors_npz(tmp_path / "lower.npz")


def test_reference_data_dir_refuses_an_explicit_missing_folder(tmp_path, monkeypatch):
    from torch_ising._utils.validation import InputError
    from torch_ising.authors.networks import reference_data_dir
    monkeypatch.setenv("TORCH_ISING_REFERENCE_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(InputError, match="TORCH_ISING_REFERENCE_DATA=.*nowhere: no such folder"):
        reference_data_dir()
    monkeypatch.setenv("TORCH_ISING_REFERENCE_DATA", str(tmp_path))
    assert reference_data_dir() == tmp_path


def test_authors_lattice_runs(reference_data, tmp_path):
    from torch_ising.authors.networks import authors_lattice_runs
    runs = authors_lattice_runs(reference_data)
    assert sorted(runs) == ["run-a", "run-b"]
    assert all(v.shape == (79800,) for v in runs.values())
    assert authors_lattice_runs(tmp_path) == {}
