import itertools

import pytest
import torch

from torch_ising.model.energy import energy, local_fields
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected


def _setup(b=3, n=7, seed=0):
    g = torch.Generator()
    g.manual_seed(seed)
    p = IsingParams.random(b, fully_connected(n), g)
    s = torch.where(torch.rand(b, n, generator=g) < 0.5, -1.0, 1.0).double()
    field = torch.randn(b, n, generator=g, dtype=torch.float64)
    return p, s, field


def test_energy_and_local_fields_match_brute_force():
    p, s, field = _setup()
    E = energy(s, p, field)
    H = local_fields(s, p, field)
    for b in range(p.batch_size):
        e = 0.0
        for i in range(p.n_units):
            e -= (p.h[b, i] + field[b, i]) * s[b, i]
        for i, j in itertools.combinations(range(p.n_units), 2):
            e -= p.J[b, i, j] * s[b, i] * s[b, j]
        assert float(E[b]) == pytest.approx(float(e), abs=1e-12)
        for i in range(p.n_units):
            hi = p.h[b, i] + field[b, i] + sum(p.J[b, i, j] * s[b, j] for j in range(p.n_units))
            assert float(H[b, i]) == pytest.approx(float(hi), abs=1e-12)


def test_energy_difference_of_a_flip_is_2_s_H():
    # The Glauber rule relies on dE(flip i) = 2 s_i H_i.
    p, s, field = _setup(seed=1)
    H = local_fields(s, p, field)
    for i in range(p.n_units):
        t = s.clone()
        t[:, i] *= -1
        dE = energy(t, p, field) - energy(s, p, field)
        assert torch.allclose(dE, 2 * s[:, i] * H[:, i], atol=1e-12)


def test_bad_states():
    p, s, field = _setup()
    with pytest.raises(ValueError, match="shape"):
        energy(s[:, :5], p)
    with pytest.raises(ValueError, match="-1 or \\+1"):
        energy(s * 0.5, p)
    with pytest.raises(TypeError, match="dtype"):
        energy(s.float(), p)
    with pytest.raises(ValueError, match="field"):
        energy(s, p, field[:, :3])
