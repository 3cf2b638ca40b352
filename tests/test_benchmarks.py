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


def _run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_bench_sweeps_quick_prints_every_table() -> None:
    proc = _run("benchmarks/bench_sweeps.py", "--quick")
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    for title in ("## Throughput", "## Local field", "## Stage timings",
                  "## `reproduce --preset paper`, extrapolated"):
        assert title in out
    # every configuration of the issue: isolated N = 10, 64, 70; both environments at 10, 70
    for kind, n in [("isolated", 10), ("isolated", 64), ("isolated", 70), ("mountain-car", 10),
                    ("mountain-car", 70), ("acrobot", 10), ("acrobot", 70)]:
        assert re.search(rf"\| {kind} \| {n} \| naive loop \| 1 \| [0-9.e+]+ ", out), (kind, n)
        assert re.search(rf"\| {kind} \| {n} \| numba \| 100 \| [0-9.e+]+ ", out), (kind, n)
    total = re.search(r"\| total \| \| ([0-9.e+]+) \|", out)
    assert total and 0 < float(total.group(1)) < 1e4
    for part in ("beta sweeps", "zipf", "training", "isolated learning", "heat capacity"):
        assert f"| {part} |" in out


def test_bench_zipf_small_run() -> None:
    proc = _run("benchmarks/bench_zipf.py", "--sweeps", "2000", "--slice", "500",
                "--n-hidden", "4")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "full run: 2000 sweeps" in proc.stdout
    assert "Zipf slope" in proc.stdout


@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present: the script would run")
def test_bench_cuda_says_no_device() -> None:
    proc = _run("benchmarks/bench_cuda.py", timeout=120)
    assert proc.returncode == 1
    assert "no CUDA device" in proc.stdout + proc.stderr
