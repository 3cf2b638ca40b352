"""Speed of the critical-lattice sampler: sweeps per second, printed as a table.

Usage:  python benchmarks/bench_lattice.py [--size 20] [--replicas 1 100] [--sweeps 2000]
"bare" times the update alone; "with statistics" is ``sample_lattice`` (the command's loop:
update + copy into the chunk buffer + chunked float32 matmul into float64 sums).
"""

from __future__ import annotations

import argparse
import time

import torch

from torch_ising.lattice.critical import (
    checkerboard_masks,
    checkerboard_sweep_,
    random_state,
    sample_lattice,
    sequential_sweep_,
)
from torch_ising.lattice.exact import CRITICAL_COUPLING


def _rate(fn, sweeps: int) -> float:
    fn(max(1, sweeps // 20))  # warm caches / allocator
    start = time.perf_counter()
    fn(sweeps)
    return sweeps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--size", type=int, default=20)
    parser.add_argument("--replicas", type=int, nargs="+", default=[1, 100])
    parser.add_argument("--sweeps", type=int, default=2000)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None,
                        help="torch CPU threads (default: torch's choice); 1 avoids OpenMP "
                             "slowdowns on a loaded machine")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    g = torch.Generator(device=device).manual_seed(0)
    masks = checkerboard_masks(args.size, device=device) if args.size % 2 == 0 else None

    print(f"L = {args.size}, device = {device}, torch {torch.__version__}, "
          f"threads = {torch.get_num_threads()}")
    print(f"{'sampler':<28}{'replicas':>9}{'sweeps/s':>12}{'replica-sweeps/s':>18}")
    for r in args.replicas:
        spins = random_state(r, args.size, g, device=device)
        rows = []
        if masks is not None:
            def bare(n, spins=spins):
                for _ in range(n):
                    checkerboard_sweep_(spins, 1.0, CRITICAL_COUPLING, g, masks)
            rows.append(("checkerboard, bare", _rate(bare, args.sweeps)))
            rows.append(("checkerboard + statistics", _rate(
                lambda n: sample_lattice(args.size, n, 0, r, g, device=device), args.sweeps)))

        def seq(n, spins=spins):
            for _ in range(n):
                sequential_sweep_(spins, 1.0, CRITICAL_COUPLING, g)
        rows.append(("sequential (paper order)", _rate(seq, max(1, args.sweeps // 50))))
        for name, rate in rows:
            print(f"{name:<28}{r:>9}{rate:>12.0f}{rate * r:>18.0f}")


if __name__ == "__main__":
    main()
