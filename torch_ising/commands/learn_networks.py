"""``torch-ising learn-networks``: critical learning of isolated networks (SPEC 3, paper Fig. 2).

For each size N in ``--sizes``, ``--networks`` fully connected networks start at h = J = 0 and
learn for ``--steps`` steps; each step is estimated from ``--sweeps-per-unit`` * N sweeps of one
persistent chain per network (``--exact``: exact enumeration instead, N <= 20, a noise-free
variant the paper does not use). References (N, N-1) per network are drawn once from P(c)
(``--reference FILE``, default: the shipped lattice distribution).

Output, one file per network, ``OUT/nNN-netK.npz``:
  ``h`` (N,), ``J`` (N, N) upper-triangular (J[i, j] for i < j, the authors' storage; the
  symmetric coupling is J + J^T), ``references`` (N, N-1) rows sorted decreasing,
  ``fit_error`` (steps,) the fit error (:func:`torch_ising.learning.fit_error`) of the
  statistics measured at each step, ``means`` (N,) and ``correlations`` (N, N) raw, from the
  last step's measurement (of the parameters before the last update), and the settings.

Resuming: every ``--checkpoint-every`` steps each size's state (parameters, chain state,
generator state, errors so far) goes atomically to ``OUT/checkpoint-nNN.npz``. Rerunning the
same command continues from there; finished sizes (all network files present) are skipped. A
checkpoint or network file written with other settings is an error and is left untouched;
all of them are checked before anything is computed. The folder is guarded
(torch_ising.output_folder): one run at a time, and its manifest
``OUT/.torch-ising-manifest.json`` records the settings and input hashes behind each network
file. ``--overwrite`` replaces files (and deletes checkpoints) made with other settings.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.exact import MAX_EXACT_UNITS
from torch_ising.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.learning import CriticalLearner, LearningDivergedError, size_seed
from torch_ising.output_folder import OutputFolder, check_memory, command_line
from torch_ising.params import IsingParams
from torch_ising.topology import fully_connected
from torch_ising.validation import check_device

COMMAND = "learn-networks"
# Recorded in the files but free to differ between an interrupted run and its resumption.
_NOT_COMPARED = {"checkpoint_every", "reference"}  # reference: path spelling; sha1 compared
_DTYPES = {"float64": torch.float64, "float32": torch.float32}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``learn-networks`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="critical learning of isolated networks (Fig. 2)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16, 32, 64],
                   help="network sizes N (default: 4 8 16 32 64)")
    p.add_argument("--networks", type=int, default=10, help="networks per size (default 10)")
    p.add_argument("--steps", type=int, default=1000, help="learning steps (default 1000)")
    p.add_argument("--sweeps-per-unit", type=int, default=1000,
                   help="sweeps per learning step, per unit: N * this (default 1000)")
    p.add_argument("--learning-rate", type=float, default=0.01, help="mu (default 0.01)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--exact", action="store_true",
                   help=f"exact statistics by enumeration (N <= {MAX_EXACT_UNITS})")
    p.add_argument("--reference", type=Path, default=None,
                   help="P(c) file (.npz from lattice-correlations or .npy); default: shipped")
    p.add_argument("--checkpoint-every", type=int, default=10,
                   help="steps between checkpoints (default 10)")
    p.add_argument("--dtype", choices=sorted(_DTYPES), default="float64")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    p.add_argument("--backend", default="auto", help="sweep backend (default auto)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace network files and checkpoints made with other settings "
                        "(without it they are an error and left untouched)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _validate(args: argparse.Namespace) -> None:
    if not args.sizes:
        raise ValueError("--sizes needs at least one size")
    for n in args.sizes:
        if n < 2:
            raise ValueError(f"--sizes: every size must be >= 2, got {n}")
        if args.exact and n > MAX_EXACT_UNITS:
            raise ValueError(f"--exact enumerates 2^N states: size {n} exceeds the limit "
                             f"{MAX_EXACT_UNITS}")
    if len(set(args.sizes)) != len(args.sizes):
        raise ValueError(f"--sizes has repeated values: {args.sizes}")
    for name in ("networks", "steps", "sweeps_per_unit", "checkpoint_every"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not (math.isfinite(args.learning_rate) and args.learning_rate > 0):
        raise ValueError(f"--learning-rate must be finite and > 0, got {args.learning_rate}")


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


def _check_same(path: Path, found: dict[str, Any], expected: dict[str, Any]) -> None:
    diff = [f"{k}: file has {found.get(k)!r}, this run {expected.get(k)!r}"
            for k in sorted(set(found) | set(expected))
            if k not in _NOT_COMPARED and found.get(k) != expected.get(k)]
    if diff:
        raise ValueError(f"{path} was written with other settings ({'; '.join(diff)}); "
                         f"use another --out, delete that file to start over, or pass "
                         f"--overwrite")


def memory_estimate(args: argparse.Namespace) -> int:
    """Bytes of the main arrays of the largest size (sizes run one after another): per
    network J (N, N) with the update's temporaries in the run's dtype, the float64
    correlations measured and kept; ``--exact`` adds the 2^N x N table of states and its
    products (one network at a time)."""
    item = 8 if args.dtype == "float64" else 4
    n = max(args.sizes)
    total = args.networks * n * n * (4 * item + 3 * 8)
    if args.exact:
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
        found = _settings_of_file(ckpt)
        if found.get("kind") != "checkpoint":
            raise FileFormatError(f"{ckpt}: not a learn-networks checkpoint")
        try:
            _check_same(ckpt, {k: v for k, v in found.items() if k != "kind"}, settings)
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


def _settings_of_file(path: Path) -> dict[str, Any]:
    """The settings recorded in one of our .npz files, errors naming the file."""
    try:
        return settings_of(load_npz(path))
    except FileFormatError as exc:
        raise FileFormatError(str(exc) if str(path) in str(exc) else f"{path}: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising learn-networks`` from parsed arguments; returns 0."""
    _validate(args)
    device = check_device(args.device)
    reference, ref_settings = _load_reference(args.reference)
    check_memory(memory_estimate(args), f"{args.networks} networks (--networks) of N = "
                 f"{max(args.sizes)} (--sizes){' enumerated (--exact)' if args.exact else ''}",
                 device, fix="use smaller --sizes or fewer --networks (the paper's largest N "
                             "is 64)")
    inputs = {"--reference": args.reference} if args.reference is not None else {}
    with OutputFolder(args.out, command=COMMAND, overwrite=args.overwrite,
                      argv=command_line(args)) as folder:
        plan = {}
        for n in args.sizes:
            settings = {"command": COMMAND, "n_units": n, "networks": args.networks,
                        "steps": args.steps, "sweeps_per_unit": args.sweeps_per_unit,
                        "learning_rate": args.learning_rate, "seed": args.seed,
                        "exact": bool(args.exact), "dtype": args.dtype,
                        "device": device.type, **ref_settings}
            plan[n] = settings, _check_outputs(folder, n, settings, inputs, args.overwrite,
                                               args.quiet)
        for n, (settings, replace) in plan.items():
            t0 = time.perf_counter()
            status = train_size(n, settings, args.out, reference, args, progress=not args.quiet,
                                folder=folder, inputs=inputs, replace=replace)
            if not args.quiet:
                print(f"N={n}: {status} ({time.perf_counter() - t0:.1f} s)")
    return 0


