"""Critical learning of isolated networks ([protocol: critical learning][critical-learning], paper
Fig. 2), into a guarded folder.

[`learn_networks`][] is the whole run; ``torch-ising learn-networks`` is an argument parser
over it and ``torch-ising reproduce`` calls it directly. For each size N, ``networks`` fully
connected networks start at h = J = 0 and learn for ``steps`` steps; each step is estimated
from ``sweeps_per_unit`` * N sweeps of one persistent chain per network (``exact``: exact
enumeration instead, N <= 20, a noise-free variant the paper does not use). References
(N, N-1) per network are drawn once from P(c) (``reference``: a file; default: the shipped
lattice distribution).

Output, one file per network, ``OUT/nNN-netK.npz``:
  ``h`` (N,), ``J`` (N, N) upper-triangular (J[i, j] for i < j, the authors' storage; the
  symmetric coupling is J + J^T), ``references`` (N, N-1) rows sorted decreasing,
  ``fit_error`` (steps,) the fit error
  ([`torch_ising.learning.learner.fit_error`][torch_ising.learning.rules.fit_error]) of the
  statistics measured at each step, ``means`` (N,) and ``correlations`` (N, N) raw, from the last
  step's measurement (of the parameters before the last update), and the settings.

Shards: each size's networks learn in shards of ``per_shard`` networks (default: all of a
size in one, seeded ``size_seed(seed, N)`` as in earlier versions; smaller shards get their
own seeds from the run's seed and their keys), run in this process or on Dask workers with
the same files ([`learn_networks`][]). Finished shards wait in ``OUT/shards/`` until their
size's files are written.

Resuming: every ``checkpoint_every`` steps each shard run in this process saves its state
(parameters, chain state, generator state, errors so far) atomically to
``OUT/checkpoint-nNN.npz`` (a whole size; ``OUT/checkpoint-nNN-netA-B.npz`` for networks
A..B). Rerunning the same call continues from there and from the cached shards; finished
sizes (all network files present) are skipped. A checkpoint or network file written with
other settings is an error and is left untouched; all of them are checked before anything
is computed.

The folder guard lives here, not in the command: [`learn_networks`][] opens
[`torch_ising.runs.output_folder.OutputFolder`][] on ``out`` itself (one run at a time; the
manifest ``OUT/.torch-ising-manifest.json`` records the settings and input hashes behind each
network file; ``overwrite`` replaces files, and deletes checkpoints, made with other
settings), so every caller, the command line or a library one, gets the same checks. Error
messages name the command-line flags (``--sizes``, ``--overwrite``, ...): the arguments here
carry the same names without the dashes.
"""

from __future__ import annotations

import logging
import hashlib
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.runs.checkpoints import load_checkpoint
from torch_ising.model.exact import MAX_EXACT_UNITS
from torch_ising._utils.io import load_npz
from torch_ising.learning.learner import CriticalLearner, LearningDivergedError, size_seed
from torch_ising.runs.output_folder import OutputFolder
from torch_ising.runs.memory import check_memory
from torch_ising.runs.shards import shard_function
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected
from torch_ising.experiments.network_files import (
    COMMAND,
    _KIND,
    _check_same,
    _checkpoints_of,
    _compared,
    _network_settings,
    _network_settings_in_file,
    _restore,
    _save_checkpoint,
    _write_size,
    checkpoint_path,
    group_checkpoint_path,
    network_path,
    shard_key,
)
from torch_ising._utils.bounds import check, check_total
from torch_ising.experiments._checks import check_backend
from torch_ising._utils.validation import check_device, check_seed
from torch_ising.runs.shards import InProcess, ShardCache, make_executor, run_shards
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.runs.shards import Shard, shard_seed

logger = logging.getLogger(__name__)

__all__ = ["learn_networks", "learn_shard", "learning_shards", "network_path", "checkpoint_path",
           "group_checkpoint_path", "memory_estimate", "COMMAND", "DTYPES", "SHARDING"]

