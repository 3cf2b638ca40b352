"""Converting the paper's public repository into the reference-data layout
([protocol: the authors' data][authors-data]).

The authors publish their networks, agents and lattice correlations in their own repository,
as ``.npz``/``.npy`` files named after the runs that made them. This module reads a clone of
it (a folder) or a zip / tar(.gz) archive of it and writes the layout that
``TORCH_ISING_REFERENCE_DATA`` points at ([`torch_ising.authors.networks`][] reads it):

- ``Network/correlations-ising2D-size{S}.npy`` -> ``lattice-correlations/run-a.npy`` (the
  ``Acrobot/`` copy is the same run: it is compared with it and not written twice);
- ``Mountain-Car/correlations-ising2D-size{S}.npy`` (a second, independent run) ->
  ``lattice-correlations/run-b.npy``;
- ``Network/files/mode_MonteCarlo-size_{N}-ind_{K}.npz`` (``h``, ``J``) ->
  ``isolated-networks/nNN-netK.npz``;
- ``Mountain-Car/files/network-size_{N}-sensors_4-motors_2-T_5000-Iterations_1000-ind_{K}.npz``
  -> ``mountain-car/nhNN-agentK.npz`` (N_h = N - 6), and the same names under ``Acrobot/files/``
  -> ``acrobot/nhNN-agentK.npz``.

Agent files rename ``m1`` -> ``m_target`` (N,) and ``Cint`` -> ``c_reference`` (N, N-1);
``h`` (N,) and ``J`` (N, N) upper-triangular are copied. S sites give S (S - 1) / 2 lattice
values (79,800 for the paper's S = 400). Everything is read with ``allow_pickle=False``: a file
that would need pickles is reported by name and never unpickled (the repository's
``Network/parameters.npz`` is such a file and is skipped). Every input is checked (keys,
shapes, finiteness, triangularity, the embodied coupling mask, sorted references) before
anything is written, and files are written atomically.

This module's one job is the conversion itself: recognising the repository's files by name,
checking their contents and planning the output. Reading the source (folders, zip and tar
entries, pickle-free loading) is [`torch_ising.authors.archive`][]'s; the output folder
(what it may hold, writing, its README, [`ConversionSummary`][]) is
[`torch_ising.authors.output`][]'s. The public names stay importable from here
(``ConversionSummary`` lives in [`torch_ising.authors.output`][], ``AuthorsDataError`` in
[`torch_ising.authors.archive`][]).
"""

from __future__ import annotations

import math
import os
import re
import tarfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Iterable

import numpy as np

from torch_ising.authors.archive import (
    ArchiveEntry,
    AuthorsDataError,
    load_array,
    load_arrays,
    needs_pickles,
    source_entries,
)
from torch_ising.authors.output import (
    MAX_LISTED,
    OUT_FOLDERS,
    README_NAME,
    ConversionSummary,
    prepare_out,
    readme_text,
    write_output,
)
from torch_ising.model.topology import embodied

__all__ = ["convert_authors_repository", "N_SENSORS", "N_MOTORS"]

N_SENSORS = 4   # the paper's agents: 4 sensor units first ...
N_MOTORS = 2    # ... and 2 motor units last (see the protocol: embodied agents)

# The repository's folders; an archive may wrap them in one top folder (GitHub's "repo-main/").
_TOP = ("Mountain-Car", "Acrobot", "Network")
_ENV_OF = {"Mountain-Car": "mountain-car", "Acrobot": "acrobot"}
# Positive integers without leading zeros, so that two names cannot map to one output file.
_INT = r"(0|[1-9]\d*)"
_AGENT_NAME = re.compile(rf"^network-size_{_INT}-sensors_{_INT}-motors_{_INT}-T_{_INT}-"
                         rf"Iterations_{_INT}-ind_{_INT}\.npz$")
_AGENT_PREFIX = "network-size_"
_AGENT_SETTINGS = {"sensors": N_SENSORS, "motors": N_MOTORS, "T": 5000, "Iterations": 1000}
_NETWORK_NAME = re.compile(rf"^mode_MonteCarlo-size_{_INT}-ind_{_INT}\.npz$")
_NETWORK_PREFIX = "mode_MonteCarlo-"
_LATTICE_NAME = re.compile(rf"^correlations-ising2D-size{_INT}\.npy$")
_LATTICE_PREFIX = "correlations-ising2D-size"
_PICKLED = "Network/parameters.npz"   # known to hold pickled objects: never opened for data


