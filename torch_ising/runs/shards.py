"""Shards: a stage's work cut into independent pieces, each with its own seed, run in this
process or on a Dask cluster, cached one small file per shard.

A :class:`Shard` names a top-level function (``"module:function"``), the arrays and plain
values it takes (agent parameters, betas, sweep counts: everything it needs, so a worker needs
only the package installed) and a seed derived from the run's seed and the shard's key
(:func:`shard_seed`, numpy's ``SeedSequence``), never from a stream shared with other shards.
The function returns a small dict of arrays. So a shard's result depends only on the shard,
and a stage that cuts its work into the same shards whatever runs them, and merges the
results in shard order, writes the same numbers with one process, N local workers or a
cluster of any size.

Executors (:func:`make_executor`): :class:`InProcess` (the default; no Dask imported) and
:class:`DaskExecutor`, on a ``LocalCluster`` of N worker processes (``--workers N``) or an
existing cluster (``--scheduler ADDRESS``). Dask retries a shard whose worker died on another
worker (``retries``, and the scheduler's ``allowed-failures``); the result is the same since
the shard carries its seed.

:class:`ShardCache` keeps each finished shard in ``DIR/shards/<stage>/<key>-<digest>.npz``
(written atomically by the client, pickle-free; ``digest`` covers the shard's function,
seed, settings and input arrays), so a run whose client died continues from the shards it
finished. :func:`run_shards` ties them together with one progress bar per stage.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import re
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Protocol, Sequence

import numpy as np

from torch_ising._utils.validation import InputError

__all__ = ["Shard", "shard_seed", "run_shard", "Executor", "InProcess", "DaskExecutor",
           "make_executor", "ShardCache", "run_shards", "SchedulerUnreachable",
           "SCHEDULER_TIMEOUT_S"]

#: Seconds to wait for ``--scheduler ADDRESS`` before giving up with a clear error.
SCHEDULER_TIMEOUT_S = float(os.environ.get("TORCH_ISING_SCHEDULER_TIMEOUT", "10"))
_KEY_RE = re.compile(r"^[A-Za-z0-9_.=-]+$")


def shard_seed(run_seed: int, stage: str, key: str) -> int:
    """A 63-bit seed for shard ``key`` of ``stage`` in a run seeded ``run_seed``: numpy's
    ``SeedSequence(run_seed, spawn_key=sha256(stage/key) as 32-bit words)``, so seeds of
    different shards are independent and none depends on which other shards exist."""
    words = np.frombuffer(hashlib.sha256(f"{stage}/{key}".encode()).digest(), dtype="<u4")
    seq = np.random.SeedSequence(int(run_seed), spawn_key=tuple(int(w) for w in words))
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def _digest_value(h: Any, value: Any) -> None:
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        h.update(f"array {arr.dtype.str} {arr.shape}".encode())
        h.update(arr.tobytes())
    else:
        h.update(json.dumps(value, sort_keys=True, default=str).encode())


@dataclass(frozen=True)
class Shard:
    """One independent piece of a stage.

    ``stage``: the stage's name; ``key``: the shard's name within it (file-name safe, e.g.
    ``nh04-a0-1``); ``seed``: its own seed (:func:`shard_seed`); ``fn``: ``"module:function"``,
    called as ``fn(seed=seed, **inputs)`` and returning a dict of arrays; ``inputs``: arrays
    and JSON-ready values; ``updates``: the spin updates it makes (for planning).
    """

    stage: str
    key: str
    seed: int
    fn: str
    inputs: Mapping[str, Any] = field(default_factory=dict)
    updates: int = 0

    def __post_init__(self) -> None:
        if not _KEY_RE.match(self.key):
            raise ValueError(f"shard key {self.key!r}: use letters, digits and _.=- only")
        if ":" not in self.fn:
            raise ValueError(f"shard fn {self.fn!r}: give 'module:function'")

    @property
    def digest(self) -> str:
        """sha256 of everything that makes the result: function, seed, inputs."""
        h = hashlib.sha256(f"{self.fn}\n{self.seed}\n".encode())
        for name in sorted(self.inputs):
            h.update(f"\n{name}=".encode())
            _digest_value(h, self.inputs[name])
        return h.hexdigest()

    @property
    def task_name(self) -> str:
        """The shard's Dask key (unique per stage, key and content)."""
        return f"torch-ising-{self.stage}-{self.key}-{self.digest[:12]}"


# One shard at a time per process: numba's workqueue threading layer (the library's choice)
# must not launch parallel kernels from two threads at once, so a Dask worker with several
# threads runs its shards one after another (give workers one thread, ``--nthreads 1``).
_ONE_AT_A_TIME = threading.Lock()


