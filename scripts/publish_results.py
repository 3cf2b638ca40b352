"""Copy a finished reproduction's report into the repository (``docs/paper-results/``).

    python scripts/publish_results.py RUN_DIR docs/paper-results

Copies ``report.md``, ``results.json``, ``stage-log.txt`` (when present), the PNG figures
the report shows (keeping their relative paths so the report's images still load) and the
run's compact ``arrays/`` folder, from which ``torch-ising report DEST/arrays --out DIR``
rebuilds report and figures with no sampling. PDFs and raw state files stay behind: the links
to PDFs are dropped from the copied report. Refuses a folder without a report (an unfinished run), a run
whose results.json is not a reproduction's, and a copy over ~8 MB (a repository keeps a few).
Files are written atomically; the destination's old figures are replaced. Prints the run's
verdicts as a markdown table, the README's headline.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

MAX_BYTES = 8 * 2 ** 20
_IMAGE = re.compile(r"!\[[^\]]*\]\(([^)]+\.png)\)")
_PDF_ONLY = re.compile(r"^(\[PDF\]\([^)]+\.pdf\)\s*)+$")


def publish(run_dir: Path, dest: Path) -> list[Path]:
    """Copy the report of ``run_dir`` into ``dest``; returns the files written."""
    from torch_ising._utils.io import write_text_atomic

    report, results = run_dir / "report.md", run_dir / "results.json"
    if not report.is_file() or not results.is_file():
        raise FileNotFoundError(f"{run_dir}: no report.md and results.json (has the run "
                                f"finished?)")
    try:
        data = json.loads(results.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{results}: not JSON ({err})") from None
    if not isinstance(data, dict) or "preset" not in data or "stage_seconds" not in data:
        raise ValueError(f"{results}: not the results of torch-ising reproduce")
    lines = report.read_text().splitlines()
    images = [m for line in lines for m in _IMAGE.findall(line)]
    missing = [p for p in images if not (run_dir / p).is_file()]
    if missing:
        raise FileNotFoundError(f"{run_dir}: the report shows figures that are missing: "
                                f"{missing[:3]}")
    arrays = sorted((run_dir / "arrays").glob("*")) if (run_dir / "arrays").is_dir() else []
    size = sum((run_dir / p).stat().st_size for p in set(images)) + report.stat().st_size \
        + results.stat().st_size + sum(f.stat().st_size for f in arrays if f.is_file())
    if size > MAX_BYTES:
        raise ValueError(f"{run_dir}: {size / 2 ** 20:.1f} MB to copy, over the "
                         f"{MAX_BYTES / 2 ** 20:.0f} MB a repository should keep")
    kept = [line for line in lines if not _PDF_ONLY.match(line.strip())]
    kept.append("")
    kept.append(f"_Copied from the run folder `{run_dir.name}` by "
                f"`scripts/publish_results.py` (PDF figures and raw state files stay there)._")
    dest.mkdir(parents=True, exist_ok=True)
    for old in (dest / "figures").glob("*.png") if (dest / "figures").is_dir() else ():
        old.unlink()
    written = [write_text_atomic(dest / "report.md", "\n".join(kept) + "\n"),
               write_text_atomic(dest / "results.json", results.read_text())]
    log = run_dir / "stage-log.txt"
    if log.is_file():
        written.append(write_text_atomic(dest / "stage-log.txt", log.read_text()))
    for rel in sorted(set(images)):
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        part = target.with_name(target.name + ".part")
        shutil.copyfile(run_dir / rel, part)
        part.replace(target)
        written.append(target)
    for f in arrays:
        if f.is_file():
            target = dest / "arrays" / f.name
            target.parent.mkdir(parents=True, exist_ok=True)
            part = target.with_name(target.name + ".part")
            shutil.copyfile(f, part)
            part.replace(target)
            written.append(target)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path, help="the --out folder of a finished reproduce run")
    ap.add_argument("dest", type=Path, help="where to copy it (e.g. docs/paper-results)")
    args = ap.parse_args(argv)
    try:
        files = publish(args.run_dir, args.dest)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    total = sum(f.stat().st_size for f in files)
    print(f"{len(files)} files, {total / 2 ** 20:.2f} MB, in {args.dest}")
    headline = headline_table(args.dest / "results.json")
    if headline:
        print("\nverdicts (for the README's headline):\n" + "\n".join(headline))
    return 0


def headline_table(results: Path) -> list[str]:
    """The verdicts of a run's ``results.json`` as a markdown table (empty if it has none)."""
    from torch_ising.reproduction.report import Claim, verdict_table

    rows = json.loads(results.read_text()).get("verdicts") or []
    return verdict_table([Claim(r["figure"], r["claim"], "", "", verdict=r["verdict"])
                          for r in rows]) if rows else []


if __name__ == "__main__":
    sys.exit(main())
