"""LayeredBoltzmannMachine (torch_ising.machines.layered): energy and conditionals against
enumeration, one layer pair equals an RBM, block Gibbs reaches the exact marginals, mean
field, PCD training through the data step functions, files, errors."""

from __future__ import annotations

import pytest
import torch

from torch_ising.analysis.likelihood import binary_states
from torch_ising.learning.data import fit
from torch_ising.machines.layered import LayeredBoltzmannMachine
from torch_ising.machines.rbm import RBM

SIZES = (4, 3, 2)


def _dbm(seed: int = 0, sizes=SIZES, scale: float = 1.0) -> LayeredBoltzmannMachine:
    g = torch.Generator().manual_seed(seed)
    m = LayeredBoltzmannMachine(sizes, weight_scale=scale, generator=g, dtype=torch.float64)
    with torch.no_grad():
        for b in m.biases:
            b.normal_(0, 0.5, generator=g)
    return m


def _all_layers(sizes=SIZES) -> list[torch.Tensor]:
    x = binary_states(sum(sizes), torch.float64, torch.device("cpu"))
    out, start = [], 0
    for n in sizes:
        out.append(x[:, start:start + n])
        start += n
    return out


def _exact(m: LayeredBoltzmannMachine) -> tuple[list[torch.Tensor], torch.Tensor]:
    layers = _all_layers(m.sizes)
    return layers, torch.softmax(-m.energy(layers).detach(), 0)


def test_energy_and_conditionals_match_the_formula_and_enumeration():
    m = _dbm()
    layers, p = _exact(m)
    x0, x1, x2 = layers
    w0, w1 = m.weights
    b0, b1, b2 = m.biases
    want = -(x0 @ b0 + x1 @ b1 + x2 @ b2) - ((x0 @ w0) * x1).sum(1) - ((x1 @ w1) * x2).sum(1)
    torch.testing.assert_close(m.energy(layers), want)
    # p(x1 = 1 | x0, x2) from the joint table, for one configuration of the neighbours
    pick = (x0 == torch.tensor([1., 0, 1, 1])).all(1) & (x2 == torch.tensor([0., 1])).all(1)
    cond = p[pick] / p[pick].sum()
    torch.testing.assert_close(m.layer_probs([x0[pick][:1], x1[pick][:1], x2[pick][:1]], 1)[0],
                               cond @ x1[pick])


def test_two_layers_are_an_rbm():
    m = _dbm(1, sizes=(5, 3))
    rbm = RBM(5, 3, weight_scale=0.0, dtype=torch.float64)
    with torch.no_grad():
        rbm.weight.copy_(m.weights[0])
        rbm.visible_bias.copy_(m.biases[0])
        rbm.hidden_bias.copy_(m.biases[1])
    v, h = _all_layers((5, 3))
    torch.testing.assert_close(m.energy([v, h]), rbm.energy(v, h))
    torch.testing.assert_close(m.mean_field(v)[1], rbm.hidden_probs(v).detach())


def test_block_gibbs_reaches_the_exact_marginals():
    # 4000 independent chains, 100 steps: each mean's sd <= 0.5 / sqrt(4000) = 0.008;
    # tolerance 0.035 (> 4 sd).
    m = _dbm(2)
    layers, p = _exact(m)
    g = torch.Generator().manual_seed(3)
    x = m.gibbs(m.init_chains(4000, g), 100, g)
    for l in range(3):
        assert (x[l].mean(0) - p @ layers[l]).abs().max() < 0.035, l


def test_mean_field_is_a_fixed_point():
    m = _dbm(4, scale=0.5)
    v = torch.tensor([[1.0, 0, 0, 1]], dtype=torch.float64)
    mu = m.mean_field(v, n_iter=200)
    torch.testing.assert_close(mu[1], m.layer_probs(mu, 1), atol=1e-10, rtol=0)
    torch.testing.assert_close(mu[2], m.layer_probs(mu, 2), atol=1e-10, rtol=0)


def test_pcd_training_fits_the_visible_means():
    # Data: 2000 states with independent units on with probabilities q. A fitted model's
    # visible means (exact, by enumeration) must be within 0.05 of the data means (their own
    # sampling sd is <= 0.011); the untrained model has all means 0.5, off by >= 0.3.
    g = torch.Generator().manual_seed(5)
    q = torch.tensor([0.1, 0.9, 0.2, 0.8], dtype=torch.float64)
    data = torch.bernoulli(q.expand(2000, 4), generator=g)
    m = _dbm(6, scale=0.01)
    fit(m, data, epochs=15, batch_size=50, learning_rate=0.1, n_chains=100, seed=7)
    layers, p = _exact(m)
    assert (p @ layers[0] - data.mean(0)).abs().max() < 0.05


def test_save_load_repr_and_errors(tmp_path):
    m = _dbm(8)
    m.save(tmp_path / "dbm.npz")
    back = LayeredBoltzmannMachine.load(tmp_path / "dbm.npz")
    assert all(torch.equal(a, b) for a, b in zip(m.parameters(), back.parameters()))
    assert "sizes=(4, 3, 2)" in repr(m)
    with pytest.raises(ValueError, match=r"chains\[2\] must have shape \(S, 2\)"):
        m.gibbs([torch.zeros(1, 4), torch.zeros(1, 3), torch.zeros(1, 5)])
    with pytest.raises(ValueError, match="at least 2 layers"):
        LayeredBoltzmannMachine((4,))
