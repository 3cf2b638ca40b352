"""Isolated networks end to end (paper Fig. 2): train, sweep beta, compare with the authors.

    python scripts/report_isolated.py --out runs/isolated [--sizes 4 8 16 32 64] \
        [--networks 10] [--steps 1000] [--sweeps-per-unit 1000] \
        [--hc-sweeps 100000] [--hc-warmup 10000] [--betas 101] [--skip-training]

1. ``torch-ising learn-networks`` into OUT/networks (resumable: rerun to continue).
2. ``torch-ising heat-capacity`` on our networks -> OUT/hc_ours.npz, and on the authors' 50
   networks (``reference-data/isolated-networks``) -> OUT/hc_authors.npz.
3. Prints per N, for ours and theirs: beta of the peak of the mean C/N curve, its value, the
   spread (min-max) of the per-network peaks, and the wall times of each stage (with
   ``--reuse``, a kept sweep reports the wall time recorded when it was made).

Defaults are the paper's scale; at that scale training needs a compiled sweep backend
(``backend="auto"`` picks one up when registered) and hours of CPU time.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from torch_ising.analysis.heat_capacity import (
    format_peak_table,
    load_heat_capacity,
    peak_table,
)
from torch_ising.authors.networks import reference_data_dir
from torch_ising.cli import main as cli


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/isolated"))
    p.add_argument("--sizes", type=int, nargs="+", default=[4, 8, 16, 32, 64])
    p.add_argument("--networks", type=int, default=10)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--sweeps-per-unit", type=int, default=1000)
    p.add_argument("--exact", action="store_true", help="train with exact statistics (N <= 20)")
    p.add_argument("--reference", type=Path, default=None, help="P(c) file (default: shipped)")
    p.add_argument("--betas", type=int, default=101)
    p.add_argument("--hc-sweeps", type=int, default=10 ** 5)
    p.add_argument("--hc-warmup", type=int, default=10 ** 4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--authors", type=Path, default=None,
                   help="folder of the authors' nNN-netK.npz (default: reference data)")
    p.add_argument("--skip-training", action="store_true", help="only the authors' sweep")
    p.add_argument("--reuse", action="store_true",
                   help="keep existing OUT/hc_*.npz made with the same protocol")
    p.add_argument("--quiet", action="store_true")
    return p.parse_args()


def run_cli(argv: list[str]) -> float:
    """Run one torch-ising command; returns its wall time in seconds."""
    t0 = time.perf_counter()
    rc = cli(argv)
    if rc != 0:
        raise SystemExit(f"torch-ising {argv[0]} failed with exit code {rc}")
    return time.perf_counter() - t0


def reusable(out: Path, files: list[Path], args: argparse.Namespace) -> bool:
    """``--reuse``: an existing sweep of the same networks under the same protocol (betas,
    sweeps, warm-up; the seed is not compared) is kept instead of being recomputed."""
    if not (args.reuse and out.is_file()):
        return False
    hc = load_heat_capacity(out)
    s = hc.settings
    same = (hc.betas.size == args.betas and s.get("sweeps") == args.hc_sweeps
            and s.get("warmup") == args.hc_warmup and not s.get("exact")
            and sorted(Path(f).name for f in s.get("files", [])) == sorted(f.name for f in files))
    if same:
        print(f"reusing {out} (seed {s.get('seed')}, {s.get('wall_time_s')} s when made)")
    return same


def heat_capacity(files: list[Path], out: Path, args: argparse.Namespace) -> float:
    if reusable(out, files, args):
        return float(load_heat_capacity(out).settings.get("wall_time_s", float("nan")))
    argv = ["heat-capacity", *map(str, files), "--betas", str(args.betas),
            "--sweeps", str(args.hc_sweeps), "--warmup", str(args.hc_warmup),
            "--seed", str(args.seed), "--out", str(out)]
    return run_cli(argv + (["--quiet"] if args.quiet else []))


def main() -> None:
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    quiet = ["--quiet"] if args.quiet else []
    times: dict[str, float] = {}
    tables = []

    if not args.skip_training:
        nets = args.out / "networks"
        argv = ["learn-networks", "--sizes", *map(str, args.sizes), "--networks",
                str(args.networks), "--steps", str(args.steps), "--sweeps-per-unit",
                str(args.sweeps_per_unit), "--seed", str(args.seed), "--out", str(nets)]
        argv += (["--exact"] if args.exact else []) + quiet
        argv += ["--reference", str(args.reference)] if args.reference else []
        times["training"] = run_cli(argv)
        ours = sorted(p for n in args.sizes for p in nets.glob(f"n{n:02d}-net*.npz"))
        times["heat capacity (ours)"] = heat_capacity(ours, args.out / "hc_ours.npz", args)
        hc = load_heat_capacity(args.out / "hc_ours.npz")
        tables.append(format_peak_table(peak_table(hc.betas, hc.heat_capacity, hc.sizes),
                                        "ours"))

    authors = args.authors
    if authors is None and reference_data_dir() is not None:
        authors = reference_data_dir() / "isolated-networks"
    if authors is not None and authors.is_dir():
        theirs = sorted(authors.glob("n*-net*.npz"))
        times["heat capacity (authors)"] = heat_capacity(theirs, args.out / "hc_authors.npz",
                                                         args)
        hc = load_heat_capacity(args.out / "hc_authors.npz")
        tables.append(format_peak_table(peak_table(hc.betas, hc.heat_capacity, hc.sizes),
                                        "authors"))
    else:
        print("authors' networks not found: skipping their heat capacity")

    print(f"\nheat capacity: {args.betas} betas in [0.1, 10], {args.hc_warmup} warm-up + "
          f"{args.hc_sweeps} measured sweeps per beta")
    if not args.skip_training:
        print(f"training: sizes {args.sizes}, {args.networks} networks, {args.steps} steps, "
              f"{args.sweeps_per_unit} sweeps per unit{' (exact)' if args.exact else ''}")
    for t in tables:
        print("\n" + t)
    print("\nwall times: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))


if __name__ == "__main__":
    main()
