"""Sweep speed: the naive one-unit-per-Python-call loop, the eager torch sweep and the numba
backend, side by side, for the isolated network and the embodied sweep with each environment.

    python benchmarks/bench_sweeps.py            # full run (a few minutes)
    python benchmarks/bench_sweeps.py --quick    # CI-size

Figures are spin (unit) updates per second: N per sweep and chain (the environment slot of an
embodied sweep is not counted). "wall" is updates / elapsed time; "cpu" is updates / CPU time of
this process (all threads), i.e. the rate per busy core, which is what a shared, loaded machine
still measures fairly; the machine's load average is printed with the tables. Ratios are to the
naive loop's wall rate measured in the same run. Ends with stage timings and an extrapolated
wall time of the paper's full protocol (the formula is printed with it).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np
import torch

from analysis.beta_sweep import SweepConfig, record_beta_sweep
from torch_ising.agents import make_embodiment
from torch_ising.backends import numba_cpu
from torch_ising.embodied_sweep import BehaviourStatistics, run_embodied_sweeps
from torch_ising.glauber import random_state, run_sweeps
from torch_ising.params import IsingParams
from torch_ising.statistics import SweepStatistics
from torch_ising.topology import embodied, fully_connected

ENVS = ("mountain-car", "acrobot")


# ----- the naive loop (the original style: one Python call per unit update, one chain) -------
def _naive_mountain_car(x: float, v: float, a: float, p) -> tuple[float, float]:
    v = v + (a * p.force + math.cos(3 * x) * (-p.gravity))
    v = min(max(v, -p.max_speed), p.max_speed)
    x = min(max(x + v, p.min_position), p.max_position)
    if (x == p.min_position and v < 0) or (p.right_wall_stops and x == p.max_position and v > 0):
        v = 0.0
    return x, v


def _naive_acrobot(s: np.ndarray, a: float, p) -> np.ndarray:
    def dsdt(y):
        th1, th2, w1, w2 = y
        m1, m2, l1, lc1, lc2, moi, g = (p.link_mass_1, p.link_mass_2, p.link_length_1,
                                        p.link_com_pos_1, p.link_com_pos_2, p.link_moi,
                                        p.gravity)
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(th2)) + 2 * moi
        d2 = m2 * (lc2**2 + l1 * lc2 * np.cos(th2)) + moi
        phi2 = m2 * lc2 * g * np.cos(th1 + th2 - np.pi / 2)
        phi1 = (-m2 * l1 * lc2 * w2**2 * np.sin(th2) - 2 * m2 * l1 * lc2 * w2 * w1 * np.sin(th2)
                + (m1 * lc1 + m2 * l1) * g * np.cos(th1 - np.pi / 2) + phi2)
        dd2 = ((a + d2 / d1 * phi1 - m2 * l1 * lc2 * w1**2 * np.sin(th2) - phi2)
               / (m2 * lc2**2 + moi - d2**2 / d1))
        return np.array([w1, w2, -(d2 * dd2 + phi1) / d1, dd2])
    dt = p.dt
    k1 = dsdt(s)
    k2 = dsdt(s + dt / 2 * k1)
    k3 = dsdt(s + dt / 2 * k2)
    k4 = dsdt(s + dt * k3)
    y = s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    y[:2] = (y[:2] + np.pi) % (2 * np.pi) - np.pi
    y[2] = np.clip(y[2], -p.max_vel_1, p.max_vel_1)
    y[3] = np.clip(y[3], -p.max_vel_2, p.max_vel_2)
    return y


def naive_sweeps(h: np.ndarray, J: np.ndarray, s: np.ndarray, beta: float, n_sweeps: int,
                 rng: np.random.Generator, env: str | None = None, env_params=None) -> None:
    """One chain, one Python-level call per unit update (numpy scalars), env step at a slot."""
    n = s.shape[0]
    slots = n + (env is not None)
    inputs = np.zeros(n)
    x = np.array([-0.5, 0.0]) if env == "mountain-car" else np.zeros(4)
    v_max = 0.045 if env == "mountain-car" else 4 * np.pi
    for _ in range(n_sweeps):
        for i in rng.permutation(slots):
            if i == n:
                a = float(np.round(s[-2:].mean()))
                if env == "mountain-car":
                    x[0], x[1] = _naive_mountain_car(x[0], x[1], a, env_params)
                    speed = x[1]
                else:
                    x = _naive_acrobot(x, a, env_params)
                    speed = x[2]
                k = min(max(int(np.floor((speed + v_max) / (2 * v_max) * 16)), 0), 15)
                inputs[:4] = [2 * ((k >> (3 - q)) & 1) - 1 for q in range(4)]
                continue
            field = h[i] + inputs[i] + J[i] @ s
            s[i] = 1.0 if rng.random() < 1.0 / (1.0 + np.exp(-2 * beta * field)) else -1.0


# ----- timing --------------------------------------------------------------------------------
def timed(fn, units: int, min_time: float, max_reps: int = 1 << 30) -> tuple[float, float]:
    """(wall rate, cpu rate) in updates/s of ``fn(reps)``, doing ``units`` updates per rep."""
    reps = 1
    while True:
        w0, c0 = time.perf_counter(), time.process_time()
        fn(reps)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        if wall >= min_time or reps >= max_reps:
            return units * reps / wall, units * reps / max(cpu, 1e-9)
        reps = min(max_reps, max(2 * reps, int(reps * 1.2 * min_time / max(wall, 1e-6))))


def setup(kind: str, n: int, batch: int, seed: int = 0):
    """Params, state, beta (and env state, field, embodiment) for one benchmark row."""
    g = torch.Generator().manual_seed(seed)
    if kind == "isolated":
        top, emb = fully_connected(n), None
    else:
        emb = make_embodiment(kind, n_hidden=n - 6)
        top = embodied(n - 6)
    # Couplings scaled as a learned network's (~1/sqrt(N)), so flips are neither rare nor
    # certain: the kernel's cost depends on the flip rate.
    params = IsingParams.random(batch, top, g, field_scale=0.2, coupling_scale=1 / math.sqrt(n))
    state = random_state(batch, n, g)
    beta = torch.ones(batch, dtype=torch.float64)
    if emb is None:
        return g, params, state, beta, None
    env_state = emb.reset(batch, g, torch.float64)
    return g, params, state, beta, (emb, env_state, emb.input_field(env_state, n))


def run(g, params, state, beta, env, sweeps, backend, stats=False, corr=True):
    b, n = state.shape
    st = SweepStatistics(b, n, correlations=corr) if stats else None
    if env is None:
        return run_sweeps(state, params, beta, g, sweeps, statistics=st, backend=backend)
    emb, env_state, field = env
    beh = BehaviourStatistics(b) if stats else None
    return run_embodied_sweeps(state, env_state, field, params, beta, g, sweeps, emb,
                               statistics=st, behaviour=beh, backend=backend)


def throughput_table(args) -> list[str]:
    rows = ["| sweep | N | method | chains | wall upd/s | cpu upd/s | x naive (wall) |",
            "|---|---|---|---|---|---|---|"]
    kinds = [("isolated", (10, 64, 70))] + [(e, (10, 70)) for e in ENVS]
    for kind, sizes in kinds:
        for n in sizes:
            g, params, state, beta, env = setup(kind, n, 1)
            rng = np.random.default_rng(0)
            h, J, s = params.h[0].numpy().copy(), params.J[0].numpy().copy(), state[0].numpy().copy()
            envp = None if env is None else env[0].kernel_spec["env_params"]
            naive, naive_cpu = timed(lambda r: naive_sweeps(h, J, s, 1.0, r, rng,
                                                            None if env is None else kind, envp),
                                     n, args.min_time)
            rows.append(f"| {kind} | {n} | naive loop | 1 | {naive:.3g} | {naive_cpu:.3g} | 1 |")
            for backend in ("torch", "numba"):
                for batch in args.batches:
                    # Eager sweeps cost ~N torch calls each; big batches are skipped there.
                    if backend == "torch" and batch * n > args.eager_limit:
                        rows.append(f"| {kind} | {n} | torch | {batch} | skipped | | |")
                        continue
                    g, params, state, beta, env = setup(kind, n, batch)
                    run(g, params, state, beta, env, 1, backend)  # compile / warm up
                    wall, cpu = timed(lambda r: run(g, params, state, beta, env, r, backend),
                                      batch * n, args.min_time)
                    rows.append(f"| {kind} | {n} | {backend} | {batch} | {wall:.3g} | "
                                f"{cpu:.3g} | {wall / naive:.0f} |")
    return rows


def local_field_table(args) -> list[str]:
    rows = ["| sweep | N | local field | chains | wall upd/s | cpu upd/s |", "|---|---|---|---|---|---|"]
    batch = 100 if args.quick else 1000
    for kind in ("isolated", "mountain-car"):
        for n in (10, 70):
            g, params, state, beta, env = setup(kind, n, batch)
            for lf in ("incremental", "dot"):
                def go(r):
                    if env is None:
                        numba_cpu.numba_backend(state, params, beta, g, r, None, None, None,
                                                local_field=lf)
                    else:
                        numba_cpu.numba_embodied_backend(state, env[1], env[2], params, beta, g,
                                                         r, env[0], None, None, local_field=lf)
                go(1)
                wall, cpu = timed(go, batch * n, args.min_time)
                rows.append(f"| {kind} | {n} | {lf} | {batch} | {wall:.3g} | {cpu:.3g} |")
    return rows


def stage_table(args) -> tuple[list[str], list[str]]:
    """Stage timings with statistics on, and the extrapolated full protocol."""
    scale = 0.1 if args.quick else 1.0
    rows = ["| stage | config | measured | seconds | upd/s (wall) |", "|---|---|---|---|---|"]
    sizes_h = (1, 2, 4, 8, 16, 32, 64)

    def stage(name, kind, n, batch, sweeps, corr):
        g, params, state, beta, env = setup(kind, n, batch)
        run(g, params, state, beta, env, 2, "numba", stats=True, corr=corr)
        w0 = time.perf_counter()
        run(g, params, state, beta, env, sweeps, "numba", stats=True, corr=corr)
        sec = time.perf_counter() - w0
        rate = batch * n * sweeps / sec
        rows.append(f"| {name} | {kind}, N={n}, {batch} chains | {sweeps} sweeps | {sec:.3g} | "
                    f"{rate:.3g} |")
        return sec, rate

    def hist_stage(name, env, n, agents, betas, sweeps, groups=None, chunk=256,
                   kernel_histograms=True):
        # record_beta_sweep as the analyses call it: histograms of the unit groups (or the
        # full state for Zipf) and the mean height, one reset at the start, no warmup
        g, params, _, _, e = setup(env, n, agents)
        cfg = SweepConfig(n_betas=1, sweeps=sweeps, reset_every=sweeps, chunk=chunk)
        warm = SweepConfig(n_betas=1, sweeps=2, reset_every=2, chunk=chunk)
        record_beta_sweep(params, e[0], betas, warm, g, groups=groups,
                          kernel_histograms=kernel_histograms)   # compile
        w0 = time.perf_counter()
        res = record_beta_sweep(params, e[0], betas, cfg, g, groups=groups,
                                kernel_histograms=kernel_histograms)
        sec = time.perf_counter() - w0
        chains = agents * len(betas)
        # the sweeps (and reset) loop, apart from the once-per-run setup and the final
        # compaction of the count tables, so that only the loop is scaled up
        loop = chains * sweeps / res.sweeps_per_s
        rows.append(f"| {name} | {env}, N={n}, {chains} chains | {sweeps} sweeps | "
                    f"{loop:.3g} (+{sec - loop:.2g} once) | {chains * n * sweeps / loop:.3g} |")
        assert res.histograms == ("kernel" if kernel_histograms else "torch")
        return loop, sec - loop

    train = beta_s = zipf = beta_h = zipf_h = 0.0
    paper_betas = np.logspace(-1, 1, 101)
    for env in ENVS:
        for nh in sizes_h:
            n = nh + 6
            # One training trial: 5000 sweeps of the 10 agents of one size (means, correlations,
            # heights); the learning update itself is not timed.
            sweeps = int(5000 * scale)
            sec, _ = stage("training trial", env, n, 10, sweeps, True)
            train += 1000 * sec * 5000 / sweeps
            # Beta sweep: the 10 agents x 101 betas of one size as 1010 chains (means and
            # energy moments, no correlations); timed over a slice and scaled to 10^6 sweeps.
            sweeps = int(200 * scale) + 10
            sec, rate = stage("beta-sweep point", env, n, 1010, sweeps, False)
            beta_s += sec * 1e6 / sweeps
            # The same point as record_beta_sweep runs it: state histograms counted in the
            # kernel (hidden for N_h <= 16, sensors, motors, full state for N <= 16), heights.
            loop, once = hist_stage("beta-sweep point with histograms", env, n, 10,
                                    paper_betas, sweeps)
            beta_h += loop * 1e6 / sweeps + once
            if nh == 4:  # the sweep-by-sweep path that packs states in torch, for comparison
                hist_stage("beta-sweep point, torch packing", env, n, 10, paper_betas, sweeps,
                           kernel_histograms=False)
    # Zipf: 10^8 sweeps per agent at beta 1, the 10 agents of a size as 10 chains, no
    # statistics (the pattern counting itself is not in the kernel, so not timed).
    for env in ENVS:
        for nh in sizes_h:
            n = nh + 6
            g, params, state, beta, e = setup(env, n, 10)
            run(g, params, state, beta, e, 2, "numba")
            sweeps = int(2000 * scale) + 10
            w0 = time.perf_counter()
            run(g, params, state, beta, e, sweeps, "numba")
            zipf += (time.perf_counter() - w0) * 1e8 / sweeps
            # with the full-state codes written by the kernel and counted (sparse histogram)
            loop, once = hist_stage("zipf with state counting", env, n, 10, [1.0], sweeps,
                                    groups={"all": tuple(range(n))}, chunk=2048)
            zipf_h += loop * 1e8 / sweeps + once
    iso = 0.0
    for n in (4, 8, 16, 32, 64):
        sweeps = int(1000 * n * scale)
        sec, _ = stage("isolated learning step", "isolated", n, 10, sweeps, True)
        iso += 1000 * sec * 1000 * n / sweeps
    bare = {k: v / 3600 for k, v in
            (("training", train), ("beta sweeps", beta_s), ("zipf", zipf), ("isolated", iso))}
    real = dict(bare, **{"beta sweeps": beta_h / 3600, "zipf": zipf_h / 3600})
    out = ["| protocol part | hours, bare kernel | hours, with histograms / counting |",
           "|---|---|---|"]
    out += [f"| {k} | {v:.3g} | {real[k]:.3g} |" for k, v in bare.items()]
    out.append(f"| total | {sum(bare.values()):.3g} | {sum(real.values()):.3g} |")
    out.append("")
    out.append("Formula: T = sum over parts and configurations of (measured seconds of the timed "
               "slice) x (protocol sweeps / timed sweeps) (+ the once-per-run seconds of the "
               "histogram rows). Training: 2 envs x 7 sizes x 1000 "
               "trials x t(5000 sweeps, 10 chains, N = N_h + 6). Beta sweeps: 2 envs x 7 sizes "
               "x t(10^6 sweeps, 1010 chains = 10 agents x 101 betas). Zipf: 2 envs x 7 sizes "
               "x t(10^8 sweeps, 10 chains). Isolated learning: 5 sizes x 1000 steps x "
               "t(1000 N sweeps, 10 chains, correlations on). The last column times beta sweeps "
               "and Zipf with record_beta_sweep (kernel histograms, heights; Zipf: full-state "
               "codes counted by a sparse histogram, whose per-chunk sort grows with the "
               "distinct states seen, so a short slice under-estimates long Zipf runs of big "
               "networks). Learning updates and file I/O are not included.")
    return rows, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CI-size run (seconds, not minutes)")
    ap.add_argument("--min-time", type=float, default=None, help="seconds per measurement")
    ap.add_argument("--stages-only", action="store_true",
                    help="only the stage timings and the extrapolated protocol")
    args = ap.parse_args()
    if args.min_time is None:
        args.min_time = 0.05 if args.quick else 0.4
    args.batches = (1, 10, 100) if args.quick else (1, 10, 100, 1000, 10000)
    args.eager_limit = 2000 if args.quick else 100000
    import numba
    print(f"# bench_sweeps on {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, numba {numba.__version__} with {numba.get_num_threads()} "
          f"threads, torch {torch.__version__} with {torch.get_num_threads()} threads; "
          f"load average at start {os.getloadavg()[0]:.1f}")
    t0 = time.perf_counter()
    if not args.stages_only:
        print("\n## Throughput (spin updates per second)\n")
        print("\n".join(throughput_table(args)))
        print("\n## Local field: incremental vs dot product (numba)\n")
        print("\n".join(local_field_table(args)))
    print("\n## Stage timings (numba, statistics on)\n")
    stages, protocol = stage_table(args)
    print("\n".join(stages))
    print("\n## Paper's full protocol, extrapolated\n")
    print("\n".join(protocol))
    print(f"\n(benchmark took {time.perf_counter() - t0:.0f} s; load average at end "
          f"{os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
