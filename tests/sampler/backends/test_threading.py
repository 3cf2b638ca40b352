"""numba's threading layer is the library's choice (workqueue) unless the user set one, and a
numba call leaves torch's thread count alone (see torch_ising/sampler/backends/_threading.py). Each
case runs in a fresh interpreter: the layer is fixed per process. Nothing here is timed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("numba")

REPO = Path(__file__).resolve().parents[3]
_PROBE = """
import torch
torch.set_num_threads(1)
import numba
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected
from torch_ising.sampler.core import Chains, run
g = torch.Generator(); g.manual_seed(0)
p = IsingParams.random(64, fully_connected(40), g)
run(Chains.start(p, g), p, 1.0, 50, backend="numba")  # > 1 thread's worth
print(numba.config.THREADING_LAYER, numba.threading_layer(), torch.get_num_threads())
"""


def _probe(**env: str) -> list[str]:
    full = dict(os.environ, PYTHONPATH=str(REPO))
    for key in ("NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS"):
        full.pop(key, None)
    full.update(env)
    proc = subprocess.run([sys.executable, "-c", _PROBE], env=full, cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.split()


def test_library_picks_workqueue_and_keeps_torch_threads() -> None:
    configured, running, torch_threads = _probe()
    assert configured == "workqueue" and running == "workqueue"
    assert torch_threads == "1"  # the omp layer would have reset it to numba's count


def test_user_choice_is_respected() -> None:
    configured, running, _ = _probe(NUMBA_THREADING_LAYER="omp")
    assert configured == "omp" and running == "omp"


def test_configure_leaves_a_set_config_alone(monkeypatch) -> None:
    from numba.core import config

    from torch_ising.sampler.backends import _threading
    monkeypatch.delenv("NUMBA_THREADING_LAYER", raising=False)
    monkeypatch.setattr(config, "THREADING_LAYER", "threadsafe")
    assert _threading.configure() == "threadsafe"
    assert config.THREADING_LAYER == "threadsafe"
    monkeypatch.setattr(config, "THREADING_LAYER", "omp")
    monkeypatch.setenv("NUMBA_THREADING_LAYER", "omp")
    assert _threading.configure() == "omp"
