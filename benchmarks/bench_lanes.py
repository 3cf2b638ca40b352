"""The lane kernel (torch_ising.sampler.backends.numba_lanes) against today's numba kernel
(``run(..., backend="numba")``), side by side in one run.

    python benchmarks/bench_lanes.py            # N = 70 and 10, 5 alternating rounds
    python benchmarks/bench_lanes.py --quick    # CI-size

A second table runs the beta-sweep layout end to end through the sampler core
(``Sampler(backend="numba")`` against ``"numba-lanes"``, state counts and heights recorded in
the kernels, numba's threads).

Both run on one numba thread (``numba.set_num_threads(1)``), so a figure is per core: ns per
unit update = process CPU time / (chains x N x sweeps), best of the rounds, old and new
alternating so machine drift hits both. Rows: isolated with per-chain J (B different
networks) and shared J (B betas of one network: the old kernel gets the network repeated,
the lane kernel one (N, N) J), and embodied Mountain Car. The roofline line counts the field
update only: N multiply-adds per chain update, done W = 4 float64 lanes per AVX2 FMA (8 with
AVX-512), 2 FMA pipes per core, at the clock estimated from a dependent-add chain (3 cycles
per add on Zen 3 and most x86 cores), i.e. N / (2 W) cycles per update.

Measured on the shared 2-core dev machine (AMD EPYC, Zen 3, AVX2, no AVX-512; 3 rounds, the
other core busy): lanes vs numba at N = 70 0.85x per-chain J, 1.1-1.3x shared J; at N = 10
1.7x per-chain, 1.7-1.9x shared; Mountain Car 0.8-0.9x (N = 70 per chain), 1.1x (shared),
1.1-1.3x (N = 10). The issue's targets (4x / 8x at N = 70, 2x at N = 10) are not met: an
8x at N = 70 would need ~1.2 ns per update, 2.6x below this machine's AVX2 float64 roofline
(~3 ns). With no flips (beta = 100) the lane kernel still costs ~6 ns per update (draws,
thresholds, decisions): that fixed cost, not the field update, is what to cut next.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import time

import numba
import numpy as np
import torch
from numba import njit

from torch_ising.agents.embodied import make_embodiment
from torch_ising.sampler.backends.numba_lanes import LANES, lane_embodied_sweeps, lane_sweeps
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied, fully_connected


@njit(cache=True)
def _add_chain(n):
    x, y = 0.0, 1e-9
    for _ in range(n):
        x += y
    return x


def clock_ghz() -> float:
    """Core clock estimate: a dependent float add takes 3 cycles."""
    _add_chain(10)
    best = 1e9
    for _ in range(5):
        t = time.perf_counter()
        _add_chain(20_000_000)
        best = min(best, (time.perf_counter() - t) / 20_000_000)
    return 3.0 / (best * 1e9)


def vector_width() -> int:
    try:
        flags = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    except OSError:
        return 4
    return 8 if "avx512f" in flags else 4


def _cpu_ns(f, updates: int) -> float:
    t = time.process_time()
    f()
    return (time.process_time() - t) * 1e9 / updates


def case(kind: str, n_hidden_or_n: int, b: int, sweeps: int, shared: bool):
    """(label, N, one-chain kernel callable, lane kernel callable) for one configuration."""
    g = torch.Generator().manual_seed(0)
    if kind == "isolated":
        n = n_hidden_or_n
        one = IsingParams.random(1 if shared else b, fully_connected(n), g)
        params = one.repeat(b) if shared else one
        J = one.J[0] if shared else params.J
        beta = torch.linspace(0.5, 2.0, b, dtype=torch.float64)
        s0 = random_state(b, n, g)
        old = lambda: run(Chains(s0, g), params, beta, sweeps, backend="numba").spins  # noqa: E731
        new = lambda: lane_sweeps(s0, J, params.h, beta, sweeps, 1)  # noqa: E731
        return n, old, new
    emb = make_embodiment("mountain-car", n_hidden=n_hidden_or_n)
    top = embodied(n_hidden_or_n)
    n = top.n_units
    one = IsingParams.random(1 if shared else b, top, g)
    params = one.repeat(b) if shared else one
    J = one.J[0] if shared else params.J
    beta = torch.ones(b, dtype=torch.float64)
    s0 = random_state(b, n, g)
    e0 = emb.reset(b, g, torch.float64)
    f0 = emb.input_field(e0, n)
    old = lambda: run(Chains(s0, g, e0, f0), params, beta, sweeps,  # noqa: E731
                      embodiment=emb, backend="numba").spins
    new = lambda: lane_embodied_sweeps(s0, e0, f0, J, params.h, beta, sweeps, 1,  # noqa: E731
                                       emb)
    return n, old, new


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--rounds", type=int, default=None)
    args = ap.parse_args(argv)
    rounds = args.rounds or (1 if args.quick else 5)
    numba.set_num_threads(1)
    torch.set_num_threads(1)
    ghz, width = clock_ghz(), vector_width()
    configs = []
    for kind, size, b in [("isolated", 70, 64), ("isolated", 10, 256),
                          ("mountain-car", 64, 64), ("mountain-car", 4, 256)]:
        for shared in (False, True):
            configs.append((kind, size, b, shared))
    print(f"## Lane kernel vs numba kernel, one thread, {rounds} round(s) (L = {LANES} "
          f"float64 lanes; load average {os.getloadavg()[0]:.2f}; clock ~{ghz:.2f} GHz, "
          f"{width} float64 per vector FMA)\n")
    print("| body | N | J | chains | numba ns/update | lanes ns/update | speed-up | "
          "roofline ns/update (N/(2W) cycles) | lanes / roofline |")
    print("|---|---|---|---|---|---|---|---|---|")
    for kind, size, b, shared in configs:
        target = 2e6 if args.quick else 2e7
        n = size if kind == "isolated" else embodied(size).n_units
        sweeps = max(3, int(target / (b * n)))
        n, old, new = case(kind, size, b, sweeps, shared)
        old(), new()  # compile / warm
        updates = b * n * sweeps
        t_old, t_new = 1e9, 1e9
        for _ in range(rounds):
            t_old = min(t_old, _cpu_ns(old, updates))
            t_new = min(t_new, _cpu_ns(new, updates))
        roof = n / (2 * width) / ghz
        print(f"| {kind} | {n} | {'shared' if shared else 'per chain'} | {b} | {t_old:.2f} | "
              f"{t_new:.2f} | {t_old / t_new:.2f}x | {roof:.2f} | {t_new / roof:.1f} |")
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    beta_sweep_table(rounds, args.quick)


def beta_sweep_table(rounds: int, quick: bool) -> None:
    """The beta-sweep layout through the sampler core: 2 Mountain Car agents x K betas, with
    the reproduction's state counts and heights, ``Sampler`` on ``"numba"`` vs
    ``"numba-lanes"`` (betas of one agent in groups sharing J), numba's threads, wall time
    (ns per update per core = wall x threads / updates), best of the rounds, alternating."""
    from torch_ising.analysis.beta_sweep import log_betas, unit_groups
    from torch_ising.sampler.recorders import Behaviour, Recording, StateCounts
    from torch_ising.sampler.core import Chains, Sampler
    threads = numba.get_num_threads()
    k = 21 if quick else 101
    print(f"\n## Beta-sweep layout through the sampler: 2 agents x {k} betas, state counts "
          f"(hidden, sensors, motors, all up to 16 units) and heights, {threads} thread(s), "
          f"wall time\n")
    print("| N | sweeps | numba ns/update/core | lanes ns/update/core | speed-up |")
    print("|---|---|---|---|---|")
    for nh in ((4,) if quick else (4, 16, 64)):
        emb = make_embodiment("mountain-car", n_hidden=nh)
        top = embodied(nh)
        n = top.n_units
        agents = IsingParams.random(2, top, torch.Generator().manual_seed(nh))
        chains = agents.repeat(k)
        betas = torch.as_tensor(log_betas(k)).repeat(2)
        groups = unit_groups(n, emb.sensor_units, emb.motor_units)
        sweeps = max(50, int((2e5 if quick else 3e7) / (2 * k * n)))
        best = {}
        for _ in range(rounds + 1):  # the first round compiles and warms
            for backend in ("numba", "numba-lanes"):
                rec = Recording.of([StateCounts(groups), Behaviour()], 2 * k, n)
                smp = Sampler(chains, betas, embodiment=emb, backend=backend).start(
                    Chains.start(chains, torch.Generator().manual_seed(1), emb))
                t = time.perf_counter()
                smp.sweep(sweeps, rec, chunk=2048)
                best[backend] = min(best.get(backend, 1e9), time.perf_counter() - t)
        per = {b: best[b] * threads * 1e9 / (2 * k * n * sweeps) for b in best}
        print(f"| {n} | {sweeps} | {per['numba']:.1f} | {per['numba-lanes']:.1f} | "
              f"{best['numba'] / best['numba-lanes']:.2f}x |")


if __name__ == "__main__":
    main()
