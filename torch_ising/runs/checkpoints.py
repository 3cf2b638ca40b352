"""Checkpoint files: save and resume a run's state, refusing files of other runs.

One job: the file side of resuming. Each resumable run (isolated learning, embodied
training, the lattice protocol) keeps its state in a plain ``.npz`` archive written
atomically by `torch_ising._utils.io.save_npz_atomic` (never pickles), with its settings as
JSON. This module holds what they all need around that:

* a tag in the settings that says which kind of checkpoint a file is
  ([`CheckpointKind`][]: ``settings[key] == value``), so a foreign file is refused
  instead of being misread;
* [`save_checkpoint`][] / [`load_checkpoint`][], the latter returning a
  [`Checkpoint`][] whose [`check_shapes`][Checkpoint.check_shapes], [`integer`][Checkpoint.integer]
  and [`generator`][Checkpoint.generator] check the arrays, every error naming the file;
* [`check_same_settings`][]: a ValueError naming every setting in which the checkpoint
  differs from the run asked for (resuming with other settings would silently mix two runs);
* [`generator_array`][] / [`restore_generator`][]: a ``torch.Generator``'s state as a
  1-D uint8 array and back, so a resumed run draws the numbers the uninterrupted one would.

The layout of each file (array names, the tag's key and value, the other settings) stays
the caller's: the utility only adds the tag and, when asked, ``generator_state``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Collection, Iterable, Mapping

import numpy as np
import torch

from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of

__all__ = ["CheckpointKind", "Checkpoint", "save_checkpoint", "load_checkpoint",
           "check_same_settings", "differing_settings", "generator_array",
           "restore_generator", "GENERATOR_KEY"]

#: The array under which `save_checkpoint` stores a generator's state.
GENERATOR_KEY = "generator_state"
_ABSENT = object()  # a setting one side does not record (unlike a recorded null)


@dataclass(frozen=True)
class CheckpointKind:
    """What marks a file as one kind of checkpoint: ``settings[key] == value``.

    The key and value are part of each file format (files already written carry them), so
    they are the caller's, e.g. ``CheckpointKind("kind", "checkpoint", "a learn-networks
    checkpoint")``. ``name``: how errors call such a file, article included.
    """

    key: str
    value: str
    name: str


@dataclass(frozen=True)
class Checkpoint:
    """A checkpoint as read back: its ``arrays`` (``settings_json`` removed), its
    ``settings`` (the kind's tag removed: it has been checked) and the ``path`` it came from,
    which every error raised by the methods names."""

    path: Path
    arrays: dict[str, np.ndarray]
    settings: dict[str, Any]

    def check_shapes(self, shapes: Mapping[str, tuple[int, ...]], *, context: str = "") -> None:
        """FileFormatError unless each array in ``shapes`` has its expected shape.

        Arrays absent from the file are skipped (optional ones; ``required`` of
        [`load_checkpoint`][] is what demands presence). ``context`` is appended to the
        message (e.g. "for acrobot", what the expected shape comes from).
        """
        for key, shape in shapes.items():
            if key in self.arrays and self.arrays[key].shape != tuple(shape):
                raise FileFormatError(f"{self.path}: {key} has shape {self.arrays[key].shape}, "
                                      f"expected {tuple(shape)}" + (f" {context}" if context
                                                                     else ""))

    def integer(self, key: str) -> int:
        """The integer scalar ``arrays[key]`` (a counter such as the step), else
        FileFormatError: a float or an array there means the file was not written by us."""
        arr = self.arrays[key]
        if arr.ndim != 0 or arr.dtype.kind not in "iu":
            raise FileFormatError(f"{self.path}: {key} must be an integer scalar, got dtype "
                                  f"{arr.dtype} shape {arr.shape}")
        return int(arr)

    def generator(self, device: torch.device | str | None = None,
                  key: str = GENERATOR_KEY) -> torch.Generator:
        """A new generator on ``device`` (default CPU) in the state stored under ``key``."""
        return restore_generator(self.path, self.arrays[key], device)


def generator_array(generator: torch.Generator) -> np.ndarray:
    """The state of ``generator`` as a 1-D uint8 array (a plain array: no pickle needed)."""
    # get_state is a CPU ByteTensor even for a CUDA generator; .cpu() and the cast keep that
    # true whatever torch version or device, so the file's dtype never varies.
    return generator.get_state().cpu().numpy().astype(np.uint8)


def restore_generator(path: str | os.PathLike, array: np.ndarray,
                      device: torch.device | str | None = None) -> torch.Generator:
    """A new ``torch.Generator`` on ``device`` in the state ``array`` (see
    [`generator_array`][]), read from ``path``, which any FileFormatError names.

    The array must be 1-D uint8, what ``get_state`` gives: anything else is refused rather
    than cast, since a cast state would restore without error and draw other numbers. A
    state from another device type (CPU vs CUDA states differ in size) is refused too.
    """
    device = torch.device(device or "cpu")
    array = np.asarray(array)
    if array.dtype != np.uint8 or array.ndim != 1:
        raise FileFormatError(f"{path}: {GENERATOR_KEY} must be a 1-D uint8 array (what "
                              f"torch.Generator.get_state gives), got {array.dtype} "
                              f"shape {array.shape}")
    generator = torch.Generator(device=device)
    try:
        # a copy: from_numpy shares memory, and set_state must not see the array change
        generator.set_state(torch.from_numpy(np.array(array, dtype=np.uint8, copy=True)))
    except (RuntimeError, ValueError, TypeError) as exc:
        raise FileFormatError(f"{path}: {GENERATOR_KEY} cannot be restored on {device} "
                              f"({exc})") from exc
    return generator


def save_checkpoint(path: str | os.PathLike, arrays: Mapping[str, Any], *,
                    kind: CheckpointKind, settings: Mapping[str, Any],
                    generator: torch.Generator | None = None) -> Path:
    """Write ``arrays`` and ``settings`` (plus the kind's tag) to ``path`` atomically.

    ``generator``: also store its state under [`GENERATOR_KEY`][]. Tensors are moved to
    the CPU; object arrays are refused (see `torch_ising._utils.io.save_npz_atomic`): an
    interrupted write leaves the previous checkpoint, never half a file.
    """
    if kind.key in settings:
        raise ValueError(f"settings must not contain the kind's tag {kind.key!r}")
    arrays = dict(arrays)
    if generator is not None:
        arrays[GENERATOR_KEY] = generator_array(generator)
    return save_npz_atomic(path, arrays, settings={**settings, kind.key: kind.value})


def load_checkpoint(path: str | os.PathLike, *, kind: CheckpointKind,
                    required: Iterable[str] = (),
                    shapes: Mapping[str, tuple[int, ...]] | None = None) -> Checkpoint:
    """Read a checkpoint of ``kind`` from ``path`` (pickles disabled, the file untouched).

    Raises FileFormatError naming the file when it is missing, unreadable, not of ``kind``,
    lacks one of the ``required`` arrays, holds an array of non-real numbers, or when an
    array has another shape than ``shapes`` says. Settings are not compared here: see
    [`check_same_settings`][].
    """
    path = Path(path)
    data = load_npz(path, required=tuple(required), real=True)
    try:
        settings = settings_of(data)
    except FileFormatError as exc:  # settings_of cannot know the file's name
        raise FileFormatError(f"{path}: {exc}") from exc
    if not isinstance(settings, dict):
        raise FileFormatError(f"{path}: not {kind.name} (its settings are not a JSON object)")
    found = settings.pop(kind.key, _ABSENT)
    if found != kind.value:
        what = f"no {kind.key!r} recorded" if found is _ABSENT else f"{kind.key} {found!r}"
        raise FileFormatError(f"{path}: not {kind.name} ({what})")
    data.pop("settings_json", None)
    checkpoint = Checkpoint(path, data, settings)
    if shapes:
        checkpoint.check_shapes(shapes)
    return checkpoint


def differing_settings(stored: Mapping[str, Any], expected: Mapping[str, Any], *,
                       free: Collection[str] = ()) -> list[str]:
    """The keys whose values differ between ``stored`` and ``expected``, ``expected``'s
    order first; a key recorded on one side only differs. Keys in ``free`` are skipped."""
    keys = list(expected) + [k for k in stored if k not in expected]
    return [k for k in keys if k not in free
            and stored.get(k, _ABSENT) != expected.get(k, _ABSENT)]


def _shown(settings: Mapping[str, Any], key: str) -> str:
    return repr(settings[key]) if key in settings else "(not recorded)"


def check_same_settings(path: str | os.PathLike, stored: Mapping[str, Any],
                        expected: Mapping[str, Any], *, free: Collection[str] = (),
                        stored_as: str = "checkpoint",
                        problem: str = "was written with other settings",
                        fix: str = "rerun with those settings to continue it, or delete it "
                                   "to start over") -> None:
    """ValueError unless ``stored`` (what ``path`` records) equals ``expected`` (this run).

    The message names ``path`` and each differing key, ``key: checkpoint X vs now Y``
    (``stored_as`` replaces "checkpoint", e.g. "file" for a result file), then ``fix``:
    ``{path} {problem} (...); {fix}``. Keys in ``free`` may differ (e.g. how often to
    checkpoint, or more steps asked for on resume).
    """
    differ = differing_settings(stored, expected, free=free)
    if differ:
        detail = "; ".join(f"{k}: {stored_as} {_shown(stored, k)} vs now {_shown(expected, k)}"
                           for k in differ)
        raise ValueError(f"{path} {problem} ({detail}); {fix}")
