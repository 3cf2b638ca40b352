"""The NSB entropy estimator (Nemenman, Shafee & Bialek 2002) for undersampled histograms.

The plug-in entropy of T samples over an alphabet of A states is biased low by about
(K_obs - 1) / (2T) when T >> A, and by far more when T << A (it can never exceed log T). NSB
is Bayesian: a Dirichlet prior of concentration ``a`` per state gives the posterior mean and
variance of the entropy in closed form (digamma / trigamma sums, Wolpert & Wolf 1995), and the
NSB prior over ``a``, p(a) proportional to d xi / d a with xi(a) = psi(A a + 1) - psi(a + 1)
the prior mean entropy, makes the prior on the entropy itself nearly flat on [0, log A], so
the data, not the choice of ``a``, decide the estimate. The concentration is integrated out
numerically over log a.

What makes it usable at A up to 2^30 and beyond: every sum over the A states is written as a
sum over the observed count values (grouped by multiplicity) plus ``A - K_obs`` times the term
of an empty state, so the cost is O(distinct counts x grid points), never O(A). All in float64;
the evidence's lgamma differences are taken in a cancellation-free form and A enters only as
1/A, so any alphabet works, 2^1024 hidden-unit states included (tested to 2^2048 and the
A -> infinity limit).

When to trust it: NSB infers the entropy from coincidences (samples that land on an already
seen state). With Delta = T - K_obs coincidences, its posterior is dominated by the data once
Delta is of order 10 or more (Nemenman 2011, "Coincidences and estimation of entropies of
random variables with large cardinalities"); with none (every sample distinct) it returns
little more than the prior and its error bar is the prior's width. [`nsb_trusted`][] is that
rule as a flag.

Input convention: the (B, K) zero-padded counts of [`torch_ising.sampler.histograms`][]
(padding and empty entries count as unobserved states); the alphabet size ``n_states`` is
given (2^n for n binary units).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

__all__ = ["NSBEstimate", "nsb_entropy", "nsb_trusted", "coincidences", "MIN_COINCIDENCES"]

#: the default number of coincidences (T - K_obs) above which [`nsb_trusted`][] is True
MIN_COINCIDENCES = 10

# grid over log(kappa), kappa = A * a, the total pseudo-count of the Dirichlet prior
_COARSE_POINTS = 800
_FINE_POINTS = 1200
_LOG_WINDOW = 40.0  # keep the part of the log posterior within this of its maximum


class NSBEstimate(NamedTuple):
    """NSB posterior of the entropy per chain (all float64, nats).

    Attributes:
        entropy: (B,) posterior mean of the entropy.
        std: (B,) posterior standard deviation.
        kappa: (B,) posterior-mode total concentration A * a (a diagnostic).
        coincidences: (B,) T - K_obs.
    """

    entropy: torch.Tensor
    std: torch.Tensor
    kappa: torch.Tensor
    coincidences: torch.Tensor


def _check(counts: object, n_states: int | float) -> torch.Tensor:
    if not isinstance(counts, torch.Tensor):
        raise TypeError(f"counts must be a torch.Tensor (B, K), got {type(counts).__name__}")
    if counts.ndim != 2 or counts.dtype == torch.bool or counts.is_complex():
        raise ValueError(f"counts must be a real (B, K) tensor, got {counts.dtype} with shape "
                         f"{tuple(counts.shape)}")
    c = counts.to(torch.float64)
    if not bool(torch.isfinite(c).all()) or bool((c < 0).any()) \
            or not bool((c == torch.round(c)).all()):
        raise ValueError("counts must be finite non-negative integers")
    if bool((c.sum(1) <= 0).any()):
        raise ValueError("every row of counts needs at least one sample")
    if isinstance(n_states, bool) or not isinstance(n_states, (int, float)) \
            or not n_states >= 2:
        raise ValueError(f"n_states must be a number >= 2 (2^n for n binary units, any n; "
                         f"math.inf for the infinite-alphabet limit), got {n_states!r}")
    k_obs = (c > 0).sum(1)
    # a Python int beyond int64 cannot meet a tensor; no histogram has 2^62 states anyway
    bound = n_states if isinstance(n_states, float) else min(n_states, 2 ** 62)
    if bool((k_obs > bound).any()):
        raise ValueError(f"n_states={n_states} is smaller than the number of observed states "
                         f"{int(k_obs.max())}")
    return c


def coincidences(counts: torch.Tensor) -> torch.Tensor:
    """(B,) float64 T - K_obs: samples that fell on a state already seen."""
    c = counts.to(torch.float64)
    return c.sum(1) - (c > 0).sum(1).to(torch.float64)


def nsb_trusted(counts: torch.Tensor, min_coincidences: int = MIN_COINCIDENCES) -> torch.Tensor:
    """(B,) bool: whether the NSB estimate of each row rests on the data (at least
    ``min_coincidences`` coincidences, see the module docstring) rather than on its prior."""
    if isinstance(min_coincidences, bool) or not isinstance(min_coincidences, int) \
            or min_coincidences < 1:
        raise ValueError(f"min_coincidences must be an int >= 1, got {min_coincidences!r}")
    return coincidences(counts) >= min_coincidences


def _lgamma_ratio(x: torch.Tensor, n: torch.Tensor | float) -> torch.Tensor:
    """lgamma(x + n) - lgamma(x) for x > 0, n >= 0 (broadcast), without the cancellation of two
    huge lgamma values when x is large (x ~ 1e25 when the alphabet is 2^64): Stirling's series
    in log1p form, whose first omitted term 1/(1260 x^5) is below 1e-23 for x > 1e4."""
    n = torch.as_tensor(n, dtype=x.dtype, device=x.device)
    direct = torch.lgamma(x + n) - torch.lgamma(x)
    big = x > 1e4
    xs = torch.where(big, x, torch.full_like(x, 1e4))  # keeps the unused branch finite
    tail = lambda y: 1.0 / (12.0 * y) - 1.0 / (360.0 * y ** 3)  # noqa: E731
    stirling = ((xs - 0.5) * torch.log1p(n / xs) + n * torch.log(xs + n) - n
                + tail(xs + n) - tail(xs))
    return torch.where(big, stirling, direct)


def _log_posterior(log_kappa: torch.Tensor, values: torch.Tensor, mult: torch.Tensor,
                   total: float, inv_states: float) -> torch.Tensor:
    """log p(kappa | n) + log(kappa) up to a constant, on a grid (G,): the Dirichlet-
    multinomial evidence times the NSB prior d xi / d a, times the Jacobian da = a dlog a.

    Written with 1/A only, so A may be beyond float64 (1/A = 0: the A -> infinity limit):
    lgamma(n + a) - lgamma(a) = lgamma(n + a) - lgamma(1 + a) + log kappa - log A, and the
    prior A psi1(kappa + 1) - psi1(a + 1) = A (psi1(kappa + 1) - psi1(a + 1) / A); the
    log A terms are the same at every kappa and drop out."""
    kappa = log_kappa.exp()
    a = kappa * inv_states
    k_obs = float(mult.sum())
    ev = (-_lgamma_ratio(kappa, total)
          + (mult[:, None] * _lgamma_ratio(1.0 + a[None, :], values[:, None] - 1.0)).sum(0)
          + k_obs * log_kappa)
    prior = torch.special.polygamma(1, kappa + 1) \
        - inv_states * torch.special.polygamma(1, a + 1)
    return ev + torch.log(prior.clamp_min(1e-300)) + log_kappa


def _moments(log_kappa: torch.Tensor, values: torch.Tensor, mult: torch.Tensor, total: float,
             inv_states: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Posterior mean and second moment of the entropy given kappa, on a grid (G,).

    Sums over the A states run over the observed count values (``values`` (D,), each held by
    ``mult`` states) and the A - K_obs empty states (pseudo-count a each). Every term carries
    one factor of its pseudo-count n, so a group enters through w n: mult (value + a) for the
    observed ones and (A - K_obs) a = (1 - K_obs / A) kappa for the empty ones, which needs
    only 1/A."""
    kappa = log_kappa.exp()
    a = kappa * inv_states
    t = total + kappa
    k_obs = float(mult.sum())
    n = torch.cat([values[:, None] + a[None, :], a[None, :]])                    # (D + 1, G)
    wn = torch.cat([mult[:, None] * n[:-1], ((1.0 - k_obs * inv_states) * kappa)[None, :]])
    dig = torch.special.digamma
    tri = lambda x: torch.special.polygamma(1, x)  # noqa: E731
    mean = dig(t + 1) - (wn * dig(n + 1)).sum(0) / t
    u = dig(n + 1) - dig(t + 2)
    qu = (wn * u).sum(0) / t
    q2u2 = (wn * n * u * u).sum(0) / t ** 2
    q2 = (wn * n).sum(0) / t ** 2
    cross = t / (t + 1) * (qu * qu - q2u2 - tri(t + 2) * (1.0 - q2))
    diag = (wn * (n + 1) / (t * (t + 1))
            * ((dig(n + 2) - dig(t + 2)) ** 2 + tri(n + 2) - tri(t + 2))).sum(0)
    return mean, cross + diag


