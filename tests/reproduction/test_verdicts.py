"""Verdicts (torch_ising.reproduction.verdicts): each criterion on summaries that pass, half pass
and fail it, and testability by preset."""

from __future__ import annotations

from torch_ising.reproduction import verdicts as V
from torch_ising.reproduction.presets import PRESETS


def _peak(b, c, interior=True):
    return {"beta_peak": b, "peak": c, "interior": interior}


def test_peaks_reproduced_partly_not_and_edge_maxima_are_not_peaks():
    good = {"1": {"C": _peak(2.0, 0.3)}, "8": {"C": _peak(1.05, 0.5)},
            "16": {"C": _peak(0.95, 0.7)}}
    assert V.judge_peaks(good, "C") == V.REPRODUCED
    falling = {k: {"C": _peak(v["C"]["beta_peak"], 1 - v["C"]["peak"])} for k, v in good.items()}
    assert V.judge_peaks(falling, "C") == V.PARTLY  # near 1, but the peak does not grow
    assert V.judge_peaks(falling, "C", grow=False) == V.REPRODUCED
    far = {"8": {"C": _peak(3.0, 0.5)}, "16": {"C": _peak(10.0, 0.7, interior=False)}}
    assert V.judge_peaks(far, "C") == V.NOT_REPRODUCED
    # an edge maximum at beta = 1 of a grid ending there is still no peak
    edge = {"8": {"C": _peak(1.0, 0.5, interior=False)}, "16": {"C": _peak(1.0, 0.7)}}
    assert V.judge_peaks(edge, "C") == V.PARTLY
    assert V.judge_peaks({}, "C") == "-"


def test_other_criteria():
    assert V.judge_zipf({"4": {"slope_mean": -1.0}, "8": {"slope_mean": -0.9}}) == V.REPRODUCED
    assert V.judge_zipf({"4": {"slope_mean": -1.0}, "8": {"slope_mean": -0.6}}) == V.PARTLY
    assert V.judge_zipf({"4": {"slope_mean": -2.0}}) == V.NOT_REPRODUCED
    assert V.judge_behaviour({"1": {"goal_reached": True}}) == V.REPRODUCED
    assert V.judge_behaviour({"1": {"goal_reached": False}}) == V.NOT_REPRODUCED
    assert V.judge_lattice({"median": 0.505, "top1pct_mean": 0.72}) == V.REPRODUCED
    assert V.judge_lattice({"median": 0.45, "top1pct_mean": 0.72}) == V.NOT_REPRODUCED
    assert V.judge_signs({"fraction_positive": 1.0}) == V.NOT_REPRODUCED
    assert V.judge_signs({"fraction_positive": 0.6}) == V.REPRODUCED
    assert V.judge_ks({"ks_vs_reference": 0.05, "median": 0.3}, 0.5) == V.REPRODUCED
    assert V.judge_ks({"ks_vs_reference": 0.3, "median": 0.52}, 0.5) == V.PARTLY
    assert V.judge_ks({"ks_vs_reference": 0.3, "median": 0.6}, 0.5) == V.NOT_REPRODUCED
    assert V.judge_fit({"1": {"first": 0.5, "final": 0.1}}) == V.REPRODUCED
    assert V.judge_difficulty({"rate": 0.068, "stderr": 0.008, "paper": 0.061}) == V.REPRODUCED
    assert V.judge_difficulty({"rate": 0.2, "stderr": 0.01, "paper": 0.061}) \
        == V.NOT_REPRODUCED


def test_the_paper_preset_can_test_every_claim_and_smoke_almost_none():
    paper, smoke = PRESETS["paper"], PRESETS["smoke"]
    for claim in V.CRITERIA:
        assert V.testable(paper, claim, "ours"), claim
    assert not V.testable(smoke, "peaks", "ours") and not V.testable(smoke, "6", "authors")
    assert V.verdict(smoke, "peaks", V.REPRODUCED, V.PARTLY) == \
        f"ours: {V.UNTESTABLE}; authors': {V.UNTESTABLE}"
    assert V.verdict(paper, "7", V.REPRODUCED, "-") == "ours: reproduced"
