"""Does a peak grow without bound? Three models of C*(N) compared by their corrected AIC.

A finite-size series of heat-capacity peaks C*(N) (with 95% intervals over agents) is fitted
by weighted least squares (``scipy.optimize.curve_fit``, sigma = interval width / 3.92) to

- ``log``:        C* = a + b log N             (unbounded, slow: the 2-D Ising heat capacity),
- ``power``:      C* = c N^d                   (unbounded for d > 0),
- ``saturation``: C* = C_inf - a N^(-b), b > 0 (bounded: a plateau at C_inf).

Each gets chi^2 (the weighted residual sum) and AICc = chi^2 + 2k + 2k(k+1)/(n-k-1)
(Hurvich & Tsai 1989; k parameters, n sizes); the model with the smallest AICc is preferred,
and a difference of 2 or more is the usual threshold for preferring it (Burnham & Anderson
2002, section 2.6). The growth coefficient (b of ``log``, d of ``power``) has a 95% interval
from the fit's covariance (1.96 standard errors). [`growth_verdict`][] turns this into the
verdict on "C* grows without bound", with the criterion stated in its docstring.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import curve_fit

__all__ = ["fit_growth_models", "growth_verdict", "MODELS", "AICC_THRESHOLD"]

#: AICc difference above which one model is preferred to another
AICC_THRESHOLD = 2.0


def _log(n, a, b):
    return a + b * np.log(n)


def _power(n, c, d):
    return c * n ** d


def _saturation(n, c_inf, a, b):
    return c_inf - a * n ** (-b)


#: name -> (function, parameter names, initial guess from (sizes, peaks), bounds)
MODELS: dict[str, tuple] = {
    "log": (_log, ("a", "b"), lambda n, y: (y[0], 0.1), (-np.inf, np.inf)),
    "power": (_power, ("c", "d"), lambda n, y: (max(y[0], 1e-3), 0.1),
              ([0.0, -5.0], [np.inf, 5.0])),
    "saturation": (_saturation, ("C_inf", "a", "b"),
                   lambda n, y: (y.max() * 1.1, y.max() - y.min() + 1e-3, 0.5),
                   ([-np.inf, -np.inf, 1e-3], [np.inf, np.inf, 5.0])),
}


def fit_growth_models(sizes: np.ndarray, peaks: np.ndarray,
                      widths: np.ndarray | None = None) -> dict[str, Any] | None:
    """Fit the three [`MODELS`][] to C*(N).

    Args:
        sizes: (n,) N > 0. peaks: (n,) C*. widths: (n,) 95% interval widths (None: equal
            weights; a zero or missing width is floored at 2% of the peak).
    Returns None with fewer than 5 sizes (the saturation model has 3 parameters and AICc
    needs n > k + 1); else ``models`` name -> {params, chi2, aicc, ok}, ``best``,
    ``delta`` name -> AICc - min AICc, ``growth`` {"log": [low, high], "power": [low, high]}
    (95% intervals of b and d).
    """
    n = np.asarray(sizes, dtype=np.float64)
    y = np.asarray(peaks, dtype=np.float64)
    if n.shape != y.shape or n.ndim != 1:
        raise ValueError(f"sizes and peaks must be 1-D of one length, got {n.shape}, {y.shape}")
    if n.size < 5 or np.any(n <= 0):
        return None
    if widths is None:
        sigma = np.ones_like(y)
    else:
        w = np.asarray(widths, dtype=np.float64) / 3.92
        w = np.where(np.isfinite(w), w, 0.0)
        sigma = np.maximum(w, 0.02 * np.abs(y) + 1e-6)
    out: dict[str, Any] = {"models": {}, "growth": {}}
    for name, (fn, names, guess, bounds) in MODELS.items():
        k = len(names)
        try:
            popt, pcov = curve_fit(fn, n, y, p0=guess(n, y), sigma=sigma, absolute_sigma=True,
                                   bounds=bounds, maxfev=20000)
            chi2 = float(np.sum(((fn(n, *popt) - y) / sigma) ** 2))
            aicc = chi2 + 2 * k + 2 * k * (k + 1) / (n.size - k - 1)
            err = np.sqrt(np.clip(np.diag(pcov), 0, None))
            out["models"][name] = {"params": dict(zip(names, map(float, popt), strict=True)),
                                   "errors": dict(zip(names, map(float, err), strict=True)),
                                   "chi2": chi2, "aicc": float(aicc), "ok": True}
            if name in ("log", "power"):
                out["growth"][name] = [float(popt[1] - 1.96 * err[1]),
                                       float(popt[1] + 1.96 * err[1])]
        except (RuntimeError, ValueError):
            out["models"][name] = {"params": None, "chi2": math.inf, "aicc": math.inf,
                                   "ok": False}
    best = min(out["models"], key=lambda m: out["models"][m]["aicc"])
    out["best"] = best
    low = out["models"][best]["aicc"]
    out["delta"] = {m: float(v["aicc"] - low) for m, v in out["models"].items()}
    return out


def growth_verdict(fit: dict[str, Any] | None) -> tuple[str, str]:
    """The verdict on "C* grows without bound" and its reason.

    Criterion (fixed before the run):

    - "supported": the preferred model (smallest AICc) is ``log`` or ``power``, its growth
      coefficient's 95% interval lies above 0, and ``saturation`` is worse by at least
      [`AICC_THRESHOLD`][];
    - "refuted": ``saturation`` is preferred by at least [`AICC_THRESHOLD`][] over both
      others, or the ``log`` model's growth interval lies below or straddles 0 while being
      preferred (no growth);
    - "undetermined" otherwise (the data do not separate the models), or with too few sizes.
    """
    if fit is None:
        return "undetermined", "fewer than 5 sizes"
    best, delta = fit["best"], fit["delta"]
    others = [m for m in delta if m != best]
    margin = min(delta[m] for m in others)
    if best in ("log", "power"):
        lo, hi = fit["growth"].get(best, [math.nan, math.nan])
        if lo > 0 and delta["saturation"] >= AICC_THRESHOLD:
            return "supported", (f"{best} preferred (saturation worse by "
                                 f"{delta['saturation']:.1f} in AICc), growth coefficient "
                                 f"[{lo:.3g}, {hi:.3g}] > 0")
        if best == "log" and hi <= 0:
            return "refuted", f"log preferred but its growth [{lo:.3g}, {hi:.3g}] is not > 0"
        return "undetermined", (f"{best} preferred by only {margin:.1f} in AICc"
                                if margin < AICC_THRESHOLD else
                                f"{best} preferred, growth [{lo:.3g}, {hi:.3g}] includes 0")
    if margin >= AICC_THRESHOLD:
        c_inf = fit["models"]["saturation"]["params"]["C_inf"]
        return "refuted", (f"saturation preferred by {margin:.1f} in AICc (plateau "
                           f"C_inf = {c_inf:.3g})")
    return "undetermined", f"saturation preferred by only {margin:.1f} in AICc"