DTYPES = {"float64": torch.float64, "float32": torch.float32}
# The tag of this command's checkpoints (the layout files already written carry).
def _validate(sizes: list[int], networks: int, steps: int, sweeps_per_unit: int,
              checkpoint_every: int, learning_rate: float, exact: bool) -> None:
    """The declared bounds (``torch_ising._utils.bounds``), shared with the flags, and
    the total work of the largest size."""
    if not sizes:
        raise ValueError("--sizes needs at least one size")
    for n in sizes:
        check("sizes", n)
        if exact and n > MAX_EXACT_UNITS:
            raise ValueError(f"--exact enumerates 2^N states: size {n} exceeds the limit "
                             f"{MAX_EXACT_UNITS}")
    if len(set(sizes)) != len(sizes):
        raise ValueError(f"--sizes has repeated values: {list(sizes)}")
    for name, value in (("networks", networks), ("steps", steps),
                        ("sweeps-per-unit", sweeps_per_unit),
                        ("checkpoint-every", checkpoint_every)):
        check(name, value)
    check("learning-rate", learning_rate)
    if not exact:
        check_total(steps * sweeps_per_unit * max(sizes),
                    f"--steps {steps} x --sweeps-per-unit {sweeps_per_unit} x N = "
                    f"{max(sizes)} (--sizes)")


