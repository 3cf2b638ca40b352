import pytest
import torch

from torch_ising.model.topology import (
    Topology,
    bipartite,
    embodied,
    fully_connected,
    square_lattice,
)


def test_embodied_mask_allows_only_pairs_with_a_hidden_end():
    topo = embodied(n_hidden=5)  # 4 sensors, 5 hidden, 2 motors
    assert topo.n_units == 11
    s, h, m = topo.group("sensors"), topo.group("hidden"), topo.group("motors")
    assert s == (0, 1, 2, 3) and h == (4, 5, 6, 7, 8) and m == (9, 10)
    mask = topo.coupling_mask
    for i in range(11):
        for j in range(11):
            expected = i != j and (i in h or j in h)
            assert bool(mask[i, j]) == expected, (i, j)
    assert topo.field_mask.tolist() == [False] * 4 + [True] * 7
    assert topo.input_units == s
    # hidden-hidden (5*4/2) + sensor-hidden (4*5) + hidden-motor (5*2)
    assert topo.n_couplings() == 10 + 20 + 10


def test_fully_connected_and_lattice_and_bipartite():
    assert fully_connected(7).n_couplings() == 21
    lat = square_lattice(5)
    assert lat.n_units == 25
    assert lat.coupling_mask.sum(1).tolist() == [4] * 25   # periodic: 4 neighbours each
    assert bool(lat.coupling_mask[0, 1]) and bool(lat.coupling_mask[0, 4])   # wrap in x
    assert bool(lat.coupling_mask[0, 5]) and bool(lat.coupling_mask[0, 20])  # wrap in y
    rbm = bipartite(3, 2)
    assert rbm.n_couplings() == 6 and not bool(rbm.coupling_mask[0, 1])


def test_user_mask_and_bad_masks():
    mask = torch.zeros(3, 3, dtype=torch.bool)
    mask[0, 1] = mask[1, 0] = True
    topo = Topology.from_mask(mask, groups={"pair": [0, 1]})
    assert topo.group("pair") == (0, 1)
    with pytest.raises(ValueError, match="symmetric"):
        Topology.from_mask(torch.triu(torch.ones(3, 3, dtype=torch.bool), 1))
    with pytest.raises(ValueError, match="diagonal"):
        Topology.from_mask(torch.ones(3, 3, dtype=torch.bool))
    with pytest.raises(TypeError, match="bool"):
        Topology.from_mask(torch.zeros(3, 3))
    with pytest.raises(ValueError, match="outside"):
        Topology.from_mask(mask, groups={"bad": [5]})
    with pytest.raises(KeyError, match="no group"):
        topo.group("motors")
    with pytest.raises(ValueError, match="n_hidden"):
        embodied(0)
    with pytest.raises(ValueError, match="size"):
        square_lattice(1)
