"""Finite-size scaling fits (torch_ising.analysis.finite_size) on curves with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from torch_ising.analysis.finite_size import (
    fit_beta_inf,
    fit_growth,
    growth_text,
    scaling_lines,
    scaling_rows,
)


def test_beta_inf_is_recovered_from_exact_power_law_points():
    n = np.array([4, 8, 16, 32, 64], float)
    beta = 1.07 + 0.9 * n ** (-1 / 1.3)
    fit = fit_beta_inf(n, beta)
    assert fit["beta_inf"] == pytest.approx(1.07, abs=1e-4)
    assert fit["nu"] == pytest.approx(1.3, rel=1e-3)
    lo, hi = fit["beta_inf_ci"]
    assert lo <= 1.07 <= hi and fit["dof"] == 2
    assert fit_beta_inf(n[:3], beta[:3]) is None  # three points, three parameters


def test_growth_tells_log_from_power():
    n = np.array([4, 8, 16, 32, 64], float)
    log_like = fit_growth(n, 0.3 + 0.2 * np.log(n))
    power_like = fit_growth(n, 0.05 * n ** 0.9)
    assert log_like["better"] == "log" and power_like["better"] == "power"
    assert log_like["rss_ratio"] > 10 and power_like["rss_ratio"] > 10
    assert power_like["power"]["d"] == pytest.approx(0.9, abs=1e-9)
    assert growth_text(fit_growth(n, 1.0 - 0.1 * np.log(n))) == "falls with N"
    assert fit_growth(n, np.array([1, 2, -1, 3, 4.0])) is None  # a power law needs C > 0


def test_rows_drop_edge_peaks_and_judge_consistency_with_one():
    def peak(b, c, interior=True):
        return {"beta_peak": b, "peak": c, "interior": interior,
                "beta_peak_ci": [b * 0.95, b * 1.05], "peak_ci": [c * 0.9, c * 1.1]}
    n = [4, 8, 16, 32, 64]
    iso = {str(k): peak(1.0 + 0.8 * k ** -1.0, 0.2 * np.log(k)) for k in n}
    iso["2"] = peak(10.0, 0.1, interior=False)
    rows = scaling_rows({"isolated": {"ours": iso}}, ())
    (row,) = rows
    assert row["sizes"] == n and row["excluded_no_interior_peak"] == [2]
    assert row["beta_inf_consistent_with_1"] is True
    assert row["growth"]["better"] == "log"
    text = "\n".join(scaling_lines(rows))
    assert "isolated (ours)" in text and "no interior peak: [2]" in text and "| yes |" in text
    # every size's beta* and C* with its interval: N = 4 gives beta* 1.2 [1.14, 1.26]
    assert "1.2 [1.14, 1.26]; " in text and "0.277 [0.25, 0.305]; " in text


def test_a_fit_at_its_bound_or_with_a_huge_interval_is_undetermined():
    """beta* that rise with N and fall back (the acrobot sensor series of a short run: 1.26
    ... 8.71 then 1.26) give beta_inf = 3.7 [-1.0, 8.3] (with the intervals' weights, 0 at
    its bound, +-200): "undetermined", not a "yes" by an interval that contains everything."""
    n = np.array([1, 2, 4, 8, 16, 32, 64], float)
    beta = np.array([1.26, 1.32, 2.0, 4.57, 8.71, 1.32, 1.26])
    fit = fit_beta_inf(n, beta)
    assert not fit["determined"] and "interval wider than 1" in fit["undetermined_because"]
    good = fit_beta_inf(n[2:], 1.07 + 0.9 * n[2:] ** (-1 / 1.3))
    assert good["determined"] and good["undetermined_because"] is None
    rows = scaling_rows({"isolated": {"ours": {
        str(int(k)): {"beta_peak": b, "peak": 0.1 * (i + 1), "interior": True,
                      "beta_peak_ci": [b * 0.9, b * 1.1]}
        for i, (k, b) in enumerate(zip(n, beta))}}}, ())
    assert rows[0]["beta_inf_consistent_with_1"] is None
    assert "| undetermined (" in "\n".join(scaling_lines(rows))


def test_the_figure_has_one_column_per_kind_of_series(tmp_path):
    from torch_ising.analysis.finite_size import _panel, draw_scaling, scaling_figure

    assert _panel("isolated (ours)") == "isolated networks"
    assert _panel("acrobot hidden C (authors)") == "hidden-unit C (agents)"
    assert _panel("mountain-car sensors C (ours)") == "sensor C (agents)"
    n = [4, 8, 16, 32, 64]
    peaks = {str(k): {"beta_peak": 1.0 + 0.8 / k, "peak": 0.2 * np.log(k), "interior": True,
                      "beta_peak_ci": [1.0, 1.2], "peak_ci": None} for k in n}
    rows = scaling_rows({"isolated": {"ours": peaks}}, ())
    fig = scaling_figure(rows)
    beta_ax, peak_ax = fig.axes
    assert [t.get_text() for t in beta_ax.get_xticklabels()] == ["4", "8", "16", "32", "64"]
    fits = [t.get_text() for t in beta_ax.texts if "beta_" in t.get_text()]
    assert fits and "\\nu$ = " in fits[0] and "A" in [t.get_text() for t in beta_ax.texts]
    png, pdf = draw_scaling(rows, tmp_path)
    assert (tmp_path / png).stat().st_size > 10_000 and pdf.endswith(".pdf")
    assert (tmp_path / pdf).read_bytes().startswith(b"%PDF")


def test_agents_series_are_also_fitted_in_the_whole_networks_size():
    """beta* that follow 1.07 + 2 N^(-1/1.3) in N = N_h + 6 (4 sensors, 2 motors) give back
    beta_inf = 1.07 in all units; the isolated networks have no such second fit."""
    nh = np.array([2, 4, 8, 16, 32, 64], float)
    beta = 1.07 + 2.0 * (nh + 6) ** (-1 / 1.3)
    series = {str(int(n)): {"beta_peak": b, "peak": 0.1 * np.log(n + 1), "interior": True}
              for n, b in zip(nh, beta)}
    s = {"sweeps-ours-acrobot": {k: {"C_sensors": v} for k, v in series.items()},
         "isolated": {"ours": series}}
    rows = {r["series"]: r for r in scaling_rows(s, ("acrobot",))}
    agents, iso = rows["acrobot sensors C (ours)"], rows["isolated (ours)"]
    assert agents["io_units"] == 6
    whole = agents["beta_inf_all_units"]
    assert whole["beta_inf"] == pytest.approx(1.07, abs=1e-3)
    assert whole["nu"] == pytest.approx(1.3, rel=1e-2) and whole["consistent_with_1"] is False
    # in N_h the same points are a different curve: beta_inf moves
    assert abs(agents["beta_inf"]["beta_inf"] - 1.07) > 1e-3
    assert "beta_inf_all_units" not in iso
    text = "\n".join(scaling_lines(list(rows.values())))
    assert "N = N_h + 6: 1.07 [" in text