def run_shard(shard: Shard) -> dict[str, np.ndarray]:
    """Run one shard where it is (this process or a Dask worker); returns its arrays."""
    import torch

    module, name = shard.fn.split(":", 1)
    fn = getattr(importlib.import_module(module), name)
    with _ONE_AT_A_TIME:
        # torch splits long reductions (exact enumeration sums 2^N states) across its
        # threads, and the rounding follows the split: one torch thread in every shard, here
        # and on any worker, so a shard's arrays do not depend on where it ran (measured: the
        # quick preset's exact heat capacities differed in the last bit between 2 threads
        # in-process and 1 on a worker). The compiled kernels keep their numba threads.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            out = fn(seed=shard.seed, **dict(shard.inputs))
        finally:
            torch.set_num_threads(threads)
    result = {}
    for k, v in out.items():
        if hasattr(v, "detach"):
            v = v.detach().cpu().numpy()
        result[k] = np.asarray(v)
    return result


class Executor(Protocol):
    """Runs shards; ``on_result(shard, arrays)`` is called in this process as each finishes."""

    description: str
    dashboard: str | None

    def run(self, shards: Sequence[Shard],
            on_result: Callable[[Shard, dict[str, np.ndarray]], None]) -> None: ...

    def close(self) -> None: ...


class InProcess:
    """Shards one after another in this process (the default; no Dask needed)."""

    description = "in-process"
    dashboard: str | None = None
    workers = 1

    def run(self, shards: Sequence[Shard],
            on_result: Callable[[Shard, dict[str, np.ndarray]], None]) -> None:
        for shard in shards:
            on_result(shard, run_shard(shard))

    def close(self) -> None:
        pass

    def __enter__(self) -> "InProcess":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SchedulerUnreachable(InputError):
    """``--scheduler ADDRESS`` could not be reached in time (nothing was written)."""


_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def check_scheduler_address(address: object) -> str:
    """``--scheduler``: ``[scheme://]host:port`` with a port in 1 .. 65535, else
    :class:`~torch_ising._utils.validation.InputError` at once (a malformed address would
    otherwise reach Dask, whose client then waits for its timeout twice)."""
    text = str(address).strip()
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    host, colon, port = rest.rpartition(":")
    if scheme not in _SCHEMES or not colon or not host or not port.isdigit() \
            or not 1 <= int(port) <= 65535:
        raise InputError(f"--scheduler {text!r} is not a scheduler address; give "
                         f"[tcp://]HOST:PORT, e.g. tcp://10.0.0.1:8786")
    return text


def _probe(address: str, timeout: float) -> None:
    """Refuse at once a tcp address nothing listens on (Dask would wait for its timeout,
    then once more while closing the half-made client)."""
    import socket

    scheme, _, rest = address.rpartition("://")
    if scheme not in ("", "tcp"):
        return
    host, _, port = rest.rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise SchedulerUnreachable(
            f"--scheduler {address}: nothing answers there ({exc.strerror or exc}); check "
            f"the address (tcp://HOST:8786) and that the scheduler runs; nothing was "
            f"written") from None


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover - dask is an optional extra
        raise ValueError("--workers and --scheduler need Dask: pip install "
                         "'torch-ising[cluster]' (or 'dask[distributed]')") from exc
    return distributed


class DaskExecutor:
    """Shards on a Dask cluster: a ``LocalCluster`` of ``workers`` processes, or the
    cluster whose scheduler listens at ``scheduler`` (e.g. ``tcp://10.0.0.1:8786``).

    Local workers have one task thread each and ``threads`` numba threads (default: this
    machine's cores / workers). ``retries``: how often a shard that failed (or whose
    worker died) is rerun on another worker.
    """

    def __init__(self, workers: int | None = None, scheduler: str | None = None, *,
                 threads: int | None = None, retries: int = 3,
                 timeout: float | None = None) -> None:
        if (workers is None) == (scheduler is None):
            raise ValueError("give either --workers N or --scheduler ADDRESS")
        if scheduler is not None:   # before Dask is imported (seconds): a dead address fails now
            _probe(check_scheduler_address(scheduler),
                   SCHEDULER_TIMEOUT_S if timeout is None else timeout)
        distributed = _import_distributed()
        self.retries = retries
        self._cluster = None
        if workers is not None:
            if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
                raise ValueError(f"--workers must be an integer >= 1, got {workers!r}")
            import importlib.util
            import logging

            cores = os.cpu_count() or 1
            threads = threads or max(1, cores // workers)
            dashboard = ":0" if importlib.util.find_spec("bokeh") else None
            self._cluster = distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                dashboard_address=dashboard, silence_logs=logging.ERROR,
                env={"NUMBA_NUM_THREADS": str(threads), "OMP_NUM_THREADS": "1"})
            self.client = distributed.Client(self._cluster, set_as_default=False)
            self.description = f"LocalCluster of {workers} worker processes"
        else:
            address = check_scheduler_address(scheduler)
            timeout = SCHEDULER_TIMEOUT_S if timeout is None else timeout
            start = time.monotonic()
            try:
                self.client = distributed.Client(address, timeout=timeout,
                                                 set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise SchedulerUnreachable(
                    f"--scheduler {address}: no Dask scheduler answered within "
                    f"{time.monotonic() - start:.0f} s ({type(exc).__name__}: "
                    f"{str(exc).splitlines()[0][:200] if str(exc) else 'no detail'}); check "
                    f"the address (tcp://HOST:8786) and that the scheduler runs; nothing was "
                    f"written") from None
            self.description = f"Dask cluster at {address}"
        self.dashboard = self._dashboard()

    @property
    def workers(self) -> int:
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def _dashboard(self) -> str | None:
        try:
            services = self.client.scheduler_info().get("services", {})
        except Exception:  # pragma: no cover
            return None
        return self.client.dashboard_link if "dashboard" in services else None

    def run(self, shards: Sequence[Shard],
            on_result: Callable[[Shard, dict[str, np.ndarray]], None]) -> None:
        from distributed import as_completed

        if not shards:
            return
        futures = {self.client.submit(run_shard, s, key=s.task_name, retries=self.retries,
                                      pure=False): s for s in shards}
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                on_result(futures[fut], fut.result())
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()

    def __enter__(self) -> "DaskExecutor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_executor(workers: int | None = None, scheduler: str | None = None
                  ) -> InProcess | DaskExecutor:
    """The executor the command line asks for: in-process when neither is given."""
    if workers is not None and scheduler is not None:
        raise ValueError("--workers and --scheduler exclude each other: give one")
    if workers is None and scheduler is None:
        return InProcess()
    return DaskExecutor(workers=workers, scheduler=scheduler)


