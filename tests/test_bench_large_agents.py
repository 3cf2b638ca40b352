"""benchmarks/bench_large_agents.py runs end to end at CI size and prints its table (no timing
is asserted)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_bench_large_agents_quick(tmp_path):
    out = tmp_path / "costs.json"
    proc = subprocess.run([sys.executable, "benchmarks/bench_large_agents.py", "--sizes", "4",
                           "--updates", "2e4", "--rounds", "1", "--json", str(out)],
                          cwd=REPO, env=dict(os.environ, PYTHONPATH=str(REPO)),
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert re.search(r"\| 4 \| 10 \| 8 \| \d+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \| [0-9.]+ \|",
                     proc.stdout), proc.stdout
    rows = json.loads(out.read_text())
    assert rows[0]["n_units"] == 10 and rows[0]["numba training"] > 0
