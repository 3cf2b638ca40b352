"""The reproduction report: ``report.md`` (claims beside measured numbers) and ``results.json``.

:func:`write_report` takes the measured numbers as one JSON-serialisable dict (built by
``torch-ising reproduce``) and a list of :class:`Claim` rows: what the paper says, our number,
the same measurement on the authors' agents (when their data were present). Figures appear
inline as relative image links. Both files are written atomically.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from torch_ising.io import write_text_atomic

__all__ = ["Claim", "write_report", "peak_summary", "fmt"]


@dataclass(frozen=True)
class Claim:
    """One row of the report: the paper's claim, our measurement, the authors' agents' one."""

    figure: str
    claim: str
    paper: str
    ours: str
    authors: str = "-"


def fmt(x: Any, digits: int = 3) -> str:
    """A number as short text ('-' for None/NaN)."""
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return ", ".join(fmt(v, digits) for v in x)
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not math.isfinite(v):
        return "-"
    return f"{v:.{digits}g}"


def peak_summary(betas: np.ndarray, values: np.ndarray, signed: bool = False
                 ) -> dict[str, float]:
    """Where the agent-mean curve (A, K) -> (K,) peaks: ``beta_peak``, ``peak`` (its value).

    ``signed``: the extremum of |mean| (with its sign), for curves such as chi_y that may
    swing either way at a transition; else the maximum.
    """
    v = np.atleast_2d(np.asarray(values, dtype=np.float64)).mean(0)
    k = int(np.argmax(np.abs(v) if signed else v))
    return {"beta_peak": float(betas[k]), "peak": float(v[k])}


def _json_default(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def _row(c: Claim) -> str:
    cells = [c.figure, c.claim, c.paper, c.ours, c.authors]
    return "| " + " | ".join(str(x).replace("|", "/") for x in cells) + " |"


def write_report(out_dir: str | os.PathLike, results: Mapping[str, Any],
                 claims: Sequence[Claim], figures: Mapping[str, Sequence[str]], *,
                 title: str = "torch-ising reproduction", protocol: Sequence[str] = (),
                 notes: Sequence[str] = (),
                 figure_claims: Mapping[str, str] | None = None) -> tuple[Path, Path]:
    """Write ``out_dir/report.md`` and ``out_dir/results.json``; returns both paths.

    Args:
        results: every measured number (nested, JSON-serialisable; numpy scalars allowed).
        claims: rows of the claims table.
        figures: caption -> image paths relative to ``out_dir`` (PNG shown inline, every
            other file, e.g. the PDF, linked under it).
        figure_claims: caption -> figure id (``Claim.figure``): the claims of that figure are
            repeated as a small table just above its image.
        protocol: lines describing the sizes and sweeps used (the preset).
        notes: free lines appended at the end (caveats).
    """
    out = Path(out_dir)
    lines = [f"# {title}", ""]
    if protocol:
        lines += ["## Protocol of this run", ""] + [f"- {p}" for p in protocol] + [""]
    lines += ["## Claims of the paper and our measurements", "",
              "| Fig. | Claim | Paper | Ours | Authors' agents |", "|---|---|---|---|---|"]
    lines += [_row(c) for c in claims]
    lines += ["", "## Figures", ""]
    for caption, paths in figures.items():
        pngs = [p for p in paths if str(p).endswith(".png")]
        if not pngs:
            continue
        lines.append(f"### {caption}")
        lines.append("")
        fig_id = (figure_claims or {}).get(caption)
        mine = [c for c in claims if fig_id is not None and c.figure == fig_id]
        if mine:
            lines += ["| Fig. | Claim | Paper | Ours | Authors' agents |",
                      "|---|---|---|---|---|"] + [_row(c) for c in mine] + [""]
        for p in pngs:
            lines.append(f"![{caption}]({p})")
            lines.append("")
        others = [p for p in paths if not str(p).endswith(".png")]
        if others:
            lines.append(" ".join(f"[{Path(p).suffix.lstrip('.').upper()}]({p})"
                                  for p in others))
            lines.append("")
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    md = write_text_atomic(out / "report.md", "\n".join(lines) + "\n")
    js = write_text_atomic(out / "results.json",
                           json.dumps(results, indent=2, sort_keys=True, default=_json_default))
    return md, js
