"""A shard function outside the library, registered when this module is imported: what a Dask
worker, whose registry starts empty, must import by itself (tests/runs/test_shards.py)."""

from __future__ import annotations

import os

import numpy as np

from torch_ising.runs.shards import shard_function


@shard_function("test-squares")
def squares(*, seed: int, n: int) -> dict[str, np.ndarray]:
    """(n,) squares of seeded integer draws, and the pid of the process that ran it."""
    draws = np.random.default_rng(int(seed)).integers(0, 1000, int(n))
    return {"squares": draws * draws, "pid": np.int64(os.getpid())}
