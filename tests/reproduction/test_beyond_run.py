"""The beyond-the-paper run at toy size: run, resume, collect the arrays, rebuild the report
from them alone."""

import dataclasses
import json

import numpy as np
import pytest

import torch_ising.reproduction.beyond_run as beyond_run
from torch_ising.reproduction.beyond_report import build, collect
from torch_ising.reproduction.beyond_run import BeyondRun, learning_rate, run_beyond, run_spin_bath

TOY = BeyondRun(bodies=("mountain-car",), paper_sizes=(1, 2), new_sizes=(8,), agents=3,
                trials_paper=20, trials_new=20, sweeps_per_trial=100, sweeps=300,
                reset_every=150, log_betas=9, refined_betas=4)


def test_learning_rate_is_the_papers_up_to_128_then_scaled():
    assert learning_rate(64) == 0.01
    assert learning_rate(128) == 0.01
    assert learning_rate(256) == pytest.approx(0.01 * 134 / 262)
    assert learning_rate(1024) * 1030 == pytest.approx(0.01 * 134)


def test_bad_protocols_are_named():
    with pytest.raises(ValueError, match="agents"):
        BeyondRun(agents=0)
    with pytest.raises(ValueError, match="refine_factor"):
        BeyondRun(refine_factor=1.0)
    with pytest.raises(ValueError, match="log_betas"):
        BeyondRun(log_betas=3)


def test_run_resume_collect_and_rebuild(tmp_path, monkeypatch):
    monkeypatch.setattr(beyond_run, "_lr_check", lambda *a, **k: None)
    out = tmp_path / "run"
    run_beyond(TOY, out)
    run_spin_bath(TOY, out, (1, 2), trials_small=20)
    times = (out / "stage-times.jsonl").read_text()
    run_beyond(TOY, out)  # everything is on disk: nothing is redone
    run_spin_bath(TOY, out, (1, 2), trials_small=20)
    assert (out / "stage-times.jsonl").read_text() == times
    # a rerun with another protocol into the same folder is refused, not mixed in
    with pytest.raises(ValueError, match="other settings"):
        run_beyond(dataclasses.replace(TOY, sweeps=400), out)
    log = np.load(out / "sweeps" / "mountain-car" / "nh0001-log.npz")
    refined = np.load(out / "sweeps" / "mountain-car" / "nh0001-refined.npz")
    assert log["betas"].size == 9 and refined["betas"].size == 4
    assert refined["betas"].min() > 0.1 and refined["betas"].max() < 10

    arrays = tmp_path / "report" / "arrays"
    collect(out, arrays)
    report = build(arrays, tmp_path / "report")
    first = (tmp_path / "report" / "results.json").read_text()

    # the rebuild reads the arrays only: no sampler, no agent files, no run folder
    import torch_ising.sampler.core as core
    monkeypatch.setattr(core, "run", lambda *a, **k: pytest.fail("the rebuild sampled"))
    (out / "run.json").unlink()
    again = build(arrays, tmp_path / "again")
    assert (tmp_path / "again" / "results.json").read_text() == first
    assert again.read_text() == report.read_text()

    text = report.read_text()
    for heading in ("## Answer", "## Sensor units", "## Training convergence",
                    "## Hidden units", "## Spin bath", "## Finite-size fits"):
        assert heading in text
    res = json.loads(first)
    assert res["schema_version"] == 1
    assert set(res["peaks"]["mountain-car"]) == {"1", "2", "8"}
    for stem in ("sensor-heat-capacity", "finite-size", "training", "hidden-entropy",
                 "spin-bath"):
        assert (tmp_path / "report" / "figures" / f"{stem}.png").is_file()
        assert (tmp_path / "report" / "figures" / f"{stem}.pdf").is_file()
    # the spin bath's smallest agents carry their exact C(beta)
    spin = np.load(arrays / "spin-bath.npz")
    assert "nh1_exact_per_unit" in spin and "nh2_exact_per_unit" in spin
