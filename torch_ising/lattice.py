"""The critical 2D Ising lattice: a batched Glauber sampler and Kaufman's exact solution.

The lattice is L x L with periodic boundaries, zero field and nearest-neighbour coupling
``coupling`` (default J = log(1 + sqrt 2) / 2, so beta = 1 is the critical point):

    E(s) = -J * sum_<ij> s_i s_j        (2 L^2 bonds; site index = x + L * y)

Sampler. For even L the lattice is bipartite under periodic boundaries, so the two checkerboard
colours are conditionally independent given each other: updating a whole colour at once with
the heat-bath (Glauber) rule is exactly a sequential update of its sites in any order. Each
half-sweep therefore satisfies detailed balance and leaves the Boltzmann distribution
stationary: the same equilibrium distribution as the paper's random-order sequential sweep,
with a different (not the same) autocorrelation. For odd L a checkerboard colour would contain
neighbouring sites across the boundary, so the sampler falls back to the paper's sweep: every
site updated once, in a fresh random order per replica (slower; one torch step per site).

Statistics are accumulated while sampling (sum s_i, sum s_i s_j over all pairs, bond sums and
their squares) so long runs store no samples.

Exact solution. ``log_partition_function`` and its first two derivatives follow Kaufman
(Phys. Rev. 76, 1232, 1949) for the finite periodic lattice, written as four signed products;
energy and heat capacity are the analytic derivatives (no finite differences). All sums are
done in log space (log-sum-exp over the four signed terms), so large L neither overflows nor
divides by the factor of Z_4 that vanishes at K_c. Accuracy: ~1e-14 relative against brute
force for L <= 4; the heat capacity loses ~eps * L^2 relatively to cancellation in
<E^2> - <E>^2 (about 1e-9 at L = 4000).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

__all__ = [
    "CRITICAL_COUPLING",
    "random_state",
    "neighbour_sum",
    "bond_sum",
    "checkerboard_masks",
    "checkerboard_sweep_",
    "sequential_sweep_",
    "LatticeStatistics",
    "LatticeChain",
    "sample_lattice",
    "log_partition_function",
    "energy_per_site",
    "heat_capacity_per_site",
    "nearest_neighbour_correlation_exact",
]

CRITICAL_COUPLING: float = 0.5 * math.log1p(math.sqrt(2.0))
"""J = log(1 + sqrt 2) / 2 = 0.44069: the square lattice is critical at beta = 1."""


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


def random_state(replicas: int, size: int, generator: torch.Generator,
                 dtype: torch.dtype = torch.float32,
                 device: torch.device | str | None = None) -> torch.Tensor:
    """Uniformly random spins, shape (replicas, size, size), values +-1 of ``dtype``."""
    size = _check_size(size)
    if replicas < 1:
        raise ValueError(f"replicas must be >= 1, got {replicas}")
    device = generator.device if device is None else torch.device(device)
    bits = torch.randint(0, 2, (replicas, size, size), generator=generator, device=device)
    return (2 * bits - 1).to(dtype)


def neighbour_sum(spins: torch.Tensor) -> torch.Tensor:
    """Sum of the 4 periodic nearest neighbours, shape (R, L, L) -> (R, L, L)."""
    return (torch.roll(spins, 1, -1) + torch.roll(spins, -1, -1)
            + torch.roll(spins, 1, -2) + torch.roll(spins, -1, -2))


def bond_sum(spins: torch.Tensor) -> torch.Tensor:
    """sum_<ij> s_i s_j over the 2 L^2 bonds, shape (..., L, L) -> (...,); E = -J * bond_sum."""
    right = spins * torch.roll(spins, -1, -1)
    down = spins * torch.roll(spins, -1, -2)
    return (right + down).sum(dim=(-2, -1))


def checkerboard_masks(size: int, device: torch.device | str | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """Boolean masks (L, L) of the two colours, (x + y) even and odd. Needs even L."""
    size = _check_size(size)
    if size % 2:
        raise ValueError(f"the checkerboard update needs an even lattice side, got L = {size}")
    idx = torch.arange(size, device=device)
    even = ((idx[:, None] + idx[None, :]) % 2) == 0
    return even, ~even


def checkerboard_sweep_(spins: torch.Tensor, beta: float, coupling: float,
                        generator: torch.Generator,
                        masks: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """One heat-bath sweep in place: colour 0 then colour 1. spins (R, L, L), L even.

    P(s_i = +1 | neighbours) = 1 / (1 + exp(-2 beta J sum_j s_j)), the Glauber rule of SPEC 1.
    """
    two_k = 2.0 * beta * coupling
    for mask in masks:
        p_up = torch.sigmoid(two_k * neighbour_sum(spins))
        u = torch.rand(spins.shape, generator=generator, device=spins.device, dtype=spins.dtype)
        new = torch.where(u < p_up, 1.0, -1.0).to(spins.dtype)
        spins.copy_(torch.where(mask, new, spins))
    return spins


def sequential_sweep_(spins: torch.Tensor, beta: float, coupling: float,
                      generator: torch.Generator) -> torch.Tensor:
    """One sweep in place in the paper's order: each site once, fresh random order per replica.

    spins (R, L, L), any L >= 2. Costs one small torch step per site (L^2 per sweep).
    """
    replicas, size, _ = spins.shape
    n_sites = size * size
    flat = spins.view(replicas, n_sites)
    device = spins.device
    # A uniformly random permutation per replica: argsort of iid uniforms.
    order = torch.argsort(torch.rand(replicas, n_sites, generator=generator, device=device), dim=1)
    u = torch.rand(replicas, n_sites, generator=generator, device=device, dtype=spins.dtype)
    rows = torch.arange(replicas, device=device)
    two_k = 2.0 * beta * coupling
    for t in range(n_sites):
        site = order[:, t]
        x, y = site % size, site // size
        nb = (flat[rows, (x + 1) % size + size * y] + flat[rows, (x - 1) % size + size * y]
              + flat[rows, x + size * ((y + 1) % size)] + flat[rows, x + size * ((y - 1) % size)])
        p_up = torch.sigmoid(two_k * nb)
        flat[rows, site] = torch.where(u[:, t] < p_up, 1.0, -1.0).to(spins.dtype)
    return spins


@dataclass
class LatticeStatistics:
    """Streaming sums over measured sweeps, pooled over replicas for the site statistics.

    Fields: ``count`` samples per replica; ``sum_s`` (N,) and ``sum_ss`` (N, N) float64 summed
    over replicas and sweeps (N = L^2, site = x + L y); ``sum_bond`` and ``sum_bond2`` (R,)
    float64 per replica, the bond sum b = sum_<ij> s_i s_j and its square (E = -J b).
    """

    size: int
    replicas: int
    coupling: float
    beta: float
    count: int = 0
    sum_s: torch.Tensor = field(default=None)  # type: ignore[assignment]
    sum_ss: torch.Tensor = field(default=None)  # type: ignore[assignment]
    sum_bond: torch.Tensor = field(default=None)  # type: ignore[assignment]
    sum_bond2: torch.Tensor = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        n = self.size * self.size
        if self.sum_s is None:
            self.sum_s = torch.zeros(n, dtype=torch.float64)
            self.sum_ss = torch.zeros(n, n, dtype=torch.float64)
            self.sum_bond = torch.zeros(self.replicas, dtype=torch.float64)
            self.sum_bond2 = torch.zeros(self.replicas, dtype=torch.float64)

    def add(self, samples: torch.Tensor) -> None:
        """Accumulate ``samples`` of shape (T, R, L, L) (T sweeps, R replicas), values +-1."""
        t, r = samples.shape[:2]
        device = samples.device
        if self.sum_s.device != device:
            for name in ("sum_s", "sum_ss", "sum_bond", "sum_bond2"):
                setattr(self, name, getattr(self, name).to(device))
        # Products of +-1 summed over fewer than 2^24 rows are exact integers in float32,
        # so the fast float32 matmul loses nothing; the running totals are float64.
        if t * r >= 2 ** 24:
            raise ValueError(f"chunk of {t * r} samples too large for exact float32 sums")
        x = samples.reshape(t * r, -1).to(torch.float32)
        self.sum_s += x.sum(0).double()
        self.sum_ss += (x.T @ x).double()
        b = bond_sum(samples.to(torch.float64))  # (T, R), exact integers
        self.sum_bond += b.sum(0)
        self.sum_bond2 += (b * b).sum(0)
        self.count += t

    # --- site statistics, pooled over all replicas and sweeps -----------------------------
    def mean_spin(self) -> torch.Tensor:
        """<s_i>, shape (N,), float64."""
        return self.sum_s / (self.count * self.replicas)

    def correlation_matrix(self) -> torch.Tensor:
        """Connected correlations C_ij = <s_i s_j> - <s_i><s_j>, shape (N, N), float64."""
        m = self.mean_spin()
        return self.sum_ss / (self.count * self.replicas) - torch.outer(m, m)

    def nearest_neighbour_connected(self) -> float:
        """Mean of C_ij over the 2 L^2 bonds (right and down neighbour of every site)."""
        c = self.correlation_matrix()
        size = self.size
        site = torch.arange(size * size, device=c.device)
        x, y = site % size, site // size
        right = (x + 1) % size + size * y
        down = x + size * ((y + 1) % size)
        return float(torch.cat([c[site, right], c[site, down]]).mean())

    # --- energy statistics ----------------------------------------------------------------
    def energy_moments(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-replica <E> and <E^2>, shapes (R,), (R,), float64."""
        j = self.coupling
        return -j * self.sum_bond / self.count, j * j * self.sum_bond2 / self.count

    def energy_per_site(self) -> float:
        """<E>/N pooled over replicas."""
        e1, _ = self.energy_moments()
        return float(e1.mean()) / (self.size ** 2)

    def heat_capacity_per_site(self) -> float:
        """beta^2 (<E^2> - <E>^2) / N, moments pooled over replicas."""
        e1, e2 = self.energy_moments()
        var = float(e2.mean()) - float(e1.mean()) ** 2
        return self.beta ** 2 * var / (self.size ** 2)


