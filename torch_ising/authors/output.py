"""The output side of converting the authors' data: the layout folder, its README, the summary.

One job: everything about ``--out`` of ``torch-ising authors-data``. Which names the layout
holds (so a previous conversion's files can be told from a user's own), whether the folder
may take a planned conversion ([`prepare_out`][]: identical files are kept, other data is
refused unless ``overwrite``), writing each file atomically ([`write_output`][]), the
folder's README ([`readme_text`][]) and the [`ConversionSummary`][] the command prints.
What is converted, and the checks, are [`torch_ising.authors.convert`][]'s.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torch_ising.authors.archive import AuthorsDataError
from torch_ising._utils.io import (
    atomic_write,
    save_npz_atomic,
    sweep_temporary_files,
    write_text_atomic,
)

__all__ = ["ConversionSummary", "OUT_FOLDERS", "README_NAME", "MAX_LISTED", "prepare_out",
           "write_output", "readme_text"]

# What the output folder may hold: names this module writes (used to tell a previous
# conversion's files from anything else a user keeps there).
OUT_FOLDERS = ("lattice-correlations", "isolated-networks", "mountain-car", "acrobot")
_OUT_NAME = {"lattice-correlations": re.compile(r"^run-[ab]\.npy$"),
             "isolated-networks": re.compile(r"^n\d+-net\d+\.npz$"),
             "mountain-car": re.compile(r"^nh\d+-agent\d+\.npz$"),
             "acrobot": re.compile(r"^nh\d+-agent\d+\.npz$")}
README_NAME = "README.md"
MAX_LISTED = 20   # errors / skipped files listed by name before "... and N more"


@dataclass
class ConversionSummary:
    """What [`torch_ising.authors.convert.convert_authors_repository`][] found and wrote.

    Attributes:
        source: the ``--from`` path; ``kind``: "folder", "zip" or "tar".
        out: the output folder (absolute).
        counts: output folder -> number of files converted into it (0 when none).
        sizes: output folder -> {N_h (agents) or N (networks): sorted indices K}.
        lattice: "run-a"/"run-b" -> the source file it came from.
        notes: remarks worth reading (identical copies, replaced or removed files).
        skipped: (source file, why) for every data-like file not converted.
        other_files: number of other files (code, figures, text) ignored.
        written / unchanged / removed: output files written, already identical, and stale
            files of an older conversion removed (``overwrite`` only).
    """

    source: str
    kind: str
    out: Path
    counts: dict[str, int] = field(default_factory=dict)
    sizes: dict[str, dict[int, list[int]]] = field(default_factory=dict)
    lattice: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    other_files: int = 0
    written: int = 0
    unchanged: int = 0
    removed: list[str] = field(default_factory=list)

    @property
    def export_line(self) -> str:
        """The shell line that points the library at the converted folder."""
        return f"export TORCH_ISING_REFERENCE_DATA={shlex.quote(str(self.out))}"

    def format(self) -> str:
        """A human-readable account: counts per folder, skipped files, how to use it."""
        lines = [f"Converted the authors' data from {self.source} ({self.kind}) into {self.out}:"]
        for folder in OUT_FOLDERS:
            n = self.counts.get(folder, 0)
            what = _describe(folder, self.sizes.get(folder, {}), self.lattice)
            lines.append(f"  {folder + '/':<22} {n:5d} file{'s' if n != 1 else ' '}  {what}")
        lines.append(f"{self.written} file(s) written, {self.unchanged} already identical"
                     + (f", {len(self.removed)} stale file(s) removed" if self.removed else ""))
        lines += [f"Note: {n}" for n in self.notes]
        if self.skipped or self.other_files:
            lines.append("Skipped (not converted):")
            lines += [f"  {name}: {why}" for name, why in self.skipped[:MAX_LISTED]]
            if len(self.skipped) > MAX_LISTED:
                lines.append(f"  ... and {len(self.skipped) - MAX_LISTED} more data files")
            if self.other_files:
                lines.append(f"  {self.other_files} other file(s) (code, figures, text): not "
                             f"part of the data")
        lines += ["To use it:", f"  {self.export_line}",
                  f"  (or pass --reference-data {shlex.quote(str(self.out))} to torch-ising "
                  f"reproduce)"]
        return "\n".join(lines)


def _same_content(path: Path, arrays: dict[str, np.ndarray]) -> bool:
    """Whether ``path`` already holds exactly ``arrays`` (keys, dtypes, values)."""
    try:
        if "" in arrays:
            old = np.load(path, allow_pickle=False)
            new = arrays[""]
            return (isinstance(old, np.ndarray) and old.dtype == new.dtype
                    and np.array_equal(old, new))
        with np.load(path, allow_pickle=False) as data:
            if list(data.files) != list(arrays):
                return False
            return all(data[k].dtype == v.dtype and np.array_equal(data[k], v)
                       for k, v in arrays.items())
    except Exception:   # unreadable or foreign: not the same data
        return False


def readme_text(summary: ConversionSummary) -> str:
    """The output folder's README (deterministic: no paths, no dates, so reruns compare)."""
    def row(folder: str, contents: str) -> str:
        return (f"| `{folder}/` | {summary.counts.get(folder, 0)}: "
                f"{_describe(folder, summary.sizes.get(folder, {}), summary.lattice)} | "
                f"{contents} |")
    return "\n".join([
        "# The authors' published data (for tests and comparisons only)", "",
        "Converted by `torch-ising authors-data` from the paper's public repository (Aguilera & "
        "Bedia 2018), licensed GPL-3.0. Renamed and repacked as plain `.npz`/`.npy` (no pickles). "
        "Do not copy these files into other projects' test fixtures.", "",
        "| folder | files | contents |", "|---|---|---|",
        row("lattice-correlations", "independent estimates of P(c): the connected correlations "
            "C_ij (i<j, row-major over the sites, site = x + L y) of the periodic lattice at "
            "beta_c (see the protocol: reference correlations)"),
        row("isolated-networks", "`h` (N,), `J` (N, N) upper-triangular: the isolated networks "
            "after critical learning (see the protocol: critical learning)"),
        row("mountain-car", "`h` (N,), `J` (N, N) upper-triangular, `m_target` (N,), "
            "`c_reference` (N, N-1) rows sorted decreasing; units ordered 4 sensors, N_h "
            "hidden, 2 motors; N = N_h + 6"),
        row("acrobot", "as `mountain-car/`"), "",
        "Energy convention for all of them: E(s) = -sum_i h_i s_i - sum_{i<j} J_ij s_i s_j.", ""])


