"""``reproduce`` with its stages as shards: the same files and results.json in this process,
on 2 local Dask workers, with a worker killed mid-run, and after a client killed mid-run and
rerun; an unreachable scheduler stops at once and writes nothing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from torch_ising.cli import main

REPO = Path(__file__).resolve().parents[2]
# What measures time, not results: left out of the comparison.
TIMING = {"sweeps_per_s", "wall_time_s", "stage_seconds", "total_stage_seconds",
          "this_run_seconds", "seconds", "wall_s"}
# The stage cache's bookkeeping and the log name times; figures are drawn from the files.
SKIPPED = ("stages", "figures", "stage-log.txt")


def _strip(x, out: Path):
    if isinstance(x, dict):
        return {k: _strip(v, out) for k, v in x.items() if k not in TIMING}
    if isinstance(x, list):
        return [_strip(v, out) for v in x]
    if isinstance(x, str):
        return x.replace(str(out), "OUT")
    return x


def _files(out: Path) -> list[Path]:
    # training checkpoints are resume state kept where a shard ran in this process (workers
    # keep none), not results
    return sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file()
                  and not any(part.startswith(".") for part in p.relative_to(out).parts)
                  and p.relative_to(out).parts[0] not in SKIPPED
                  and "checkpoints" not in p.relative_to(out).parts)


def _untimed(report: str) -> list[str]:
    """A report's lines without its timings: the Compute section and the total-compute note."""
    head, _, rest = report.partition("## Compute")
    tail = rest.partition("\n## ")[2]
    return [ln for ln in (head + tail).splitlines() if "total compute" not in ln]


def assert_same_outputs(a: Path, b: Path) -> None:
    """Every output file of two reproduce folders holds the same numbers (timings aside)."""
    files = _files(a)
    assert files == _files(b)
    assert any(f.parts[0] == "beta-sweeps" for f in files)
    for rel in files:
        x, y = a / rel, b / rel
        if rel.suffix == ".npz":
            if x.read_bytes() == y.read_bytes():
                continue
            dx, dy = np.load(x), np.load(y)
            assert sorted(dx.files) == sorted(dy.files), rel
            for k in dx.files:
                if k == "settings_json":
                    assert _strip(json.loads(str(dx[k])), a) == \
                        _strip(json.loads(str(dy[k])), b), rel
                elif k not in TIMING:
                    np.testing.assert_array_equal(dx[k], dy[k], err_msg=f"{rel}: {k}")
        elif rel.suffix == ".json":
            assert _strip(json.loads(x.read_text()), a) == _strip(json.loads(y.read_text()), b), rel
        elif rel.name == "report.md":
            assert _untimed(x.read_text()) == _untimed(y.read_text())
        else:
            assert x.read_bytes() == y.read_bytes(), rel


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("in-process") / "smoke"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    return out


def _command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "torch_ising", "reproduce", "--preset", "smoke", "--out",
            str(out), "--quiet", *extra]


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_client_killed_mid_run_continues_from_its_cached_shards(tmp_path, in_process):
    out = tmp_path / "smoke"
    proc = subprocess.Popen(_command(out), cwd=REPO, env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    seen: list[Path] = []
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        seen = list((out / "shards").rglob("*.npz")) if (out / "shards").is_dir() else []
        if seen:
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.01)
    proc.wait(timeout=60)
    assert seen, "the run finished before any shard was cached"
    left = list((out / "shards").rglob("*.npz"))
    assert not (out / "results.json").exists()
    rerun = subprocess.run([a for a in _command(out) if a != "--quiet"], cwd=REPO, env=_env(),
                           capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    if left:  # the shards it had finished were read, not rerun
        assert "shards cached" in rerun.stdout, rerun.stdout[-3000:]
    assert_same_outputs(in_process, out)


distributed = pytest.importorskip("distributed")


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_two_local_workers_write_the_same_files(tmp_path, in_process):
    out = tmp_path / "smoke"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet",
                 "--workers", "2"]) == 0
    assert_same_outputs(in_process, out)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_worker_killed_during_the_run_changes_nothing(tmp_path, in_process):
    import logging

    from tests.runs.test_shards import kill_first_busy_worker
    from torch_ising.reproduction import reproduce
    from torch_ising.runs.shards import make_executor

    out = tmp_path / "smoke"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.CRITICAL) as c:
        with make_executor(scheduler=c.scheduler_address) as ex:
            killed: list = []
            stop = threading.Event()
            watcher = threading.Thread(target=kill_first_busy_worker,
                                       args=(ex.client, "torch-ising-sweeps-", killed, stop))
            watcher.start()
            try:
                reproduce("smoke", out, quiet=True, executor=ex)
            finally:
                stop.set()
                watcher.join()
    assert killed, "no worker was killed"
    assert_same_outputs(in_process, out)


def test_a_bad_scheduler_address_stops_at_once_and_writes_nothing(tmp_path, capsys,
                                                                  monkeypatch):
    import torch_ising.runs.shards as shards_mod

    monkeypatch.setattr(shards_mod, "SCHEDULER_TIMEOUT_S", 3.0)
    out = tmp_path / "never"
    start = time.monotonic()
    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet",
                 "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert time.monotonic() - start < 30
    err = capsys.readouterr().err
    assert "--scheduler tcp://127.0.0.1:9" in err and "nothing was written" in err
    assert not out.exists()


def test_plan_prints_the_shards_and_expected_times_and_writes_nothing(tmp_path, capsys,
                                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "--preset", "smoke", "--plan", "--cores", "4"]) == 0
    text = capsys.readouterr().out
    assert "| sweeps-ours-mountain-car | 2 |" in text       # N_h 1 and 2, 2 agents each
    assert "| zipf-ours-acrobot | 1 |" in text
    assert "| isolated: learning | 2 |" in text             # N 4 and 8, 2 networks each
    assert "| train-acrobot | 2 |" in text                  # N_h 1 and 2, 2 agents each
    assert "one process" not in text
    assert "W=16" in text and "**total**" in text and "C = 4 cores" in text
    assert list(tmp_path.iterdir()) == []


def test_expected_wall_adds_each_shards_fixed_cost_to_its_sweeping():
    """Three shards of 2 chains on 2 cores at 1e6 updates/s per core, 0.5 s fixed each: one
    worker takes 3 x 0.5 + (4e6 + 2e6 + 2e6) / 2e6 = 5.5 s; two take max(0.5 + 2, 2 x 0.5 + 2)
    = 3 s (longest first, onto the least loaded worker); without the fixed costs, 4 s."""
    from torch_ising.reproduction.plan import StagePlan, expected_wall

    plan = StagePlan("sweeps-x", "sweeps", 3, 4_000_000, 8_000_000, 2,
                     shard_updates=(4_000_000, 2_000_000, 2_000_000), shard_units=(7, 7, 7))
    rates = {("sweeps", 7): 1e6, "overheads": {("sweeps", 7): 0.5}}
    assert expected_wall(plan, rates, 1, 2) == pytest.approx(5.5)
    assert expected_wall(plan, rates, 2, 2) == pytest.approx(3.0)
    assert expected_wall(plan, {("sweeps", 7): 1e6}, 1, 2) == pytest.approx(4.0)