class ShardCache:
    """Finished shards in ``DIR/<stage>/<key>-<digest16>.npz`` (atomic, pickle-free)."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.dir = Path(directory)

    def path(self, shard: Shard) -> Path:
        return self.dir / shard.stage / f"{shard.key}-{shard.digest[:16]}.npz"

    def load(self, shard: Shard) -> dict[str, np.ndarray] | None:
        from torch_ising._utils.io import FileFormatError, load_npz, settings_of

        path = self.path(shard)
        if not path.is_file():
            return None
        try:
            data = load_npz(path)
            ok = settings_of(data).get("digest") == shard.digest
        except FileFormatError:
            ok = False
        if not ok:
            path.unlink(missing_ok=True)
            return None
        data.pop("settings_json", None)
        return data

    def save(self, shard: Shard, result: Mapping[str, np.ndarray]) -> Path:
        from torch_ising._utils.io import save_npz_atomic

        return save_npz_atomic(self.path(shard), result,
                               settings={"stage": shard.stage, "key": shard.key,
                                         "seed": shard.seed, "digest": shard.digest})

    def clear(self, stage: str) -> None:
        """Remove the cached shards of ``stage`` (once its merged output is written)."""
        shutil.rmtree(self.dir / stage, ignore_errors=True)
        try:
            self.dir.rmdir()
        except OSError:
            pass


def run_shards(shards: Sequence[Shard], executor: Executor | None = None,
               cache: ShardCache | None = None, *, desc: str = "shards",
               progress: bool = False, log: Callable[[str], None] | None = None
               ) -> list[dict[str, np.ndarray]]:
    """The results of ``shards``, in their order: cached ones read, the rest run by
    ``executor`` (default in-process) and cached as each finishes. One tqdm bar counts the
    shards done."""
    from tqdm.auto import tqdm

    executor = executor or InProcess()
    keys = [(s.stage, s.key) for s in shards]
    if len(set(keys)) != len(keys):
        raise ValueError("shard keys repeat within a stage")
    results: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    todo = []
    for s in shards:
        found = cache.load(s) if cache is not None else None
        if found is not None:
            results[(s.stage, s.key)] = found
        else:
            todo.append(s)
    if log is not None and results:
        log(f"{desc}: {len(results)} of {len(shards)} shards cached")
    with tqdm(total=len(shards), initial=len(results), desc=desc, unit="shard",
              disable=not progress) as bar:
        def done(shard: Shard, arrays: dict[str, np.ndarray]) -> None:
            if cache is not None:
                cache.save(shard, arrays)
            results[(shard.stage, shard.key)] = arrays
            bar.update(1)

        executor.run(todo, done)
    return [results[k] for k in keys]


def total_updates(shards: Iterable[Shard]) -> int:
    """Spin updates of all ``shards`` (their ``updates``)."""
    return int(sum(s.updates for s in shards))


def draw_shard(*, seed: int, n: int = 4, delay: float = 0.0) -> dict[str, np.ndarray]:
    """A self-check shard: ``n`` normal draws from ``seed`` after ``delay`` seconds (what the
    tests run on clusters, and a quick way to see that a cluster runs this package)."""
    if delay > 0:
        time.sleep(delay)
    return {"draws": np.random.default_rng(int(seed)).standard_normal(int(n)),
            "pid": np.int64(os.getpid())}
