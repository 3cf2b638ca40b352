"""The compiled "numba" sweep backend: trajectory equality with the eager sweep given the same
draws, in-kernel statistics, determinism, and equilibrium against exact enumeration."""

from __future__ import annotations

import math

import pytest
import torch

pytest.importorskip("numba")

from torch_ising.model.exact import exact_statistics  # noqa: E402
from torch_ising.sampler.registry import BACKENDS, auto_backend_name  # noqa: E402
from torch_ising.sampler.rules.glauber import (
    draw_sweep_randomness,
    random_state,
    sweep_with_randomness,
)
from torch_ising.model.energy import energy  # noqa: E402
from torch_ising.model.params import IsingParams  # noqa: E402
from torch_ising.sampler.statistics import SweepStatistics  # noqa: E402
from torch_ising.model.topology import fully_connected  # noqa: E402
from torch_ising.sampler.backends import numba_cpu as nb  # noqa: E402
from tests._support.sampling import sweeps

B, N, T = 5, 11, 71  # T > 64 sweeps crosses a packed-word boundary of the kernel's sums


def _model(dtype=torch.float64, seed=0, batch=B, n=N):
    g = torch.Generator().manual_seed(seed)
    params = IsingParams.random(batch, fully_connected(n), g, dtype=dtype)
    state = random_state(batch, n, g, dtype)
    beta = (0.5 + torch.rand(batch, generator=g, dtype=torch.float64)).to(dtype)
    field = torch.randn(batch, n, generator=g, dtype=torch.float64).to(dtype)
    return params, state, beta, field, g


def test_registered_as_cpu_default() -> None:
    assert "numba" in BACKENDS
    assert auto_backend_name(torch.device("cpu")) == "numba"


# n = 11 runs the kernel's branch-free field update (n <= BRANCHLESS_MAX_UNITS), 37 the
# flip-only one
@pytest.mark.parametrize("local_field,n", [("incremental", 11), ("incremental", 37),
                                           ("dot", 11)])
def test_given_draws_reproduce_eager_trajectory(local_field: str, n: int) -> None:
    from torch_ising.sampler.backends._sweep_kernels import BRANCHLESS_MAX_UNITS
    assert (n <= BRANCHLESS_MAX_UNITS) == (n == 11)
    params, state, beta, field, g = _model(n=n)
    clamped = torch.zeros(n, dtype=torch.bool)
    clamped[[2, 7]] = True
    s, orders, uniforms = state, [], []
    eager_stats = SweepStatistics(B, n)
    for _ in range(T):
        order, u = draw_sweep_randomness(B, n, g, torch.float64)
        orders.append(order)
        uniforms.append(u)
        s = sweep_with_randomness(s, params, beta, order, u, field, clamped)
        eager_stats.update(s, energy(s, params, field))
    kernel_stats = SweepStatistics(B, n)
    out = nb.numba_sweeps_with_randomness(state, params, beta, torch.stack(orders),
                                          torch.stack(uniforms), field, clamped,
                                          statistics=kernel_stats, local_field=local_field)
    assert torch.equal(out, s)
    assert torch.equal(out[:, clamped], state[:, clamped])
    # Spin sums are exact counts; energies are kept incrementally, so agree to rounding.
    assert torch.equal(kernel_stats.sum_s, eager_stats.sum_s)
    assert torch.equal(kernel_stats.sum_ss, eager_stats.sum_ss)
    torch.testing.assert_close(kernel_stats.energy_mean, eager_stats.energy_mean,
                               rtol=0, atol=1e-10)
    torch.testing.assert_close(kernel_stats.energy_var, eager_stats.energy_var,
                               rtol=0, atol=1e-9)


def test_given_draws_one_sweep_shape_and_validation() -> None:
    params, state, beta, _, g = _model()
    order, u = draw_sweep_randomness(B, N, g, torch.float64)
    out = nb.numba_sweeps_with_randomness(state, params, beta, order, u)
    assert torch.equal(out, sweep_with_randomness(state, params, beta, order, u))
    with pytest.raises(ValueError, match="shape"):
        nb.numba_sweeps_with_randomness(state, params, beta, order[:, :-1], u[:, :-1])
    with pytest.raises(ValueError, match="permutation"):
        nb.numba_sweeps_with_randomness(state, params, beta, torch.zeros_like(order), u)


def test_float32_in_float32_out_and_input_untouched() -> None:
    params, state, beta, field, g = _model(torch.float32)
    before = state.clone()
    out = sweeps(state, params, beta, g, 3, field=field, backend="numba")
    assert out.dtype == torch.float32 and out.shape == (B, N)
    assert torch.equal(state, before)
    assert bool(((out == 1) | (out == -1)).all())


def test_same_seed_same_result_whatever_the_threads() -> None:
    import numba
    params, state, beta, _, _ = _model(batch=13)
    runs = []
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        numba.set_num_threads(threads)
        g = torch.Generator().manual_seed(5)
        stats = SweepStatistics(13, N)
        runs.append((sweeps(state, params, beta, g, 20, statistics=stats,
                                backend="numba"), stats.sum_ss))
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    assert torch.equal(runs[0][0], runs[1][0]) and torch.equal(runs[0][1], runs[1][1])
    g = torch.Generator().manual_seed(6)
    assert not torch.equal(sweeps(state, params, beta, g, 20, backend="numba"), runs[0][0])


