"""The reproduction report: ``report.md`` (claims beside measured numbers) and ``results.json``.

[`write_report`][] takes the measured numbers as one JSON-serialisable dict (built by
``torch-ising reproduce``) and a list of [`Claim`][] rows: what the paper says, our number,
the same measurement on the authors' agents (when their data were present). The table's
cells are short (numbers with their intervals); each row's criterion and longer
explanations are numbered notes below the table (a text shared by several rows, such as a
criterion, is one note), referenced from the row's last column. Figures appear inline as
relative image links, each once. Both files are written atomically.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import numpy as np

from torch_ising._utils.io import write_text_atomic

__all__ = ["Claim", "write_report", "verdict_table", "json_default", "numbered_notes"]


@dataclass(frozen=True)
class Claim:
    """One row of the report: the paper's claim, our measurement, the authors' agents' one,
    the verdict and the criterion it was judged by ([`torch_ising.reproduction.verdicts`][]);
    ``notes``: what explains the numbers (numbered notes under the table)."""

    figure: str
    claim: str
    paper: str
    ours: str
    authors: str = "-"
    verdict: str = ""
    criterion: str = ""
    notes: tuple[str, ...] = ()


def json_default(x: Any) -> Any:
    """``json.dumps``'s ``default`` for numpy scalars and arrays and paths."""
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


_HEADER = "| Fig. | Claim | Paper | Ours | Authors' agents | Verdict | Notes |"
_RULE = "|---|---|---|---|---|---|---|"


_GLANCE_HEADER = "| Fig. | Claim | Verdict |"


def _glance_row(c: Claim) -> str:
    return "| " + " | ".join(str(x).replace("|", "/") for x in (c.figure, c.claim, c.verdict)) \
        + " |"


def verdict_table(claims: Sequence[Claim]) -> list[str]:
    """The "verdicts at a glance" table of a report (markdown lines), e.g. for a README."""
    return [_GLANCE_HEADER, "|---|---|---|"] + [_glance_row(c) for c in claims if c.verdict]


def _row(c: Claim, refs: Sequence[int]) -> str:
    cells = [c.figure, c.claim, c.paper, c.ours, c.authors, c.verdict or "-",
             ", ".join(f"[{k}]" for k in refs) or "-"]
    return "| " + " | ".join(str(x).replace("|", "/") for x in cells) + " |"


def numbered_notes(claims: Sequence[Claim]) -> tuple[list[list[int]], list[str]]:
    """(note numbers of each claim, the notes in order): each claim's criterion
    ("Criterion: ...") and its ``notes``, a text shared by several claims numbered once."""
    texts: dict[str, int] = {}
    refs = []
    for c in claims:
        mine = []
        for text in ([f"Criterion: {c.criterion}"] if c.criterion else []) + list(c.notes):
            if text not in texts:
                texts[text] = len(texts) + 1
            mine.append(texts[text])
        refs.append(mine)
    return refs, list(texts)


def write_report(out_dir: str | os.PathLike, results: Mapping[str, Any],
                 claims: Sequence[Claim], figures: Mapping[str, Sequence[str]], *,
                 title: str = "torch-ising reproduction", protocol: Sequence[str] = (),
                 notes: Sequence[str] = (),
                 figure_claims: Mapping[str, str] | None = None,
                 sections: Mapping[str, Sequence[str]] | None = None) -> tuple[Path, Path]:
    """Write ``out_dir/report.md`` and ``out_dir/results.json``; returns both paths.

    Args:
        results: every measured number (nested, JSON-serialisable; numpy scalars allowed).
        claims: rows of the claims table.
        figures: caption -> image paths relative to ``out_dir`` (PNG shown inline, every
            other file, e.g. the PDF, linked under it).
        figure_claims: caption -> figure id (``Claim.figure``): a line above the image
            names that figure's rows of the table (they are not repeated).
        protocol: lines describing the sizes and sweeps used (the preset).
        notes: free lines appended at the end (caveats).
        sections: title -> markdown lines, placed after the claims table (e.g. the
            finite-size-scaling table).
    """
    out = Path(out_dir)
    lines = [f"# {title}", ""]
    if any(c.verdict for c in claims):
        lines += ["## Verdicts at a glance", "", "Each claim's measurements, intervals and "
                  "criterion are in the table of claims below.", ""]
        lines += verdict_table(claims) + [""]
    if protocol:
        lines += ["## Protocol of this run", ""] + [f"- {p}" for p in protocol] + [""]
    refs, table_notes = numbered_notes(claims)
    lines += ["## Claims of the paper and our measurements", "",
              "Numbers are the agent (network) mean with its 95% interval in brackets; the "
              "last column points to the numbered notes under the table.", "",
              _HEADER, _RULE]
    lines += [_row(c, r) for c, r in zip(claims, refs, strict=True)]
    if table_notes:
        lines += ["", "Notes on the table:", ""]
        lines += [f"{k}. {text}" for k, text in enumerate(table_notes, 1)]
    for title_, body in (sections or {}).items():
        lines += ["", f"## {title_}", ""] + list(body)
    lines += ["", "## Figures", ""]
    for caption, paths in figures.items():
        pngs = [p for p in paths if str(p).endswith(".png")]
        if not pngs:
            continue
        lines.append(f"### {caption}")
        lines.append("")
        fig_id = (figure_claims or {}).get(caption)
        if fig_id is not None and any(c.figure == fig_id for c in claims):
            lines += [f"Its claims: the rows of Fig. {fig_id} in the table above.", ""]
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
                           json.dumps(results, indent=2, sort_keys=True, default=json_default))
    return md, js
