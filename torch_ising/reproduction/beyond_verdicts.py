"""The verdicts of the beyond-the-paper study, with their criteria (fixed before the run).

Each function takes the compact arrays the report is built from and returns
``(verdict, reason)`` with verdict "supported", "refuted" or "undetermined" (or, for the
per-size checks, "yes" / "no"). The criteria are stated here, in code and in words, and were
committed before the run they judge.

1. **"C* grows without bound"** (per body, sensor units; the spin bath's whole system, per
   unit): [`torch_ising.analysis.growth_models.growth_verdict`][] on the agent-mean peaks
   C*(N_h), N_h = 1 .. 1024, weighted by their bootstrap intervals: log or power growth
   preferred by AICc, its coefficient's interval above 0 and saturation worse by >= 2.
2. **"beta* -> 1"** (same series): beta*(N_h) = beta_inf + a N_h^(-1/nu) by
   [`torch_ising.analysis.finite_size.fit_beta_inf`][]; supported when the fit is determined
   and its 95% interval of beta_inf contains 1, refuted when determined and it does not,
   undetermined otherwise.
3. **"training has converged"** (per body and size): the mean fit error of the last 10 trials
   has fallen by less than max(0.005, 10%) from that of the 10 before (it is no longer
   falling). A size that has not converged is reported as such, not silently used.
4. **"the hidden-unit entropy is trustworthy"** (per body, size and estimator): the plug-in
   and Miller-Madow estimates where every agent's histogram at every beta of the window
   [beta*/2, 2 beta*] has at least 10 samples per observed state (T / K_obs >= 10, so the
   Miller-Madow correction (K_obs - 1) / 2T, the leading bias of the plug-in, is below 0.05
   nats and its own error, of order K_obs / T^2, negligible);
   NSB where every agent has >= ``MIN_COINCIDENCES`` coincidences (T - K_obs) at every beta of
   that window ([`torch_ising.analysis.nsb.nsb_trusted`][]). NSB is cross-checked against
   Miller-Madow where both are trusted: their C* must agree within 10%.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from torch_ising.analysis.finite_size import fit_beta_inf
from torch_ising.analysis.growth_models import fit_growth_models, growth_verdict
from torch_ising.analysis.nsb import MIN_COINCIDENCES

__all__ = ["unbounded_growth", "beta_limit", "converged", "entropy_trusted",
           "estimators_agree", "SAMPLES_PER_STATE", "AGREEMENT"]

#: plug-in / Miller-Madow are trusted at T / K_obs >= this (criterion 4)
SAMPLES_PER_STATE = 10
#: NSB and Miller-Madow C* must agree within this fraction where both are trusted
AGREEMENT = 0.10


def unbounded_growth(sizes: np.ndarray, peaks: np.ndarray, widths: np.ndarray
                     ) -> tuple[str, str, dict[str, Any] | None]:
    """Criterion 1: (verdict, reason, the model fits)."""
    fit = fit_growth_models(sizes, peaks, widths)
    verdict, why = growth_verdict(fit)
    return verdict, why, fit


def beta_limit(sizes: np.ndarray, beta_peaks: np.ndarray, widths: np.ndarray
               ) -> tuple[str, str, dict[str, Any] | None]:
    """Criterion 2: (verdict, reason, the fit)."""
    fit = fit_beta_inf(sizes, beta_peaks, widths)
    if fit is None:
        return "undetermined", "the fit failed or has too few sizes", None
    lo, hi = fit["beta_inf_ci"]
    text = f"beta_inf = {fit['beta_inf']:.3g} [{lo:.3g}, {hi:.3g}], nu = {fit['nu']:.3g}"
    if not fit["determined"]:
        return "undetermined", f"{text}: {fit['undetermined_because']}", fit
    if lo <= 1.0 <= hi:
        return "supported", f"{text} contains 1", fit
    return "refuted", f"{text} excludes 1", fit


def converged(fit_error: np.ndarray) -> tuple[str, str]:
    """Criterion 3 on the agent-mean fit error per trial, (T,)."""
    e = np.asarray(fit_error, dtype=np.float64)
    if e.ndim != 1 or e.size < 20:
        return "no", f"only {e.size} trials (20 are needed to judge)"
    last, before = float(e[-10:].mean()), float(e[-20:-10].mean())
    drop = before - last
    if drop < max(0.005, 0.1 * before):
        return "yes", f"fit error {before:.3g} -> {last:.3g} over the last 20 trials"
    return "no", f"fit error still falling: {before:.3g} -> {last:.3g} over the last 20 trials"


def entropy_trusted(estimator: str, samples: int, n_states: np.ndarray,
                    coincidences: np.ndarray | None, window: np.ndarray) -> bool:
    """Criterion 4: whether ``estimator`` ("plugin", "miller_madow" or "nsb") is trusted at
    every beta of ``window`` (K,) bool, for every agent (``n_states``, ``coincidences``:
    (A, K))."""
    w = np.asarray(window, dtype=bool)
    if not w.any():
        return False
    if estimator in ("plugin", "miller_madow"):
        return bool(np.all(samples / np.maximum(np.asarray(n_states)[:, w], 1)
                           >= SAMPLES_PER_STATE))
    if estimator == "nsb":
        if coincidences is None:
            return False
        return bool(np.all(np.asarray(coincidences)[:, w] >= MIN_COINCIDENCES))
    raise ValueError(f"estimator must be 'plugin', 'miller_madow' or 'nsb', got {estimator!r}")


def estimators_agree(c_nsb: float, c_mm: float) -> bool:
    """Criterion 4's cross-check: |C*_NSB - C*_MM| <= 10% of C*_MM."""
    return bool(abs(c_nsb - c_mm) <= AGREEMENT * abs(c_mm))