def test_statistics_merge_into_existing_object() -> None:
    params, state, beta, _, g = _model()
    stats = SweepStatistics(B, N, correlations=False)
    s = sweeps(state, params, beta, g, 30, statistics=stats, backend="numba")
    sweeps(s, params, beta, g, 40, statistics=stats, backend="numba")
    assert stats.count == 70 and stats.sum_ss is None
    assert bool((stats.means.abs() <= 1).all())
    assert bool((stats.energy_var >= 0).all())


def test_refuses_unknown_local_field() -> None:
    params, state, beta, _, g = _model()
    with pytest.raises(ValueError, match="local_field"):
        nb.numba_backend(state, params, beta, g, 1, None, None, None, local_field="fast")


def _state_codes(states: torch.Tensor, free: torch.Tensor) -> torch.Tensor:
    """Index of each state's free units in :func:`all_states` order (unit 0 most significant)."""
    bits = (states[:, free] > 0).to(torch.int64)
    weights = 2 ** torch.arange(bits.shape[1] - 1, -1, -1)
    return bits @ weights


CHAINS = 12000  # independent chains per beta
BETAS = (0.5, 1.0, 2.0)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("n", [5, 7])
@pytest.mark.parametrize("inputs", [False, True])
def test_equilibrium_matches_exact_enumeration(dtype: torch.dtype, n: int, inputs: bool) -> None:
    g = torch.Generator().manual_seed(100 + n + 10 * inputs)
    model = IsingParams.random(1, fully_connected(n), g, field_scale=0.5, coupling_scale=0.5,
                               dtype=dtype)
    m = CHAINS * len(BETAS)
    params = model.repeat(m)
    beta = torch.tensor(BETAS, dtype=dtype).repeat_interleave(CHAINS)
    field = clamped = None
    state = random_state(m, n, g, dtype)
    if inputs:
        field = (0.7 * torch.randn(1, n, generator=g, dtype=torch.float64)).to(dtype).expand(m, n)
        clamped = torch.zeros(n, dtype=torch.bool)
        clamped[[1, n - 1]] = True
        state[:, 1], state[:, n - 1] = 1.0, -1.0
    free = torch.ones(n, dtype=torch.bool) if clamped is None else ~clamped
    # 25 sweeps from a random start: these weakly coupled models (|h|, |J| <= 0.5, beta <= 2)
    # mix in a few sweeps; a remaining bias would show as a failure, not be hidden.
    state = sweeps(state, params, beta, g, 25, field=field, clamped=clamped, backend="numba")
    stats = SweepStatistics(m, n)
    sweeps(state, params, beta, g, 10, field=field, clamped=clamped, statistics=stats,
               backend="numba")
    exact = exact_statistics(model.repeat(len(BETAS)).to(dtype=torch.float64),
                             torch.tensor(BETAS, dtype=torch.float64),
                             field=None if field is None else field[:3].double(),
                             clamped=clamped, clamped_state=state[:3].double(),
                             return_probabilities=True)
    codes = _state_codes(state, free)
    for k in range(len(BETAS)):
        chains = slice(k * CHAINS, (k + 1) * CHAINS)
        p = exact.probabilities[k]
        counts = torch.bincount(codes[chains], minlength=p.numel()).double()
        tv = 0.5 * (counts / CHAINS - p).abs().sum()
        # The final states of independent chains are i.i.d. draws. Each |count/M - p_x| has mean
        # <= sqrt(p_x (1 - p_x) / M), so E[TV] <= mu below; TV's standard deviation is at most
        # 0.5 / sqrt(M), and we allow 5 of them.
        mu = 0.5 * torch.sqrt(p * (1 - p) / CHAINS).sum()
        assert tv < mu + 5 * 0.5 / math.sqrt(CHAINS), (BETAS[k], float(tv), float(mu))
        # Chains are independent and each chain's time average lies in [-1, 1] (variance <= 1),
        # so the mean over M chains has standard deviation <= 1/sqrt(M): 5 of them allowed.
        tol = 5 / math.sqrt(CHAINS)
        means = stats.means[chains].mean(0)
        corr = stats.correlations[chains].mean(0)
        assert (means - exact.means[k]).abs().max() < tol
        assert (corr - exact.correlations[k]).abs().max() < tol
        e_range = float(2 * (model.h.abs().sum() + model.J.abs().sum() / 2)
                        + (0 if field is None else 2 * field[0].abs().sum()))
        e_mean = stats.energy_mean[chains].mean()
        assert abs(float(e_mean - exact.energy_mean[k])) < 5 * e_range / 2 / math.sqrt(CHAINS)


def test_progress_chunks_keep_the_trajectory() -> None:
    params, state, beta, field, _ = _model()
    out = []
    for progress in (False, True):
        g = torch.Generator().manual_seed(8)
        stats = SweepStatistics(B, N)
        out.append((sweeps(state, params, beta, g, 250, field=field, statistics=stats,
                               backend="numba", progress=progress), stats))
    assert torch.equal(out[0][0], out[1][0])
    assert torch.equal(out[0][1].sum_ss, out[1][1].sum_ss) and out[1][1].count == 250
    torch.testing.assert_close(out[0][1].energy_mean, out[1][1].energy_mean, rtol=0, atol=1e-9)
