"""Kaufman's exact solution of the finite periodic 2D Ising lattice (zero field).

One job: exact reference values for the L x L periodic lattice with nearest-neighbour
coupling J (default [`CRITICAL_COUPLING`][], critical at beta = 1), against which the
sampler of [`torch_ising.lattice.critical`][] is tested and the
lattice protocol's ``nearest_neighbour_exact`` is computed.

``log_partition_function`` and its first two derivatives follow Kaufman (Phys. Rev. 76,
1232, 1949) for the finite periodic lattice, written as four signed products; energy and
heat capacity are the analytic derivatives (no finite differences). All sums are done in log
space (log-sum-exp over the four signed terms), so large L neither overflows nor divides by
the factor of Z_4 that vanishes at K_c. Accuracy: ~1e-14 relative against brute force for
L <= 4; the heat capacity loses ~eps * L^2 relatively to cancellation in <E^2> - <E>^2
(about 1e-9 at L = 4000).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    "CRITICAL_COUPLING",
    "log_partition_function",
    "energy_per_site",
    "heat_capacity_per_site",
    "nearest_neighbour_correlation_exact",
]

CRITICAL_COUPLING: float = 0.5 * math.log1p(math.sqrt(2.0))
"""J = log(1 + sqrt 2) / 2 = 0.44069: the square lattice is critical at beta = 1."""


# The argument checks are shared with the sampler (torch_ising.lattice.critical imports them), so
# both refuse a bad L or beta with the same words.
def _check_size(size: int) -> int:
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
        raise TypeError(f"size must be an int, got {type(size).__name__}")
    if size < 2:
        raise ValueError(f"size (lattice side L) must be >= 2, got {size}")
    return int(size)


def _check_positive_finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be finite and > 0, got {value}")
    return value


def _log2cosh(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    return ax + np.log1p(np.exp(-2.0 * ax))


def _log2sinh_abs(x: np.ndarray) -> np.ndarray:
    """log |2 sinh x|, stable for large |x| and accurate for small |x| (-inf at x = 0)."""
    ax = np.abs(x)
    with np.errstate(divide="ignore"):
        return ax + np.log(-np.expm1(-2.0 * ax))


def _kaufman_terms(size: int, k: float) -> tuple[Any, ...]:
    """The angles gamma_q of Kaufman's four products and their first two K-derivatives.

    Z = 1/2 (2 sinh 2K)^(N/2) sum_{i=1..4} Z_i with, for r = 0..L-1,
      Z_1 = prod 2 cosh(L g_{2r+1}/2),  Z_2 = prod 2 sinh(L g_{2r+1}/2),
      Z_3 = prod 2 cosh(L g_{2r}/2),    Z_4 = prod 2 sinh(L g_{2r}/2),
    cosh g_q = cosh 2K coth 2K - cos(pi q / L) for q >= 1, and g_0 = 2K + log tanh K, which
    changes sign at K_c (negative in the ordered phase, making Z_4 negative there).
    Returns the factor L/2 and gamma_q, d gamma_q/dK, d^2 gamma_q/dK^2 for q = 0..2L-1, with
    the index sets of odd and even q.
    """
    size_f = float(size)
    s2 = math.sinh(2.0 * k)
    c2 = math.cosh(2.0 * k)
    # c(K) = cosh 2K coth 2K = s + 1/s with s = sinh 2K; derivatives in K.
    dc = 2.0 * c2 * (1.0 - 1.0 / s2 ** 2)
    ddc = 4.0 * s2 * (1.0 - 1.0 / s2 ** 2) + 8.0 * c2 ** 2 / s2 ** 3
    q = np.arange(1, 2 * size, dtype=np.float64)  # q = 1 .. 2L-1
    # cosh g - 1 = (s - 1)^2 / s + 2 sin^2(pi q / 2L): no cancellation near criticality.
    a = (s2 - 1.0) ** 2 / s2 + 2.0 * np.sin(np.pi * q / (2.0 * size_f)) ** 2
    sinh_g = np.sqrt(a * (a + 2.0))
    g = np.log1p(a + sinh_g)
    dg = dc / sinh_g
    ddg = (ddc - (1.0 + a) * dg ** 2) / sinh_g
    g0 = 2.0 * k + math.log(math.tanh(k))
    dg0 = 2.0 + 2.0 / s2
    ddg0 = -4.0 * c2 / s2 ** 2
    gamma = np.concatenate([[g0], g])  # index q = 0 .. 2L-1
    dgamma = np.concatenate([[dg0], dg])
    ddgamma = np.concatenate([[ddg0], ddg])
    odd = np.arange(1, 2 * size, 2)
    even = np.arange(0, 2 * size, 2)
    half = 0.5 * size_f
    return half, gamma, dgamma, ddgamma, odd, even


def _product_moments(x: np.ndarray, dx: np.ndarray, ddx: np.ndarray,
                     kind: str) -> tuple[float, float, float, float]:
    """For Q = prod_r 2f(x_r) (f = cosh or sinh, all x_r != 0 for sinh): log|Q|, sign, Q'/Q,
    Q''/Q."""
    if kind == "cosh":
        logabs = float(np.sum(_log2cosh(x)))
        sign = 1.0
        g = np.tanh(x)
        dg = 1.0 - g ** 2
    else:
        logabs = float(np.sum(_log2sinh_abs(x)))
        sign = float(np.prod(np.sign(x)))
        g = 1.0 / np.tanh(x)
        dg = 1.0 - g ** 2
    d1 = float(np.sum(g * dx))
    d2 = d1 ** 2 + float(np.sum(g * ddx + dg * dx ** 2))
    return logabs, sign, d1, d2


def _kaufman(size: int, k: float) -> tuple[float, float, float]:
    """log Z, d log Z / dK, d^2 log Z / dK^2 for the L x L periodic lattice at K = beta J > 0."""
    half, gamma, dgamma, ddgamma, odd, even = _kaufman_terms(size, k)
    terms = []  # per product: (log|Z_i|, sign, Z_i'/Z_i, Z_i''/Z_i)
    for idx, kind in ((odd, "cosh"), (odd, "sinh"), (even, "cosh")):
        la, sg, d1, d2 = _product_moments(half * gamma[idx], half * dgamma[idx],
                                          half * ddgamma[idx], kind)
        terms.append((la, sg, d1, d2))
    # Z_4 = f0 * P with f0 = 2 sinh(x0) (zero at K_c) and P regular: expand by the product rule
    # with everything in units of |P| so nothing is divided by f0.
    rest = even[1:]
    la_p, sg_p, p1, p2 = _product_moments(half * gamma[rest], half * dgamma[rest],
                                          half * ddgamma[rest], "sinh")
    x0, dx0, ddx0 = half * gamma[0], half * dgamma[0], half * ddgamma[0]
    # In units of |P| * 2 cosh(x0) (never overflows): f0 -> tanh x0, f0' -> x0',
    # f0'' -> tanh(x0) x0'^2 + x0''; then Z4 = f0 P, Z4' = f0' P + f0 P', Z4'' = ... .
    t0 = math.tanh(x0)
    z4 = (la_p + float(_log2cosh(np.array(x0))), sg_p * t0, sg_p * (dx0 + t0 * p1),
          sg_p * (t0 * dx0 ** 2 + ddx0 + 2.0 * dx0 * p1 + t0 * p2))
    logs = np.array([t[0] for t in terms] + [z4[0]])
    # Values in units of exp(logs[i]): Z_i, Z_i', Z_i''.
    v0 = np.array([t[1] for t in terms] + [z4[1]])
    v1 = np.array([t[1] * t[2] for t in terms] + [z4[2]])
    v2 = np.array([t[1] * t[3] for t in terms] + [z4[3]])
    lmax = float(np.max(logs))
    w = np.exp(logs - lmax)
    s0, s1, s2_ = float(np.sum(w * v0)), float(np.sum(w * v1)), float(np.sum(w * v2))
    n = size * size
    sh = math.sinh(2.0 * k)
    log_z = -math.log(2.0) + 0.5 * n * math.log(2.0 * sh) + lmax + math.log(s0)
    d1 = n * math.cosh(2.0 * k) / sh + s1 / s0
    d2 = -2.0 * n / sh ** 2 + s2_ / s0 - (s1 / s0) ** 2
    return log_z, d1, d2


def _exact_args(size: int, beta: float, coupling: float) -> float:
    size = _check_size(size)
    beta = _check_positive_finite("beta", beta)
    coupling = _check_positive_finite("coupling", coupling)
    return beta * coupling


def log_partition_function(size: int, beta: float = 1.0,
                           coupling: float = CRITICAL_COUPLING) -> float:
    """log Z of the L x L periodic lattice (exact, Kaufman 1949), float64. L >= 2, beta J > 0."""
    k = _exact_args(size, beta, coupling)
    return _kaufman(size, k)[0]


def energy_per_site(size: int, beta: float = 1.0, coupling: float = CRITICAL_COUPLING) -> float:
    """Exact <E>/N = -J (d log Z / dK) / N with K = beta J."""
    k = _exact_args(size, beta, coupling)
    return -coupling * _kaufman(size, k)[1] / (size * size)


def heat_capacity_per_site(size: int, beta: float = 1.0,
                           coupling: float = CRITICAL_COUPLING) -> float:
    """Exact C/N = beta^2 Var(E) / N = K^2 (d^2 log Z / dK^2) / N."""
    k = _exact_args(size, beta, coupling)
    return k * k * _kaufman(size, k)[2] / (size * size)


def nearest_neighbour_correlation_exact(size: int, beta: float = 1.0,
                                        coupling: float = CRITICAL_COUPLING) -> float:
    """Exact <s_i s_j> of a bond = -(energy per bond) / J = (d log Z / dK) / (2 N)."""
    k = _exact_args(size, beta, coupling)
    return _kaufman(size, k)[1] / (2.0 * size * size)
