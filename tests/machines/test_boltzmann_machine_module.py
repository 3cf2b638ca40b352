"""BoltzmannMachine as an nn.Module: load_state_dict checks the topology and never rewrites a
shared Topology, sampling follows torch's global generator, repr, save/load with the
topology, argument-naming errors, energies of mean-field states."""

from __future__ import annotations

import pytest
import torch

from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import bipartite, fully_connected


def test_load_state_dict_of_another_topology_is_refused_and_the_topology_untouched():
    topo = bipartite(6, 2)
    before = topo.coupling_mask.clone()
    rbm_like = BoltzmannMachine(topo)
    other = BoltzmannMachine(topo)
    full = BoltzmannMachine(fully_connected(8))
    with pytest.raises(ValueError, match="coupling_mask of the state_dict differs"):
        rbm_like.load_state_dict(full.state_dict())
    assert torch.equal(topo.coupling_mask, before) and topo.n_couplings() == 12
    assert torch.equal(other.coupling_mask, before)
    # the buffers are the module's own copies: writing them leaves the Topology alone
    with torch.no_grad():
        rbm_like.coupling_mask.fill_(True)
    assert torch.equal(topo.coupling_mask, before)


def test_load_state_dict_of_the_same_topology_still_works():
    topo = bipartite(3, 2)
    src = BoltzmannMachine.from_params(IsingParams.random(2, topo,
                                                          torch.Generator().manual_seed(1)))
    dst = BoltzmannMachine(topo, 2)
    result = dst.load_state_dict(src.state_dict())
    assert not result.missing_keys and not result.unexpected_keys
    assert torch.equal(dst.couplings(), src.couplings())


def test_sampling_without_a_generator_follows_torch_manual_seed():
    bm = BoltzmannMachine.from_params(IsingParams.random(1, fully_connected(6),
                                                         torch.Generator().manual_seed(2)))
    torch.manual_seed(3)
    a = bm.sample(3, replicas=8, backend="torch").spins
    b = bm.sample(3, replicas=8, backend="torch").spins
    torch.manual_seed(3)
    c = bm.sample(3, replicas=8, backend="torch").spins
    assert torch.equal(a, c) and not torch.equal(a, b)


def test_wrong_replicas_for_given_chains_names_the_argument():
    bm = BoltzmannMachine(fully_connected(8), 2)
    chains = bm.sample(1, replicas=5, generator=torch.Generator().manual_seed(0),
                       backend="torch")
    with pytest.raises(ValueError, match=r"replicas=1 need \(2, 8\)"):
        bm.sample(1, chains=chains, backend="torch")


def test_repr_says_what_the_model_is():
    text = repr(BoltzmannMachine(bipartite(3, 2), 4))
    assert text == ("BoltzmannMachine(n_units=5, batch_size=4, n_couplings=6, "
                    "groups={visible: 3, hidden: 2, all: 5}, dtype=torch.float64, device=cpu)")


def test_save_and_load_with_the_topology(tmp_path):
    topo = bipartite(4, 3)
    bm = BoltzmannMachine.from_params(IsingParams.random(2, topo,
                                                         torch.Generator().manual_seed(4)))
    bm.save(tmp_path / "bm.npz")
    back = BoltzmannMachine.load(tmp_path / "bm.npz")
    assert torch.equal(back.topology.coupling_mask, topo.coupling_mask)
    assert back.topology.groups == topo.groups and back.batch_size == 2
    assert torch.equal(back.couplings(), bm.couplings())
    assert torch.equal(back.fields(), bm.fields())


def test_energy_of_mean_field_states():
    bm = BoltzmannMachine.from_params(IsingParams.random(1, fully_connected(4),
                                                         torch.Generator().manual_seed(5)))
    m = torch.tensor([[[0.2, -0.5, 1.0, 0.0]]], dtype=torch.float64)
    h, J = bm.fields()[0], bm.couplings()[0]
    want = -(h @ m[0, 0]) - 0.5 * m[0, 0] @ J @ m[0, 0]
    torch.testing.assert_close(bm.energy(m, mean_field=True)[0, 0], want)
    with pytest.raises(ValueError, match="mean_field=True"):
        bm.energy(m)
    with pytest.raises(ValueError, match=r"must lie in \[-1, 1\]"):
        bm.energy(2 * m, mean_field=True)