def learn_networks(out: str | Path, *, sizes: tuple[int, ...] | list[int] = (4, 8, 16, 32, 64),
                   networks: int = 10, steps: int = 1000, sweeps_per_unit: int = 1000,
                   learning_rate: float = 0.01, seed: int = 0, exact: bool = False,
                   reference: str | Path | None = None, checkpoint_every: int = 10,
                   dtype: str = "float64", device: torch.device | str | None = "cpu",
                   backend: str = "auto", overwrite: bool = False, progress: bool = True,
                   argv: str | None = None, report: Callable[[str], None] | None = None,
                   per_shard: int | None = None, executor: Any = None,
                   workers: int | None = None, scheduler: str | None = None
                   ) -> dict[int, str]:
    """Learn (resume, or skip when done) ``networks`` networks of every size into ``out``.

    Everything is checked before anything is computed: the arguments, the device, the
    memory, and every checkpoint and network file already in ``out`` (see the module
    docstring). ``argv``: the command line the folder's lock names (default: this
    process's); ``progress``: a bar per shard; ``report``: called with one line per size
    (what was done, how long it took; ``print`` for the command line). Returns N -> what
    was done ("trained", "resumed at step K", "already done", "trained in S shards").

    Shards: each size's networks are learnt in groups of ``per_shard`` (default: all of
    them, one shard per size, seeded ``size_seed(seed, N)`` as in earlier versions; smaller
    shards are seeded from ``seed`` and their keys), so the files depend on
    ``per_shard`` but not on what runs the shards: this process (default; each shard keeps
    a checkpoint ``OUT/checkpoint-nNN[-netA-B].npz``), ``executor`` (a
    [`torch_ising.runs.shards`][] executor), a Dask ``LocalCluster`` of ``workers`` processes or
    the cluster at ``scheduler``. Finished shards wait in ``OUT/shards/`` until their size's
    files are written, so a run whose client died continues from them.
    """

    sizes = list(sizes)
    if dtype not in DTYPES:
        raise ValueError(f"--dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    _validate(sizes, networks, steps, sweeps_per_unit, checkpoint_every, learning_rate, exact)
    if per_shard is not None:
        per_shard = check("per-shard", per_shard)
    per = networks if per_shard is None else min(int(per_shard), networks)
    seed = check_seed(seed)
    device = check_device(device)
    if not exact:   # checked before the folder is touched, not at the first sweep
        check_backend(backend, "glauber", device)
    if executor is not None and (workers is not None or scheduler is not None):
        raise ValueError("give executor, or workers / scheduler, not both")
    remote = (workers is not None or scheduler is not None
              or (executor is not None and not isinstance(executor, InProcess)))
    if remote and device.type != "cpu":
        raise ValueError("--workers / --scheduler run the shards on the workers' CPUs; "
                         "leave --device at cpu")
    ref, ref_settings = _load_reference(None if reference is None else Path(reference))
    check_memory(memory_estimate(sizes, per, exact, dtype),
                 f"{per} networks ({'--networks' if per == networks else '--per-shard'}) of "
                 f"N = {max(sizes)} (--sizes)"
                 f"{' enumerated (--exact)' if exact else ''}",
                 device, fix="use smaller --sizes or fewer --networks (the paper's largest N "
                             "is 64)")
    out = Path(out)
    inputs = {"--reference": reference} if reference is not None else {}

    def settings_of_size(n: int) -> dict[str, Any]:
        return {"command": COMMAND, "n_units": n, "networks": networks, "steps": steps,
                "sweeps_per_unit": sweeps_per_unit, "learning_rate": learning_rate,
                "seed": seed, "exact": bool(exact), "dtype": dtype, "device": device.type,
                **ref_settings, **sharding}

    # Recorded only when shards are smaller than a size (one shard per size draws the
    # numbers of earlier versions, whose files and checkpoints stay valid).
    sharding = {"per_shard": per, "sharding": SHARDING} if per < networks else {}

    statuses: dict[int, str] = {}
    own = remote and executor is None
    if own:                 # before the folder is touched: a bad --scheduler writes nothing
        executor = make_executor(workers, scheduler)
    try:
        with OutputFolder(out, command=COMMAND, overwrite=overwrite, argv=argv) as folder:
            todo = []
            for n in sizes:
                settings = settings_of_size(n)
                replace = _check_outputs(folder, n, settings, inputs, overwrite, not progress)
                finals = [network_path(out, n, k) for k in range(networks)]
                if not replace and all(p.is_file() for p in finals) \
                        and not _checkpoints_of(out, n):
                    for p in finals:
                        _check_same(p, _network_settings(load_npz(p)), settings)
                    statuses[n] = "already done"
                    if report is not None:
                        report(f"N={n}: already done")
                    continue
                todo.append(n)
            cache = ShardCache(out / "shards")
            here = _LearnHere(out, device, checkpoint_every, settings_of_size, progress) \
                if not remote else None
            runner = here or executor
            # In this process sizes run one after another (each written when done); on a
            # cluster all shards are submitted together.
            batches = [[n] for n in todo] if here is not None else ([todo] if todo else [])
            for batch in batches:
                t0 = time.perf_counter()
                shards = learning_shards(batch, settings_of_size, ref, per, backend)
                results = run_shards(shards, runner, cache, desc=COMMAND,
                                     progress=progress and here is None, log=report)
                for n in batch:
                    mine = [(s, r) for s, r in zip(shards, results, strict=True)
                            if s.inputs["n_units"] == n]
                    _write_size(out, n, [s for s, _ in mine], [r for _, r in mine],
                                settings_of_size(n), folder, inputs)
                    said = [here.status.get(s.key, "from the shard cache") if here else "trained"
                            for s, _ in mine]
                    statuses[n] = said[0] if len(said) == 1 else f"trained in {len(said)} shards"
                    if report is not None:
                        report(f"N={n}: {statuses[n]} ({time.perf_counter() - t0:.1f} s)")
            cache.clear(COMMAND)
    finally:
        if own:
            executor.close()
    return statuses


def _load_reference(path: Path | None):
    ref = ReferenceCorrelations.default() if path is None \
        else ReferenceCorrelations.from_file(path, "--reference")
    digest = hashlib.sha1(np.ascontiguousarray(ref.values).tobytes()).hexdigest()[:16]
    return ref, {"reference": "default" if path is None else str(path), "reference_sha1": digest,
                 "reference_count": len(ref)}


def memory_estimate(sizes: tuple[int, ...] | list[int], networks: int, exact: bool,
                    dtype: str) -> int:
    """Bytes of the main arrays of the largest size (sizes run one after another): per
    network J (N, N) with the update's temporaries in the run's dtype, the float64
    correlations measured and kept; ``exact`` adds the 2^N x N table of states and its
    products (one network at a time)."""
    item = 8 if dtype == "float64" else 4
    n = max(sizes)
    total = networks * n * n * (4 * item + 3 * 8)
    if exact:
        total += 3 * 8 * n * 2 ** n
    return total


def _check_outputs(folder: OutputFolder, n: int, settings: dict[str, Any],
                   inputs: dict[str, Path], overwrite: bool, quiet: bool = True) -> bool:
    """Before anything is computed: may this run write the files of size ``n``?

    A checkpoint or network file made with other settings is an error naming the setting
    (with ``overwrite``: the checkpoint is deleted and the networks are redone). Returns
    whether finished networks are to be replaced.
    """
    for ckpt in _checkpoints_of(folder.path, n):
        found = load_checkpoint(ckpt, kind=_KIND).settings
        try:
            _check_same(ckpt, found, {**settings, "shard": found.get("shard")}, "checkpoint")
        except ValueError:
            if not overwrite:
                raise
            ckpt.unlink()
            if not quiet:
                logger.info("N=%d: removed %s, made with other settings (--overwrite)", n,
                            ckpt.name)
    replace = False
    for k in range(settings["networks"]):
        status = folder.check(network_path(folder.path, n, k).name, _compared(settings), inputs,
                              legacy=_network_settings_in_file)
        replace = replace or status == "replace"
    return replace


#: Recorded in the settings of runs with several shards per size: how their seeds are made.
SHARDING = "shard seeds v1 (SeedSequence of run seed and shard key)"


def network_groups(networks: int, per_shard: int) -> list[tuple[int, int]]:
    """[start, stop) networks of each shard of one size (the last may be smaller)."""
    return [(a, min(networks, a + per_shard)) for a in range(0, networks, per_shard)]


def learning_shards(sizes, settings_of_size: Callable[[int], dict[str, Any]], reference,
                    per_shard: int, backend: str = "auto") -> list:
    """The shards of a run: per size, its networks in groups of ``per_shard``, each with its
    own seed from the run's seed and the shard's key ([`torch_ising.runs.shards.shard_seed`][]);
    a shard holding all the networks of a size is seeded ``size_seed(seed, N)`` as before."""

    values = np.asarray(reference.values, dtype=np.float64)
    shards = []
    for n in sizes:
        st = settings_of_size(n)
        for a, b in network_groups(st["networks"], per_shard):
            key = shard_key(n, a, b)
            inputs = dict(n_units=int(n), count=int(b - a), steps=int(st["steps"]),
                          sweeps_per_unit=int(st["sweeps_per_unit"]),
                          learning_rate=float(st["learning_rate"]), exact=bool(st["exact"]),
                          dtype=st["dtype"], reference=values, backend=backend)
            updates = (b - a) * st["steps"] * st["sweeps_per_unit"] * n * n
            # a shard of all the networks of a size: seeded as before shards (size_seed), so
            # runs of one shard per size keep their numbers; smaller shards: their own seeds
            whole = (a, b) == (0, st["networks"])
            seed = size_seed(st["seed"], n) if whole else shard_seed(st["seed"], COMMAND, key)
            shards.append(Shard(COMMAND, key, seed,
                                "learn-networks", inputs,
                                0 if st["exact"] else updates))
    return shards


@shard_function("learn-networks")
def learn_shard(*, seed: int, n_units: int, count: int, steps: int, sweeps_per_unit: int,
                learning_rate: float, exact: bool, dtype: str, reference: np.ndarray,
                backend: str = "auto", device: torch.device | str = "cpu",
                checkpoint: Path | None = None, checkpoint_every: int = 10,
                settings: dict[str, Any] | None = None, progress: bool = False,
                status: list | None = None) -> dict[str, np.ndarray]:
    """Learn ``count`` networks of ``n_units`` from h = J = 0 (one shard): the generator is
    seeded ``seed``; it draws the references from ``reference`` (P(c) values), then the
    chains. Returns h (c, N), J (c, N, N) upper-triangular, references, fit_error
    (c, steps), means and correlations. In this process it may keep a ``checkpoint``
    (every ``checkpoint_every`` steps; resumed when present; ``settings``: what it records
    and is checked against)."""

    n, m = int(n_units), int(count)
    dt, device = DTYPES[dtype], torch.device(device)
    settings = dict(settings or {})
    if checkpoint is not None and Path(checkpoint).is_file():
        learner, errors = _restore(Path(checkpoint), settings, dt, device, backend, m, n)
        what = f"resumed at step {learner.step_count}"
    else:
        gen = torch.Generator(device=device).manual_seed(int(seed))
        refs = ReferenceCorrelations(reference).sample_sorted(m, n, gen, dtype=dt,
                                                              device=device)
        learner = CriticalLearner(IsingParams.zeros(m, fully_connected(n), dt, device), refs,
                                  learning_rate=learning_rate,
                                  sweeps_per_step=sweeps_per_unit * n, exact=exact,
                                  generator=gen, backend=backend)
        errors = []
        what = "trained"
    if status is not None:
        status.append(what)
    bar = tqdm(total=steps, initial=learner.step_count, desc=f"learn N={n}",
               disable=not progress, unit="step")
    t0 = time.perf_counter()

    def after_step(lrn: CriticalLearner, err: torch.Tensor) -> None:
        errors.append(err.detach().cpu().numpy())
        bar.update(1)
        bar.set_postfix(fit_error=f"{float(err.mean()):.4f}")
        if checkpoint is not None and lrn.step_count % checkpoint_every == 0 \
                and lrn.step_count < steps:
            _save_checkpoint(Path(checkpoint), lrn, errors, settings)

    try:
        learner.run(steps - learner.step_count, callback=after_step)
    except LearningDivergedError as exc:
        where = f"; start over in a new --out (or delete {checkpoint})" if checkpoint else ""
        raise LearningDivergedError(f"N={n}, {exc}{where}") from None
    finally:
        bar.close()
    out = {"h": learner.params.h, "J": learner.params.to_upper_triangular(),
           "references": learner.references,
           "fit_error": (np.stack(errors, axis=1) if errors else np.zeros((m, 0))),
           "wall_s": np.float64(time.perf_counter() - t0)}
    if learner.last_means is not None:
        out["means"], out["correlations"] = learner.last_means, learner.last_correlations
    return {k: (v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v))
            for k, v in out.items()}


