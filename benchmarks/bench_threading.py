"""Eager torch after a numba parallel call, under each numba threading set-up.

    python benchmarks/bench_threading.py            # each set-up, 3 alternating rounds
    python benchmarks/bench_threading.py --quick    # CI-size (1 round, small ops)
    python benchmarks/bench_threading.py --load 1   # with 1 busy-looping process beside it

Each set-up runs in a fresh subprocess (the layer is fixed per process), in alternating rounds
so machine drift hits them alike. A subprocess sets ``torch.set_num_threads(1)`` (as the test
suite does), times the eager reference sweep of 8000 chains of 7 units (as the
exact-enumeration tests run it), runs ``run(..., backend="numba")`` once, reads torch's
thread count, times the eager sweep again, then times the numba kernel (ns per unit update);
every timing is the best of 5. Printed: the eager sweep's after/before ratio (1.0 = no
slowdown) and each set-up's kernel time relative to the library's default. The slowdown shows
where other processes hold cores (``--load`` makes that reproducible): the omp layer's first
call resets torch's thread count to numba's, so every eager op above torch's parallel grain
forks a 2-thread OpenMP team whose barrier then waits on a descheduled thread.

Measured on the 2-core dev machine with ``--load 1`` (2 rounds): eager sweep after/before
0.86x workqueue, 31.1x omp, 1.18x omp + passive, 1.21x omp with 1 numba thread; kernel time
vs workqueue 1.35 (omp), 1.06, 1.23 (noisy: the machine was shared).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SETUPS = {  # name -> environment additions
    "library default (workqueue)": {},
    "omp (numba's default)": {"NUMBA_THREADING_LAYER": "omp"},
    "omp + OMP_WAIT_POLICY=passive": {"NUMBA_THREADING_LAYER": "omp",
                                      "OMP_WAIT_POLICY": "passive"},
    "omp, 1 numba thread": {"NUMBA_THREADING_LAYER": "omp", "NUMBA_NUM_THREADS": "1"},
}

_CHILD = r"""
import json, sys, time
import torch
torch.set_num_threads(1)
import numba
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected
quick = sys.argv[1] == "1"
g = torch.Generator(); g.manual_seed(0)
# The eager reference sweep of the exact-enumeration tests (8000 chains of 7 units): each of
# its ops spans 56k elements, above torch's parallel grain, so it forks an OpenMP team
# whenever torch believes it has more than one thread.
small = IsingParams.random(2000 if quick else 8000, fully_connected(7), g)
s_small = random_state(small.batch_size, 7, g)
def op():
    run(Chains(s_small, g), small, 1.0, 2 if quick else 5, backend="torch")
def best(f, k=5):
    f(); f(); out = []
    for _ in range(k):
        t = time.perf_counter(); f(); out.append(time.perf_counter() - t)
    return min(out)
before = best(op)
threads_before = torch.get_num_threads()
b, n, sweeps = (64, 70, 50) if quick else (200, 70, 300)
big = IsingParams.random(b, fully_connected(n), g)
s_big = random_state(b, n, g)
run(Chains(s_big, g), big, 1.0, 2, backend="numba")  # compiles (cached), launches threads
threads_after = torch.get_num_threads()
after = best(op)
kernel = best(lambda: run(Chains(s_big, g), big, 1.0, sweeps, backend="numba").spins)
print(json.dumps({"layer": numba.threading_layer(), "before": before, "after": after,
                  "threads": [threads_before, threads_after],
                  "kernel_ns": kernel * 1e9 / (b * n * sweeps)}))
"""


def _child(extra: dict, quick: bool) -> dict:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for key in ("NUMBA_THREADING_LAYER", "OMP_WAIT_POLICY", "NUMBA_NUM_THREADS"):
        env.pop(key, None)
    env.update(extra)
    proc = subprocess.run([sys.executable, "-c", _CHILD, "1" if quick else "0"], env=env,
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rounds", type=int, default=None)
    ap.add_argument("--load", type=int, default=0, help="busy-looping processes to run beside")
    args = ap.parse_args(argv)
    rounds = args.rounds or (1 if args.quick else 3)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.load)]
    try:
        time.sleep(0.2 if hogs else 0.0)
        results = {name: [] for name in SETUPS}
        for _ in range(rounds):
            for name, extra in SETUPS.items():
                results[name].append(_child(extra, args.quick))
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    print(f"## Eager torch after a numba call ({rounds} round(s), {args.load} busy process(es), "
          f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cpus)\n")
    print("| set-up | layer | torch threads before -> after | torch op after/before "
          "(median) | kernel ns/update (best) | kernel vs library default |")
    print("|---|---|---|---|---|---|")
    ref = min(r["kernel_ns"] for r in results["library default (workqueue)"])
    for name, rs in results.items():
        ratios = sorted(r["after"] / r["before"] for r in rs)
        kern = min(r["kernel_ns"] for r in rs)
        t0, t1 = rs[0]["threads"]
        print(f"| {name} | {rs[0]['layer']} | {t0} -> {t1} | {ratios[len(ratios) // 2]:.2f}x | "
              f"{kern:.2f} | {kern / ref:.2f} |")


if __name__ == "__main__":
    main()
