"""``torch-ising reproduce --preset smoke``: runs end to end, writes the report, uses its cache."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import torch_ising
from torch_ising.cli import main
from torch_ising.reproduction.arrays import SCHEMA_VERSION


def _last_run(log_text: str) -> list[str]:
    lines = log_text.strip().splitlines()
    start = max(i for i, line in enumerate(lines) if " run start " in line)
    return [line.split(" ", 1)[1] for line in lines[start + 1:] if " stage " in line]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_smoke_preset_runs_and_reruns_from_cache(tmp_path, monkeypatch):
    out = tmp_path / "smoke"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    assert "| Fig. |" in report and "Methods" in report
    # every claim row has a verdict and its criterion; at smoke scale the trained-agent
    # claims cannot be judged
    rows = [r for r in report.splitlines() if r.startswith("| ") and "---" not in r
            and not r.startswith("| Fig. |") and not r.startswith("| Series |")]
    claim_rows = [r for r in rows if r.count("|") == 8]
    assert claim_rows and all("ours: " in r for r in claim_rows)
    assert "ours: not testable at this preset" in report
    results = json.loads((out / "results.json").read_text())
    assert "finite_size_scaling" in results
    assert results["preset"]["name"] == "smoke"
    assert 0.0 <= results["stages"]["task-difficulty"]["acrobot"]["rate"] <= 1.0
    for stem in ("fig4_hidden_entropy", "fig5_sensor_entropy", "fig6_zipf", "fig7_behaviour",
                 "fig8_height_susceptibility"):
        for ext in ("png", "pdf"):
            f = out / "figures" / f"{stem}.{ext}"
            assert f.is_file() and f.stat().st_size > 1000, f
        assert f"](figures/{stem}.png)" in report  # inline, relative link
    # Figs. 1, 2A, 2B, S2: always drawn (2A/2B/S2 always have our isolated networks)
    for stem in ("fig1_correlations", "fig2a_heat_capacity", "fig2b_couplings",
                 "figS2_correlations"):
        for ext in ("png", "pdf"):
            f = out / "figures" / f"{stem}.{ext}"
            assert f.is_file() and f.stat().st_size > 1000, f
    # every file in figures/ is linked from the report, and every link points at a file
    linked = set(re.findall(r"\]\((figures/[^)]+)\)", report))
    on_disk = {f"figures/{f.name}" for f in (out / "figures").iterdir()}
    assert linked == on_disk, (sorted(linked - on_disk), sorted(on_disk - linked))
    # each figure once, with a pointer to its rows of the claims table (not repeated)
    for fig_id, stem in (("1", "fig1_correlations"), ("2A", "fig2a_heat_capacity"),
                         ("2B", "fig2b_couplings"), ("S2", "figS2_correlations")):
        section = report.split(f"](figures/{stem}.png)")[0].rsplit("### ", 1)[-1]
        assert f"Its claims: the rows of Fig. {fig_id} in the table above." in section
    assert report.count("| Fig. | Claim | Paper |") == 1
    # short cells; the explanations are numbered notes under the table
    assert max(len(cell) for r in claim_rows for cell in r.split("|")) < 200
    assert "Notes on the table:" in report and "\n1. Criterion: " in report
    # the numbers the new figures show are in results.json
    st = results["stages"]
    assert st["fig-lattice"]["ours"]["count"] == 79800
    assert 0.4 < st["fig-lattice"]["ours"]["median"] < 0.6
    assert st["fig-isolated"]["couplings"]["ours"]["n"] == 8
    signs = st["fig-isolated"]["couplings"]["ours"]["fraction_positive_all"]
    assert signs["networks"] == 2 and signs["min"] <= signs["mean"] <= signs["max"]
    assert "all 2 networks of N=8: " in report
    assert {row["n"] for row in st["fig-isolated"]["heat_capacity_peaks"]["ours"]} == {4, 8}
    s2 = st["fig-correlations"]["correlations"]
    for env in ("mountain-car", "acrobot"):
        # 2 agents x learnable pairs i < j of N_h = 2: sensor-hidden 8, hidden-hidden 1,
        # hidden-motor 4 -> 13 per agent
        assert s2[env]["ours"]["count"] == 2 * 13
        assert 0.0 <= s2[env]["ours"]["ks_vs_reference"] <= 1.0
    assert s2["isolated"]["ours"]["count"] == 2 * 8 * 7 // 2
    beh = st["behaviour-ours-mountain-car"]
    assert beh["agents"] == 2 and set(beh["agents_reaching_goal"]) == {"0.75", "1", "1.2"}
    assert all(0 <= k <= 2 for k in beh["agents_reaching_goal"].values())
    assert int(beh["1"]["goal_reached"]) <= beh["agents_reaching_goal"]["1"]
    assert "agents reaching the top in that run: beta=0.75 " in report
    # the goal rate: 20 runs per agent (multiples of 1/20), its mean over the 2 agents
    rate = beh["goal_rate"]
    assert rate["runs"] == 20
    for bt in ("0.75", "1", "1.2"):
        per_agent = np.asarray(rate[bt]["per_agent"])
        assert per_agent.shape == (2,) and np.allclose(per_agent * 20, np.round(per_agent * 20))
        assert rate[bt]["mean"] == pytest.approx(per_agent.mean())
        assert rate[bt]["ci"] is None  # 2 agents: too few to resample
    assert "goal rate: fraction of 20 runs per agent reaching the top" in report
    assert "| goal rate beta=0.75 " in report
    # Zipf: how much of the state space the run saw (N = N_h + 4 sensors + 2 motors)
    assert re.search(r"N_h=\d+: \d+ of 2\^\d+ states seen", report)
    # beta* read from the splines, between the grid points (11 betas at smoke)
    grid = np.geomspace(0.1, 10, 11)
    peaks = [row[k]["beta_peak"] for name, rows in st.items() if name.startswith("sweeps-")
             for row in rows.values() for k in ("C_sensors", "chi_y") if k in row]
    assert peaks and any(np.min(np.abs(grid - b)) > 1e-6 for b in peaks)
    # provenance: version, commit (or None), seed; no absolute path of this machine
    prov = results["provenance"]
    assert prov["version"] == torch_ising.__version__ and prov["seed"] == 0
    assert prov["git_commit"] is None or re.fullmatch(r"[0-9a-f]{40}(-dirty)?",
                                                      prov["git_commit"])
    assert results["schema_version"] == SCHEMA_VERSION
    assert str(tmp_path) not in (out / "results.json").read_text()
    assert str(tmp_path) not in report
    # the compact arrays the figures and tables need, a few MB at most
    kept = sorted(f.name for f in (out / "arrays").iterdir())
    assert kept == ["fig-correlations.npz", "fig-isolated.npz", "fig-lattice.npz",
                    "figures.npz", "report-inputs.json"]
    assert sum(f.stat().st_size for f in (out / "arrays").iterdir()) < 5 * 2 ** 20
    # the verdicts at a glance, first, one row per judged claim, also in results.json
    glance = report.split("## Verdicts at a glance")[1].split("## ")[0]
    assert report.index("## Verdicts at a glance") < report.index("## Protocol of this run")
    verdicts = results["verdicts"]
    assert len(verdicts) == len(set(claim_rows))  # the rows above figures repeat them
    assert all(f"| {v['figure']} | {v['claim']} | {v['verdict']} |" in glance
               for v in verdicts)
    compute = report.split("## Compute")[1].split("## ")[0]
    assert "cores" in compute and "| lattice |" in compute and "| **total** |" in compute
    assert results["machine"]["cores"] >= 1
    first = _last_run((out / "stage-log.txt").read_text())
    assert first and all(" ran " in line for line in first)

    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    second = _last_run((out / "stage-log.txt").read_text())
    assert len(second) == len(first)
    assert all(line.endswith("cached") for line in second), second
    assert (out / "report.md").read_text() == report

    _rebuilds_the_same_report_without_sampling(out, tmp_path, monkeypatch)


def _without_timing(results: dict) -> dict:
    return {k: v for k, v in results.items() if k != "this_run_seconds"}


def _rebuilds_the_same_report_without_sampling(out, tmp_path, monkeypatch) -> None:
    """`torch-ising report` from the run folder and from a copy of its arrays/ alone: the
    same report.md and results.json (apart from the rebuild's own time) and the same
    figures, with the sampler and every stage function made to fail."""
    import shutil

    from torch_ising.reproduction import figure_stages, pipeline, stages
    from torch_ising.sampler import core

    def no_sampling(*args, **kwargs):
        raise AssertionError("the rebuild sampled or ran a stage")

    monkeypatch.setattr(core, "run", no_sampling)
    monkeypatch.setattr(figure_stages, "run", no_sampling)
    for module in (pipeline, stages, figure_stages):
        for name in dir(module):
            if name.startswith("stage_") and callable(getattr(module, name)):
                monkeypatch.setattr(module, name, no_sampling)
    shutil.copytree(out / "arrays", tmp_path / "elsewhere" / "arrays")
    (out / "agents").rename(tmp_path / "agents-moved")  # the rebuild needs none of it
    run_results = json.loads((out / "results.json").read_text())
    for src, dest in ((out, tmp_path / "rebuilt"),
                      (tmp_path / "elsewhere" / "arrays", tmp_path / "rebuilt-2")):
        assert main(["report", str(src), "--out", str(dest), "--quiet"]) == 0
        assert (dest / "report.md").read_text() == (out / "report.md").read_text()
        again = json.loads((dest / "results.json").read_text())
        assert _without_timing(again) == _without_timing(run_results)
        drawn = sorted(f.name for f in (dest / "figures").iterdir())
        assert drawn == sorted(f.name for f in (out / "figures").iterdir())
        for f in (dest / "figures").glob("*.png"):
            assert f.read_bytes() == (out / "figures" / f.name).read_bytes(), f.name


def test_report_refuses_what_is_not_a_run_with_exit_status_2(tmp_path, capsys):
    """`torch-ising report`: a missing folder, a file, a folder without arrays, arrays of
    another schema and a run folder as --out are one-line errors naming the problem."""
    from torch_ising.reproduction.arrays import REPORT_INPUTS
    f = tmp_path / "file"
    f.write_text("x")
    empty = tmp_path / "empty"
    empty.mkdir()
    old = tmp_path / "old" / "arrays"
    old.mkdir(parents=True)
    (old / REPORT_INPUTS).write_text(json.dumps({"schema_version": 1}))
    run = tmp_path / "run"
    (run / "stages").mkdir(parents=True)
    cases = [(tmp_path / "missing", tmp_path / "o", "no such folder"),
             (f, tmp_path / "o", "not a folder"),
             (empty, tmp_path / "o", f"no {REPORT_INPUTS}"),
             (tmp_path / "old", tmp_path / "o", "schema 1"),
             (tmp_path / "old", run, "run folder")]
    for src, dest, what in cases:
        capsys.readouterr()
        assert main(["report", str(src), "--out", str(dest)]) == 2, what
        err = capsys.readouterr().err
        assert what in err and len(err.strip().splitlines()) == 1, err


def test_bad_arguments(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--preset", "smoke", "--out", str(f), "--quiet"]) == 2
    assert main(["reproduce", "--preset", "smoke", "--out", str(tmp_path / "o"),
                 "--reference-data", str(tmp_path / "missing"), "--quiet"]) == 2
    with pytest.raises(SystemExit):
        main(["reproduce", "--preset", "huge", "--out", str(tmp_path)])


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_figure_stages_use_the_authors_data_when_present(tmp_path):
    """With the authors' folder: their runs in Fig. 1, their N = 64 network in Fig. 2B and S2."""
    from pathlib import Path

    from torch_ising.reproduction import PRESETS
    from torch_ising.reproduction.figure_stages import stage_fig_isolated, stage_fig_lattice

    ref = Path(__file__).resolve().parents[3] / "shared" / "reference-data"
    if not (ref / "lattice-correlations").is_dir() or not (ref / "isolated-networks").is_dir():
        pytest.skip("the authors' reference data are absent")
    s = stage_fig_lattice(PRESETS["smoke"], tmp_path, ref)
    assert (tmp_path / "figures" / "fig1_correlations.png").stat().st_size > 1000
    # SPEC 2: the authors' two runs differ, two-sample KS about 0.14 (0.10-0.18 allowed:
    # this is a fixed number of their data, the band only guards against a wrong pairing)
    assert 0.10 < s["ks_run_a_vs_run_b"] < 0.18
    assert abs(s["run-a"]["median"] - 0.503) < 0.002 and abs(s["run-b"]["median"] - 0.499) < 0.002
    s = stage_fig_isolated(PRESETS["smoke"], tmp_path, ref)
    assert s["couplings"]["authors"]["n"] == 64 and "ours" not in s["couplings"]
    assert "fig2b_couplings" in s["figures"] and "fig2a_heat_capacity" not in s["figures"]


# ----- the stage cache checks its outputs and settings (issue 15) ----------------------------
def _stage_lines(out) -> list[str]:
    return _last_run((out / "stage-log.txt").read_text())


def _ran(out) -> set[str]:
    return {line.split()[1] for line in _stage_lines(out) if line.split()[2] == "ran"}


def test_stage_cache_reruns_on_changed_settings_outputs_or_upstream(tmp_path):
    from torch_ising.reproduction import PRESETS
    from torch_ising.runs.stage_cache import Stages

    out = tmp_path / "r"
    calls: list[str] = []

    def writer(name, text):
        def fn():
            calls.append(name)
            (out / name).mkdir(parents=True, exist_ok=True)
            (out / name / "result.txt").write_text(text)
            return {"text": text}
        return fn

    def run_all(backend="a", text="x"):
        st = Stages(out, PRESETS["smoke"], quiet=True)
        st.run("first", writer("first", text), {"backend": backend}, outputs=("first",))
        st.run("second", writer("second", "y"), outputs=("second",), after=("first",))
        return st

    run_all()
    assert calls == ["first", "second"]
    run_all()
    assert calls == ["first", "second"]                       # all cached
    (out / "first" / "stray.txt").write_text("made under backend a")
    run_all(backend="b")                                      # a setting changed:
    assert calls[2:] == ["first"]                             # first reruns, cleared first;
    assert not (out / "first" / "stray.txt").exists()         # second's input is unchanged
    (out / "second" / "result.txt").write_text("edited")
    run_all(backend="b")
    assert calls[3:] == ["second"] and (out / "second" / "result.txt").read_text() == "y"
    (out / "second" / "result.txt").unlink()
    run_all(backend="b")
    assert calls[4:] == ["second"]
    run_all(backend="b", text="z")                            # same keys: all cached
    assert calls[4:] == ["second"] and (out / "first" / "result.txt").read_text() == "x"
    # an interrupted stage under the same key reruns without clearing (its own resume);
    # its new output reruns what reads it
    (out / "stages" / "first.json").write_text(
        (out / "stages" / "first.json").read_text().replace('"summary": {"text": "x"}',
                                                            '"summary": null'))
    (out / "first" / "partial.txt").write_text("kept for resuming")
    run_all(backend="b", text="z")
    assert calls[5:] == ["first", "second"]
    assert (out / "first" / "partial.txt").exists()


def test_an_interrupted_stage_counts_its_time_to_the_last_heartbeat(tmp_path):
    """A stage killed mid-run leaves its running record; the run that finishes it adds the
    killed run's start-to-last-heartbeat time, so the report's wall time covers both."""
    import json
    import os
    import time

    from torch_ising.reproduction import PRESETS
    from torch_ising.reproduction.pipeline import compute_lines, machine
    from torch_ising.runs.stage_cache import Stages

    out = tmp_path / "r"
    st = Stages(out, PRESETS["smoke"], quiet=True)
    st.run("first", lambda: {"n": 1}, {"backend": "a"})
    record = out / "stages" / "first.json"
    key = json.loads(record.read_text())["settings"]
    # what a run killed 300 s after it started, 40 s after an earlier killed one, leaves
    started = time.time() - 1000
    record.write_text(json.dumps({"settings": key, "summary": None, "status": "running",
                                  "started_at": started, "earlier_seconds": 40.0}))
    os.utime(record, (started + 300, started + 300))
    st = Stages(out, PRESETS["smoke"], quiet=True)
    st.run("first", lambda: time.sleep(0.05) or {"n": 1}, {"backend": "a"})
    done = json.loads(record.read_text())
    assert 340.05 <= done["seconds"] < 341 and 0.05 <= done["this_run_seconds"] < 1
    assert st.seconds("first") == done["seconds"]
    # under another key the killed run's time is not counted
    record.write_text(json.dumps({"settings": key, "summary": None, "status": "running",
                                  "started_at": started, "earlier_seconds": 40.0}))
    st.run("first", lambda: {"n": 1}, {"backend": "b"})
    assert json.loads(record.read_text())["seconds"] < 1
    host = machine()
    assert host["cores"] >= 1 and host["torch"]
    lines = compute_lines({"first": 340.4, "second": 7300.0}, host)
    assert "| first | 5.7 min |" in lines and "| second | 2.03 h |" in lines
    assert lines[-1] == "| **total** | **2.12 h** |" and "cores" in lines[0]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_deleted_or_changed_outputs_are_regenerated(tmp_path):
    out = tmp_path / "smoke"
    args = ["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]
    assert main(args) == 0
    agent = out / "agents" / "mountain-car" / "nh02-agent1.npz"
    network = out / "isolated" / "networks" / "n04-net0.npz"
    originals = {agent: agent.read_bytes(), network: network.read_bytes()}
    cases = [  # (file, deleted or corrupted, the stage that must rerun)
        ("figures/fig6_zipf.png", "delete", "figures"),
        ("figures/fig1_correlations.pdf", "delete", "fig-lattice"),
        ("figures/fig2b_couplings.png", "corrupt", "fig-isolated"),
        ("figures/figS2_correlations.png", "delete", "fig-correlations"),
        ("agents/mountain-car/nh02-agent1.npz", "delete", "train-mountain-car"),
        ("agents/acrobot/nh01-agent0.npz", "corrupt", "train-acrobot"),
        ("beta-sweeps/ours/acrobot/nh01.npz", "delete", "sweeps-ours-acrobot"),
        ("zipf/ours/mountain-car-nh02.npz", "corrupt", "zipf-ours-mountain-car"),
        ("behaviour/ours/acrobot.npz", "delete", "behaviour-ours-acrobot"),
        ("isolated/networks/n04-net0.npz", "delete", "isolated"),
        ("isolated/heat-capacity-ours.npz", "corrupt", "isolated"),
    ]
    for rel, how, stage in cases:
        path = out / rel
        assert path.is_file(), rel
        if how == "delete":
            path.unlink()
        else:
            path.write_bytes(b"not what the stage wrote")
        assert main(args) == 0
        assert stage in _ran(out), (rel, _stage_lines(out))
        assert path.is_file() and path.read_bytes() != b"not what the stage wrote", rel
        assert (out / "report.md").is_file()
    # the same seed regenerates the same results, so nothing downstream of them reran
    for path, data in originals.items():
        assert path.read_bytes() == data, path
    assert main(args) == 0
    assert not _ran(out)                                      # and now everything holds


def test_a_reference_folder_without_the_authors_agents_skips_their_stages_at_once(
        tmp_path, monkeypatch):
    """An empty (or wrong) reference-data folder used to start the authors' agent stages,
    which failed at the first of them after the stages before it had run; now the run
    leaves them out at the start, with a warning naming the folder and the bodies."""
    import dataclasses

    from torch_ising.reproduction import PRESETS, pipeline

    seen = []
    monkeypatch.setattr(pipeline, "_walk", lambda run: seen.append(run.whos) or {})
    preset = dataclasses.replace(PRESETS["smoke"], authors_agents=True)
    empty = tmp_path / "no-data"
    empty.mkdir()
    with pytest.warns(UserWarning, match=r"no authors' agents for \['mountain-car', 'acrobot'\]"):
        pipeline.reproduce(preset, tmp_path / "a", reference_data=empty, quiet=True)
    assert seen[-1] == ("ours",)
    for env in ("mountain-car", "acrobot"):
        (empty / env).mkdir()
        (empty / env / "nh01-agent0.npz").write_bytes(b"")
    pipeline.reproduce(preset, tmp_path / "b", reference_data=empty, quiet=True)
    assert seen[-1] == ("ours", "authors")


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_other_reference_data_reruns_the_stages_that_read_it(tmp_path):
    out = tmp_path / "smoke"
    empty = tmp_path / "no-data"
    empty.mkdir()
    args = ["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]
    assert main(args + ["--reference-data", str(empty)]) == 0
    (empty / "isolated-networks").mkdir()  # the folder gains one (made-up) network of N = 4
    J = np.triu(np.full((4, 4), 0.3), k=1)
    np.savez(empty / "isolated-networks" / "n04-net0.npz", h=np.zeros(4), J=J)
    assert main(args + ["--reference-data", str(empty)]) == 0
    assert {"isolated", "fig-lattice", "fig-isolated", "fig-correlations"} <= _ran(out)
    assert not {"train-mountain-car", "sweeps-ours-acrobot", "figures"} & _ran(out)


def test_two_reproduce_runs_on_one_folder_the_second_stops_at_once(tmp_path, start_command,
                                                                   capsys):
    out = tmp_path / "r"
    first = start_command(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"], out)
    assert main(["reproduce", "--preset", "quick", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "in use by another run" in err and f"pid {first.pid}" in err, err
    first.kill()
    first.wait(timeout=60)


def test_a_failing_stage_is_one_line_with_what_to_do(tmp_path, monkeypatch, capsys):
    from torch_ising.experiments.heat_capacity import write_heat_capacity
    from torch_ising.reproduction import pipeline

    def lattice_fails(p, out, quiet, argv=None):  # as a stage's library call would
        write_heat_capacity([tmp_path / "missing.npz"], tmp_path / "hc.npz", progress=False)
    monkeypatch.setattr(pipeline, "stage_lattice", lattice_fails)
    assert main(["reproduce", "--preset", "smoke", "--out", str(tmp_path / "r"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "missing.npz" in err and "stage lattice failed" in err
    assert "rerun this reproduce command" in err and "Traceback" not in err


# ----- reproduce is a list of stages over the library (issue 14) -----------------------------
@pytest.mark.filterwarnings("ignore::UserWarning")
def test_reproduce_calls_the_library_not_the_command_line(tmp_path, monkeypatch):
    from torch_ising import cli
    from torch_ising.reproduction import reproduce

    def no_command_line(*args, **kwargs):
        raise AssertionError("reproduce went through the command line")

    monkeypatch.setattr(cli, "main", no_command_line)
    monkeypatch.setattr(cli, "build_parser", no_command_line)
    out = tmp_path / "smoke"
    results = reproduce("smoke", out, quiet=True)
    assert (out / "report.md").is_file() and (out / "results.json").is_file()
    assert tuple(results["preset"]["envs"]) == ("mountain-car", "acrobot")
    assert set(results["stages"]) >= {"lattice", "isolated", "train-acrobot", "fig-correlations"}
    assert {f.name for f in (out / "isolated" / "networks").glob("*.npz")} == {
        f"n{n:02d}-net{k}.npz" for n in (4, 8) for k in range(2)}
    ran = _ran(out)
    assert ran == {stage.name for stage in _smoke_stages()}, ran


def _smoke_stages():
    from torch_ising.reproduction import PRESETS, stage_list

    return stage_list(PRESETS["smoke"], ("ours",))


def test_the_stage_list_is_declared_in_running_order():
    from torch_ising.reproduction import PRESETS, stage_list

    for whos in (("ours",), ("ours", "authors")):
        stages = stage_list(PRESETS["quick"], whos)
        names = [s.name for s in stages]
        assert len(set(names)) == len(names)
        for i, stage in enumerate(stages):
            assert set(stage.after) <= set(names[:i]), stage.name  # reads only earlier stages
            assert stage.name == "task-difficulty" or stage.outputs, stage.name
        assert {f"sweeps-{who}-{env}" for who in whos for env in PRESETS["quick"].envs} \
            <= set(names)


def test_presets_are_built_with_keywords_and_name_their_environments():
    from dataclasses import replace

    from torch_ising.reproduction import PRESETS, Preset, stage_list

    with pytest.raises(TypeError):
        Preset("smoke", None, (4, 8))  # positional arguments are refused
    assert PRESETS["paper"].envs == ("mountain-car", "acrobot")
    one = replace(PRESETS["smoke"], envs=("acrobot",))
    names = [s.name for s in stage_list(one, ("ours",))]
    assert "train-acrobot" in names and not any("mountain-car" in n for n in names)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_preset_with_its_own_lattice_feeds_that_p_of_c_to_learning(tmp_path):
    """The paper preset's path (its own P(c) from the lattice stage, read by learning and
    training), on a 4 x 4 lattice; a Preset object may be given instead of a name."""
    from dataclasses import replace

    from torch_ising._utils.io import load_npz, settings_of
    from torch_ising.reproduction import PRESETS, reproduce

    p = replace(PRESETS["smoke"], name="smoke-lattice", envs=("acrobot",),
                lattice={"size": 4, "sweeps": 300, "warmup": 50})
    out, empty = tmp_path / "r", tmp_path / "no-data"
    empty.mkdir()                                             # without the authors' data
    results = reproduce(p, out, reference_data=empty, quiet=True)
    pc = out / "lattice" / "correlations.npz"
    assert results["stages"]["lattice"]["source"] == "lattice/correlations.npz"
    assert results["stages"]["lattice"]["count"] == 16 * 15 // 2
    assert settings_of(load_npz(pc))["size"] == 4
    net = settings_of(load_npz(out / "isolated" / "networks" / "n04-net0.npz"))
    assert net["reference"] == str(pc) and net["reference_count"] == 120
    assert "mountain-car" not in json.dumps(results["stages"])
    # the agents were trained from that P(c): their manifest records the file as the input
    manifest = json.loads((out / "agents" / "acrobot" / ".torch-ising-manifest.json").read_text())
    assert {r["inputs"]["--reference"]["path"] for r in manifest["files"].values()} == {str(pc)}