class _LearnHere:
    """Runs learning shards one after another in this process, on ``device``, each keeping
    its checkpoint in the output folder (what makes an in-process run resumable mid-shard)."""

    description = "in-process"
    dashboard = None
    workers = 1

    def __init__(self, out: Path, device: torch.device, checkpoint_every: int,
                 settings_of_size: Callable[[int], dict[str, Any]], progress: bool) -> None:
        self.out, self.device, self.every = out, device, checkpoint_every
        self.settings_of_size, self.progress = settings_of_size, progress
        self.status: dict[str, str] = {}

    def checkpoint(self, shard) -> Path:
        inp = shard.inputs
        n, networks = inp["n_units"], self.settings_of_size(inp["n_units"])["networks"]
        a = int(shard.key.rsplit("-net", 1)[1].split("-")[0])
        return group_checkpoint_path(self.out, n, a, a + inp["count"], networks)

    def run(self, shards, on_result) -> None:
        for shard in shards:
            ckpt, said = self.checkpoint(shard), []
            settings = dict(self.settings_of_size(shard.inputs["n_units"]), shard=shard.key)
            result = learn_shard(seed=shard.seed, **dict(shard.inputs), device=self.device,
                                 checkpoint=ckpt, checkpoint_every=self.every,
                                 settings=settings, progress=self.progress, status=said)
            # cached (on_result) before its checkpoint goes
            on_result(shard, result)
            ckpt.unlink(missing_ok=True)
            self.status[shard.key] = said[0] if said else "trained"

    def close(self) -> None:
        pass


