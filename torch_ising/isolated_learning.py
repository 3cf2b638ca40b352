"""Critical learning of isolated networks (SPEC 3, paper Fig. 2), into a guarded folder.

:func:`learn_networks` is the whole run; ``torch-ising learn-networks`` is an argument parser
over it and ``torch-ising reproduce`` calls it directly. For each size N, ``networks`` fully
connected networks start at h = J = 0 and learn for ``steps`` steps; each step is estimated
from ``sweeps_per_unit`` * N sweeps of one persistent chain per network (``exact``: exact
enumeration instead, N <= 20, a noise-free variant the paper does not use). References
(N, N-1) per network are drawn once from P(c) (``reference``: a file; default: the shipped
lattice distribution).

Output, one file per network, ``OUT/nNN-netK.npz``:
  ``h`` (N,), ``J`` (N, N) upper-triangular (J[i, j] for i < j, the authors' storage; the
  symmetric coupling is J + J^T), ``references`` (N, N-1) rows sorted decreasing,
  ``fit_error`` (steps,) the fit error (:func:`torch_ising.learning.fit_error`) of the
  statistics measured at each step, ``means`` (N,) and ``correlations`` (N, N) raw, from the
  last step's measurement (of the parameters before the last update), and the settings.

Resuming: every ``checkpoint_every`` steps each size's state (parameters, chain state,
generator state, errors so far) goes atomically to ``OUT/checkpoint-nNN.npz``. Rerunning the
same call continues from there; finished sizes (all network files present) are skipped. A
checkpoint or network file written with other settings is an error and is left untouched;
all of them are checked before anything is computed.

The folder guard lives here, not in the command: :func:`learn_networks` opens
:class:`torch_ising.output_folder.OutputFolder` on ``out`` itself (one run at a time; the
manifest ``OUT/.torch-ising-manifest.json`` records the settings and input hashes behind each
network file; ``overwrite`` replaces files, and deletes checkpoints, made with other
settings), so every caller, the command line or a library one, gets the same checks. Error
messages name the command-line flags (``--sizes``, ``--overwrite``, ...): the arguments here
carry the same names without the dashes.
"""

from __future__ import annotations

import hashlib
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.checkpoints import (CheckpointKind, check_same_settings, load_checkpoint,
                                     save_checkpoint)
from torch_ising.exact import MAX_EXACT_UNITS
from torch_ising.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.learning import CriticalLearner, LearningDivergedError, size_seed
from torch_ising.output_folder import OutputFolder, check_memory
from torch_ising.params import IsingParams
from torch_ising.topology import fully_connected
from torch_ising.validation import check_device, check_seed

__all__ = ["learn_networks", "train_size", "network_path", "checkpoint_path", "memory_estimate",
           "COMMAND", "DTYPES"]

COMMAND = "learn-networks"
# Recorded in the files but free to differ between an interrupted run and its resumption.
_NOT_COMPARED = {"checkpoint_every", "reference"}  # reference: path spelling; sha1 compared
DTYPES = {"float64": torch.float64, "float32": torch.float32}
# The tag of this command's checkpoints (the layout files already written carry).
_KIND = CheckpointKind("kind", "checkpoint", "a learn-networks checkpoint")
_CHECKPOINT_ARRAYS = ("h", "J", "references", "state", "step", "generator_state", "fit_error")


def _validate(sizes: list[int], networks: int, steps: int, sweeps_per_unit: int,
              checkpoint_every: int, learning_rate: float, exact: bool) -> None:
    if not sizes:
        raise ValueError("--sizes needs at least one size")
    for n in sizes:
        if n < 2:
            raise ValueError(f"--sizes: every size must be >= 2, got {n}")
        if exact and n > MAX_EXACT_UNITS:
            raise ValueError(f"--exact enumerates 2^N states: size {n} exceeds the limit "
                             f"{MAX_EXACT_UNITS}")
    if len(set(sizes)) != len(sizes):
        raise ValueError(f"--sizes has repeated values: {list(sizes)}")
    for name, value in (("networks", networks), ("steps", steps),
                        ("sweeps_per_unit", sweeps_per_unit),
                        ("checkpoint_every", checkpoint_every)):
        if value < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if not (math.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"--learning-rate must be finite and > 0, got {learning_rate}")


