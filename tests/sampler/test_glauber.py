"""The Glauber sampler against exact enumeration, and its reproducibility.

Every statistical check draws one independent sample per chain (many chains, each warmed up),
so the samples are i.i.d. draws from the sampler's distribution after warm-up:
- Pearson's chi-square goodness of fit against the exact state probabilities (bins with an
  expected count below 5 pooled) must not reject at p < 1e-3. A correct sampler passes with
  probability 0.999 for a fresh seed; the seed is fixed, so the outcome is deterministic.
  Checked by mutation: a sampler running at 1.1 beta is rejected for N = 7 at beta = 1 and 2
  (p ~ 1e-12 and 1e-37); at beta = 0.5 on weak couplings such a small error goes unseen, which
  is why the test runs at three betas.
- Means and raw correlations must lie within 5 standard errors of the exact values, with
  sd(s_i) = sqrt(1 - m_i^2) and sd(s_i s_j) = sqrt(1 - c_ij^2) known exactly: a 5-sigma miss
  has probability < 1e-6 per entry.
Warm-up: 50 sweeps. Couplings are drawn in [-0.4, 0.4], so at beta <= 2 the chains of N <= 7
units decorrelate in a few sweeps (checked by the chi-square itself).
"""

from __future__ import annotations

import pytest
import scipy.stats
import torch

from torch_ising.model.exact import exact_statistics
from torch_ising.sampler.rules.glauber import (
    draw_sweep_randomness,
    glauber_sweep,
    random_state,
    sweep_with_randomness,
)
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import fully_connected
from tests._support.sampling import sweeps
from torch_ising.sampler.core import Chains, Sampler
from torch_ising.sampler.recorders import EnergyMoments, Moments, Recording

CHAINS = 8000
WARMUP = 50


def _model(n: int, seed: int, dtype=torch.float64) -> IsingParams:
    g = torch.Generator()
    g.manual_seed(seed)
    return IsingParams.random(1, fully_connected(n), g, field_scale=0.4, coupling_scale=0.4,
                              dtype=dtype)


def _codes(states: torch.Tensor) -> torch.Tensor:
    """Index of each state in exact.all_states order (unit 0 = most significant bit)."""
    n = states.shape[1]
    bits = (states > 0).long()
    weights = 2 ** torch.arange(n - 1, -1, -1)
    return (bits * weights).sum(1)


