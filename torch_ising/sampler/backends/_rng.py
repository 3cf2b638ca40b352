"""Per-chain random numbers for the compiled kernels: splitmix64 seeding, xoshiro256**.

Each chain owns a 4-word xoshiro256** state (a row of a (B, 4) uint64 array), so draws do not
depend on how chains are spread over threads. Seeds come from one torch draw per call.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_U = np.uint64
_GOLDEN = _U(0x9E3779B97F4A7C15)
_TWO_M53 = 1.0 / 9007199254740992.0  # 2^-53
_LOW32 = _U(0xFFFFFFFF)


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << _U(k)) | (x >> _U(64 - k))


@njit(cache=True)
def splitmix64(x):
    """One splitmix64 output of the uint64 counter ``x`` (the counter is advanced by the caller)."""
    z = x + _GOLDEN
    z = (z ^ (z >> _U(30))) * _U(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U(27))) * _U(0x94D049BB133111EB)
    return z ^ (z >> _U(31))


@njit(cache=True)
def seed_states(seed, n_chains):
    """(n_chains, 4) uint64 xoshiro256** states; chain b reads splitmix64 outputs 4b..4b+3."""
    out = np.empty((n_chains, 4), dtype=np.uint64)
    base = _U(seed)
    for b in range(n_chains):
        for w in range(4):
            out[b, w] = splitmix64(base + _U(4 * b + w) * _GOLDEN)
        if out[b, 0] == 0 and out[b, 1] == 0 and out[b, 2] == 0 and out[b, 3] == 0:
            out[b, 0] = _U(1)  # the all-zero state is the one xoshiro forbids
    return out


@njit(cache=True, inline="always")
def _step(s0, s1, s2, s3):
    """One xoshiro256** output of the state (s0, s1, s2, s3): (output, new s0, s1, s2, s3)."""
    result = _rotl(s1 * _U(5), 7) * _U(9)
    t = s1 << _U(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


@njit(cache=True, inline="always")
def shuffle(s0, s1, s2, s3, perm):
    """``perm`` (n,) <- a Fisher-Yates shuffle of the identity drawn from the generator state
    (s0, s1, s2, s3), passed and returned by value so it stays in registers; returns the
    advanced state. For i = n-1 .. 1, swap i with an exactly uniform j in [0, i] (Lemire's
    multiply-and-reject on the top 32 bits of one output)."""
    n = perm.shape[0]
    for k in range(n):
        perm[k] = k
    for i in range(n - 1, 0, -1):
        un = _U(i + 1)
        r, s0, s1, s2, s3 = _step(s0, s1, s2, s3)
        m = (r >> _U(32)) * un
        low = m & _LOW32
        if low < un:
            threshold = (_U(0x100000000) - un) % un
            while low < threshold:
                r, s0, s1, s2, s3 = _step(s0, s1, s2, s3)
                m = (r >> _U(32)) * un
                low = m & _LOW32
        j = np.int64(m >> _U(32))
        tmp = perm[i]
        perm[i] = perm[j]
        perm[j] = tmp
    return s0, s1, s2, s3


@njit(cache=True, inline="always")
def draw_sweep(st, perm, u):
    """One sweep's draws from the chain's state ``st`` (4,) uint64, advanced in place.

    ``perm`` (n,) <- a Fisher-Yates shuffle of the identity (for i = n-1 .. 1, swap i with an
    exactly uniform j in [0, i], Lemire's multiply-and-reject on the top 32 bits of one
    output), then ``u`` (n,) <- one uniform in [0, 1) per slot (the top 53 bits of one output
    each). The state stays in registers for the whole sweep: storing and reloading it at every
    draw cost ~2 ns more per slot (measured at n = 71).
    """
    s0, s1, s2, s3 = shuffle(st[0], st[1], st[2], st[3], perm)
    for k in range(u.shape[0]):
        r, s0, s1, s2, s3 = _step(s0, s1, s2, s3)
        u[k] = np.float64(r >> _U(11)) * _TWO_M53
    st[0], st[1], st[2], st[3] = s0, s1, s2, s3
