"""The critical 2D Ising lattice: a batched Glauber sampler and its running statistics.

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

Exact solution: Kaufman's finite-lattice ``log_partition_function``, ``energy_per_site``,
``heat_capacity_per_site`` and ``nearest_neighbour_correlation_exact`` live in
[`torch_ising.lattice.exact`][].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from collections.abc import Callable

import numpy as np
import torch

from torch_ising.lattice.exact import (
    CRITICAL_COUPLING,
    _check_positive_finite,
    _check_size,
)

__all__ = [
    "random_state",
    "neighbour_sum",
    "bond_sum",
    "checkerboard_masks",
    "checkerboard_sweep_",
    "sequential_sweep_",
    "LatticeStatistics",
    "LatticeChain",
    "sample_lattice",
    "upper_triangle_values",
]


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

    P(s_i = +1 | neighbours) = 1 / (1 + exp(-2 beta J sum_j s_j)), the Glauber rule of
    [protocol: Glauber dynamics][glauber-dynamics].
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
    """Where a [`sample_lattice`][] run stands: enough, with its generator's state, to go on.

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


def upper_triangle_values(c: torch.Tensor | np.ndarray) -> torch.Tensor | np.ndarray:
    """Entries C_ij with i < j of a square (N, N) matrix, row-major: shape (N (N - 1) / 2,).

    Row-major i < j is the authors' storage order (site = x + L y on the lattice). Returns the
    same kind (tensor or array) as given.
    """
    if c.ndim != 2 or c.shape[0] != c.shape[1]:
        raise ValueError(f"C must be a square (N, N) matrix, got shape {tuple(c.shape)}")
    n = c.shape[0]
    if isinstance(c, torch.Tensor):
        i, j = torch.triu_indices(n, n, offset=1, device=c.device)
        return c[i, j]
    i, j = np.triu_indices(n, k=1)
    return np.asarray(c)[i, j]
