import pytest
import torch

from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied, fully_connected


def _gen(seed=0):
    g = torch.Generator()
    g.manual_seed(seed)
    return g


def test_upper_triangular_round_trip_and_symmetry():
    topo = fully_connected(7)
    p = IsingParams.random(3, topo, _gen(), coupling_scale=0.7)
    assert torch.equal(p.J, p.J.transpose(1, 2))
    assert torch.all(p.J.diagonal(dim1=1, dim2=2) == 0)
    upper = p.to_upper_triangular()
    assert torch.all(torch.tril(upper) == 0)
    back = IsingParams.from_upper_triangular(p.h, upper, topo)
    assert torch.equal(back.J, p.J)
    # The authors' energy convention sums i<j once: J_upper[i, j] is J_ij itself.
    i, j = 1, 5
    assert upper[0, i, j] == p.J[0, i, j] == p.J[0, j, i]


def test_embodied_random_respects_masks():
    topo = embodied(3)
    p = IsingParams.random(5, topo, _gen(1))
    assert torch.all(p.J[:, ~topo.coupling_mask] == 0)
    assert torch.all(p.h[:, ~topo.field_mask] == 0)
    assert torch.all(p.J[:, topo.coupling_mask] != 0)


def test_repeat_select_concatenate():
    p = IsingParams.random(2, fully_connected(5), _gen(2))
    r = p.repeat(3)
    assert r.batch_size == 6 and torch.equal(r.h[3], p.h[1]) and torch.equal(r.J[2], p.J[0])
    assert torch.equal(p.select([1]).h, p.h[1:2])
    assert IsingParams.concatenate([p, p]).batch_size == 4


def test_float32_and_tiny_asymmetry_is_repaired():
    topo = fully_connected(5)
    p = IsingParams.random(1, topo, _gen(3), dtype=torch.float32)
    J = p.J.clone()
    J[0, 0, 1] += 1e-7
    q = IsingParams(p.h, J, topo)
    assert torch.equal(q.J, q.J.transpose(1, 2))


@pytest.mark.parametrize("change, error, match", [
    (lambda h, J: (h[None], J), ValueError, "dimensions"),
    (lambda h, J: (h, J[:, :, :4]), ValueError, "shape"),
    (lambda h, J: (h.to(torch.int64), J), TypeError, "float"),
    (lambda h, J: (h, J.float()), TypeError, "one dtype"),
    (lambda h, J: (h.index_fill(1, torch.tensor([0]), float("nan")), J), ValueError, "NaN"),
    (lambda h, J: (h, J.index_fill(2, torch.tensor([1]), float("inf"))), ValueError, "NaN or inf"),
    (lambda h, J: (h[:, :4], J[:, :4, :4]), ValueError, "topology"),
])
def test_bad_parameters_are_named(change, error, match):
    topo = fully_connected(5)
    p = IsingParams.random(2, topo, _gen(4))
    h, J = change(p.h.clone(), p.J.clone())
    with pytest.raises(error, match=match):
        IsingParams(h, J, topo)


def test_invariants_are_enforced():
    topo = embodied(2)
    p = IsingParams.random(1, topo, _gen(5))
    J = p.J.clone()
    J[0, 0, 5] += 0.3
    with pytest.raises(ValueError, match="symmetric"):
        IsingParams(p.h, J, topo)
    J = p.J.clone()
    J[0, 3, 3] = 0.1
    with pytest.raises(ValueError, match="diagonal"):
        IsingParams(p.h, J, topo)
    J = p.J.clone()
    J[0, 0, 1] = J[0, 1, 0] = 0.2   # sensor-sensor: forbidden
    with pytest.raises(ValueError, match="outside the topology"):
        IsingParams(p.h, J, topo)
    h = p.h.clone()
    h[0, 0] = 0.5                    # a sensor field
    with pytest.raises(ValueError, match="field"):
        IsingParams(h, p.J, topo)
    with pytest.raises(ValueError, match="upper-triangular"):
        IsingParams.from_upper_triangular(p.h, p.J, topo)