@dataclass
class LatticeChain:
    """Where a :func:`sample_lattice` run stands: enough, with its generator's state, to go on.

    ``spins`` (R, L, L) the current configuration; ``warmup_done`` warm-up sweeps done;
    ``stats`` the sums over the ``stats.count`` measured sweeps done so far.
    """

    spins: torch.Tensor
    warmup_done: int
    stats: LatticeStatistics

    @property
    def sweeps_done(self) -> int:
        """Warm-up plus measured sweeps done."""
        return self.warmup_done + self.stats.count


def _check_resume(chain: LatticeChain, size: int, sweeps: int, warmup: int, replicas: int,
                  chunk: int) -> None:
    if tuple(chain.spins.shape) != (replicas, size, size):
        raise ValueError(f"resume: spins have shape {tuple(chain.spins.shape)}, expected "
                         f"{(replicas, size, size)}")
    if not bool(((chain.spins == 1) | (chain.spins == -1)).all()):
        raise ValueError("resume: spins must be exactly -1 or +1")
    if not 0 <= chain.warmup_done <= warmup:
        raise ValueError(f"resume: {chain.warmup_done} warm-up sweeps done, the run has {warmup}")
    count = chain.stats.count
    if not 0 <= count <= sweeps or (count and chain.warmup_done != warmup):
        raise ValueError(f"resume: {count} measured sweeps done (warm-up {chain.warmup_done} of "
                         f"{warmup}); the run has {sweeps}")
    # Chunks of measured sweeps must end where an uninterrupted run's do, so the float sums
    # are added in the same order (bit-identical results even where they are not exact).
    if count % chunk and count != sweeps:
        raise ValueError(f"resume: {count} measured sweeps is not a multiple of the chunk {chunk}")
    if (chain.stats.size, chain.stats.replicas) != (size, replicas):
        raise ValueError("resume: statistics are for another lattice or replica count")


