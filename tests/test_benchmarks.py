"""The benchmark scripts run end to end at CI size and print their tables (no timing is
asserted: speed is reported by the scripts, never tested)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]


def _run(*args: str, timeout: float = 300, env: dict | None = None
         ) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    return subprocess.run([sys.executable, *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_bench_sweeps_quick_prints_every_table() -> None:
    proc = _run("benchmarks/bench_sweeps.py", "--quick")
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    for title in ("## The sampler core's overhead", "## Throughput", "## Local field",
                  "## Stage timings",
                  "## `reproduce --preset paper`, extrapolated"):
        assert title in out
    # every configuration of the issue: isolated N = 10, 64, 70; both environments at 10, 70
    for kind, n in [("isolated", 10), ("isolated", 64), ("isolated", 70), ("mountain-car", 10),
                    ("mountain-car", 70), ("acrobot", 10), ("acrobot", 70)]:
        assert re.search(rf"\| {kind} \| {n} \| naive loop \| 1 \| [0-9.e+]+ ", out), (kind, n)
        assert re.search(rf"\| {kind} \| {n} \| numba \| 100 \| [0-9.e+]+ ", out), (kind, n)
    # the core against the entry points it replaced: a ratio per request
    assert len(re.findall(r"\| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|\n", out)) >= 5
    total = re.search(r"\| total \| \| ([0-9.e+]+) \|", out)
    assert total and 0 < float(total.group(1)) < 1e4
    for part in ("beta sweeps", "zipf", "training", "isolated learning", "heat capacity"):
        assert f"| {part} |" in out


def test_bench_zipf_small_run() -> None:
    proc = _run("benchmarks/bench_zipf.py", "--sweeps", "2000", "--slice", "500",
                "--n-hidden", "4")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "full run: 2000 sweeps" in proc.stdout
    assert re.search(r"Zipf slope mean -?[0-9.]+ \(range", proc.stdout), proc.stdout


def test_bench_zipf_without_reference_data_trains_its_agents(tmp_path: Path) -> None:
    # What a user without the authors' data runs: agents trained in place give a slope.
    proc = _run("benchmarks/bench_zipf.py", "--sweeps", "3000", "--slice", "500",
                "--n-hidden", "2", "--train-trials", "20",
                env={"TORCH_ISING_REFERENCE_DATA": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "trained-in-place (20 trials) mountain-car agents" in proc.stdout
    assert re.search(r"Zipf slope mean -?[0-9.]+ \(range", proc.stdout), proc.stdout


def test_bench_zipf_too_short_a_run_says_so(tmp_path: Path) -> None:
    proc = _run("benchmarks/bench_zipf.py", "--sweeps", "20", "--slice", "10", "--n-hidden",
                "8", "--train-trials", "1", env={"TORCH_ISING_REFERENCE_DATA": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Zipf slope: not measured (need at least 2 ranks" in proc.stdout


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present: the script would run")
def test_bench_cuda_says_no_device() -> None:
    proc = _run("benchmarks/bench_cuda.py", timeout=120)
    assert proc.returncode == 1
    assert "no CUDA device" in proc.stdout + proc.stderr


def test_bench_bodies_quick_prints_the_ratios() -> None:
    proc = _run("benchmarks/bench_bodies.py", "--quick", "--chains", "7", "--hidden", "3")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| N | mountain-car | acrobot | cartpole |" in proc.stdout, proc.stdout
    rate = r"[0-9.]+e[+-][0-9]+ / [0-9.]+e[+-][0-9]+"
    assert re.search(rf"\| 9 \| {rate} \| {rate} \| {rate} \|", proc.stdout), proc.stdout


def test_bench_lanes_and_common_random_numbers_quick_print_their_tables() -> None:
    proc = _run("benchmarks/bench_lanes.py", "--quick")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert re.search(r"\| isolated \| 70 \| shared \| 64 \| [0-9.]+ \| [0-9.]+ \| [0-9.]+x", proc.stdout)
    assert re.search(r"\| 10 \| [0-9]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+x \|", proc.stdout)
    proc = _run("benchmarks/bench_common_random_numbers.py", "--quick")
    assert proc.returncode == 0, proc.stderr[-3000:]
    for row in ("sd H", "sd dH", "sd C", "sd log beta*"):
        assert re.search(rf"\| {re.escape(row)} \| [0-9.e-]+ \| [0-9.e-]+ \| [0-9.na]+ \|",
                         proc.stdout), row


def test_bench_rbm_quick_prints_both_tables() -> None:
    pytest.importorskip("sklearn", reason="scikit-learn (the dev extra) is not installed")
    proc = _run("benchmarks/bench_rbm.py", "--quick")
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    for key, label in (("a", "64 hidden, batch 20"), ("b", "256 hidden, batch 256")):
        assert re.search(rf"\| \({key}\) {label} \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| "
                         r"[0-9.]+ \| [0-9.]+ \|", out), key
        for name in ("sklearn", "plain torch", "torch-ising"):
            assert re.search(rf"\| \({key}\) \| {name} \| -[0-9.]+ \(AIS \+- [0-9.]+\) \| "
                             r"-[0-9.]+ \| [0-9.]+ \|", out), (key, name)
