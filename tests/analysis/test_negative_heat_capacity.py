"""Why a heat capacity goes below zero (torch_ising.analysis.negative_heat_capacity): a real
rise of the measured entropy against a spline ripple, and the report's annotation of the
beta-sweep stages. Sizes are distinct primes: 7 agents, 53 betas."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from torch_ising.analysis import negative_heat_capacity as N
from torch_ising.analysis.beta_sweep import BetaSweepResult, _save, sweep_path
from torch_ising.reproduction.claims import peak_text
from torch_ising.analysis.splines import heat_capacity_from_entropy
from torch_ising.reproduction.stages import explain_negative_heat_capacities
from torch_ising.reproduction.presets import PRESETS

AGENTS, K = 7, 53
BETAS = np.logspace(-1, 1, K)


def _entropy(rise: float, noise: float, seed: int = 0) -> np.ndarray:
    """(AGENTS, K) per-unit entropies: log 2 falling to ~0 near beta = 1.5, then rising by
    ``rise`` towards beta = 10 (a body that starts to move again), plus white noise."""
    g = np.random.default_rng(seed)
    x = np.log(BETAS)
    fall = np.log(2) / (1 + np.exp((x - np.log(1.5)) / 0.15))
    up = rise / (1 + np.exp(-(x - np.log(5.0)) / 0.2))
    return fall + up + noise * g.standard_normal((AGENTS, K))


def _heat_capacity(h: np.ndarray, s: float) -> np.ndarray:
    return np.stack([heat_capacity_from_entropy(BETAS, row, s) for row in h])


def test_a_real_rise_of_the_entropy_is_told_from_the_spline():
    h = _entropy(rise=0.2, noise=0.002)
    why = N.explain_negative(BETAS, h, _heat_capacity(h, K * 0.002 ** 2))
    assert why is not None and why["cause"] == N.ENTROPY_RISES
    # the rise sits around beta = 5: the stretch tested brackets it
    assert why["beta_from"] < 5.0 < why["beta_to"] and 3.0 < why["beta_min"] < 8.0
    assert why["entropy_to"] - why["entropy_from"] > 0.1
    assert why["t"] > N.RISE_T and why["agents_rising"] == AGENTS == why["agents"]
    assert why["basis"] == "agents" and why["min"] < 0
    json.dumps(why)  # plain JSON (no NaN, no inf)


def test_a_dip_where_the_entropy_is_flat_is_a_spline_ripple():
    # flat entropy, noisy; C dips below zero where nothing rises
    h = np.log(2) + 0.003 * np.random.default_rng(3).standard_normal((AGENTS, K))
    c = np.zeros((AGENTS, K))
    c[:, 31:34] = -0.05
    why = N.explain_negative(BETAS, h, c)
    assert why["cause"] == N.SPLINE_RIPPLE
    assert (why["beta_from"], why["beta_to"]) == (BETAS[30], BETAS[34])
    assert abs(why["t"]) < N.RISE_T


def test_no_negative_values_no_explanation_and_few_agents_use_the_curve_noise():
    h = _entropy(rise=0.0, noise=0.0)
    assert N.explain_negative(BETAS, h, np.abs(_heat_capacity(h, 0.0))) is None
    h2 = _entropy(rise=0.2, noise=0.001)[:2]
    why = N.explain_negative(BETAS, h2, _heat_capacity(h2, K * 0.001 ** 2))
    assert why["basis"] == "curve noise" and why["cause"] == N.ENTROPY_RISES
    # identical agents: no spread over agents, t undefined, the sign decides
    same = np.repeat(h2[:1], 3, axis=0)
    c = _heat_capacity(same, K * 0.001 ** 2)
    why = N.explain_negative(BETAS, same, c)
    assert why["t"] is None and why["cause"] == N.ENTROPY_RISES


def test_bad_input_is_named():
    h = _entropy(0.1, 0.0)
    with pytest.raises(ValueError, match="heat_capacity"):
        N.explain_negative(BETAS, h, h[:, :-1])
    with pytest.raises(ValueError, match="NaN"):
        N.explain_negative(BETAS, np.where(h > 0.5, np.nan, h), h)
    with pytest.raises(ValueError, match="betas"):
        N.explain_negative(BETAS[None], h, h)


def test_the_report_annotates_the_sweep_stages_from_their_files(tmp_path: Path):
    h = _entropy(rise=0.2, noise=0.002)
    res = BetaSweepResult(BETAS, [f"agent{i}" for i in range(AGENTS)], 3,
                          np.zeros((AGENTS, K)), {"hidden": 3 * h}, {"hidden": 3 * h},
                          {"hidden": np.ones((AGENTS, K), dtype=np.int64)}, {"hidden": 3})
    _save(sweep_path(tmp_path / "beta-sweeps" / "ours" / "mountain-car", 3), res,
          {"n_hidden": 3})
    summaries = {"sweeps-ours-mountain-car": {"3": {"C_hidden": {"min": -0.1},
                                                     "C_sensors": {"min": -0.1}}},
                 "sweeps-ours-acrobot": {"5": {"C_hidden": {"min": -0.2}}},  # no file
                 "zipf-ours-mountain-car": {"3": {"slope_mean": -1.0}}}
    assert explain_negative_heat_capacities(PRESETS["paper"], tmp_path, summaries) == 1
    why = summaries["sweeps-ours-mountain-car"]["3"]["C_hidden"]["negative"]
    assert why["cause"] == N.ENTROPY_RISES
    # the sensors were not recorded in that file; the missing file is left alone
    assert "negative" not in summaries["sweeps-ours-mountain-car"]["3"]["C_sensors"]
    assert "negative" not in summaries["sweeps-ours-acrobot"]["5"]["C_hidden"]
    peak = {"beta_peak": 1.5, "peak": 1.0, "interior": True, "min": why["min"],
            "beta_min": why["beta_min"], "negative": why}
    assert "the measured H/N rises there" in peak_text(peak)
    ripple = dict(why, cause=N.SPLINE_RIPPLE)
    assert "spline ripple" in peak_text(dict(peak, negative=ripple))
