"""Why a heat-capacity curve goes below zero: the measured entropy rising with beta, or the
smoothing spline.

C = -beta dH/dbeta is estimated from a smoothing spline of a group's per-unit entropy H(beta).
For an isolated network H is the entropy of a Gibbs distribution and C = beta^2 var(E) is never
negative. For a group of units of an embodied agent it is not such an entropy: the sensors
follow a body whose motion changes with beta, the hidden units follow the sensors, and their
measured entropy can rise with beta (a car that starts to rock again, a unit that starts to
track a swinging sensor). A negative C there is a measurement. Elsewhere it comes from the
spline's derivative rippling where H is flat or noisy.

[`explain_negative`][] tells the two apart on the agent-mean curve. It takes the stretch of
betas where the mean C is negative around its minimum, widened by one grid point on each side,
and asks whether the agents' measured H rises over it: a one-sample t statistic over agents of
H(end) - H(start) above [`RISE_T`][] reads "entropy rises", anything else "spline ripple".
With fewer than 3 agents the rise is compared with the curve's own noise (sigma from second
differences, as the "auto" smoothing estimates it) instead.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from torch_ising.analysis.beta_sweep import noise_scaled_smoothing

__all__ = ["RISE_T", "ENTROPY_RISES", "SPLINE_RIPPLE", "explain_negative"]

# t = 3 over agents: a rise this large arises by chance in fewer than 1% of sets of 10 agents
# whose entropies do not rise (one-sided Student t, 9 degrees of freedom: p = 0.007)
RISE_T = 3.0
ENTROPY_RISES, SPLINE_RIPPLE = "entropy rises", "spline ripple"


def _curve(name: str, x: Any, ndim: int) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if ndim == 2:
        a = np.atleast_2d(a)
    if a.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


def explain_negative(betas: Any, entropy: Any, heat_capacity: Any) -> dict[str, Any] | None:
    """Why the agent-mean heat capacity goes below zero, or None when it does not.

    betas (K,); entropy (A, K): the measured per-unit entropy of A agents; heat_capacity
    (A, K): the C curves estimated from it. Returns ``cause`` (`ENTROPY_RISES` or
    `SPLINE_RIPPLE`), ``min`` and ``beta_min`` of the mean C, the stretch tested
    (``beta_from``, ``beta_to``) with the mean entropy at its ends (``entropy_from``,
    ``entropy_to``), ``t`` (the rise over its standard error; None when that error is zero),
    ``basis`` ("agents" or "curve noise"), ``agents`` and ``agents_rising`` (how many agents'
    H rises over the stretch).
    """

    b = _curve("betas", betas, 1)
    h = _curve("entropy", entropy, 2)
    c = _curve("heat_capacity", heat_capacity, 2)
    if h.shape != c.shape or h.shape[1] != b.size:
        raise ValueError(f"entropy {h.shape} and heat_capacity {c.shape} must both be "
                         f"(agents, {b.size} betas)")
    if b.size < 3:
        raise ValueError(f"need at least 3 betas, got {b.size}")
    mean_c = c.mean(0)
    k = int(np.argmin(mean_c))
    if mean_c[k] >= 0:
        return None
    lo = hi = k
    while lo > 0 and mean_c[lo - 1] < 0:
        lo -= 1
    while hi < b.size - 1 and mean_c[hi + 1] < 0:
        hi += 1
    lo, hi = max(lo - 1, 0), min(hi + 1, b.size - 1)
    rise = h[:, hi] - h[:, lo]
    agents = h.shape[0]
    if agents >= 3:
        spread = float(rise.std(ddof=1)) / math.sqrt(agents)
        basis = "agents"
    else:
        # the rise of the mean curve between two of its points, against their noise: the
        # "auto" smoothing's sigma^2 (its s = K sigma^2)
        sigma2 = float(noise_scaled_smoothing(h.mean(0))[0]) / b.size
        spread = math.sqrt(2.0 * sigma2)
        basis = "curve noise"
    mean_rise = float(rise.mean())
    # identical rises in every agent (or a noiseless curve) have no spread: t is undefined
    t = mean_rise / spread if spread > 0 else None
    rises = mean_rise > 0 if t is None else t > RISE_T
    return {"cause": ENTROPY_RISES if rises else SPLINE_RIPPLE,
            "min": float(mean_c[k]), "beta_min": float(b[k]),
            "beta_from": float(b[lo]), "beta_to": float(b[hi]),
            "entropy_from": float(h[:, lo].mean()), "entropy_to": float(h[:, hi].mean()),
            "t": None if t is None else float(t), "basis": basis, "agents": int(agents),
            "agents_rising": int(np.sum(rise > 0))}