def train_size(n: int, settings: dict[str, Any], out: Path, reference, args: argparse.Namespace,
               progress: bool = True, folder: OutputFolder | None = None,
               inputs: dict[str, Path] | None = None, replace: bool = False) -> str:
    """Learn (or resume, or skip) the networks of one size; returns what was done.

    ``folder``: the guard of ``out``, whose manifest records the network files written;
    ``replace``: redo finished networks (made with other settings, ``--overwrite``).
    """
    m, steps = settings["networks"], settings["steps"]
    finals = [network_path(out, n, k) for k in range(m)]
    ckpt = checkpoint_path(out, n)
    if not replace and all(p.is_file() for p in finals) and not ckpt.is_file():
        for p in finals:
            _check_same(p, _network_settings(load_npz(p)), settings)
        return "already done"
    dtype, device = _DTYPES[settings["dtype"]], torch.device(args.device)
    gen = torch.Generator(device=device).manual_seed(size_seed(settings["seed"], n))
    if ckpt.is_file():
        learner, errors = _restore(ckpt, settings, gen, dtype, device, args.backend)
        status = f"resumed at step {learner.step_count}"
    else:
        refs = reference.sample_sorted(m, n, gen, dtype=dtype, device=device)
        learner = CriticalLearner(IsingParams.zeros(m, fully_connected(n), dtype, device), refs,
                                  learning_rate=settings["learning_rate"],
                                  sweeps_per_step=settings["sweeps_per_unit"] * n,
                                  exact=settings["exact"], generator=gen, backend=args.backend)
        errors = []
        status = "trained"
    bar = tqdm(total=steps, initial=learner.step_count, desc=f"learn N={n}", disable=not progress,
               unit="step")

    def after_step(lrn: CriticalLearner, err: torch.Tensor) -> None:
        errors.append(err.detach().cpu().numpy())
        bar.update(1)
        bar.set_postfix(fit_error=f"{float(err.mean()):.4f}")
        if lrn.step_count % args.checkpoint_every == 0 and lrn.step_count < steps:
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
    b, n = learner.params.batch_size, learner.params.n_units
    arrays = {"h": learner.params.h, "J": learner.params.J, "references": learner.references,
              "state": learner.state, "step": np.asarray(learner.step_count),
              "generator_state": learner.generator.get_state().numpy(),
              "fit_error": (np.stack(errors) if errors else np.zeros((0, b)))}
    if learner.last_means is not None:
        arrays["means"], arrays["correlations"] = learner.last_means, learner.last_correlations
    save_npz_atomic(path, arrays, settings={**settings, "kind": "checkpoint"})


