"""The compiled kernels' random draws and threshold arithmetic (backends/_rng, _fastmath)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit
from scipy import stats

from torch_ising.sampler.backends._fastmath import fast_log, logit
from torch_ising.sampler.backends._rng import draw_sweep, seed_states

_MASK = (1 << 64) - 1


class _Xoshiro:
    """xoshiro256** in plain Python integers: the reference the kernels' draws must follow."""

    def __init__(self, state) -> None:
        self.s = [int(w) for w in state]

    def next(self) -> int:
        s = self.s
        rotl = lambda x, k: ((x << k) | (x >> (64 - k))) & _MASK  # noqa: E731
        result = (rotl((s[1] * 5) & _MASK, 7) * 9) & _MASK
        t = (s[1] << 17) & _MASK
        s[2] ^= s[0]
        s[3] ^= s[1]
        s[1] ^= s[2]
        s[0] ^= s[3]
        s[2] ^= t
        s[3] = rotl(s[3], 45)
        return result

    def below(self, n: int) -> int:
        """Lemire's exactly uniform integer in [0, n) from the top 32 bits of an output."""
        m = (self.next() >> 32) * n
        if (m & 0xFFFFFFFF) < n:
            threshold = ((1 << 32) - n) % n
            while (m & 0xFFFFFFFF) < threshold:
                m = (self.next() >> 32) * n
        return m >> 32

    def sweep(self, n: int) -> tuple[list[int], list[float]]:
        perm = list(range(n))
        for i in range(n - 1, 0, -1):
            j = self.below(i + 1)
            perm[i], perm[j] = perm[j], perm[i]
        return perm, [(self.next() >> 11) * 2.0 ** -53 for _ in range(n)]


def test_xoshiro_reference_known_answers() -> None:
    # Blackman & Vigna's xoshiro256** from state (1, 2, 3, 4): outputs 11520, 0, 1509978240.
    ref = _Xoshiro((1, 2, 3, 4))
    assert [ref.next() for _ in range(3)] == [11520, 0, 1509978240]


@njit
def _draws(st, perm, u, sweeps, out_perm, out_u):
    for t in range(sweeps):
        draw_sweep(st, perm, u)
        out_perm[t] = perm
        out_u[t] = u


@pytest.mark.parametrize("n", [2, 7, 71])
def test_draw_sweep_follows_the_reference_stream(n: int) -> None:
    # Every sweep's order and uniforms, and the state after them, as the Python reference.
    for seed in (0, 13):
        st = seed_states(seed, 3)[2].copy()
        ref = _Xoshiro(st)
        sweeps = 37
        out_perm, out_u = np.empty((sweeps, n), np.int64), np.empty((sweeps, n))
        _draws(st, np.empty(n, np.int64), np.empty(n), sweeps, out_perm, out_u)
        for t in range(sweeps):
            perm, u = ref.sweep(n)
            assert out_perm[t].tolist() == perm and out_u[t].tolist() == u
        assert [int(w) for w in st] == ref.s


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
