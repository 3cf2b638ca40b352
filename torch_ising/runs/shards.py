"""Shards: a stage's work cut into independent pieces, each with its own seed, run in this
process or on a Dask cluster, cached one small file per shard.

A [`Shard`][] names a top-level function by its registered id (``"train-agents"``, see
below), the arrays and plain values it takes (agent parameters, betas, sweep counts:
everything it needs, so a worker needs only the package installed) and a seed derived from the
run's seed and the shard's key ([`shard_seed`][], numpy's ``SeedSequence``), never from a
stream shared with other shards.
The function returns a small dict of arrays. So a shard's result depends only on the shard,
and a stage that cuts its work into the same shards whatever runs them, and merges the
results in shard order, writes the same numbers with one process, N local workers or a
cluster of any size.

Shard functions by id: the module that defines a shard function registers it with
``@shard_function("an-id")`` ([`shard_function`][]) when it is imported, and a shard names the
id, never the function's import path. The id enters the shard's digest, so moving the function
to another module leaves finished shards valid. Nothing here names a module above this layer:
the caller that builds a shard has imported the module that defines its function (it is that
module, or imports it), so the id resolves in its process ([`resolve_shard_function`][]); a
Dask worker is sent the resolved function itself, which pickle carries by reference (its module
and name at run time), so the worker imports that module, and with it the registration. The
built-in ids: ``train-agents``, ``learn-networks``, ``heat-capacity``, ``beta-sweep``,
``zipf-counts`` (the library's stages) and ``draws`` ([`draw_shard`][], a self-check).

Executors ([`make_executor`][]): [`InProcess`][] (the default; no Dask imported) and
[`DaskExecutor`][], on a ``LocalCluster`` of N worker processes (``--workers N``) or an
existing cluster (``--scheduler ADDRESS``). Dask retries a shard whose worker died on another
worker (``retries``, and the scheduler's ``allowed-failures``); the result is the same since
the shard carries its seed.

[`ShardCache`][] keeps each finished shard in ``DIR/shards/<stage>/<key>-<digest>.npz``
(written atomically by the client, pickle-free; ``digest`` covers the shard's function id,
seed, settings and input arrays), so a run whose client died continues from the shards it
finished. [`run_shards`][] ties them together with one progress bar per stage.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol
from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from torch_ising._utils.validation import InputError
import torch
import socket
import importlib.util
import logging
from torch_ising._utils.io import FileFormatError, load_npz, settings_of
from torch_ising._utils.io import save_npz_atomic
from tqdm.auto import tqdm

__all__ = ["Shard", "shard_seed", "run_shard", "shard_function", "resolve_shard_function",
           "shard_functions", "Executor", "InProcess", "DaskExecutor",
           "make_executor", "ShardCache", "run_shards", "SchedulerUnreachable",
           "SCHEDULER_TIMEOUT_S"]

#: Seconds to wait for ``--scheduler ADDRESS`` before giving up with a clear error.
SCHEDULER_TIMEOUT_S = float(os.environ.get("TORCH_ISING_SCHEDULER_TIMEOUT", "10"))
_KEY_RE = re.compile(r"^[A-Za-z0-9_.=-]+$")
_ID_RE = re.compile(r"^[a-z0-9]+(?:-[a-z0-9]+)*$")

#: shard function id -> the function (filled by @shard_function as modules are imported)
_FUNCTIONS: dict[str, Callable[..., Mapping[str, Any]]] = {}


def _where(fn: Callable) -> str:
    return f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}"


def shard_function(shard_id: str) -> Callable[[Callable], Callable]:
    """Register the decorated top-level function as the shard function ``shard_id`` (lower
    case words joined by ``-``, e.g. ``"train-agents"``) and return it unchanged.

    The function is called as ``fn(seed=seed, **inputs)`` and returns a dict of arrays. The id
    is what a [`Shard`][] records and digests, so keep it when the function moves. An id
    taken by another function is refused (the same function registered again, as by
    ``importlib.reload``, replaces itself).
    """
    if not isinstance(shard_id, str) or not _ID_RE.match(shard_id):
        raise ValueError(f"shard function id {shard_id!r}: use lower case words joined by '-' "
                         f"(e.g. 'train-agents')")

    def register(fn: Callable) -> Callable:
        if not callable(fn):
            raise TypeError(f"@shard_function({shard_id!r}) decorates a function, got "
                            f"{type(fn).__name__}")
        old = _FUNCTIONS.get(shard_id)
        if old is not None and old is not fn and _where(old) != _where(fn):
            raise ValueError(f"shard function id {shard_id!r} is already registered to "
                             f"{_where(old)}; choose another id for {_where(fn)}")
        _FUNCTIONS[shard_id] = fn
        return fn

    return register


def resolve_shard_function(shard_id: str) -> Callable[..., Mapping[str, Any]]:
    """The function registered as ``shard_id``; an unknown id is a ValueError listing the
    registered ones."""
    fn = _FUNCTIONS.get(shard_id)
    if fn is None:
        raise ValueError(f"unknown shard function {shard_id!r}; registered: "
                         f"{sorted(_FUNCTIONS)} (a shard function is registered with "
                         f"@shard_function({shard_id!r}) by the module that defines it, when "
                         f"that module is imported)")
    return fn


def shard_functions() -> dict[str, str]:
    """id -> ``"module:function"`` of every registered shard function (where each is now)."""
    return {k: _where(v) for k, v in sorted(_FUNCTIONS.items())}


def shard_seed(run_seed: int, stage: str, key: str) -> int:
    """A 63-bit seed for shard ``key`` of ``stage`` in a run seeded ``run_seed``: numpy's
    ``SeedSequence(run_seed, spawn_key=sha256(stage/key) as 32-bit words)``, so seeds of
    different shards are independent and none depends on which other shards exist."""
    words = np.frombuffer(hashlib.sha256(f"{stage}/{key}".encode()).digest(), dtype="<u4")
    seq = np.random.SeedSequence(int(run_seed), spawn_key=tuple(int(w) for w in words))
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def _value_parts(value: Any) -> Iterable[bytes]:
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        yield f"array {arr.dtype.str} {arr.shape}".encode()
        yield arr.tobytes()
    else:
        yield json.dumps(value, sort_keys=True, default=str).encode()


@dataclass(frozen=True)
class Shard:
    """One independent piece of a stage.

    ``stage``: the stage's name; ``key``: the shard's name within it (file-name safe, e.g.
    ``nh04-a0-1``); ``seed``: its own seed ([`shard_seed`][]); ``fn``: the id of a
    registered shard function ([`shard_function`][]), called as ``fn(seed=seed, **inputs)``
    and returning a dict of arrays; ``inputs``: arrays and JSON-ready values; ``updates``: the
    spin updates it makes (for planning). An unknown id is refused here, before anything runs.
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
        if not isinstance(self.fn, str) or not _ID_RE.match(self.fn):
            raise ValueError(f"shard fn {self.fn!r}: give the id of a registered shard function "
                             f"(e.g. 'train-agents', @shard_function), not an import path, "
                             f"which a module move would change")
        resolve_shard_function(self.fn)

    def digest_parts(self) -> Iterable[bytes]:
        """The bytes [`digest`][] hashes, in order: function id, seed, each input by name."""
        yield f"{self.fn}\n{self.seed}\n".encode()
        for name in sorted(self.inputs):
            yield f"\n{name}=".encode()
            yield from _value_parts(self.inputs[name])

    @property
    def digest(self) -> str:
        """sha256 of everything that makes the result: function id, seed, inputs."""
        h = hashlib.sha256()
        for part in self.digest_parts():
            h.update(part)
        return h.hexdigest()

    @property
    def task_name(self) -> str:
        """The shard's Dask key (unique per stage, key and content)."""
        return f"torch-ising-{self.stage}-{self.key}-{self.digest[:12]}"