def learn_networks(out: str | Path, *, sizes: tuple[int, ...] | list[int] = (4, 8, 16, 32, 64),
                   networks: int = 10, steps: int = 1000, sweeps_per_unit: int = 1000,
                   learning_rate: float = 0.01, seed: int = 0, exact: bool = False,
                   reference: str | Path | None = None, checkpoint_every: int = 10,
                   dtype: str = "float64", device: torch.device | str | None = "cpu",
                   backend: str = "auto", overwrite: bool = False, progress: bool = True,
                   argv: str | None = None, report: Callable[[str], None] | None = None
                   ) -> dict[int, str]:
    """Learn (resume, or skip when done) ``networks`` networks of every size into ``out``.

    Everything is checked before anything is computed: the arguments, the device, the
    memory, and every checkpoint and network file already in ``out`` (see the module
    docstring). ``argv``: the command line the folder's lock names (default: this
    process's); ``progress``: a bar per size; ``report``: called with one line per size
    (what was done, how long it took; ``print`` for the command line). Returns N -> what
    was done ("trained", "resumed at step K", "already done").
    """
    sizes = list(sizes)
    if dtype not in DTYPES:
        raise ValueError(f"--dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    _validate(sizes, networks, steps, sweeps_per_unit, checkpoint_every, learning_rate, exact)
    seed = check_seed(seed)
    device = check_device(device)
    ref, ref_settings = _load_reference(None if reference is None else Path(reference))
    check_memory(memory_estimate(sizes, networks, exact, dtype),
                 f"{networks} networks (--networks) of N = {max(sizes)} (--sizes)"
                 f"{' enumerated (--exact)' if exact else ''}",
                 device, fix="use smaller --sizes or fewer --networks (the paper's largest N "
                             "is 64)")
    out = Path(out)
    inputs = {"--reference": reference} if reference is not None else {}
    statuses: dict[int, str] = {}
    with OutputFolder(out, command=COMMAND, overwrite=overwrite, argv=argv) as folder:
        plan = {}
        for n in sizes:
            settings = {"command": COMMAND, "n_units": n, "networks": networks,
                        "steps": steps, "sweeps_per_unit": sweeps_per_unit,
                        "learning_rate": learning_rate, "seed": seed,
                        "exact": bool(exact), "dtype": dtype,
                        "device": device.type, **ref_settings}
            plan[n] = settings, _check_outputs(folder, n, settings, inputs, overwrite,
                                               not progress)
        for n, (settings, replace) in plan.items():
            t0 = time.perf_counter()
            statuses[n] = train_size(n, settings, out, ref, device=device, backend=backend,
                                     checkpoint_every=checkpoint_every, progress=progress,
                                     folder=folder, inputs=inputs, replace=replace)
            if report is not None:
                report(f"N={n}: {statuses[n]} ({time.perf_counter() - t0:.1f} s)")
    return statuses


def _load_reference(path: Path | None):
    from torch_ising.reference import ReferenceCorrelations
    ref = ReferenceCorrelations.default() if path is None else ReferenceCorrelations.from_file(path)
    digest = hashlib.sha1(np.ascontiguousarray(ref.values).tobytes()).hexdigest()[:16]
    return ref, {"reference": "default" if path is None else str(path), "reference_sha1": digest,
                 "reference_count": len(ref)}


def network_path(out: Path, n: int, k: int) -> Path:
    """Where network k of size N goes: ``OUT/nNN-netK.npz``."""
    return out / f"n{n:02d}-net{k}.npz"


def checkpoint_path(out: Path, n: int) -> Path:
    """Where the checkpoint of one size lives: ``DIR/checkpoint-nNN.npz``."""
    return out / f"checkpoint-n{n:02d}.npz"


def _check_same(path: Path, found: dict[str, Any], expected: dict[str, Any],
                stored_as: str = "file") -> None:
    check_same_settings(path, found, expected, free=_NOT_COMPARED, stored_as=stored_as,
                        fix="use another --out, delete that file to start over, or pass "
                            "--overwrite")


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


def _compared(settings: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in settings.items() if k not in _NOT_COMPARED}


def _network_settings_in_file(path: Path) -> dict[str, Any] | None:
    """The settings a network file records (for files written before the manifest)."""
    try:
        found = _network_settings(load_npz(path))
    except FileFormatError:
        return None
    return _compared(found) if found.get("command") == COMMAND else None


def _check_outputs(folder: OutputFolder, n: int, settings: dict[str, Any],
                   inputs: dict[str, Path], overwrite: bool, quiet: bool = True) -> bool:
    """Before anything is computed: may this run write the files of size ``n``?

    A checkpoint or network file made with other settings is an error naming the setting
    (with ``overwrite``: the checkpoint is deleted and the networks are redone). Returns
    whether finished networks are to be replaced.
    """
    ckpt = checkpoint_path(folder.path, n)
    if ckpt.is_file():
        found = load_checkpoint(ckpt, kind=_KIND).settings
        try:
            _check_same(ckpt, found, settings, "checkpoint")
        except ValueError:
            if not overwrite:
                raise
            ckpt.unlink()
            if not quiet:
                print(f"N={n}: removed {ckpt.name}, made with other settings (--overwrite)")
    replace = False
    for k in range(settings["networks"]):
        status = folder.check(network_path(folder.path, n, k).name, _compared(settings), inputs,
                              legacy=_network_settings_in_file)
        replace = replace or status == "replace"
    return replace


def train_size(n: int, settings: dict[str, Any], out: Path, reference, *,
               device: torch.device, backend: str = "auto", checkpoint_every: int = 10,
               progress: bool = True, folder: OutputFolder | None = None,
               inputs: dict[str, Path] | None = None, replace: bool = False) -> str:
    """Learn (or resume, or skip) the networks of one size; returns what was done.

    ``settings``: what the run records (see :func:`learn_networks`); ``folder``: the guard of
    ``out``, whose manifest records the network files written; ``replace``: redo finished
    networks (made with other settings, ``overwrite``).
    """
    m, steps = settings["networks"], settings["steps"]
    finals = [network_path(out, n, k) for k in range(m)]
    ckpt = checkpoint_path(out, n)
    if not replace and all(p.is_file() for p in finals) and not ckpt.is_file():
        for p in finals:
            _check_same(p, _network_settings(load_npz(p)), settings)
        return "already done"
    dtype, device = DTYPES[settings["dtype"]], torch.device(device)
    if ckpt.is_file():
        learner, errors = _restore(ckpt, settings, dtype, device, backend)
        status = f"resumed at step {learner.step_count}"
    else:
        gen = torch.Generator(device=device).manual_seed(size_seed(settings["seed"], n))
        refs = reference.sample_sorted(m, n, gen, dtype=dtype, device=device)
        learner = CriticalLearner(IsingParams.zeros(m, fully_connected(n), dtype, device), refs,
                                  learning_rate=settings["learning_rate"],
                                  sweeps_per_step=settings["sweeps_per_unit"] * n,
                                  exact=settings["exact"], generator=gen, backend=backend)
        errors = []
        status = "trained"
    bar = tqdm(total=steps, initial=learner.step_count, desc=f"learn N={n}", disable=not progress,
               unit="step")

    def after_step(lrn: CriticalLearner, err: torch.Tensor) -> None:
        errors.append(err.detach().cpu().numpy())
        bar.update(1)
        bar.set_postfix(fit_error=f"{float(err.mean()):.4f}")
        if lrn.step_count % checkpoint_every == 0 and lrn.step_count < steps:
            _save_checkpoint(ckpt, lrn, errors, settings)

    try:
        learner.run(steps - learner.step_count, callback=after_step)
    except LearningDivergedError as exc:
        raise LearningDivergedError(
            f"N={n}, {exc}; the checkpoints of this run hold the diverging parameters, so "
            f"start over in a new --out (or delete {ckpt})") from None
    finally:
        bar.close()
    # Checkpoint the finished state first, so a crash while writing the networks loses nothing.
    _save_checkpoint(ckpt, learner, errors, settings)
    names = [p.name for p in finals]
    if folder is not None:
        folder.claim(names, _compared(settings), inputs)
    _write_networks(out, n, learner, np.stack(errors, axis=1), settings)
    if folder is not None:
        folder.written(names)
    ckpt.unlink()
    return status


def _save_checkpoint(path: Path, learner: CriticalLearner, errors: list[np.ndarray],
                     settings: dict[str, Any]) -> None:
    b = learner.params.batch_size
    arrays = {"h": learner.params.h, "J": learner.params.J, "references": learner.references,
              "state": learner.state, "step": np.asarray(learner.step_count),
              "fit_error": (np.stack(errors) if errors else np.zeros((0, b)))}
    if learner.last_means is not None:
        arrays["means"], arrays["correlations"] = learner.last_means, learner.last_correlations
    save_checkpoint(path, arrays, kind=_KIND, settings=settings, generator=learner.generator)


def _restore(path: Path, settings: dict[str, Any], dtype: torch.dtype, device: torch.device,
             backend: str) -> tuple[CriticalLearner, list[np.ndarray]]:
    ckpt = load_checkpoint(path, kind=_KIND, required=_CHECKPOINT_ARRAYS)
    _check_same(path, ckpt.settings, settings, "checkpoint")
    m, n = settings["networks"], settings["n_units"]
    step = ckpt.integer("step")
    ckpt.check_shapes({"h": (m, n), "J": (m, n, n), "references": (m, n, n - 1),
                       "state": (m, n), "fit_error": (step, m), "means": (m, n),
                       "correlations": (m, n, n)})
    gen = ckpt.generator(device)
    data = ckpt.arrays
    try:
        t = lambda key: torch.as_tensor(data[key], dtype=dtype, device=device)  # noqa: E731
        params = IsingParams(t("h"), t("J"), fully_connected(n))
        learner = CriticalLearner(params, t("references"),
                                  learning_rate=settings["learning_rate"],
                                  sweeps_per_step=settings["sweeps_per_unit"] * n,
                                  exact=settings["exact"], generator=gen, state=t("state"),
                                  backend=backend)
    except (ValueError, TypeError, RuntimeError) as exc:
        raise FileFormatError(f"{path}: corrupt checkpoint ({exc})") from exc
    learner.step_count = step
    if "means" in data:
        learner.last_means = torch.as_tensor(data["means"], dtype=torch.float64, device=device)
        learner.last_correlations = torch.as_tensor(data["correlations"], dtype=torch.float64,
                                                    device=device)
    errors = list(np.asarray(data["fit_error"], dtype=np.float64))
    return learner, errors


def _network_settings(data: dict[str, np.ndarray]) -> dict[str, Any]:
    s = settings_of(data)
    return {k: v for k, v in s.items() if k != "network"}


def _write_networks(out: Path, n: int, learner: CriticalLearner, errors: np.ndarray,
                    settings: dict[str, Any]) -> None:
    """errors: (networks, steps)."""
    upper = learner.params.to_upper_triangular()
    for k in range(learner.params.batch_size):
        arrays = {"h": learner.params.h[k], "J": upper[k], "references": learner.references[k],
                  "fit_error": errors[k]}
        if learner.last_means is not None:
            arrays["means"] = learner.last_means[k]
            arrays["correlations"] = learner.last_correlations[k]
        save_npz_atomic(network_path(out, n, k), arrays, settings={**settings, "network": k})
