"""torch_ising.sampler.registry: rules and backends as data. A backend says which rules it
implements; requests it cannot run get an error naming why, and "auto" picks the device's
default for the rule."""

from __future__ import annotations

import pytest
import torch

from torch_ising.model.params import IsingParams
from torch_ising.model.topology import bipartite, fully_connected
from torch_ising.sampler import registry as reg
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.rules.glauber import random_state


def test_the_built_in_rules_and_who_implements_them():
    assert reg.rule_names() == ["block-gibbs", "embodied", "glauber"]
    assert reg.get_rule("embodied").embodied and not reg.get_rule("glauber").embodied
    assert set(reg.BACKENDS["torch"].rules) == {"glauber", "embodied", "block-gibbs"}
    assert set(reg.BACKENDS["numba"].rules) == {"glauber", "embodied"}
    assert reg.backend_names("block-gibbs") == ["torch"]
    # block Gibbs is a rule, not a backend
    assert "block-gibbs" not in reg.BACKENDS
    with pytest.raises(ValueError, match=r"unknown rule 'metropolis'; available: \['block-gibbs'"):
        reg.get_rule("metropolis")


def test_auto_picks_the_device_default_and_explicit_names_are_checked():
    assert reg.select_backend("auto", "glauber", "cpu").name == "numba"
    assert reg.select_backend("auto", "embodied", "cpu").name == "numba"
    # no compiled backend implements block Gibbs: "auto" is the eager one
    assert reg.select_backend("auto", "block-gibbs", "cpu").name == "torch"
    assert reg.select_backend("torch", "embodied", "cuda").name == "torch"  # eager: any device
    with pytest.raises(ValueError, match=r"backend 'numba' runs on \['cpu'\], not on cuda"):
        reg.select_backend("numba", "glauber", "cuda")
    with pytest.raises(ValueError, match="unknown backend 'fast'; available for rule 'glauber': "):
        reg.select_backend("fast", "glauber", "cpu")
    with pytest.raises(ValueError, match="backend 'numba' does not implement rule 'block-gibbs'"):
        reg.select_backend("numba", "block-gibbs", "cpu")
    with pytest.raises(ValueError, match="unknown rule 'lattice'"):
        reg.select_backend("torch", "lattice", "cpu")
    numba = reg.BACKENDS["numba"]
    assert numba.session is not None and "histograms" in numba.recorders
    assert numba.auto_for == ("cpu",) and reg.BACKENDS["torch"].session is None


def test_a_registered_backend_runs_through_run(monkeypatch):
    calls = []
    eager = reg.BACKENDS["torch"].rules["glauber"]

    def counting(state, params, beta, generator, n_sweeps, field, clamped, statistics,
                 progress=False):
        calls.append(n_sweeps)
        return eager(state, params, beta, generator, n_sweeps, field, clamped, statistics,
                     progress)

    monkeypatch.setitem(reg.BACKENDS, "counting",
                        reg.Backend("counting", ("cpu",), rules={"glauber": counting}))
    g = torch.Generator().manual_seed(3)
    params = IsingParams.random(5, fully_connected(7), g)
    state = random_state(5, 7, g)
    out = run(Chains(state, torch.Generator().manual_seed(1)), params, 1.0, 11,
              backend="counting")
    ref = run(Chains(state, torch.Generator().manual_seed(1)), params, 1.0, 11,
              backend="torch")
    assert calls == [11] and torch.equal(out.spins, ref.spins)
    with pytest.raises(ValueError, match="backend 'counting' does not implement rule 'embodied'"):
        reg.select_backend("counting", "embodied", "cpu")


def test_the_rule_must_fit_the_request():
    g = torch.Generator().manual_seed(0)
    params = IsingParams.random(2, bipartite(3, 4), g)
    chains = Chains.start(params, g)
    with pytest.raises(ValueError, match="rule 'embodied' steps an environment: pass embodiment="):
        run(chains, params, 1.0, 1, rule="embodied")
    with pytest.raises(ValueError, match="unknown rule 'gibbs'"):
        run(chains, params, 1.0, 1, rule="gibbs")


def test_registration_is_checked(monkeypatch):
    monkeypatch.setattr(reg, "BACKENDS", dict(reg.BACKENDS))
    monkeypatch.setattr(reg, "RULES", dict(reg.RULES))
    torch_backend = reg.BACKENDS["torch"]
    with pytest.raises(ValueError, match="'torch' is registered already; pass replace=True"):
        reg.register_backend(torch_backend)
    assert reg.register_backend(torch_backend, replace=True) is torch_backend
    with pytest.raises(ValueError, match="implements no rule"):
        reg.register_backend(reg.Backend("idle", ("cpu",)))
    with pytest.raises(ValueError, match="other than 'auto'"):
        reg.register_backend(reg.Backend("auto", ("cpu",), rules=torch_backend.rules))
    with pytest.raises(TypeError, match="must be a Backend"):
        reg.register_backend("numba")
    with pytest.raises(ValueError, match="a rule 'glauber' is registered already"):
        reg.register_rule(reg.RULES["glauber"])
    with pytest.raises(TypeError, match="must be a Rule"):
        reg.register_rule("glauber")