# ----- the source's layout ------------------------------------------------------------------
def _find_root(entries: list[ArchiveEntry], source: str) -> tuple[str, ...]:
    """The path prefix that holds Mountain-Car/, Acrobot/ and Network/ (one, or an error)."""
    roots: set[tuple[str, ...]] = set()
    for e in entries:
        for i, part in enumerate(e.parts[:-1]):
            if part in _TOP:
                rest = e.parts[i + 1:]
                if (len(rest) == 2 and rest[0] == "files") or (
                        len(rest) == 1 and rest[0].startswith(_LATTICE_PREFIX)):
                    roots.add(e.parts[:i])
    if not roots:
        raise AuthorsDataError(
            f"{source}: no Mountain-Car/, Acrobot/ or Network/ folder with data found; pass a "
            f"clone (or zip / tar archive) of the paper's public repository")
    if len(roots) > 1:
        shown = sorted("/".join(r) or "." for r in roots)
        raise AuthorsDataError(f"{source}: holds several copies of the repository ({shown}); "
                               f"pass one of them")
    return roots.pop()


# ----- checks -------------------------------------------------------------------------------
def _float_array(name: str, key: str, arr: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``arr`` as float64 after checking its dtype, ``shape`` and finiteness."""
    if arr.dtype.kind not in "fiu":   # no bool, complex, strings or objects
        raise AuthorsDataError(f"{name}: {key} has dtype {arr.dtype}; expected real numbers")
    if arr.shape != shape:
        raise AuthorsDataError(f"{name}: {key} has shape {arr.shape}; expected {shape}")
    out = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.isfinite(out).all():
        bad = np.argwhere(~np.isfinite(out))[0]
        raise AuthorsDataError(f"{name}: {key} holds NaN or inf (first at index "
                               f"{tuple(int(i) for i in bad)})")
    return out


def _check_upper(name: str, J: np.ndarray) -> None:
    # The authors store J_ij for i < j only; anything on or below the diagonal would be
    # double-counted or be a self-coupling once symmetrised.
    low = np.argwhere(np.tril(J) != 0)
    if low.size:
        i, j = (int(x) for x in low[0])
        raise AuthorsDataError(f"{name}: J is not upper-triangular: J[{i}, {j}] = "
                               f"{float(J[i, j])!r} (entries on and below the diagonal must "
                               f"be 0)")


def _role(unit: int, n: int) -> str:
    if unit < N_SENSORS:
        return "sensor"
    return "motor" if unit >= n - N_MOTORS else "hidden"


def _check_agent(name: str, n: int, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """An agent's arrays as the layout stores them, after every check (N = N_h + 6)."""
    h = _float_array(name, "h", arrays["h"], (n,))
    J = _float_array(name, "J", arrays["J"], (n, n))
    m1 = _float_array(name, "m1", arrays["m1"], (n,))
    cint = _float_array(name, "Cint", arrays["Cint"], (n, n - 1))
    _check_upper(name, J)
    # Only sensor-hidden, hidden-hidden and hidden-motor couplings exist (see the protocol:
    # embodied agents).
    allowed = embodied(n - N_SENSORS - N_MOTORS, N_SENSORS, N_MOTORS).coupling_mask.numpy()
    bad = np.argwhere(np.triu(~allowed, 1) & (J != 0))
    if bad.size:
        i, j = (int(x) for x in bad[0])
        raise AuthorsDataError(
            f"{name}: forbidden coupling J[{i}, {j}] = {float(J[i, j])!r} between "
            f"{_role(i, n)} {i} and {_role(j, n)} {j} ({len(bad)} nonzero; sensor-sensor, "
            f"sensor-motor and "
            f"motor-motor couplings must be 0)")
    if np.any(h[:N_SENSORS] != 0):
        raise AuthorsDataError(f"{name}: sensor fields h[:{N_SENSORS}] = {h[:N_SENSORS]} "
                               f"must be 0 (they are not learned)")
    unsorted = np.flatnonzero(np.any(np.diff(cint, axis=1) > 0, axis=1))
    if unsorted.size:
        raise AuthorsDataError(f"{name}: Cint row {int(unsorted[0])} is not sorted decreasing "
                               f"({unsorted.size} such rows); each unit's reference "
                               f"correlations must be ranked")
    return {"h": h, "J": J, "m_target": m1, "c_reference": cint}


def _check_network(name: str, n: int, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """An isolated network's ``h`` (N,) and ``J`` (N, N) upper-triangular, checked."""
    h = _float_array(name, "h", arrays["h"], (n,))
    J = _float_array(name, "J", arrays["J"], (n, n))
    _check_upper(name, J)
    return {"h": h, "J": J}


def _check_lattice(name: str, sites: int, arr: np.ndarray) -> np.ndarray:
    """The S (S - 1) / 2 connected correlations of an S-site lattice, checked, float64."""
    side = math.isqrt(sites)
    if side < 2 or side * side != sites:
        raise AuthorsDataError(f"{name}: size{sites} is not a square lattice of at least 2x2 "
                               f"sites")
    values = _float_array(name, "the array", arr, (sites * (sites - 1) // 2,))
    # Connected correlations of +-1 spins lie in [-1, 1]; anything else is not this data.
    if np.abs(values).max(initial=0.0) > 1.0:
        raise AuthorsDataError(f"{name}: correlations outside [-1, 1] (max |c| = "
                               f"{float(np.abs(values).max())!r})")
    return values


# ----- classification -----------------------------------------------------------------------
@dataclass
class _Plan:
    """What will be written: output path (relative) -> arrays (an .npy holds key "")."""

    files: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    origin: dict[str, str] = field(default_factory=dict)    # output path -> source display
    sizes: dict[str, dict[int, list[int]]] = field(default_factory=dict)
    lattice: dict[str, tuple[int, np.ndarray, str]] = field(default_factory=dict)  # top folder

    def add(self, target: str, arrays: dict[str, np.ndarray], display: str, folder: str,
            size: int, index: int) -> None:
        if target in self.files:
            raise AuthorsDataError(f"{display} and {self.origin[target]} both convert to "
                                   f"{target}")
        self.files[target] = arrays
        self.origin[target] = display
        self.sizes.setdefault(folder, {}).setdefault(size, []).append(index)


def _classify(entries: Iterable[ArchiveEntry], root: tuple[str, ...], summary: ConversionSummary
              ) -> _Plan:
    """Check every data file under ``root`` into a `_Plan`; all errors at once."""
    plan = _Plan()
    errors: list[str] = []
    for e in entries:
        if e.parts[:len(root)] != root or len(e.parts) <= len(root):
            summary.other_files += 1
            continue
        rel = e.parts[len(root):]
        rel_s = "/".join(rel)
        try:
            if not _classify_one(e, rel, rel_s, plan, summary):
                if rel[-1].endswith((".npz", ".npy")):
                    summary.skipped.append((rel_s, "not part of the reference-data layout"))
                else:
                    summary.other_files += 1
        except AuthorsDataError as exc:
            errors.append(str(exc))
    if errors:
        shown = errors[:MAX_LISTED] + ([f"... and {len(errors) - MAX_LISTED} more"]
                                        if len(errors) > MAX_LISTED else [])
        raise AuthorsDataError(f"{len(errors)} file(s) of the source failed the checks; "
                               f"nothing was written:\n  " + "\n  ".join(shown))
    return plan


def _classify_one(e: ArchiveEntry, rel: tuple[str, ...], rel_s: str, plan: _Plan,
                  summary: ConversionSummary) -> bool:
    """Convert one entry into ``plan``; False when it is not a file of the layout."""
    name = rel[-1]
    if rel_s == _PICKLED:
        why = ("holds pickled Python objects (allow_pickle=False refused it); never unpickled"
               if needs_pickles(e) else "not part of the reference-data layout")
        summary.skipped.append((rel_s, why))
        return True
    if len(rel) == 2 and rel[0] in _TOP and name.startswith(_LATTICE_PREFIX):
        m = _LATTICE_NAME.match(name)
        if not m:
            raise AuthorsDataError(f"{e.display}: malformed file name; expected "
                                   f"correlations-ising2D-size<S>.npy")
        sites = int(m.group(1))
        plan.lattice[rel[0]] = (sites, _check_lattice(e.display, sites, load_array(e)),
                                rel_s)
        return True
    if len(rel) != 3 or rel[0] not in _TOP or rel[1] != "files":
        return False
    if rel[0] == "Network":
        if not name.startswith(_NETWORK_PREFIX):
            return False
        m = _NETWORK_NAME.match(name)
        if not m:
            raise AuthorsDataError(f"{e.display}: malformed file name; expected "
                                   f"mode_MonteCarlo-size_<N>-ind_<K>.npz")
        n, k = int(m.group(1)), int(m.group(2))
        if n < 2:
            raise AuthorsDataError(f"{e.display}: a network needs N >= 2 units, got {n}")
        arrays = _check_network(e.display, n, load_arrays(e, ("h", "J")))
        plan.add(f"isolated-networks/n{n:02d}-net{k}.npz", arrays, e.display,
                 "isolated-networks", n, k)
        return True
    if not name.startswith(_AGENT_PREFIX):
        return False
    m = _AGENT_NAME.match(name)
    if not m:
        raise AuthorsDataError(f"{e.display}: malformed file name; expected network-size_<N>-"
                               f"sensors_4-motors_2-T_5000-Iterations_1000-ind_<K>.npz")
    n, sensors, motors, t, iters, k = (int(g) for g in m.groups())
    found = {"sensors": sensors, "motors": motors, "T": t, "Iterations": iters}
    if found != _AGENT_SETTINGS:
        # Another experiment of theirs (other sensors or run lengths): not the paper's agents.
        other = ", ".join(f"{key} {found[key]}" for key in found
                          if found[key] != _AGENT_SETTINGS[key])
        summary.skipped.append((rel_s, f"other settings ({other}); the layout holds the "
                                       f"paper's 4-sensor, 2-motor agents"))
        return True
    if n < N_SENSORS + N_MOTORS + 1:
        raise AuthorsDataError(f"{e.display}: an agent needs N >= {N_SENSORS + N_MOTORS + 1} "
                               f"units (N_h >= 1), got N = {n}")
    arrays = _check_agent(e.display, n, load_arrays(e, ("h", "J", "m1", "Cint")))
    env = _ENV_OF[rel[0]]
    nh = n - N_SENSORS - N_MOTORS
    plan.add(f"{env}/nh{nh:02d}-agent{k}.npz", arrays, e.display, env, nh, k)
    return True


def _plan_lattice(plan: _Plan, summary: ConversionSummary) -> None:
    """Choose run-a / run-b among the lattice copies.

    The Network and Acrobot folders carry the same run (checked: a difference is reported),
    so it becomes run-a, Network's copy first; the Mountain-Car folder carries a second,
    independent run, which becomes run-b.
    """
    lat = plan.lattice
    sites = {s for s, _, _ in lat.values()}
    if len(sites) > 1:
        raise AuthorsDataError("the lattice correlation files describe lattices of different "
                               "sizes: " + ", ".join(f"{src} ({s} sites)"
                                                     for s, _, src in lat.values()))
    first = "Network" if "Network" in lat else ("Acrobot" if "Acrobot" in lat else None)
    if first is not None:
        plan.files["lattice-correlations/run-a.npy"] = {"": lat[first][1]}
        summary.lattice["run-a"] = lat[first][2]
        if first == "Network" and "Acrobot" in lat:
            if np.array_equal(lat["Network"][1], lat["Acrobot"][1]):
                summary.notes.append(f"{lat['Acrobot'][2]} is identical to {lat['Network'][2]}; "
                                     f"one copy became run-a")
            else:
                summary.notes.append(f"{lat['Acrobot'][2]} differs from {lat['Network'][2]}; "
                                     f"the Network copy became run-a, the Acrobot copy was not "
                                     f"converted (the layout holds two runs)")
                summary.skipped.append((lat["Acrobot"][2], "a third lattice run (see note)"))
    if "Mountain-Car" in lat:
        plan.files["lattice-correlations/run-b.npy"] = {"": lat["Mountain-Car"][1]}
        summary.lattice["run-b"] = lat["Mountain-Car"][2]
        if first is not None and np.array_equal(lat[first][1], lat["Mountain-Car"][1]):
            summary.notes.append(f"{lat['Mountain-Car'][2]} is identical to run-a, though it "
                                 f"should be an independent run")
    if sites:
        plan.sizes["lattice-correlations"] = {sites.pop(): [0]}


# ----- the entry point ----------------------------------------------------------------------
def convert_authors_repository(source: str | os.PathLike, out: str | os.PathLike,
                               overwrite: bool = False) -> ConversionSummary:
    """Convert the paper's public repository at ``source`` into the reference-data layout.

    Args:
        source: a clone of the repository (a folder), or a zip / tar(.gz, .bz2, .xz) archive
            of it; one top folder around the repository (as in GitHub downloads) is fine.
        out: the folder to write (created); afterwards ``TORCH_ISING_REFERENCE_DATA=out``.
        overwrite: replace files in ``out`` that hold other data (see below).

    Writes ``lattice-correlations/run-{a,b}.npy`` (S (S - 1) / 2,), ``isolated-networks/
    nNN-netK.npz`` (``h`` (N,), ``J`` (N, N)), ``{mountain-car,acrobot}/nhNN-agentK.npz``
    (``h`` (N,), ``J`` (N, N), ``m_target`` (N,), ``c_reference`` (N, N-1)), all float64, and
    a ``README.md``; each file atomically, after every source file passed the checks.

    Raises:
        AuthorsDataError: naming each file that is unreadable, needs pickles, lacks a key, has
            a wrong shape, non-finite values, a J that is not upper-triangular, a forbidden
            coupling or sensor field (agents), unsorted Cint rows, or a malformed name; or when
            ``out`` already holds other data and ``overwrite`` is False.
        FileNotFoundError: ``source`` does not exist.
    """
    src = Path(source)
    out_p = Path(out).resolve()
    if not src.exists():
        raise FileNotFoundError(f"--from {src}: no such folder or archive")
    src_r = src.resolve()
    if out_p == src_r:
        raise AuthorsDataError(f"--out {out_p} is the source itself; choose another folder")
    if src_r.is_relative_to(out_p):
        raise AuthorsDataError(f"--out {out_p} contains the source {src}; choose a folder "
                               f"outside it")
    exclude = out_p if src.is_dir() and out_p.is_relative_to(src_r) else None
    try:
        with source_entries(src, exclude) as (kind, entries):
            return _convert(entries, str(src), out_p, overwrite,
                            ConversionSummary(str(src), kind, out_p))
    except (zipfile.BadZipFile, tarfile.TarError, EOFError) as exc:
        raise AuthorsDataError(f"--from {src}: a damaged archive ({exc})") from None
    except OSError as exc:   # unreadable source file, unwritable --out, full disk, ...
        raise AuthorsDataError(f"cannot read or write {exc.filename or src}: "
                               f"{exc.strerror or exc}") from None


def _convert(entries: list[ArchiveEntry], source: str, out: Path, overwrite: bool,
             summary: ConversionSummary) -> ConversionSummary:
    root = _find_root(entries, source)
    plan = _classify(entries, root, summary)
    _plan_lattice(plan, summary)
    if not plan.files:
        raise AuthorsDataError(f"{source}: no convertible files found (skipped: "
                               f"{[name for name, _ in summary.skipped[:5]]})")
    for folder in OUT_FOLDERS:
        summary.counts[folder] = sum(1 for rel in plan.files if rel.startswith(folder + "/"))
        summary.sizes[folder] = {s: sorted(ks) for s, ks in
                                 sorted(plan.sizes.get(folder, {}).items())}
    # Output in a fixed order (folders, then sizes and indices), README last: its presence
    # marks a finished conversion.
    ordered: dict[str, dict[str, np.ndarray] | str] = dict(sorted(plan.files.items(),
                                                                 key=_sort_key))
    ordered[README_NAME] = readme_text(summary)
    todo = prepare_out(out, ordered, overwrite, summary)
    for rel in todo:
        try:
            write_output(out, rel, ordered[rel])
        except OSError as exc:   # a full disk, no permission, ...: the output's fault
            raise AuthorsDataError(f"--out {out}: cannot write {exc.filename or out / rel}: "
                                   f"{exc.strerror or exc}; free some space or choose another "
                                   f"--out (the source was read and checked)") from None
    summary.written = len(todo)
    return summary


def _sort_key(item: tuple[str, object]) -> tuple:
    folder, name = item[0].split("/")
    return (OUT_FOLDERS.index(folder), [int(x) if x.isdigit() else x
                                         for x in re.split(r"(\d+)", name)])
