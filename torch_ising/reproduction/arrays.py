"""The compact arrays a reproduction keeps, from which its report and figures are rebuilt.

Every figure stage of ``torch-ising reproduce`` saves what its figures are drawn from as one
``.npz`` under ``<run folder>/arrays/`` ([`ARRAYS_DIR`][]): ``fig-lattice.npz``,
``fig-isolated.npz``, ``fig-correlations.npz`` and ``figures.npz`` (Figs. 4-8: per-agent
curves of the beta sweeps, rank-frequency curves at log-spaced ranks, trajectories and goal
rates), a few MB for the paper preset. The report step adds ``report-inputs.json``
([`REPORT_INPUTS`][]): the stage summaries, the preset, the stage times, the machine and the
provenance. [`torch_ising.reproduction.rebuild.rebuild_report`][] redraws every figure and
rewrites ``report.md`` and ``results.json`` from these files alone, with no sampling.

Arrays of nested keys are stored flat, the parts joined by ``/``
([`save_arrays`][], [`load_arrays`][]); their labels and small numbers go in the archive's
JSON settings. Files are written atomically and read without pickles.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import fields
from pathlib import Path
from typing import Any
from collections.abc import Mapping

import numpy as np

from torch_ising._utils.io import load_npz, save_npz_atomic, settings_of, write_text_atomic
from torch_ising._utils.validation import InputError
from torch_ising._utils.version import __version__
from torch_ising.reproduction.presets import Preset
from torch_ising.reproduction.report import json_default

__all__ = ["ARRAYS_DIR", "REPORT_INPUTS", "SCHEMA_VERSION", "save_arrays", "load_arrays",
           "stage_arrays_path", "write_report_inputs", "read_report_inputs", "arrays_folder",
           "preset_from_dict", "git_commit", "provenance"]

#: the folder of a run that holds its arrays, relative to the run folder
ARRAYS_DIR = "arrays"
#: the JSON file under [`ARRAYS_DIR`][] with everything else the report is written from
REPORT_INPUTS = "report-inputs.json"
#: the layout of ``results.json`` and of the arrays; raised when either changes
SCHEMA_VERSION = 2


def stage_arrays_path(out: str | Path, stage: str) -> Path:
    """``out/arrays/<stage>.npz``: where stage ``stage`` of the run in ``out`` keeps its arrays."""
    return Path(out) / ARRAYS_DIR / f"{stage}.npz"


def save_arrays(path: str | Path, arrays: Mapping[str, Any], meta: Mapping[str, Any]) -> Path:
    """Write ``arrays`` (flat keys, parts joined by ``/``) and ``meta`` (JSON-ready) to
    ``path`` atomically, with the package version and [`SCHEMA_VERSION`][]."""
    settings = {"schema_version": SCHEMA_VERSION, "version": __version__, "meta": dict(meta)}
    return save_npz_atomic(path, {k: np.asarray(v) for k, v in arrays.items()}, settings)


def load_arrays(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, meta) of a file written by [`save_arrays`][]; an
    ``InputError`` naming the file if it is of
    another schema."""
    data = load_npz(path)
    settings = settings_of(data)
    if settings.get("schema_version") != SCHEMA_VERSION:
        raise InputError(f"{path}: arrays of schema {settings.get('schema_version')!r}, this "
                         f"version reads schema {SCHEMA_VERSION}; rerun the reproduction with "
                         f"this version")
    return {k: v for k, v in data.items() if k != "settings_json"}, settings.get("meta", {})


def write_report_inputs(out: str | Path, inputs: Mapping[str, Any]) -> Path:
    """Write ``out/arrays/report-inputs.json`` (``inputs`` plus the schema version; keys in
    their order, which the report keeps, e.g. the stages' running order)."""
    body = {"schema_version": SCHEMA_VERSION, **inputs}
    return write_text_atomic(Path(out) / ARRAYS_DIR / REPORT_INPUTS,
                             json.dumps(body, indent=1, default=json_default))


def arrays_folder(src: str | Path) -> Path:
    """The arrays folder given a run folder or the arrays folder itself; an
    ``InputError`` naming what is missing."""
    src = Path(src)
    if not src.exists():
        raise InputError(f"{src}: no such folder (give a reproduction's run folder or its "
                         f"{ARRAYS_DIR}/ folder)")
    if not src.is_dir():
        raise InputError(f"{src}: not a folder (give a reproduction's run folder or its "
                         f"{ARRAYS_DIR}/ folder)")
    for folder in (src, src / ARRAYS_DIR):
        if (folder / REPORT_INPUTS).is_file():
            return folder
    raise InputError(f"{src}: no {REPORT_INPUTS} in it or in {src / ARRAYS_DIR}; give the "
                     f"folder of a finished reproduction (made by this version) or its "
                     f"{ARRAYS_DIR}/ folder")


def read_report_inputs(folder: str | Path) -> dict[str, Any]:
    """The report inputs in the arrays folder ``folder`` (see [`arrays_folder`][])."""
    path = Path(folder) / REPORT_INPUTS
    try:
        body = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(body, dict) or body.get("schema_version") != SCHEMA_VERSION:
        got = body.get("schema_version") if isinstance(body, dict) else None
        raise InputError(f"{path}: report inputs of schema {got!r}, this version reads "
                         f"schema {SCHEMA_VERSION}")
    missing = [k for k in ("preset", "whos", "stages", "stage_seconds") if k not in body]
    if missing:
        raise InputError(f"{path}: missing {missing}")
    return body


def preset_from_dict(d: Mapping[str, Any]) -> Preset:
    """The [`Preset`][torch_ising.reproduction.presets.Preset] of ``dataclasses.asdict``
    output read back from JSON (lists become tuples again)."""
    names = {f.name for f in fields(Preset)}
    unknown = sorted(set(d) - names)
    if unknown:
        raise InputError(f"preset: unknown fields {unknown}")
    kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    try:
        return Preset(**kwargs)
    except TypeError as exc:
        raise InputError(f"preset: {exc}") from None


def git_commit(where: str | Path | None = None) -> str | None:
    """The commit of the git checkout the package runs from (``where``: default the
    package's folder), with ``-dirty`` when it has uncommitted changes; None outside one."""
    folder = Path(where) if where is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=folder, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=folder, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    commit = head.stdout.strip()
    return commit + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def provenance(p: Preset, reference_data: Path | None, out: Path) -> dict[str, Any]:
    """What made a run: package version, git commit (None outside a checkout), preset name
    and seed, and the authors' data folder as a path relative to the run folder (never the
    machine's absolute path)."""
    ref: str | None = None
    if reference_data is not None:
        ref = Path(os.path.relpath(Path(reference_data).resolve(),
                                   Path(out).resolve())).as_posix()
    return {"version": __version__, "git_commit": git_commit(), "preset": p.name,
            "seed": p.seed, "reference_data": ref}