# One shard at a time per process: numba's workqueue threading layer (the library's choice)
# must not launch parallel kernels from two threads at once, so a Dask worker with several
# threads runs its shards one after another (give workers one thread, ``--nthreads 1``).
_ONE_AT_A_TIME = threading.Lock()


def run_shard(shard: Shard, fn: Callable[..., Mapping[str, Any]] | None = None
              ) -> dict[str, np.ndarray]:
    """Run one shard where it is (this process or a Dask worker); returns its arrays.
    ``fn``: its function, resolved by the caller (what a Dask worker is sent); default: the
    function registered as ``shard.fn`` in this process."""

    fn = resolve_shard_function(shard.fn) if fn is None else fn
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
            on_result: Callable[[Shard, dict[str, np.ndarray]], None]) -> None:
        """Run every shard, calling ``on_result`` for each as it finishes (any order)."""
        ...

    def close(self) -> None:
        """Release the executor's workers (nothing for the in-process one)."""
        ...


class InProcess:
    """Shards one after another in this process (the default; no Dask needed)."""

    description = "in-process"
    dashboard: str | None = None
    workers = 1

    def run(self, shards: Sequence[Shard],
            on_result: Callable[[Shard, dict[str, np.ndarray]], None]) -> None:
        """Run the shards one after another, in order."""
        for shard in shards:
            on_result(shard, run_shard(shard))

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SchedulerUnreachable(InputError):
    """``--scheduler ADDRESS`` could not be reached in time (nothing was written)."""


_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def check_scheduler_address(address: object) -> str:
    """``--scheduler``: ``[scheme://]host:port`` with a port in 1 .. 65535, else
    ``InputError`` at once (a malformed address would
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
        """Submit every shard to the cluster; results arrive as they finish."""
        from distributed import as_completed

        if not shards:
            return
        # the function itself travels (pickled by reference, so the worker imports its module
        # and that module's registrations): a worker's registry starts empty
        futures = {self.client.submit(run_shard, s, resolve_shard_function(s.fn),
                                      key=s.task_name, retries=self.retries, pure=False): s
                   for s in shards}
        try:
            for fut in as_completed(list(futures), loop=self.client.loop):
                on_result(futures[fut], fut.result())
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def close(self) -> None:
        """Close the client, and the LocalCluster when this executor started it."""
        try:
            self.client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()

    def __enter__(self) -> DaskExecutor:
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
        """Where ``shard``'s result is cached."""
        return self.dir / shard.stage / f"{shard.key}-{shard.digest[:16]}.npz"

    def load(self, shard: Shard) -> dict[str, np.ndarray] | None:
        """The cached result of ``shard``, or None (a stale or corrupt file is removed)."""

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
        """Cache ``result`` of ``shard`` atomically; returns the file."""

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


@shard_function("draws")
def draw_shard(*, seed: int, n: int = 4, delay: float = 0.0) -> dict[str, np.ndarray]:
    """A self-check shard: ``n`` normal draws from ``seed`` after ``delay`` seconds (what the
    tests run on clusters, and a quick way to see that a cluster runs this package)."""
    if delay > 0:
        time.sleep(delay)
    return {"draws": np.random.default_rng(int(seed)).standard_normal(int(n)),
            "pid": np.int64(os.getpid())}
