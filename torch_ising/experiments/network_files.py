"""The files of isolated learning ([`torch_ising.experiments.isolated_learning`][]): where the
network files and checkpoints of a size or shard live, and how they are written, checked and read
back (through [`torch_ising.runs.checkpoints`][])."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_ising.runs.checkpoints import (
    CheckpointKind,
    check_same_settings,
    load_checkpoint,
    save_checkpoint,
)
from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.learning.learner import CriticalLearner
from torch_ising.runs.output_folder import OutputFolder
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected

COMMAND = "learn-networks"
# Recorded in the files but free to differ between an interrupted run and its resumption.
_NOT_COMPARED = {"checkpoint_every", "reference"}  # reference: path spelling; sha1 compared


def _compared(settings: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in settings.items() if k not in _NOT_COMPARED}


def shard_key(n: int, start: int, stop: int) -> str:
    """The shard of networks [start, stop) of size N: ``nNN-netA-B`` (B = stop - 1)."""
    return f"n{n:02d}-net{start}-{stop - 1}"


_CHECKPOINT_ARRAYS = ("h", "J", "references", "state", "step", "generator_state", "fit_error")
_KIND = CheckpointKind("kind", "checkpoint", "a learn-networks checkpoint")


def _checkpoints_of(out: Path, n: int) -> list[Path]:
    """The checkpoints of size N's shards in ``out``."""
    return sorted(out.glob(f"checkpoint-n{n:02d}.npz")) + \
        sorted(out.glob(f"checkpoint-n{n:02d}-net*.npz"))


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


def _network_settings_in_file(path: Path) -> dict[str, Any] | None:
    """The settings a network file records (for files written before the manifest)."""
    try:
        found = _network_settings(load_npz(path))
    except FileFormatError:
        return None
    return _compared(found) if found.get("command") == COMMAND else None


def group_checkpoint_path(out: Path, n: int, start: int, stop: int, networks: int) -> Path:
    """The checkpoint of one shard: ``checkpoint-nNN.npz`` when it holds all the networks of
    its size (the layout of earlier versions), else ``checkpoint-nNN-netA-B.npz``."""
    if start == 0 and stop == networks:
        return checkpoint_path(out, n)
    return out / f"checkpoint-{shard_key(n, start, stop)}.npz"


def _write_size(out: Path, n: int, shards: list, results: list[dict[str, np.ndarray]],
                settings: dict[str, Any], folder: OutputFolder | None,
                inputs: dict[str, Path] | None) -> None:
    """Merge the shards of size N (in shard order: networks in file order) into its files."""
    names = [network_path(out, n, k).name for k in range(settings["networks"])]
    if folder is not None:
        folder.claim(names, _compared(settings), inputs)
    k = 0
    for res in results:
        for i in range(res["h"].shape[0]):
            arrays = {key: res[key][i] for key in ("h", "J", "references", "fit_error",
                                                   "means", "correlations") if key in res}
            save_npz_atomic(network_path(out, n, k), arrays, settings={**settings, "network": k})
            k += 1
    if folder is not None:
        folder.written(names)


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
             backend: str, m: int, n: int) -> tuple[CriticalLearner, list[np.ndarray]]:
    ckpt = load_checkpoint(path, kind=_KIND, required=_CHECKPOINT_ARRAYS)
    _check_same(path, ckpt.settings, settings, "checkpoint")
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