def _restore(path: Path, settings: dict[str, Any], gen: torch.Generator, dtype: torch.dtype,
             device: torch.device, backend: str) -> tuple[CriticalLearner, list[np.ndarray]]:
    data = load_npz(path, required=("h", "J", "references", "state", "step", "generator_state",
                                    "fit_error"), real=True)
    found = settings_of(data)
    if found.get("kind") != "checkpoint":
        raise FileFormatError(f"{path}: not a learn-networks checkpoint")
    found = {k: v for k, v in found.items() if k != "kind"}
    _check_same(path, found, settings)
    m, n = settings["networks"], settings["n_units"]
    try:
        gen.set_state(torch.from_numpy(np.ascontiguousarray(data["generator_state"], np.uint8)))
        t = lambda key: torch.as_tensor(data[key], dtype=dtype, device=device)  # noqa: E731
        params = IsingParams(t("h"), t("J"), fully_connected(n))
        learner = CriticalLearner(params, t("references"),
                                  learning_rate=settings["learning_rate"],
                                  sweeps_per_step=settings["sweeps_per_unit"] * n,
                                  exact=settings["exact"], generator=gen, state=t("state"),
                                  backend=backend)
    except (ValueError, TypeError, RuntimeError) as exc:
        raise FileFormatError(f"{path}: corrupt checkpoint ({exc})") from exc
    if params.batch_size != m:
        raise FileFormatError(f"{path}: holds {params.batch_size} networks, expected {m}")
    learner.step_count = int(data["step"])
    if "means" in data:
        learner.last_means = torch.as_tensor(data["means"], dtype=torch.float64, device=device)
        learner.last_correlations = torch.as_tensor(data["correlations"], dtype=torch.float64,
                                                    device=device)
    errors = list(np.asarray(data["fit_error"], dtype=np.float64).reshape(-1, m))
    if len(errors) != learner.step_count:
        raise FileFormatError(f"{path}: {len(errors)} error rows for step {learner.step_count}")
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
