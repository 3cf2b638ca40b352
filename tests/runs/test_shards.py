"""Shards (torch_ising.runs.shards): own seeds, a cache of finished shards, the same results in
this process and on Dask workers, a killed worker retried, an unreachable scheduler refused."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest

from torch_ising.runs.shards import (
    InProcess,
    Shard,
    ShardCache,
    make_executor,
    run_shard,
    run_shards,
    shard_seed,
)

FN = "draws"  # torch_ising.runs.shards.draw_shard


def _shards(count: int = 4, delay: float = 0.0) -> list[Shard]:
    return [Shard("test-stage", f"k{i}", shard_seed(7, "test-stage", f"k{i}"), FN,
                  {"n": 5, "delay": delay}) for i in range(count)]


def test_seeds_come_from_the_run_seed_and_the_key_only():
    a = shard_seed(0, "sweeps-ours-acrobot", "nh04-a0-1")
    assert a == shard_seed(0, "sweeps-ours-acrobot", "nh04-a0-1")
    assert 0 <= a < 2 ** 63
    others = {shard_seed(0, "sweeps-ours-acrobot", "nh04-a2-3"),
              shard_seed(1, "sweeps-ours-acrobot", "nh04-a0-1"),
              shard_seed(0, "sweeps-authors-acrobot", "nh04-a0-1")}
    assert a not in others and len(others) == 3


def test_a_shard_names_a_function_and_a_safe_key():
    with pytest.raises(ValueError, match="key"):
        Shard("s", "a/b", 0, FN)
    with pytest.raises(ValueError, match="not an import path"):
        Shard("s", "a", 0, "torch_ising.runs.shards:draw_shard")
    s = _shards(1)[0]
    assert s.digest != Shard(s.stage, s.key, s.seed + 1, s.fn, s.inputs).digest
    assert s.digest != Shard(s.stage, s.key, s.seed, s.fn, {"n": 6, "delay": 0.0}).digest


def test_finished_shards_are_cached_and_reused(tmp_path):
    cache = ShardCache(tmp_path / "shards")
    shards = _shards()
    first = run_shards(shards, InProcess(), cache)
    files = sorted((tmp_path / "shards" / "test-stage").glob("*.npz"))
    assert len(files) == 4
    ran = []

    class Counting(InProcess):
        def run(self, todo, on_result):
            ran.extend(todo)
            super().run(todo, on_result)

    files[0].unlink()          # as if the client died before this shard finished
    again = run_shards(shards, Counting(), cache)
    assert [s.key for s in ran] == [files[0].name.split("-")[0]]
    for x, y in zip(first, again):
        np.testing.assert_array_equal(x["draws"], y["draws"])
    files[1].write_bytes(b"not an npz")   # a damaged cache file is rerun, not trusted
    run_shards(shards, Counting(), cache)
    assert len(ran) == 2
    cache.clear("test-stage")
    assert not (tmp_path / "shards").exists()


def test_no_dask_import_in_process():
    import subprocess
    import sys

    code = ("import sys; from torch_ising.runs.shards import InProcess, run_shards, Shard; "
            "run_shards([Shard('s', 'k', 1, 'draws')], InProcess()); "
            "print('distributed' in sys.modules, 'dask' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, env=dict(os.environ))
    assert out.stdout.split() == ["False", "False"], out.stderr[-2000:]


distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    import logging

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.CRITICAL) as c:
        yield c


def test_dask_workers_give_the_in_process_results(cluster):
    shards = _shards(6)
    here = run_shards(shards, InProcess())
    with make_executor(scheduler=cluster.scheduler_address) as ex:
        there = run_shards(shards, ex)
        assert ex.workers == 2
    for x, y in zip(here, there):
        np.testing.assert_array_equal(x["draws"], y["draws"])
    assert {int(r["pid"]) for r in there}.isdisjoint({os.getpid()})


def test_a_worker_imports_the_module_of_a_shard_function_it_has_not_seen(cluster):
    # the workers never imported tests._support.shard_fns: the function travels by reference
    # and its module's import registers it there
    from tests._support import shard_fns  # noqa: F401  (registers "test-squares")

    shards = [Shard("test-stage", f"q{i}", shard_seed(3, "test-stage", f"q{i}"),
                    "test-squares", {"n": 4}) for i in range(3)]
    here = run_shards(shards, InProcess())

    def imported() -> bool:
        import sys
        return "tests._support.shard_fns" in sys.modules

    with make_executor(scheduler=cluster.scheduler_address) as ex:
        assert not any(ex.client.run(imported).values())
        there = run_shards(shards, ex)
        assert any(ex.client.run(imported).values())
    for x, y in zip(here, there):
        np.testing.assert_array_equal(x["squares"], y["squares"])
    assert {int(r["pid"]) for r in there}.isdisjoint({os.getpid()})


def kill_first_busy_worker(client, prefix: str, killed: list, stop: threading.Event) -> None:
    """Watch the scheduler; SIGKILL the first worker seen running a task named ``prefix...``."""
    while not stop.is_set() and not killed:
        for addr, keys in client.processing().items():
            if any(str(k).startswith(prefix) for k in keys):
                pid = client.run(os.getpid, workers=[addr])[addr]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
        time.sleep(0.05)


def test_a_worker_killed_mid_shard_is_retried_with_the_same_result(cluster, tmp_path):
    shards = _shards(4, delay=2.0)
    here = run_shards(shards, InProcess())
    with make_executor(scheduler=cluster.scheduler_address) as ex:
        killed: list = []
        stop = threading.Event()
        watcher = threading.Thread(target=kill_first_busy_worker,
                                   args=(ex.client, "torch-ising-test-stage", killed, stop))
        watcher.start()
        try:
            there = run_shards(shards, ex, ShardCache(tmp_path))
        finally:
            stop.set()
            watcher.join()
    assert killed, "no worker was killed"
    assert all(int(r["pid"]) != killed[0] for r in there)
    for x, y in zip(here, there):
        np.testing.assert_array_equal(x["draws"], y["draws"])


def test_an_unreachable_scheduler_is_a_clear_error_in_bounded_time(monkeypatch):
    import torch_ising.runs.shards as shards_mod

    start = time.monotonic()
    with pytest.raises(ValueError, match="nothing answers there"):
        shards_mod.DaskExecutor(scheduler="tcp://127.0.0.1:9", timeout=3)
    assert time.monotonic() - start < 10
    # a malformed address is refused before Dask is asked (which would wait twice)
    start = time.monotonic()
    with pytest.raises(ValueError, match="not a scheduler address"):
        shards_mod.DaskExecutor(scheduler="notaurl", timeout=3)
    assert time.monotonic() - start < 10
