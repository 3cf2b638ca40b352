"""The beyond-the-paper plan: per-update costs, stage times and the budget fit."""

import json

import pytest

from torch_ising.reproduction.beyond import (
    PAPER_PROTOCOL,
    BeyondProtocol,
    PerUpdateCost,
    duration,
    fit_budget,
    format_plan,
    load_costs,
    stage_times,
)


def test_cost_interpolates_and_extrapolates_linearly():
    cost = PerUpdateCost({134: 30.0, 1030: 200.0})
    assert cost(134) == 30.0 and cost(1030) == 200.0
    assert cost(582) == pytest.approx(115.0)
    assert cost(1926) == pytest.approx(370.0)
    assert PerUpdateCost({100: 5.0})(10_000) == 5.0
    with pytest.raises(ValueError, match="points"):
        PerUpdateCost({})
    with pytest.raises(ValueError, match="ns > 0"):
        PerUpdateCost({10: -1.0})


def test_stage_times_count_updates_by_hand():
    p = BeyondProtocol(agents=10, trials=1000, sweeps_per_trial=5000, betas=131,
                       sweeps_per_beta=10_000, sizes=(1024,), bodies=("mountain-car",))
    flat = PerUpdateCost({1: 100.0})
    train, sweep = stage_times(p, flat, flat, cores=2)
    assert train.updates == 10 * 1000 * 5000 * 1030
    assert train.hours == pytest.approx(train.updates * 100e-9 / 2 / 3600)
    assert sweep.updates == 10 * 131 * 10_000 * 1030
    # one agent cannot use two cores
    one = stage_times(BeyondProtocol(agents=1, sizes=(1024,), bodies=("x",)), flat, flat, 2)
    assert one[0].hours == pytest.approx(1000 * 5000 * 1030 * 100e-9 / 3600)
    with pytest.raises(ValueError, match="cores"):
        stage_times(p, flat, flat, cores=0)


def test_fit_budget_fits_and_keeps_the_sweeps_per_trial():
    train, sweep = PerUpdateCost({134: 30.0, 1030: 200.0}), PerUpdateCost({134: 24.0, 1030: 86.0})
    fitted, why = fit_budget(train, sweep, budget_hours=3.0, cores=2)
    total = sum(t.hours for t in stage_times(fitted, train, sweep, 2))
    assert total <= 3.0
    assert fitted.sweeps_per_trial == PAPER_PROTOCOL.sweeps_per_trial
    assert fitted.trials % 10 == 0 and 10 <= fitted.trials < 1000
    assert fitted.sweeps_per_beta >= 10_000 and fitted.sizes == PAPER_PROTOCOL.sizes
    # the budget is used: one more round of 10 trials would not fit
    more = stage_times(fitted.__class__(**{**fitted.__dict__, "trials": fitted.trials + 10,
                                            "sweeps_per_beta": 10_000}), train, sweep, 2)
    assert sum(t.hours for t in more) > 3.0
    assert "resume" in why
    # a budget that is ample changes nothing
    roomy, _ = fit_budget(train, sweep, budget_hours=1e6, cores=2)
    assert roomy == PAPER_PROTOCOL


def test_fit_budget_drops_the_largest_sizes_first():
    cost = PerUpdateCost({1: 100.0})
    fitted, why = fit_budget(cost, cost, budget_hours=0.2, cores=2)
    assert fitted.sizes == PAPER_PROTOCOL.sizes[:len(fitted.sizes)]
    assert len(fitted.sizes) < len(PAPER_PROTOCOL.sizes)
    assert "dropped" in why
    with pytest.raises(ValueError, match="budget_hours"):
        fit_budget(cost, cost, budget_hours=0)


def test_load_costs_and_format(tmp_path):
    rows = [{"n_units": 134, "numba training": 30.0, "numba shared J repeated": 24.0,
             "numba-lanes shared J": 40.0},
            {"n_units": 1030, "numba training": 200.0, "numba shared J repeated": 90.0,
             "numba-lanes shared J": 80.0}]
    path = tmp_path / "costs.json"
    path.write_text(json.dumps(rows))
    train, sweep = load_costs(path)
    assert train(1030) == 200.0 and sweep(134) == 24.0 and sweep(1030) == 80.0
    text = format_plan(PAPER_PROTOCOL, train, sweep)
    assert "| total |" in text and text.count("| train |") == 12
    path.write_text("[]")
    with pytest.raises(ValueError, match="rows"):
        load_costs(path)


def test_duration_text():
    assert duration(0.5) == "30 min" and duration(3.25) == "3.2 h" and duration(25) == "1 d 1.0 h"


def test_protocol_checks():
    with pytest.raises(ValueError, match="trials"):
        BeyondProtocol(trials=0)
    with pytest.raises(ValueError, match="sizes"):
        BeyondProtocol(sizes=())