def sample_lattice(size: int, sweeps: int, warmup: int, replicas: int,
                   generator: torch.Generator, beta: float = 1.0,
                   coupling: float = CRITICAL_COUPLING, sampler: str = "auto",
                   chunk: int = 1000, dtype: torch.dtype = torch.float32,
                   device: torch.device | str | None = None,
                   progress: Callable[[int], None] | None = None, *,
                   resume: LatticeChain | None = None,
                   checkpoint: Callable[[LatticeChain], None] | None = None,
                   checkpoint_every: int = 10 ** 5) -> LatticeStatistics:
    """Run the lattice from a random state: ``warmup`` sweeps, then ``sweeps`` measured ones.

    Each of the ``replicas`` independent chains (shape (R, L, L)) does warm-up + sweeps; site
    statistics pool over replicas and sweeps. ``sampler``: "checkerboard" (even L only),
    "sequential" (paper's random order, any L) or "auto" (checkerboard when L is even).
    ``progress(n)`` is called with the number of sweeps just completed.

    Resuming: ``checkpoint(chain)`` is called whenever ``checkpoint_every`` sweeps or more
    have passed since the last call, at the next point where a run can be cut: after any
    warm-up sweep, or at the end of a chunk of measured sweeps (so resumed chunks line up).
    It must save the chain and the generator's state. To go on, restore the generator's state
    and pass the saved chain as ``resume``: the result is bit-identical to an uninterrupted
    run with the same arguments.
    """
    size = _check_size(size)
    if sweeps < 1:
        raise ValueError(f"sweeps must be >= 1, got {sweeps}")
    if warmup < 0:
        raise ValueError(f"warmup must be >= 0, got {warmup}")
    if replicas < 1:
        raise ValueError(f"replicas must be >= 1, got {replicas}")
    if checkpoint is not None and (isinstance(checkpoint_every, bool)
                                   or not isinstance(checkpoint_every, int)
                                   or checkpoint_every < 1):
        raise ValueError(f"checkpoint_every must be an int >= 1, got {checkpoint_every!r}")
    beta = _check_positive_finite("beta", beta)
    coupling = float(coupling)
    if not math.isfinite(coupling):
        raise ValueError(f"coupling must be finite, got {coupling}")
    if sampler == "auto":
        sampler = "checkerboard" if size % 2 == 0 else "sequential"
    if sampler == "checkerboard":
        masks = checkerboard_masks(size, device=device if device is not None else generator.device)
        step = lambda s: checkerboard_sweep_(s, beta, coupling, generator, masks)  # noqa: E731
    elif sampler == "sequential":
        step = lambda s: sequential_sweep_(s, beta, coupling, generator)  # noqa: E731
    else:
        raise ValueError(f"sampler must be 'auto', 'checkerboard' or 'sequential', got {sampler!r}")
    chunk = max(1, min(int(chunk), (2 ** 24 - 1) // replicas))

    if resume is None:
        spins = random_state(replicas, size, generator, dtype=dtype, device=device)
        chain = LatticeChain(spins, 0, LatticeStatistics(size=size, replicas=replicas,
                                                         coupling=coupling, beta=beta))
    else:
        _check_resume(resume, size, sweeps, warmup, replicas, chunk)
        chain = resume
        spins = chain.spins = chain.spins.to(dtype)
    since = 0  # sweeps since the last checkpoint

    def maybe_checkpoint(n: int) -> None:
        nonlocal since
        since += n
        if checkpoint is not None and since >= checkpoint_every:
            checkpoint(chain)
            since = 0

    while chain.warmup_done < warmup:
        step(spins)
        chain.warmup_done += 1
        if progress is not None:
            progress(1)
        maybe_checkpoint(1)
    stats = chain.stats
    buffer = torch.empty((chunk, replicas, size, size), dtype=dtype, device=spins.device)
    while stats.count < sweeps:
        n = min(chunk, sweeps - stats.count)
        for t in range(n):
            step(spins)
            buffer[t] = spins
        stats.add(buffer[:n])
        if progress is not None:
            progress(n)
        if stats.count < sweeps:  # the finished run is the caller's to save
            maybe_checkpoint(n)
    return stats


# ------------------------------------------------------------------------------------------
# Exact finite-lattice solution (Kaufman 1949)
# ------------------------------------------------------------------------------------------

def _log2cosh(x: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    return ax + np.log1p(np.exp(-2.0 * ax))


def _log2sinh_abs(x: np.ndarray) -> np.ndarray:
    """log |2 sinh x|, stable for large |x| and accurate for small |x| (-inf at x = 0)."""
    ax = np.abs(x)
    with np.errstate(divide="ignore"):
        return ax + np.log(-np.expm1(-2.0 * ax))


def _kaufman_terms(size: int, k: float):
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


def _product_moments(x: np.ndarray, dx: np.ndarray, ddx: np.ndarray, kind: str):
    """For Q = prod_r 2f(x_r) (f = cosh or sinh, all x_r != 0 for sinh): log|Q|, sign, Q'/Q, Q''/Q."""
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
