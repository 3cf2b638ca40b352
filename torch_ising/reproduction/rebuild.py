"""The report of a reproduction, written from its arrays: at the end of a run, and again, with
no sampling, by ``torch-ising report RUN_OR_ARRAYS_DIR --out DIR``.

[`write_run_report`][] is the last step of [`torch_ising.reproduction.pipeline.reproduce`][]:
from the report inputs (stage summaries, preset, stage times, machine, provenance:
[`torch_ising.reproduction.arrays`][]) and the curves in ``arrays/figures.npz`` it explains
the negative heat capacities, fits the finite-size scaling, and writes ``report.md`` and
``results.json``. [`rebuild_report`][] does the same into another folder from a run's
``arrays/`` alone, after redrawing every figure from the stages' arrays
([`torch_ising.reproduction.figure_stages.DRAW`][]), so the rebuilt ``report.md`` and
``results.json`` equal the run's apart from the time this step took
(``results.json["this_run_seconds"]``).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

from torch_ising._utils.validation import InputError
from torch_ising.analysis import finite_size
from torch_ising.reproduction import claims as paper_claims
from torch_ising.reproduction.arrays import (SCHEMA_VERSION, arrays_folder, load_arrays,
                                             preset_from_dict, read_report_inputs)
from torch_ising.reproduction.figure_stages import DRAW
from torch_ising.reproduction.plan import duration_text
from torch_ising.reproduction.report import write_report
from torch_ising.reproduction.stages import explain_negative_heat_capacities

__all__ = ["write_run_report", "rebuild_report", "compute_lines", "provenance_lines"]


def compute_lines(stage_seconds: dict[str, float], host: dict[str, Any]) -> list[str]:
    """The report's compute section: the machine and each stage's measured wall time."""

    gpu = f", GPU {host['gpu']}" if host.get("gpu") else ", no GPU"
    lines = [f"Machine: {host['cpu']}, {host['cores']} cores, {host['memory_gib']} GiB{gpu}; "
             f"{host['platform']}; Python {host['python']}, torch {host['torch']}, numba "
             f"{host['numba']}.", "",
             "Wall time of each stage, in running order: the run that finished it plus any "
             "runs of it that were interrupted (each to its last heartbeat, within 30 s); a "
             "cached stage keeps the time it took when it ran:", "",
             "| stage | wall time |", "|---|---|"]
    for name, sec in stage_seconds.items():
        lines.append(f"| {name} | {duration_text(sec)} |")
    lines.append(f"| **total** | **{duration_text(sum(stage_seconds.values()))}** |")
    return lines


def provenance_lines(prov: dict[str, Any]) -> list[str]:
    """The report's provenance section: version, commit, preset, seed, the authors' data."""
    ref = prov.get("reference_data")
    return [f"- torch-ising {prov.get('version')}, git commit "
            f"`{prov.get('git_commit') or 'unknown (not run from a git checkout)'}`",
            f"- preset `{prov.get('preset')}`, seed {prov.get('seed')} (every shard's seed "
            f"derives from it)",
            "- the authors' data: " + (f"`{ref}` (relative to the run folder), content hash "
                                       f"`{prov.get('reference_digest')}`" if ref else "none"),
            "- paths in this report and in results.json are relative to the run folder; the "
            "arrays it was written from are in `arrays/` (rebuild with `torch-ising report "
            "RUN_FOLDER --out DIR`)"]


def _curve_source(folder: Path) -> Callable[[str, str, int, str], dict | None]:
    """``curves_of`` for the negative-heat-capacity notes, from ``folder/figures.npz``."""
    path = folder / "figures.npz"
    if not path.is_file():
        return lambda who, env, nh, group: None
    arrays, _ = load_arrays(path)

    def curves_of(who: str, env: str, nh: int, group: str) -> dict | None:
        key = f"curves/{who}/{env}/{nh}"
        if f"{key}/{group}/heat_capacity" not in arrays:
            return None
        return {"betas": arrays[f"{key}/betas"], "entropy": arrays[f"{key}/{group}/entropy"],
                "heat_capacity": arrays[f"{key}/{group}/heat_capacity"]}
    return curves_of


def write_run_report(inputs: dict[str, Any], arrays_dir: str | Path, out: str | Path,
                     figs: dict[str, list[str]], this_run_seconds: float) -> dict:
    """Write ``out/report.md`` and ``out/results.json`` from the report ``inputs`` (as
    [`torch_ising.reproduction.arrays.read_report_inputs`][] returns them), the arrays in
    ``arrays_dir`` and the figures drawn (``figs``: stem -> paths relative to ``out``);
    returns the results dict."""

    out = Path(out)
    p = preset_from_dict(inputs["preset"])
    s = copy.deepcopy(inputs["stages"])
    figs = dict(figs)
    # what made each negative heat capacity, from the sweeps' curves (cached stages too)
    explain_negative_heat_capacities(p, out, s, _curve_source(Path(arrays_dir)))
    scaling = finite_size.scaling_rows(s, p.envs)
    if scaling:
        figs["finite_size_scaling"] = finite_size.draw_scaling(scaling, out)
    fig_links, fig_ids = paper_claims.figure_links(figs)
    stage_seconds = inputs["stage_seconds"]
    prov = inputs.get("provenance", {})
    results = {"schema_version": SCHEMA_VERSION, "provenance": prov,
               "preset": inputs["preset"], "stages": s, "figures": figs,
               "stage_seconds": stage_seconds,
               "total_stage_seconds": round(sum(stage_seconds.values()), 1),
               "this_run_seconds": round(this_run_seconds, 1),
               "reference_data": prov.get("reference_data"),
               "finite_size_scaling": scaling, "machine": inputs.get("machine", {}),
               "arrays": "arrays"}
    claims = paper_claims.claims(s, p)
    results["verdicts"] = [{"figure": c.figure, "claim": c.claim, "verdict": c.verdict,
                            "criterion": c.criterion} for c in claims]
    sections = {"Finite-size scaling": finite_size.scaling_lines(scaling)} if scaling else {}
    sections["Compute"] = compute_lines(stage_seconds, results["machine"])
    sections["Provenance"] = provenance_lines(prov)
    write_report(out, results, claims, fig_links, figure_claims=fig_ids,
                 title=f"torch-ising reproduction (preset {p.name})",
                 protocol=paper_claims.protocol(p, inputs["whos"]),
                 notes=paper_claims.notes(p, results["total_stage_seconds"]),
                 sections=sections)
    return results


def rebuild_report(src: str | Path, out: str | Path) -> dict:
    """Redraw every figure and rewrite ``report.md`` and ``results.json`` into ``out`` from
    the arrays of a finished reproduction (``src``: its run folder or its ``arrays/``
    folder), with no sampling; returns the results dict. ``out`` may not be the run folder
    itself (its report is already the one these arrays give)."""

    t0 = time.perf_counter()
    folder = arrays_folder(src)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} exists and is not a folder")
    if (out / "stages").is_dir() or out.resolve() == folder.resolve():
        raise InputError(f"--out {out} is a reproduction's run folder (or the arrays "
                         f"folder); give another folder for the rebuilt report")
    inputs = read_report_inputs(folder)
    out.mkdir(parents=True, exist_ok=True)
    figs: dict[str, list[str]] = {}
    for stage, draw in DRAW.items():
        path = folder / f"{stage}.npz"
        if path.is_file():
            figs.update(draw(*load_arrays(path), out))
    return write_run_report(inputs, folder, out, figs, time.perf_counter() - t0)
