"""Verdicts on the paper's claims, by criteria fixed here before any run.

Each claim of the report is judged on our agents and on the authors' (when present) by one
criterion written below, beside its number; the criterion and its thresholds are code, not
chosen after looking at a result. A verdict is one of [`VERDICTS`][]. A claim is "not
testable at this preset" when the run is too small for its criterion to mean anything
([`testable`][]: e.g. agents trained for fewer than the paper's 1000 trials cannot show what
trained agents do); the authors' agents are fully trained, so their column only needs long
enough sweeps.

Peaks: a maximum at the first or last beta of the grid is "no interior peak", never a peak;
"near beta = 1" means |log beta*| < 0.15 (beta* in [0.86, 1.16]).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any
from collections.abc import Callable

if TYPE_CHECKING:
    from torch_ising.reproduction.presets import Preset

__all__ = ["VERDICTS", "REPRODUCED", "PARTLY", "NOT_REPRODUCED", "UNTESTABLE", "NEAR_ONE",
           "testable", "judge_peaks", "judge_zipf", "judge_behaviour", "judge_lattice",
           "judge_signs", "judge_ks", "judge_fit", "judge_difficulty", "CRITERIA", "verdict"]

REPRODUCED, PARTLY, NOT_REPRODUCED = "reproduced", "partly", "not reproduced"
UNTESTABLE = "not testable at this preset"
VERDICTS = (REPRODUCED, PARTLY, NOT_REPRODUCED, UNTESTABLE)
NEAR_ONE = 0.15  # |log beta*| below this is "near beta = 1"
NO_DATA = "-"

CRITERIA = {
    "1": "median of P(c) within 0.02 of 0.50 and mean of its top 1% within 0.05 of 0.72",
    "2A": f"agent-mean C/N has an interior peak for every N, |log beta*| < {NEAR_ONE} for "
          f"N >= 16, and the peak grows with N; partly: some of it",
    "2B": "couplings of both signs: 20-80% of the learnable J positive",
    "S2": "KS distance of the learned correlations to P(c) < 0.1 (partly: their median "
          "within 0.05 of P(c)'s)",
    "S2-agents": "KS distance of the learned correlations to P(c) < 0.1 (partly: their "
                 "median within 0.05 of P(c)'s)",
    "S2-fit": "final fit error below the first reset period's for every N_h (partly: some)",
    "peaks": f"interior peak of the agent-mean curve for every N_h, |log beta*| < {NEAR_ONE} "
             f"for N_h >= 8, peak growing with N_h; partly: some of it",
    "6": "mean Zipf slope in [-1.15, -0.85] for every N_h (partly: some)",
    "7": "the agent reaches the top at beta = 1",
    "Methods": "success rate within 3 standard errors (and 1 percentage point) of the paper's",
}


def testable(p: Preset, claim: str, who: str) -> bool:
    """Whether preset ``p`` is large enough to judge ``claim`` (a [`CRITERIA`][] key) on
    ``who``'s agents ("ours" or "authors")."""
    trained = who == "authors" or (p.train_trials >= 1000 and p.train_sweeps >= 5000)
    learned = who == "authors" or (p.iso_steps >= 1000 and p.iso_sweeps_per_unit >= 1000)
    iso_sizes = p.iso_sizes if who == "ours" else p.authors_iso_sizes
    # our isolated networks may be enumerated exactly; the authors' are always sampled
    hc_ok = (who == "ours" and p.hc_exact) or p.hc_sweeps >= 10 ** 4
    sweep_sizes = p.train_sizes if who == "ours" else p.authors_sweep_sizes
    rules: dict[str, Callable[[], bool]] = {
        "1": lambda: p.lattice is None or (p.lattice.get("size") == 20
                                           and p.lattice.get("sweeps", 0) >= 10 ** 5),
        "2A": lambda: learned and hc_ok and len(iso_sizes) >= 3 and max(iso_sizes) >= 32,
        "2B": lambda: learned and max(iso_sizes) >= 32,
        "S2": lambda: learned and p.s2_sweeps >= 10 ** 4,
        "S2-agents": lambda: trained and p.s2_sweeps >= 10 ** 4,
        "S2-fit": lambda: p.train_trials >= 100,
        "peaks": lambda: trained and p.sweep_sweeps >= 10 ** 5 and len(sweep_sizes) >= 3,
        "6": lambda: trained and p.zipf_sweeps >= 10 ** 7,
        "7": lambda: trained and p.behaviour_sweeps >= 5000,
        "Methods": lambda: p.td_controllers >= 1000,
    }
    return rules[claim]()


def _near_one(beta: float) -> bool:
    return beta > 0 and abs(math.log(beta)) < NEAR_ONE