def prepare_out(out: Path, plan: dict[str, dict[str, np.ndarray] | str], overwrite: bool,
                 summary: ConversionSummary) -> list[str]:
    """Check ``out`` against ``plan``; returns the planned files still to be written.

    Without ``overwrite`` the folder must hold nothing but files identical to the planned
    ones (a rerun, or an interrupted run, which then continues). With ``overwrite`` differing
    planned files are replaced and an older conversion's other files in the layout folders are
    removed; anything else is left untouched. Leftover temporary files of an interrupted run
    are removed either way (``torch_ising._utils.io.sweep_temporary_files``).
    """
    if out.exists() and not out.is_dir():
        raise AuthorsDataError(f"--out {out}: exists and is not a folder")
    sweep_temporary_files(out, depth=1)
    todo, different, foreign, stale = [], [], [], []
    for rel, content in plan.items():
        path = out / rel
        if not path.exists():
            todo.append(rel)
        elif (path.read_text(errors="replace") == content if isinstance(content, str)
              else _same_content(path, content)):
            summary.unchanged += 1
        else:
            todo.append(rel)
            different.append(rel)
    if out.is_dir():
        for path in sorted(p for p in out.rglob("*") if not p.is_dir()):
            rel = path.relative_to(out).as_posix()
            if rel in plan or path.name.startswith("."):
                continue  # dot files: the folder guard's lock and manifest, live temporaries
            parent = path.parent.relative_to(out).as_posix()
            ours = (parent == "." and path.name == README_NAME) or (
                parent in _OUT_NAME and _OUT_NAME[parent].match(path.name) is not None)
            if ours:
                stale.append(rel)
            else:
                foreign.append(rel)
    if (different or stale or foreign) and not overwrite:
        reasons = ([f"{r}: holds different data" for r in different]
                   + [f"{r}: not part of this conversion" for r in stale + foreign])
        shown = reasons[:5] + ([f"... and {len(reasons) - 5} more"] if len(reasons) > 5 else [])
        raise AuthorsDataError(f"--out {out} already holds other data ("
                               + "; ".join(shown) + "); pass --overwrite to replace it, or "
                               "choose a new folder")
    if overwrite:
        for rel in stale:
            (out / rel).unlink()
        summary.removed = stale
        if different:
            summary.notes.append(f"--overwrite: replaced {len(different)} file(s) that held "
                                 f"other data (first: {different[0]})")
        if stale:
            summary.notes.append(f"--overwrite: removed {len(stale)} file(s) of an older "
                                 f"conversion (first: {stale[0]})")
        if foreign:
            summary.notes.append(f"{len(foreign)} other file(s) in {out} left untouched "
                                 f"(first: {foreign[0]})")
    return todo


def write_output(out: Path, rel: str, content: dict[str, np.ndarray] | str) -> None:
    """Write ``content`` atomically to ``out / rel``: text as is, ``{"": array}`` as a plain
    ``.npy``, any other mapping as a compressed ``.npz`` without settings (the shared layout)."""
    path = out / rel
    if isinstance(content, str):
        write_text_atomic(path, content)
    elif "" in content:
        with atomic_write(path, "wb") as fh:
            np.save(fh, content[""], allow_pickle=False)
    else:
        save_npz_atomic(path, content)   # compressed, no settings: the shared layout's form


def _describe(folder: str, sizes: dict[int, list[int]], lattice: dict[str, str]) -> str:
    """E.g. "N_h = 1-64 (64 sizes), 10 agents each (K = 0-9)"."""
    if not sizes:
        return "none found"
    if folder == "lattice-correlations":
        sites = next(iter(sizes))
        runs = ", ".join(f"{tag} <- {src}" for tag, src in sorted(lattice.items()))
        return f"{sites} sites, {sites * (sites - 1) // 2:,} values each; {runs}"
    label, what = (("N", "networks") if folder == "isolated-networks" else ("N_h", "agents"))
    keys = sorted(sizes)
    counts = {len(v) for v in sizes.values()}
    per = (f"{counts.pop()} {what} each" if len(counts) == 1
           else f"{min(len(v) for v in sizes.values())}-{max(len(v) for v in sizes.values())} "
                f"{what} per size")
    return f"{label} = {_ranges(keys)} ({len(keys)} size{'s' if len(keys) != 1 else ''}), {per}"


def _ranges(values: list[int]) -> str:
    """[1, 2, 3, 5] -> "1-3, 5"."""
    parts, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            parts.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ", ".join(parts)
