import itertools
import math

import pytest
import torch

from torch_ising.model.exact import all_states, exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected


def _model(b, n, seed):
    g = torch.Generator()
    g.manual_seed(seed)
    return IsingParams.random(b, fully_connected(n), g)


def test_all_states_order():
    s = all_states(3)
    assert s.shape == (8, 3)
    assert s[0].tolist() == [-1, -1, -1] and s[1].tolist() == [-1, -1, 1]
    assert s[4].tolist() == [1, -1, -1] and s[7].tolist() == [1, 1, 1]


def test_against_brute_force_sums():
    p = _model(2, 5, 0)
    beta = torch.tensor([0.7, 1.3], dtype=torch.float64)
    ex = exact_statistics(p, beta, return_probabilities=True)
    for b in range(2):
        weights, energies, states = [], [], []
        for spins in itertools.product([-1.0, 1.0], repeat=5):
            s = torch.tensor(spins, dtype=torch.float64)
            e = -float(p.h[b] @ s) - sum(float(p.J[b, i, j]) * spins[i] * spins[j]
                                         for i, j in itertools.combinations(range(5), 2))
            weights.append(math.exp(-float(beta[b]) * e))
            energies.append(e)
            states.append(s)
        z = sum(weights)
        probs = [w / z for w in weights]
        e_mean = sum(p_ * e for p_, e in zip(probs, energies))
        e_var = sum(p_ * (e - e_mean) ** 2 for p_, e in zip(probs, energies))
        m = sum(p_ * s for p_, s in zip(probs, states))
        c = sum(p_ * torch.outer(s, s) for p_, s in zip(probs, states))
        assert float(ex.log_partition[b]) == pytest.approx(math.log(z), abs=1e-12)
        assert torch.allclose(ex.probabilities[b], torch.tensor(probs, dtype=torch.float64),
                              atol=1e-14)
        assert float(ex.energy_mean[b]) == pytest.approx(e_mean, abs=1e-12)
        assert float(ex.energy_var[b]) == pytest.approx(e_var, abs=1e-12)
        assert float(ex.heat_capacity[b]) == pytest.approx(float(beta[b]) ** 2 * e_var, abs=1e-12)
        assert torch.allclose(ex.means[b], m, atol=1e-12)
        assert torch.allclose(ex.correlations[b], c, atol=1e-12)
        entropy = -sum(p_ * math.log(p_) for p_ in probs)
        assert float(ex.entropy[b]) == pytest.approx(entropy, abs=1e-12)


def test_thermodynamic_identities():
    # <E> = -d log Z / d beta and Var E = d^2 log Z / d beta^2 (central differences, error
    # O(eps^2) ~ 1e-8 relative to the 3rd/4th cumulants, far inside the 1e-5 tolerance).
    p = _model(1, 7, 1)
    eps = 1e-4
    z = [float(exact_statistics(p, 1.0 + d).log_partition[0]) for d in (-eps, 0.0, eps)]
    ex = exact_statistics(p, 1.0)
    assert -(z[2] - z[0]) / (2 * eps) == pytest.approx(float(ex.energy_mean[0]), rel=1e-6)
    assert (z[2] - 2 * z[1] + z[0]) / eps ** 2 == pytest.approx(float(ex.energy_var[0]), rel=1e-4)
    assert float(ex.entropy[0]) == pytest.approx(
        float(ex.log_partition[0] + ex.energy_mean[0]), abs=1e-10)


def test_independent_spins_known_answer():
    topo = fully_connected(11)
    h = torch.linspace(-1.5, 1.5, 11, dtype=torch.float64)[None]
    p = IsingParams(h, torch.zeros(1, 11, 11, dtype=torch.float64), topo)
    beta = 0.8
    ex = exact_statistics(p, beta)
    assert torch.allclose(ex.means[0], torch.tanh(beta * h[0]), atol=1e-12)
    c_expected = beta ** 2 * (h[0] ** 2 / torch.cosh(beta * h[0]) ** 2).sum()
    assert float(ex.heat_capacity[0]) == pytest.approx(float(c_expected), rel=1e-10)
    assert float(ex.log_partition[0]) == pytest.approx(
        float(torch.log(2 * torch.cosh(beta * h[0])).sum()), rel=1e-12)


def test_clamped_enumeration_is_the_conditional_distribution():
    p = _model(1, 5, 2)
    clamped = torch.tensor([False, True, False, False, True])
    cs = torch.tensor([[1.0, -1.0, 1.0, 1.0, 1.0]], dtype=torch.float64)
    ex = exact_statistics(p, 1.0, clamped=clamped, clamped_state=cs, return_probabilities=True)
    full = exact_statistics(p, 1.0, return_probabilities=True)
    states = all_states(5)
    keep = (states[:, 1] == -1) & (states[:, 4] == 1)
    cond = full.probabilities[0][keep] / full.probabilities[0][keep].sum()
    assert torch.allclose(ex.probabilities[0], cond, atol=1e-14)
    assert float(ex.means[0, 1]) == pytest.approx(-1.0, abs=1e-14)
    assert float(ex.means[0, 4]) == pytest.approx(1.0, abs=1e-14)


def test_bad_inputs():
    p = _model(1, 5, 3)
    with pytest.raises(ValueError, match="max_units"):
        exact_statistics(p, 1.0, max_units=4)
    with pytest.raises(ValueError, match="beta must be > 0"):
        exact_statistics(p, 0.0)
    with pytest.raises(ValueError, match="clamped_state"):
        exact_statistics(p, 1.0, clamped=torch.tensor([True, False, False, False, False]))
    with pytest.raises(ValueError, match="2\\^21"):
        exact_statistics(_model(1, 21, 0), 1.0)