def judge_peaks(per_size: dict[str, Any] | None, key: str | None, min_size: int = 8,
                grow: bool = True) -> str:
    """Verdict of "peaks near beta = 1, growing with size" over sizes -> peak summaries
    (``per_size[n][key]`` or, with ``key`` None, ``per_size[n]``: the dicts of
    [`torch_ising.analysis.intervals.peak_summary`][])."""
    rows = []
    for n, v in sorted((per_size or {}).items(), key=lambda kv: int(kv[0])):
        d = v.get(key) if key is not None and isinstance(v, dict) else v
        if isinstance(d, dict) and "beta_peak" in d:
            rows.append((int(n), d))
    if not rows:
        return NO_DATA
    interior = [d.get("interior", True) for _, d in rows]
    big = [(n, d) for n, d in rows if n >= min_size]
    near = [d.get("interior", True) and _near_one(d["beta_peak"]) for _, d in big]
    peaks = [abs(d["peak"]) for _, d in rows]
    grows = all(b > a for a, b in zip(peaks, peaks[1:], strict=False))
    if all(interior) and big and all(near) and (grows or not grow):
        return REPRODUCED
    if any(near) or (all(interior) and (grows or not grow)):
        return PARTLY
    return NOT_REPRODUCED


def judge_zipf(per_size: dict[str, Any] | None) -> str:
    """Verdict of "Zipf slope about -1" over sizes -> {"slope_mean": ...}."""
    slopes = [v.get("slope_mean") for v in (per_size or {}).values()
              if isinstance(v, dict) and v.get("slope_mean") is not None]
    if not slopes:
        return NO_DATA
    ok = [-1.15 <= x <= -0.85 for x in slopes]
    return REPRODUCED if all(ok) else PARTLY if any(ok) else NOT_REPRODUCED


def judge_behaviour(d: dict[str, Any] | None) -> str:
    """Verdict of "the top is reached at beta = 1" from a behaviour summary."""
    if not d or "1" not in d:
        return NO_DATA
    return REPRODUCED if d["1"].get("goal_reached") else NOT_REPRODUCED


def judge_lattice(lat: dict[str, Any] | None) -> str:
    """Verdict of Fig. 1's P(c) (median about 0.50, top 1% about 0.72)."""
    if not lat or lat.get("median") is None:
        return NO_DATA
    ok = abs(lat["median"] - 0.50) <= 0.02 and abs(lat.get("top1pct_mean", 0) - 0.72) <= 0.05
    return REPRODUCED if ok else NOT_REPRODUCED


def judge_signs(d: dict[str, Any] | None) -> str:
    """Verdict of Fig. 2B's "couplings take both signs"."""
    if not d or d.get("fraction_positive") is None:
        return NO_DATA
    return REPRODUCED if 0.2 <= d["fraction_positive"] <= 0.8 else NOT_REPRODUCED


def judge_ks(d: dict[str, Any] | None, reference_median: float | None) -> str:
    """Verdict of Fig. S2's "learned correlations follow P(c)" (P(c)'s median given)."""
    if not d or d.get("ks_vs_reference") is None:
        return NO_DATA
    if d["ks_vs_reference"] < 0.1:
        return REPRODUCED
    centred = reference_median is not None and d.get("median") is not None \
        and abs(d["median"] - reference_median) <= 0.05
    return PARTLY if centred else NOT_REPRODUCED


def judge_fit(d: dict[str, Any] | None) -> str:
    """Verdict of "training fits the references" from {N_h: {"first", "final"}}."""
    rows = [v for v in (d or {}).values() if isinstance(v, dict) and "final" in v]
    if not rows:
        return NO_DATA
    ok = [v["final"] < v["first"] for v in rows]
    return REPRODUCED if all(ok) else PARTLY if any(ok) else NOT_REPRODUCED


def judge_difficulty(t: dict[str, Any] | None) -> str:
    """Verdict of the Methods' task difficulty (random controllers rarely succeed)."""
    if not t or t.get("rate") is None:
        return NO_DATA
    tol = max(3 * t.get("stderr", 0.0), 0.01)
    return REPRODUCED if abs(t["rate"] - t["paper"]) <= tol else NOT_REPRODUCED


def verdict(p: Preset, claim: str, ours: str, authors: str | None = None,
            has_authors: bool = True) -> str:
    """The report's verdict cell: ours (or "not testable at this preset"), then the
    authors' agents' when their column has data."""
    mine = ours if testable(p, claim, "ours") or ours == NO_DATA else UNTESTABLE
    text = f"ours: {mine}"
    if authors is not None and has_authors and authors != NO_DATA:
        theirs = authors if testable(p, claim, "authors") else UNTESTABLE
        text += f"; authors': {theirs}"
    return text