def _one(row: torch.Tensor, inv_states: float) -> tuple[float, float, float]:
    nz = row[row > 0]
    values, mult = torch.unique(nz, return_counts=True)
    mult = mult.to(torch.float64)
    total = float(nz.sum())
    # kappa from far below one pseudo-count to far above T and A (the entropy then tends to
    # log A); for alphabets beyond 10^12 T, up to 10^18 T: with that few coincidences the
    # posterior is the prior's anyway (nsb_trusted is False)
    states = 1.0 / inv_states if inv_states > 0 else math.inf
    lo, hi = math.log(1e-6), math.log(1e6 * (min(states, 1e12 * total) + total))
    grid = torch.linspace(lo, hi, _COARSE_POINTS, dtype=torch.float64, device=row.device)
    lp = _log_posterior(grid, values, mult, total, inv_states)
    keep = grid[lp >= lp.max() - _LOG_WINDOW]
    step = (hi - lo) / (_COARSE_POINTS - 1)
    fine = torch.linspace(float(keep.min()) - step, float(keep.max()) + step, _FINE_POINTS,
                          dtype=torch.float64, device=row.device)
    lp = _log_posterior(fine, values, mult, total, inv_states)
    weight = torch.softmax(lp, 0)  # uniform grid in log kappa: the Jacobian is in lp
    m1, m2 = _moments(fine, values, mult, total, inv_states)
    mean = float((weight * m1).sum())
    second = float((weight * m2).sum())
    var = max(second - mean * mean, 0.0)
    return mean, math.sqrt(var), float(fine[int(lp.argmax())].exp())


