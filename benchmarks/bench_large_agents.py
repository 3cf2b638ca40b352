"""Per-update cost of embodied agents at N = N_h + 6 for large N_h, against the field roofline.

    python benchmarks/bench_large_agents.py                  # N_h = 128, 256, 512, 1024
    python benchmarks/bench_large_agents.py --quick          # CI-size (N_h = 8, 16)
    python benchmarks/bench_large_agents.py --json costs.json   # also save the table

Mountain Car agents (the paper's controller: 4 sensors, N_h hidden, 2 motors), one numba thread
(so a figure is per core), ns per unit update = process CPU time / (chains x N x sweeps), best
of the rounds. Rows:

* ``numba``, per-chain J: B different agents, the training layout (each agent its own network);
* ``numba``, shared J repeated: one agent at B betas, its J copied per chain (what the plain
  kernel needs for a beta sweep);
* ``numba-lanes``, shared J: the same B betas on the lane kernel, one (N, N) J for all of them.

The roofline counts the field update only: a flip changes N local fields, N multiply-adds done
W float64 per vector FMA (W = 4 on AVX2, 8 with AVX-512, read from the CPU flags in
/proc/cpuinfo), 2 FMA pipes per core: N / (2 W) cycles per update, at the clock /proc/cpuinfo
reports ("cpu MHz"; a shared or throttled core runs slower, so the ratio is an upper bound on
the kernel's own inefficiency). The kernels update fields only when a unit flips, so at a
flip rate f the field cost is f N / (2 W) cycles; the last column is the fraction of spins that
changed over one sweep from a random start (a rough flip rate). ``numba training`` is the
per-chain row with what a training trial records (means, correlations, energy, heights): the
cost the training plan uses; the per-chain and shared rows record nothing (a beta sweep's
sensor counts add little on top).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numba
import torch

from torch_ising.agents.embodied import make_embodiment
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied
from torch_ising.sampler.backends.numba_lanes import LANES, lane_embodied_sweeps
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.recorders import Behaviour, EnergyMoments, Moments, Recording
from torch_ising.sampler.rules.glauber import random_state


def cpuinfo() -> tuple[float, int, str]:
    """(clock GHz, float64 per vector FMA, model name) from /proc/cpuinfo (2.0 GHz, 4 and
    "unknown" where it cannot be read)."""
    ghz, width, model = 2.0, 4, "unknown"
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ghz, width, model
    mhz = [float(line.split(":")[1]) for line in text.splitlines() if line.startswith("cpu MHz")]
    if mhz:
        ghz = max(mhz) / 1000.0
    names = [line.split(":", 1)[1].strip() for line in text.splitlines()
             if line.startswith("model name")]
    if names:
        model = names[0]
    flags = next((line for line in text.splitlines() if line.startswith("flags")), "")
    width = 8 if " avx512f" in flags else 4
    return ghz, width, model


def _cpu_ns(f, updates: int) -> float:
    t = time.process_time()
    f()
    return (time.process_time() - t) * 1e9 / updates


def measure(n_hidden: int, chains: int, sweeps: int, rounds: int) -> dict:
    """The three rows' ns per update for one size (a dict, also what ``--json`` saves)."""
    emb = make_embodiment("mountain-car", n_hidden=n_hidden)
    top = embodied(n_hidden)
    n = top.n_units
    g = torch.Generator().manual_seed(n_hidden)
    # couplings of a trained agent's scale: |J| ~ 1/sqrt(N) keeps the network near its
    # critical point at beta = 1 instead of frozen (a frozen network never flips, which
    # would flatter the kernels)
    scale = 1.0 / n ** 0.5
    agents = IsingParams.random(chains, top, g, field_scale=scale, coupling_scale=scale)
    one = agents.select([0])
    shared = one.repeat(chains)
    beta = torch.ones(chains, dtype=torch.float64)
    betas = torch.linspace(0.5, 2.0, chains, dtype=torch.float64)
    s0 = random_state(chains, n, g)
    e0 = emb.reset(chains, g, torch.float64)
    f0 = emb.input_field(e0, n)
    start = Chains(s0, g, e0, f0)
    def train() -> None:  # what a training trial records (agents.training)
        rec = Recording.of([Moments(), EnergyMoments(), Behaviour()], chains, n)
        run(start, agents, beta, sweeps, embodiment=emb, recording=rec, backend="numba")

    rows = {
        "numba training": train,
        "numba per-chain J": lambda: run(start, agents, beta, sweeps, embodiment=emb,
                                         backend="numba").spins,
        "numba shared J repeated": lambda: run(start, shared, betas, sweeps, embodiment=emb,
                                               backend="numba").spins,
        "numba-lanes shared J": lambda: lane_embodied_sweeps(s0, e0, f0, one.J[0], shared.h,
                                                             betas, sweeps, 1, emb,
                                                             correlations=False),
    }
    updates = chains * n * sweeps
    out = {"n_hidden": n_hidden, "n_units": n, "chains": chains, "sweeps": sweeps}
    for label, f in rows.items():
        f()  # compile / warm
        best = min(_cpu_ns(f, updates) for _ in range(rounds))
        out[label] = best
    after = run(start, agents, beta, 1, embodiment=emb, backend="numba").spins
    out["flip rate"] = float((after != s0).to(torch.float64).mean())
    return out


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI size: N_h = 8, 16")
    ap.add_argument("--sizes", type=int, nargs="*", default=None, help="N_h values")
    ap.add_argument("--chains", type=int, default=LANES,
                    help=f"chains (default {LANES}, the lane kernel's betas per group)")
    ap.add_argument("--updates", type=float, default=None,
                    help="unit updates per measurement (default 3e6; --quick 2e5)")
    ap.add_argument("--rounds", type=int, default=None, help="best of (default 2; quick 1)")
    ap.add_argument("--json", type=Path, default=None, help="also save the rows here")
    args = ap.parse_args(argv)
    sizes = args.sizes or ([8, 16] if args.quick else [128, 256, 512, 1024])
    target = args.updates or (2e5 if args.quick else 3e6)
    rounds = args.rounds or (1 if args.quick else 2)
    numba.set_num_threads(1)
    torch.set_num_threads(1)
    ghz, width, model = cpuinfo()
    print(f"## Embodied agents (Mountain Car) at large N: ns per unit update, one thread, best "
          f"of {rounds}\n")
    print(f"{model}, cpu MHz {ghz * 1000:.0f} (/proc/cpuinfo), {width} float64 per vector FMA; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (a loaded machine "
          f"inflates every figure). Roofline: N / (2 x {width}) cycles per update.\n")
    print("| N_h | N | chains | sweeps | numba training | numba per-chain J | numba shared J "
          "(repeated) | numba-lanes shared J | lanes speed-up | roofline ns | numba / roofline "
          "| lanes / roofline | changed after 1 sweep |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    results = []
    t0 = time.perf_counter()
    for nh in sizes:
        n = nh + 6
        sweeps = max(2, int(target / (args.chains * n)))
        r = measure(nh, args.chains, sweeps, rounds)
        roof = n / (2 * width) / ghz
        r["roofline ns"] = roof
        r["cpu GHz"] = ghz
        results.append(r)
        lanes, per, rep = r["numba-lanes shared J"], r["numba per-chain J"], \
            r["numba shared J repeated"]
        print(f"| {nh} | {n} | {args.chains} | {sweeps} | {r['numba training']:.1f} | "
              f"{per:.1f} | {rep:.1f} | {lanes:.1f} | "
              f"{rep / lanes:.2f}x | {roof:.1f} | {per / roof:.2f} | {lanes / roof:.2f} | "
              f"{r['flip rate']:.2f} |")
    print(f"\n(total {time.perf_counter() - t0:.0f} s wall)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        tmp.write_text(json.dumps(results, indent=1) + "\n")
        tmp.replace(args.json)  # atomic: a reader never sees half a file
    return results


if __name__ == "__main__":
    main()
