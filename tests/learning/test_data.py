"""Training from data (torch_ising.learning.data): CD-1, PCD-1 and PT-PCD recover a teacher
RBM's marginals; the step's gradient is the free-energy contrast's; seeded fits repeat;
settings are checked once.

Tolerances. The teacher has 8 visible and 4 hidden units (weights N(0, 1.5^2), biases
N(0, 0.5^2)); the data are 5000 exact draws of its visible distribution, whose own means and
pair moments miss the teacher's by <= 0.018 (sampling). A student with 8 hidden units is
fitted for 20 epochs (batch 50, SGD 0.05, momentum 0.5); its exact visible means and raw pair
moments <v_i v_j> (by enumeration of the 256 visible states) must be within 0.06 of the
teacher's and its KL divergence from the teacher below 0.1 nats. The untrained student
(all probabilities 1/2) misses the moments by 0.38; measured misses are 0.028-0.042 and KL
0.056, so the tolerance leaves room for seeds and rounding but not for a wrong sign, a
missing bias gradient or a chain that is not advanced.
"""

from __future__ import annotations

import pytest
import torch

from torch_ising.analysis.likelihood import binary_states
from torch_ising.learning.data import cd_step, fit, pcd_step
from torch_ising.learning.parallel_tempering import TemperedChains, default_betas
from torch_ising.machines.rbm import RBM

NV, NH = 8, 4
V = binary_states(NV, torch.float64, torch.device("cpu"))


def _moments(rbm: RBM) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    p = torch.softmax(-rbm.free_energy(V).detach(), 0)
    return p, p @ V, (V * p[:, None]).t() @ V