def nsb_entropy(counts: torch.Tensor, n_states: int | float) -> NSBEstimate:
    """NSB entropy (nats) of each row of a histogram.

    Args:
        counts: (B, K) non-negative integer counts, zero-padded (a histogram's distinct
            states, as ``torch_ising.sampler.histograms.state_counts`` gives); any device.
        n_states: the alphabet size A (2^n for n binary units, as a Python int of any size,
            e.g. ``2 ** 1024``; ``math.inf`` for the infinite-alphabet limit), >= the
            observed states.

    Returns:
        [`NSBEstimate`][] of (B,) float64 tensors on the device of ``counts``. Check
        [`nsb_trusted`][] before reading ``entropy`` as more than a prior-driven guess.
    """
    c = _check(counts, n_states)
    # 1/A as a float: exact enough for any int (Python divides big ints exactly), 0 beyond
    # 2^1074 and for math.inf (the A -> infinity limit)
    inv_states = float(1 / n_states)  # int / int: no overflow for big ints
    out = [_one(c[b], inv_states) for b in range(c.shape[0])]
    dev = counts.device
    mean, std, kappa = (torch.tensor([o[i] for o in out], dtype=torch.float64, device=dev)
                        for i in range(3))
    return NSBEstimate(mean, std, kappa, coincidences(c))