def _check_against_exact(model: IsingParams, beta: float, field=None, clamped=None,
                         seed: int = 0) -> None:
    n = model.n_units
    params = model.repeat(CHAINS)
    g = torch.Generator()
    g.manual_seed(seed)
    state = random_state(CHAINS, n, g, model.dtype)
    big_field = None if field is None else field.expand(CHAINS, n).contiguous()
    if clamped is not None:
        state[:, clamped] = torch.where(torch.arange(n)[clamped] % 2 == 0, 1.0, -1.0).to(model.dtype)
    state = sweeps(state, params, beta, g, WARMUP, field=big_field, clamped=clamped)
    exact = exact_statistics(model, beta, field=field, clamped=clamped,
                             clamped_state=state[:1], return_probabilities=True)
    free = torch.ones(n, dtype=torch.bool) if clamped is None else ~clamped
    if clamped is not None:  # clamped units never moved
        assert torch.all(state[:, clamped] == state[0, clamped])
    counts = torch.bincount(_codes(state[:, free]), minlength=2 ** int(free.sum())).double()
    expected = exact.probabilities[0] * CHAINS
    order = expected.argsort(descending=True)
    big = expected[order] >= 5
    obs = torch.cat([counts[order][big], counts[order][~big].sum(0, keepdim=True)])
    exp = torch.cat([expected[order][big], expected[order][~big].sum(0, keepdim=True)])
    if exp[-1] == 0:
        obs, exp = obs[:-1], exp[:-1]
    chi2 = float(((obs - exp) ** 2 / exp).sum())
    p_value = scipy.stats.chi2.sf(chi2, df=len(exp) - 1)
    assert p_value > 1e-3, f"chi-square rejects the sampler: chi2={chi2:.1f}, p={p_value:.2e}"
    s = state.double()
    m, c = s.mean(0), (s.T @ s) / CHAINS
    m_exact, c_exact = exact.means[0], exact.correlations[0]
    tol_m = 5 * torch.sqrt((1 - m_exact ** 2).clamp_min(1e-12) / CHAINS)
    tol_c = 5 * torch.sqrt((1 - c_exact ** 2).clamp_min(1e-12) / CHAINS)
    assert torch.all((m - m_exact).abs() <= tol_m + 1e-12), (m - m_exact)
    assert torch.all((c - c_exact).abs() <= tol_c + 1e-12), (c - c_exact)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("beta", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("n", [5, 7])
def test_sampler_matches_exact_enumeration(n, beta, dtype):
    _check_against_exact(_model(n, seed=n, dtype=dtype), beta, seed=100 + n)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("beta", [0.5, 2.0])
def test_sampler_with_external_field(beta, dtype):
    model = _model(7, seed=11, dtype=dtype)
    g = torch.Generator()
    g.manual_seed(3)
    field = torch.zeros(1, 7, dtype=dtype)
    field[0, :3] = torch.tensor([1.0, -1.0, 1.0], dtype=dtype)  # sensor-like inputs of +-1
    _check_against_exact(model, beta, field=field, seed=7)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_sampler_with_clamped_units(dtype):
    model = _model(7, seed=13, dtype=dtype)
    clamped = torch.tensor([True, False, False, True, False, False, False])
    _check_against_exact(model, 1.0, clamped=clamped, seed=9)


def test_beta_scales_the_external_field_too():
    # With J = h = 0 and input I, P(s_i = +1) = sigmoid(2 beta I): beta multiplies the input.
    topo = fully_connected(3)
    params = IsingParams.zeros(20000, topo)
    field = torch.full((20000, 3), 0.5, dtype=torch.float64)
    g = torch.Generator()
    g.manual_seed(0)
    state = sweeps(random_state(20000, 3, g), params, 2.0, g, 3, field=field)
    p_up = (state > 0).double().mean()
    expected = torch.sigmoid(torch.tensor(2 * 2.0 * 0.5))
    assert abs(float(p_up - expected)) < 5 * (0.88 * 0.12 / 60000) ** 0.5 * 3 ** 0.5


def test_same_seed_same_trajectory_and_chains_do_not_share_draws():
    model = _model(7, seed=1).repeat(5)

    def run(seed):
        g = torch.Generator()
        g.manual_seed(seed)
        s = random_state(5, 7, g)
        traj = []
        for _ in range(20):
            s = glauber_sweep(s, model, 1.0, g)
            traj.append(s)
        return torch.stack(traj)

    a, b, c = run(4), run(4), run(5)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    # Identical models, different chains: their trajectories must differ (own orders, uniforms).
    assert not torch.equal(a[:, 0], a[:, 1])
    g = torch.Generator()
    g.manual_seed(0)
    order, u = draw_sweep_randomness(5, 7, g, torch.float64)
    assert not torch.equal(order[0], order[1]) and not torch.equal(u[0], u[1])
    assert torch.equal(order.sort(1).values, torch.arange(7).expand(5, 7))


def test_sweep_with_randomness_follows_the_given_order():
    # With J = 0 each unit's new value depends only on its own uniform: the k-th uniform
    # decides the unit order[k].
    topo = fully_connected(5)
    h = torch.tensor([[0.3, -0.2, 0.0, 0.5, -0.4]], dtype=torch.float64)
    params = IsingParams(h, torch.zeros(1, 5, 5, dtype=torch.float64), topo)
    order = torch.tensor([[3, 0, 4, 1, 2]])
    u = torch.tensor([[0.1, 0.9, 0.5, 0.2, 0.6]], dtype=torch.float64)
    s = sweep_with_randomness(torch.ones(1, 5, dtype=torch.float64), params,
                              torch.ones(1, dtype=torch.float64), order, u)
    p_up = torch.sigmoid(2 * h[0])
    expected = torch.empty(5, dtype=torch.float64)
    for k, i in enumerate(order[0].tolist()):
        expected[i] = 1.0 if u[0, k] < p_up[i] else -1.0
    assert torch.equal(s[0], expected)


def test_sampler_chains_and_streaming_statistics_agree_with_exact():
    model = _model(5, seed=2)
    params = model.repeat(400)
    sampler = Sampler(params, 1.0)
    sampler.start(Chains.start(params, torch.Generator().manual_seed(3)))
    rec = Recording.of([Moments(), EnergyMoments()], 400, 5)
    sampler.sweep(300, rec, warmup=20)
    stats = rec.statistics
    exact = exact_statistics(model, 1.0)
    # 400 chains x 300 correlated sweeps; N = 5 with |J| < 0.4 decorrelates within ~2 sweeps,
    # so >= 40,000 effective samples: 0.03 is > 5 standard errors of every entry.
    assert torch.allclose(stats.means.mean(0), exact.means[0], atol=0.03)
    assert torch.allclose(stats.correlations.mean(0), exact.correlations[0], atol=0.03)
    assert float(stats.energy_mean.mean()) == pytest.approx(float(exact.energy_mean[0]), abs=0.05)
    assert float(stats.heat_capacity(1.0).mean()) == pytest.approx(
        float(exact.heat_capacity[0]), rel=0.1)


def test_bad_inputs_are_named():
    model = _model(5, seed=0)
    g = torch.Generator()
    s = random_state(1, 5, g)
    with pytest.raises(ValueError, match="beta must be > 0"):
        glauber_sweep(s, model, 0.0, g)
    with pytest.raises(ValueError, match="beta must be > 0"):
        glauber_sweep(s, model, -1.0, g)
    with pytest.raises(ValueError, match="beta contains NaN"):
        glauber_sweep(s, model, float("nan"), g)
    with pytest.raises(ValueError, match="beta must be a scalar"):
        glauber_sweep(s, model, torch.ones(3), g)
    with pytest.raises(ValueError, match="shape"):
        glauber_sweep(s[:, :3], model, 1.0, g)
    with pytest.raises(TypeError, match="generator"):
        glauber_sweep(s, model, 1.0, 42)
    with pytest.raises(TypeError, match="clamped"):
        glauber_sweep(s, model, 1.0, g, clamped=torch.zeros(5))
    with pytest.raises(ValueError, match="n_sweeps"):
        sweeps(s, model, 1.0, g, -1)
    with pytest.raises(ValueError, match="unknown backend"):
        sweeps(s, model, 1.0, g, 1, backend="fortran")
    with pytest.raises(ValueError, match="statistics"):
        sweeps(s, model, 1.0, g, 1, statistics=SweepStatistics(2, 5))