@pytest.fixture(scope="module")
def teacher_and_data() -> tuple[RBM, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    teacher = RBM(NV, NH, weight_scale=1.5, generator=g, dtype=torch.float64)
    with torch.no_grad():
        teacher.visible_bias.normal_(0, 0.5, generator=g)
        teacher.hidden_bias.normal_(0, 0.5, generator=g)
    p, _, _ = _moments(teacher)
    return teacher, V[torch.multinomial(p, 5000, replacement=True, generator=g)]


@pytest.mark.parametrize("method", ["cd", "pcd", "pt"])
def test_training_recovers_the_teachers_marginals(teacher_and_data, method):
    teacher, data = teacher_and_data
    student = RBM(NV, 8, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    result = fit(student, data, epochs=20, batch_size=50, learning_rate=0.05, momentum=0.5,
                 method=method, n_chains=100, seed=2,
                 betas=default_betas(5, 0.6, torch.float64) if method == "pt" else None)
    assert result.model is student
    pt, mt, ct = _moments(teacher)
    ps, ms, cs = _moments(student)
    assert (ms - mt).abs().max() < 0.06
    assert (cs - ct).abs().max() < 0.06
    assert float((pt * (pt.log() - ps.log())).sum()) < 0.1
    if method == "pt":
        assert isinstance(result.chains, TemperedChains)
        rates = result.chains.acceptance_rates()
        assert rates.shape == (4,) and bool((rates > 0).all())


def test_the_step_gradient_is_the_free_energy_contrast():
    # grad of mean F(v_data) - mean F(v_model) w.r.t. the parameters is the PCD estimate with
    # p(h | v) on both sides (Rao-Blackwellised), which accumulate_gradient writes.
    g = torch.Generator().manual_seed(3)
    rbm = RBM(NV, NH, weight_scale=1.0, generator=g, dtype=torch.float64)
    data = torch.bernoulli(torch.full((30, NV), 0.4, dtype=torch.float64), generator=g)
    chains = [torch.bernoulli(torch.full((20, NV), 0.5, dtype=torch.float64), generator=g),
              torch.zeros(20, NH, dtype=torch.float64)]
    g1 = torch.Generator().manual_seed(4)
    new_chains, negative = rbm.negative_phase(chains, 1, g1)
    (rbm.free_energy(data).mean() - rbm.free_energy(negative[0]).mean()).backward()
    want = [p.grad.clone() for p in rbm.parameters()]
    rbm.zero_grad()
    opt = torch.optim.SGD(rbm.parameters(), lr=0.0)
    pcd_step(rbm, data, chains, opt, generator=torch.Generator().manual_seed(4))
    for got, w in zip((p.grad for p in rbm.parameters()), want):
        torch.testing.assert_close(got, w)


def test_sgd_step_is_scikit_learns_update():
    # lr * (<v h>_data - <v h>_model) on W, likewise on the biases (BernoulliRBM._fit)
    g = torch.Generator().manual_seed(5)
    rbm = RBM(NV, NH, weight_scale=0.5, generator=g, dtype=torch.float64)
    before = [p.detach().clone() for p in rbm.parameters()]
    data = torch.bernoulli(torch.full((10, NV), 0.5, dtype=torch.float64), generator=g)
    chains = rbm.init_chains_for_fit(10, None)
    new = pcd_step(rbm, data, chains, torch.optim.SGD(rbm.parameters(), lr=0.1),
                   generator=torch.Generator().manual_seed(6))
    vn = new[0]
    w0, a0, b0 = before
    hp = torch.sigmoid(b0 + data @ w0)
    hn = torch.sigmoid(b0 + vn @ w0)
    torch.testing.assert_close(rbm.weight.detach() - w0,
                               0.1 * (data.t() @ hp - vn.t() @ hn) / 10)
    torch.testing.assert_close(rbm.visible_bias.detach() - a0,
                               0.1 * (data.mean(0) - vn.mean(0)))
    torch.testing.assert_close(rbm.hidden_bias.detach() - b0, 0.1 * (hp.mean(0) - hn.mean(0)))


def test_cd_step_and_weight_decay():
    g = torch.Generator().manual_seed(7)
    rbm = RBM(NV, NH, weight_scale=0.5, generator=g, dtype=torch.float64)
    data = torch.bernoulli(torch.full((10, NV), 0.5, dtype=torch.float64), generator=g)
    opt = torch.optim.SGD(rbm.parameters(), lr=0.0)
    cd_step(rbm, data, opt, generator=torch.Generator().manual_seed(8))
    plain = rbm.weight.grad.clone()
    cd_step(rbm, data, opt, generator=torch.Generator().manual_seed(8), weight_decay=0.3)
    torch.testing.assert_close(rbm.weight.grad - plain, 0.3 * rbm.weight.detach())


def test_seeded_fits_repeat_and_any_optimizer_works(teacher_and_data):
    _, data = teacher_and_data
    runs = []
    for _ in range(2):
        rbm = RBM(NV, NH, generator=torch.Generator().manual_seed(9))
        fit(rbm, data[:500], epochs=2, batch_size=25, seed=10,
            optimizer=lambda p: torch.optim.Adam(p, lr=0.01),
            callback=lambda epoch, model, chains: epoch)
        runs.append(rbm.weight.detach().clone())
    assert torch.equal(runs[0], runs[1])


def test_settings_are_checked_once_with_named_errors(teacher_and_data):
    _, data = teacher_and_data
    rbm = RBM(NV, NH)
    with pytest.raises(ValueError, match="method must be one of"):
        fit(rbm, data, method="sgd")
    with pytest.raises(ValueError, match=r"data must have shape \(S, 8\)"):
        fit(rbm, data[:, :5])
    with pytest.raises(ValueError, match=r"data entries must lie in \[0, 1\]"):
        fit(rbm, 2 * data - 1)
    with pytest.raises(ValueError, match="batch_size must be an int >= 1"):
        fit(rbm, data, batch_size=0)
    with pytest.raises(ValueError, match="betas must start at 1"):
        TemperedChains(rbm, 4, torch.tensor([0.9, 0.5]))
