"""torch_ising.sampler.registry: backends declare what they run; requests they cannot run get
an error naming why, and "auto" picks the device's default."""

from __future__ import annotations

import pytest
import torch

from torch_ising.sampler import registry as reg
from torch_ising.sampler.rules.glauber import random_state, run_sweeps
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected


def test_auto_picks_the_device_default_and_explicit_names_are_checked():
    assert reg.select_backend("auto", "isolated", "cpu").name == "numba"
    assert reg.select_backend("auto", "embodied", "cpu").name == "numba"
    assert reg.select_backend("torch", "embodied", "cuda").name == "torch"  # eager: any device
    with pytest.raises(ValueError, match=r"backend 'numba' runs on \['cpu'\], not on cuda"):
        reg.select_backend("numba", "isolated", "cuda")
    with pytest.raises(ValueError, match="unknown backend 'fast'; available: "):
        reg.select_backend("fast", "isolated", "cpu")
    with pytest.raises(ValueError, match="kind must be one of"):
        reg.select_backend("torch", "lattice", "cpu")
    numba = reg.BACKENDS["numba"]
    assert numba.session and "histograms" in numba.recorders and numba.auto_for == ("cpu",)


def test_a_registered_backend_runs_through_run_sweeps(monkeypatch):
    calls = []

    def counting(state, params, beta, generator, n_sweeps, field, clamped, statistics,
                 progress=False):
        calls.append(n_sweeps)
        return reg.BACKENDS["torch"].isolated(state, params, beta, generator, n_sweeps, field,
                                              clamped, statistics, progress)

    monkeypatch.setitem(reg.BACKENDS, "counting", reg.Backend("counting", ("cpu",),
                                                              isolated=counting))
    g = torch.Generator().manual_seed(3)
    params = IsingParams.random(5, fully_connected(7), g)
    state = random_state(5, 7, g)
    out = run_sweeps(state, params, 1.0, torch.Generator().manual_seed(1), 11, backend="counting")
    ref = run_sweeps(state, params, 1.0, torch.Generator().manual_seed(1), 11, backend="torch")
    assert calls == [11] and torch.equal(out, ref)
    with pytest.raises(ValueError, match="backend 'counting' cannot run embodied networks"):
        reg.select_backend("counting", "embodied", "cpu")


def test_registration_is_checked(monkeypatch):
    monkeypatch.setattr(reg, "BACKENDS", dict(reg.BACKENDS))
    torch_backend = reg.BACKENDS["torch"]
    with pytest.raises(ValueError, match="'torch' is registered already; pass replace=True"):
        reg.register_backend(torch_backend)
    assert reg.register_backend(torch_backend, replace=True) is torch_backend
    with pytest.raises(ValueError, match="runs nothing"):
        reg.register_backend(reg.Backend("idle", ("cpu",)))
    with pytest.raises(ValueError, match="other than 'auto'"):
        reg.register_backend(reg.Backend("auto", ("cpu",), isolated=torch_backend.isolated))
    with pytest.raises(TypeError, match="must be a Backend"):
        reg.register_backend("numba")
