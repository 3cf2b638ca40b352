"""Kaufman's exact solution (torch_ising.lattice.exact) against brute-force enumeration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from torch_ising.lattice.exact import (
    CRITICAL_COUPLING,
    energy_per_site,
    heat_capacity_per_site,
    log_partition_function,
    nearest_neighbour_correlation_exact,
)


def brute_force(size: int, beta: float, coupling: float = CRITICAL_COUPLING):
    """log Z, <E>/N, C/N, <s_i s_j>_bond by enumerating all 2^(L^2) states (same 2 L^2 bonds)."""
    n = size * size
    codes = np.arange(2 ** n, dtype=np.int64)
    spins = (((codes[:, None] >> np.arange(n)) & 1) * 2 - 1).reshape(-1, size, size)
    bonds = (spins * np.roll(spins, -1, 2) + spins * np.roll(spins, -1, 1)).sum((1, 2))
    bonds = bonds.astype(np.float64)
    k = beta * coupling
    a = k * bonds
    w = np.exp(a - a.max())
    z = w.sum()
    mean_b = (w * bonds).sum() / z
    var_b = (w * (bonds - mean_b) ** 2).sum() / z
    return (a.max() + math.log(z), -coupling * mean_b / n, k * k * var_b / n, mean_b / (2 * n))


# Kaufman's four-term formula holds for any L >= 2 (for L = 2 each neighbour pair is joined by
# two bonds, which is what the periodic 2 L^2-bond Hamiltonian and the enumeration both count).
@pytest.mark.parametrize("size", [2, 3, 4])
@pytest.mark.parametrize("beta", [0.3, 0.7, 1.0, 1.3, 2.5])
def test_kaufman_matches_enumeration(size, beta):
    log_z, e, c, nn = brute_force(size, beta)
    assert log_partition_function(size, beta) == pytest.approx(log_z, rel=1e-12, abs=1e-10)
    assert energy_per_site(size, beta) == pytest.approx(e, rel=1e-10, abs=1e-12)
    assert heat_capacity_per_site(size, beta) == pytest.approx(c, rel=1e-10, abs=1e-12)
    assert nearest_neighbour_correlation_exact(size, beta) == pytest.approx(nn, rel=1e-10)


def test_kaufman_other_coupling():
    # beta and J enter only through K = beta J; a non-critical coupling checks that.
    log_z, e, c, _ = brute_force(4, 0.35, coupling=1.0)
    assert log_partition_function(4, 0.35, coupling=1.0) == pytest.approx(log_z, rel=1e-12)
    assert energy_per_site(4, 0.35, coupling=1.0) == pytest.approx(e, rel=1e-10)
    assert heat_capacity_per_site(4, 0.35, coupling=1.0) == pytest.approx(c, rel=1e-10)


def test_kaufman_large_lattice_limits():
    # Onsager: at K_c the bond correlation tends to sqrt(2)/2; far from K_c the finite lattice
    # is already at the infinite-lattice value. Also smooth through K_c (g_0 changes sign).
    assert nearest_neighbour_correlation_exact(4000, 1.0) == pytest.approx(math.sqrt(0.5), abs=2e-4)
    for beta in (0.999999, 1.0, 1.000001):
        assert math.isfinite(heat_capacity_per_site(1000, beta))
    left, right = energy_per_site(200, 1 - 1e-7), energy_per_site(200, 1 + 1e-7)
    assert abs(left - right) < 1e-5
    assert energy_per_site(20, 3.0) == pytest.approx(-2 * CRITICAL_COUPLING, rel=2e-3)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_exact_rejects_bad_beta(bad):
    with pytest.raises(ValueError, match="beta"):
        energy_per_site(4, bad)


def test_exact_rejects_small_lattice():
    with pytest.raises(ValueError, match="size"):
        log_partition_function(1, 1.0)
