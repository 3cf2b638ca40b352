"""The compiled kernels' random draws and threshold arithmetic (backends/_rng, _fastmath)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy import stats

from torch_ising.backends._fastmath import fast_log, logit
from torch_ising.backends._rng import draw_sweep, next_uniform, seed_states, shuffle


@njit
def _array_state_draws(st, perm, u, sweeps):
    for _ in range(sweeps):
        for k in range(perm.shape[0]):
            perm[k] = k
        shuffle(st, perm)
        for k in range(u.shape[0]):
            u[k] = next_uniform(st)


@njit
def _register_state_draws(st, perm, u, sweeps):
    for _ in range(sweeps):
        draw_sweep(st, perm, u)


@pytest.mark.parametrize("n", [2, 7, 71])
def test_draw_sweep_is_the_shuffle_then_uniforms_stream(n: int) -> None:
    # The CPU kernel uses draw_sweep, other kernels the array form: one stream for both.
    for seed in (0, 13):
        a = seed_states(seed, 3)[2].copy()
        b = a.copy()
        p1, p2 = np.empty(n, np.int64), np.empty(n, np.int64)
        u1, u2 = np.empty(n), np.empty(n)
        _array_state_draws(a, p1, u1, 37)
        _register_state_draws(b, p2, u2, 37)
        assert np.array_equal(a, b) and np.array_equal(p1, p2) and np.array_equal(u1, u2)


def test_draw_sweep_orders_are_uniform_permutations() -> None:
    # 24 orders of 4 slots, 24,000 sweeps: each expected 1,000 times. Chi-square with 23 dof;
    # p > 1e-4 fails a correct sampler once in 10^4 seeds (it is fixed here).
    n, sweeps = 4, 24_000
    st = seed_states(5, 1)[0].copy()
    perm, u = np.empty(n, np.int64), np.empty(n)
    counts: dict[tuple, int] = {}
    for _ in range(sweeps):
        draw_sweep(st, perm, u)
        key = tuple(perm)
        counts[key] = counts.get(key, 0) + 1
    assert len(counts) == 24
    assert stats.chisquare(list(counts.values())).pvalue > 1e-4


@njit
def _logs(x, out):
    for i in range(x.shape[0]):
        out[i] = fast_log(x[i])


@njit
def _logits(u, out):
    for i in range(u.shape[0]):
        out[i] = logit(u[i])


def test_fast_log_within_one_ulp_of_libm() -> None:
    rng = np.random.default_rng(0)
    x = np.concatenate([
        np.exp(rng.uniform(-40.0, 40.0, 200_000)),
        2.0 ** np.arange(-53, 54, dtype=np.float64),            # exact powers of two
        np.nextafter(np.sqrt(2.0) * 2.0 ** np.arange(-20, 21), 0.0),  # the mantissa split
        np.nextafter(np.sqrt(2.0) * 2.0 ** np.arange(-20, 21), np.inf),
        [1.0, np.nextafter(1.0, 2.0), np.nextafter(1.0, 0.0), 2.0 ** -53, 2.0 ** 53],
    ])
    out = np.empty_like(x)
    _logs(x, out)
    ref = np.array([math.log(v) for v in x])
    assert out[np.flatnonzero(x == 1.0)[0]] == 0.0
    ulps = np.abs(out - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))
    assert ulps.max() <= 1.0


def test_logit_thresholds_decide_as_the_sigmoid() -> None:
    # x > logit(u) and u < sigmoid(x) are the same event; in floating point they may differ
    # only where u is within a few ulp of sigmoid(x), which 10^6 random pairs never hit.
    rng = np.random.default_rng(1)
    u = rng.random(1_000_000)
    u[:3] = (0.0, 0.5, 1.0 - 2.0 ** -53)
    x = rng.normal(0.0, 4.0, u.shape[0])
    thr = np.empty_like(u)
    _logits(u, thr)
    assert thr[0] == -np.inf and thr[1] == 0.0 and np.isfinite(thr[2])
    with np.errstate(over="ignore"):
        sigmoid = 1.0 / (1.0 + np.exp(-x))
    assert np.array_equal(x > thr, u < sigmoid)
