"""Sweep speed: the naive one-unit-per-Python-call loop, the eager torch sweep and the numba
backend, side by side, for the isolated network and the embodied sweep with each environment.

    python benchmarks/bench_sweeps.py            # full run (a few minutes)
    python benchmarks/bench_sweeps.py --quick    # CI-size

Figures are spin (unit) updates per second: N per sweep and chain (the environment slot of an
embodied sweep is not counted). "wall" is updates / elapsed time; "cpu" is updates / CPU time of
this process (all threads), i.e. the rate per busy core, which is what a shared, loaded machine
still measures fairly; the machine's load average is printed with the tables. Ratios are to the
naive loop's wall rate measured in the same run; naive and compiled rates are each the best
of three measurements (the machine's rates drift between rows). Ends with stage timings and an
extrapolated wall time of ``reproduce --preset paper`` (the formula is printed with it).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np
import torch

from torch_ising.analysis.beta_sweep import SweepConfig, record_beta_sweep
from torch_ising.agents.embodied import make_embodiment
from torch_ising.sampler.backends import numba_cpu
from torch_ising.sampler.statistics import BehaviourStatistics
from torch_ising.envs import MountainCarParams
from torch_ising.envs.registry import get_env
from torch_ising.sampler.core import Chains
from torch_ising.sampler.core import run as core_run
from torch_ising.sampler.recorders import Behaviour, EnergyMoments, Moments, Recording
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import embodied, fully_connected

# the paper's bodies: what the paper-scale extrapolation runs (and what the naive loops model)
ENVS = ("mountain-car", "acrobot")
EPS = float(np.finfo(np.float64).eps)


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
    spec = get_env(env) if env is not None else None
    n_sensors, n_motors = (spec.n_sensors, spec.n_motors) if spec else (0, 0)
    car = isinstance(env_params, MountainCarParams)  # the naive physics is written per body
    x = np.array([-0.5, 0.0]) if car else np.zeros(4)
    v_max = spec.module.sensor_range(env_params) if spec else 0.0
    for _ in range(n_sweeps):
        for i in rng.permutation(slots):
            if i == n:
                a = float(np.round(s[n - n_motors:].mean()))
                if car:
                    x[0], x[1] = _naive_mountain_car(x[0], x[1], a, env_params)
                    k = np.floor((x[1] + v_max) / (2 * v_max + 10 * EPS) * 16)
                else:
                    x = _naive_acrobot(x, a, env_params)
                    k = np.floor((x[2] * (1 - 10 * EPS) + v_max) / (2 * v_max) * 16)
                k = min(max(int(k), 0), 15)  # the published speed codings (SPEC 4)
                inputs[:n_sensors] = [2 * ((k >> (n_sensors - 1 - q)) & 1) - 1
                                      for q in range(n_sensors)]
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
        spec = get_env(kind)
        n_hidden = n - spec.n_io_units  # n counts the body's sensor and motor units too
        emb = make_embodiment(spec, n_hidden=n_hidden)
        top = embodied(n_hidden, spec.n_sensors, spec.n_motors)
    # Couplings scaled as a learned network's (~1/sqrt(N)), so flips are neither rare nor
    # certain: the kernel's cost depends on the flip rate.
    params = IsingParams.random(batch, top, g, field_scale=0.2, coupling_scale=1 / math.sqrt(n))
    state = random_state(batch, n, g)
    beta = torch.ones(batch, dtype=torch.float64)
    if emb is None:
        return g, params, state, beta, None
    env_state = emb.reset(batch, g, torch.float64)
    return g, params, state, beta, (emb, env_state, emb.input_field(env_state, n))


def run(g, params, state, beta, env, sweeps, backend, stats=False, corr=True, rule=None):
    b, n = state.shape
    recorders = [Moments(corr), EnergyMoments()] if stats else []
    if env is None:
        rec = Recording.of(recorders, b, n) if stats else None
        return core_run(Chains(state, g), params, beta, sweeps, recording=rec, rule=rule,
                        backend=backend).spins
    emb, env_state, field = env
    rec = Recording.of(recorders + [Behaviour()], b, n) if stats else None
    return core_run(Chains(state, g, env_state, field), params, beta, sweeps, embodiment=emb,
                    recording=rec, backend=backend).spins


def _old_and_new(old, new, min_time: float) -> tuple[float, float]:
    """Seconds per call of ``old`` and ``new``, best of three, alternated so that drifting
    load hits both alike."""
    t_old, t_new = [], []
    for _ in range(3):
        t_old.append(1 / timed(old, 1, min_time)[0])
        t_new.append(1 / timed(new, 1, min_time)[0])
    return min(t_old), min(t_new)


def core_table(args) -> list[str]:
    """The sampler core against calling the backend's implementation directly (what the core
    adds: the request's checks, the backend choice, the recording), and a kernel session's
    step against :meth:`Sampler.sweep`, in one run."""
    from torch_ising.sampler.backends.sessions import numba_session
    from torch_ising.sampler.core import Sampler
    from torch_ising.sampler.registry import BACKENDS
    numba = BACKENDS["numba"].rules
    rows = ["| request | sweeps per call | backend called directly ms | core ms | core / direct |",
            "|---|---|---|---|---|"]
    for kind, n, batch in (("isolated", 70, 8), ("mountain-car", 14, 10)):
        g, params, state, beta, env = setup(kind, n, batch)
        for sweeps in (1, 100):
            if env is None:
                def old(reps):
                    for _ in range(reps):
                        st = SweepStatistics(batch, n)
                        numba["glauber"](state, params, beta, g, sweeps, None, None, st)

                def new(reps):
                    for _ in range(reps):
                        rec = Recording.of([Moments()], batch, n)
                        core_run(Chains(state, g), params, beta, sweeps, recording=rec,
                                 backend="numba")
            else:
                emb, env_state, field = env

                def old(reps):
                    for _ in range(reps):
                        st, beh = SweepStatistics(batch, n), BehaviourStatistics(batch)
                        numba["embodied"](state, env_state, field, params, beta, g, sweeps,
                                          emb, st, beh)

                def new(reps):
                    for _ in range(reps):
                        rec = Recording.of([Moments(), Behaviour()], batch, n)
                        core_run(Chains(state, g, env_state, field), params, beta, sweeps,
                                 embodiment=emb, recording=rec, backend="numba")
            o, c = _old_and_new(old, new, args.min_time)
            rows.append(f"| {kind} N={n} B={batch} | {sweeps} | {o * 1e3:.3f} | "
                        f"{c * 1e3:.3f} | {c / o:.3f} |")
    g, params, state, beta, env = setup("mountain-car", 14, 10)
    emb, env_state, field = env
    session = numba_session(params, beta, emb, state, env_state, field, g)
    sampler = Sampler(params, beta, embodiment=emb, backend="numba").start(
        Chains(state, g, env_state, field))

    def old_step(reps):
        for _ in range(reps):
            session.step()

    def new_step(reps):
        for _ in range(reps):
            sampler.sweep()
    o, c = _old_and_new(old_step, new_step, args.min_time)
    rows.append(f"| mountain-car N=14 B=10, stepwise (session vs Sampler) | 1 | "
                f"{o * 1e3:.4f} | {c * 1e3:.4f} | {c / o:.3f} |")
    return rows


def block_gibbs_table(args) -> list[str]:
    """An RBM of 64 + 64 units: the colour-class sweep (two batched updates per sweep)
    against the sequential sweep, in spin updates per second, in one run."""
    from torch_ising.model.topology import bipartite
    rows = ["| sweep | chains | wall upd/s | x sequential torch | x sequential numba |",
            "|---|---|---|---|---|"]
    n = 128
    for batch in (1, 100):
        g = torch.Generator().manual_seed(0)
        params = IsingParams.random(batch, bipartite(64, 64), g, field_scale=0.2,
                                    coupling_scale=1 / math.sqrt(64))
        state = random_state(batch, n, g)
        rates = {}
        for name, sweeps in (("torch", 2), ("numba", 200), ("block-gibbs", 200)):
            rule, backend = ("block-gibbs", "torch") if name == "block-gibbs" else (None, name)
            fn = lambda reps: core_run(Chains(state, g), params, 1.0,  # noqa: E731
                                       sweeps * reps, rule=rule, backend=backend)
            fn(1)  # compile / load the kernel outside the timing
            rates[name] = timed(fn, n * batch * sweeps, args.min_time)[0]
        for backend in ("torch", "numba", "block-gibbs"):
            r = rates[backend]
            rows.append(f"| {backend} | {batch} | {r:.3g} | {r / rates['torch']:.1f} | "
                        f"{r / rates['numba']:.2f} |")
    return rows


def throughput_table(args) -> list[str]:
    rows = ["| sweep | N | method | chains | wall upd/s | cpu upd/s | x naive (wall) |",
            "|---|---|---|---|---|---|---|"]
    kinds = [("isolated", (10, 64, 70))] + [(e, (10, 70)) for e in ENVS]
    for kind, sizes in kinds:
        for n in sizes:
            g, params, state, beta, env = setup(kind, n, 1)
            rng = np.random.default_rng(0)
            h, J, s = params.h[0].numpy().copy(), params.J[0].numpy().copy(), state[0].numpy().copy()
            envp = None if env is None else get_env(kind).params()  # make_embodiment's preset
            # best of three (the naive loop's rate varied up to 2x between runs on the
            # shared machine)
            naive, naive_cpu = max(timed(lambda r: naive_sweeps(h, J, s, 1.0, r, rng,
                                                                None if env is None else kind,
                                                                envp),
                                         n, args.min_time) for _ in range(3))
            rows.append(f"| {kind} | {n} | naive loop | 1 | {naive:.3g} | {naive_cpu:.3g} | 1 |")
            for backend in ("torch", "numba"):
                for batch in args.batches:
                    # Eager sweeps cost ~N torch calls each; big batches are skipped there.
                    if backend == "torch" and batch * n > args.eager_limit:
                        rows.append(f"| {kind} | {n} | torch | {batch} | skipped | | |")
                        continue
                    g, params, state, beta, env = setup(kind, n, batch)
                    run(g, params, state, beta, env, 1, backend)  # compile / warm up
                    # compiled rows: best of three too, as the naive loop (the shared
                    # machine's rates drift by up to ~25% between rows)
                    repeats = 3 if backend != "torch" else 1
                    wall, cpu = max(timed(lambda r: run(g, params, state, beta, env, r, backend),
                                          batch * n, args.min_time) for _ in range(repeats))
                    rows.append(f"| {kind} | {n} | {backend} | {batch} | {wall:.3g} | "
                                f"{cpu:.3g} | {wall / naive:.0f} |")
    return rows


def local_field_table(args) -> list[str]:
    rows = ["| sweep | N | local field | chains | wall upd/s | cpu upd/s |", "|---|---|---|---|---|---|"]
    batch = 100 if args.quick else 1000
    for kind in ("isolated", ENVS[0]):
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


def compile_table(args) -> list[str]:
    """torch.compile of the eager sweep (inductor), a CPU candidate, beside eager and numba."""
    from torch_ising.sampler.rules.glauber import draw_sweep_randomness, sweep_with_randomness

    rows = ["| sweep | N | chains | method | compile s | wall upd/s |", "|---|---|---|---|---|---|"]
    batch = 1000
    for n in (10, 70):
        g, params, state, beta, _ = setup("isolated", n, batch)
        order, u = draw_sweep_randomness(batch, n, g, torch.float64)
        compiled = torch.compile(sweep_with_randomness, dynamic=False)
        w0 = time.perf_counter()
        out = compiled(state, params, beta, order, u)
        first = time.perf_counter() - w0
        assert torch.equal(out, sweep_with_randomness(state, params, beta, order, u))
        for name, fn in (("torch.compile", compiled), ("eager torch", sweep_with_randomness)):
            wall, _ = timed(lambda r: [fn(state, params, beta, order, u) for _ in range(r)],
                            batch * n, args.min_time)
            rows.append(f"| isolated | {n} | {batch} | {name} | "
                        f"{first if fn is compiled else 0:.3g} | {wall:.3g} |")
        run(g, params, state, beta, None, 1, "numba")
        wall, _ = max(timed(lambda r: run(g, params, state, beta, None, r, "numba"), batch * n,
                            args.min_time) for _ in range(3))
        rows.append(f"| isolated | {n} | {batch} | numba | | {wall:.3g} |")
    return rows


def stage_table(args) -> tuple[list[str], list[str]]:
    """Stage timings (timed slices) and the extrapolated ``reproduce --preset paper``.

    Every part of the paper preset (``torch_ising.reproduction.PRESETS["paper"]``) is
    timed on a slice of its sweeps (or controllers) and scaled up by the preset's own counts:
    sizes, agents, trials, betas, sweeps, ours and the authors' agents.
    """
    from torch_ising.analysis.agent_runs import trajectories
    from torch_ising.analysis.task_difficulty import PROTOCOL, task_difficulty
    from torch_ising.agents.embodied import EmbodiedAgents
    from torch_ising.reproduction import BEHAVIOUR_BETAS, PRESETS
    from torch_ising.lattice.critical import sample_lattice

    p = PRESETS["paper"]
    scale = 0.1 if args.quick else 1.0
    rows = ["| stage | config | measured | seconds | upd/s (wall) |", "|---|---|---|---|---|"]
    parts: dict[str, float] = {}
    notes: dict[str, str] = {}

    def add(part: str, seconds: float, note: str) -> None:
        parts[part] = parts.get(part, 0.0) + seconds
        notes.setdefault(part, note)

    def stage(name, kind, n, batch, sweeps, corr):
        g, params, state, beta, env = setup(kind, n, batch)
        run(g, params, state, beta, env, 2, "numba", stats=True, corr=corr)
        w0 = time.perf_counter()
        run(g, params, state, beta, env, sweeps, "numba", stats=True, corr=corr)
        sec = time.perf_counter() - w0
        rows.append(f"| {name} | {kind}, N={n}, {batch} chains | {sweeps} sweeps | {sec:.3g} | "
                    f"{batch * n * sweeps / sec:.3g} |")
        return sec

    def hist_stage(name, env, n, agents, betas, sweeps, groups=None, chunk=256):
        # record_beta_sweep as the analyses call it (kernel histograms, heights, one reset)
        g, params, _, _, e = setup(env, n, agents)
        cfg = SweepConfig(n_betas=1, sweeps=sweeps, reset_every=sweeps, chunk=chunk)
        warm = SweepConfig(n_betas=1, sweeps=2, reset_every=2, chunk=chunk)
        record_beta_sweep(params, e[0], betas, warm, g, groups=groups)   # compile
        w0 = time.perf_counter()
        res = record_beta_sweep(params, e[0], betas, cfg, g, groups=groups)
        sec = time.perf_counter() - w0
        chains = agents * len(betas)
        # the sweeps loop apart from the once-per-run setup and the final compaction of the
        # count tables, so that only the loop is scaled up
        loop = chains * sweeps / res.sweeps_per_s
        rows.append(f"| {name} | {env}, N={n}, {chains} chains | {sweeps} sweeps | "
                    f"{loop:.3g} (+{sec - loop:.2g} once) | {chains * n * sweeps / loop:.3g} |")
        return loop, sec - loop

    # lattice P(c): one 20 x 20 replica, warm-up + sweeps
    lat = p.lattice
    sweeps = int(20000 * scale)
    w0 = time.perf_counter()
    sample_lattice(lat["size"], sweeps, 0, 1, torch.Generator().manual_seed(0))
    sec = time.perf_counter() - w0
    rows.append(f"| lattice P(c) | L={lat['size']}, 1 replica | {sweeps} sweeps | {sec:.3g} | "
                f"{lat['size'] ** 2 * sweeps / sec:.3g} |")
    add("lattice P(c)", sec * (lat["sweeps"] + lat["warmup"]) / sweeps,
        f"{lat['sweeps'] + lat['warmup']:.0e} sweeps of one L = {lat['size']} lattice")
    # isolated learning (correlations on) and heat capacity (ours + the authors' networks)
    hc_chains = p.iso_networks * p.hc_betas
    for n in p.iso_sizes:
        sweeps = int(100 * n * scale) + 10
        sec = stage("isolated learning step", "isolated", n, p.iso_networks, sweeps, True)
        add("isolated learning", p.iso_steps * sec * p.iso_sweeps_per_unit * n / sweeps,
            f"{len(p.iso_sizes)} sizes x {p.iso_steps} steps x {p.iso_sweeps_per_unit} N sweeps,"
            f" {p.iso_networks} networks")
        sweeps = int(200 * scale) + 10
        sec = stage("heat-capacity point", "isolated", n, hc_chains, sweeps, False)
        copies = 1 + (n in p.authors_iso_sizes)
        add("heat capacity", copies * sec * (p.hc_sweeps + p.hc_warmup) / sweeps,
            f"ours + authors' networks x {p.hc_betas} betas x {p.hc_sweeps + p.hc_warmup} "
            f"sweeps")
    log_betas_paper = np.logspace(-1, 1, p.sweep_betas)
    for env in ENVS:
        for nh in sorted(set(p.train_sizes) | set(p.authors_sweep_sizes)):
            n = nh + get_env(env).n_io_units
            if nh in p.train_sizes:
                # one training trial: the agents of one size, means, correlations, heights
                sweeps = int(p.train_sweeps * scale)
                sec = stage("training trial", env, n, p.train_agents, sweeps, True)
                add("training", p.train_trials * sec * p.train_sweeps / sweeps,
                    f"2 envs x {len(p.train_sizes)} sizes x {p.train_trials} trials x "
                    f"{p.train_sweeps} sweeps, {p.train_agents} agents")
            # beta sweep: agents x betas as one batch, kernel histograms and heights
            sweeps = int(200 * scale) + 10
            loop, once = hist_stage("beta-sweep point", env, n, 10, log_betas_paper, sweeps)
            copies = (nh in p.train_sizes) + (nh in p.authors_sweep_sizes)
            add("beta sweeps", copies * (loop * p.sweep_sweeps / sweeps + once),
                f"ours + authors' agents x 2 envs x sizes x {p.sweep_betas} betas x "
                f"{p.sweep_sweeps:.0e} sweeps")
    for env in ENVS:
        ours = [nh for nh in p.zipf_sizes if nh in p.train_sizes]
        for nh in sorted(set(ours) | set(p.authors_zipf_sizes)):
            n = nh + get_env(env).n_io_units
            # long enough that first touches of the dense count table (336 MB at N = 22)
            # do not dominate the slice
            sweeps = int(200000 * scale) + 10
            loop, once = hist_stage("zipf (full-state counts)", env, n, 10, [1.0], sweeps,
                                    groups={"all": tuple(range(n))}, chunk=2048)
            copies = (nh in ours) + (nh in p.authors_zipf_sizes)
            add("zipf", copies * (loop * p.zipf_sweeps / sweeps + once),
                f"ours + authors' agents x 2 envs x N_h {sorted(set(ours))} x "
                f"{p.zipf_sweeps:.0e} sweeps")
        # behaviour: one agent at 3 betas, every sweep recorded (one kernel call per sweep)
        sweeps = int(500 * scale) + 10
        agents = EmbodiedAgents.new(env, max(p.train_sizes), 1, torch.Generator().manual_seed(0))
        trajectories(agents, BEHAVIOUR_BETAS, 5)
        w0 = time.perf_counter()
        trajectories(agents, BEHAVIOUR_BETAS, sweeps)
        sec = time.perf_counter() - w0
        rows.append(f"| behaviour | {env}, N={agents.n_units}, 1 agent x 3 betas | {sweeps} "
                    f"sweeps | {sec:.3g} | |")
        add("behaviour", 2 * sec * p.behaviour_sweeps / sweeps,
            f"ours + authors' x 2 envs x 3 betas x {p.behaviour_sweeps} recorded sweeps")
        # task difficulty: random controllers
        count = int(100 * scale) + 10
        w0 = time.perf_counter()
        task_difficulty(env, count, p.td_hidden)
        sec = time.perf_counter() - w0
        rows.append(f"| task difficulty | {env}, N_h={p.td_hidden}, {count} controllers | "
                    f"{PROTOCOL[env]} sweeps | {sec:.3g} | |")
        add("task difficulty", sec * p.td_controllers / count,
            f"2 envs x {p.td_controllers} random controllers")
    # Fig. S2: correlations at beta = 1 of the largest networks and agents
    sweeps = int(2000 * scale) + 10
    sec = stage("S2 correlations", "isolated", 64, 10, sweeps, True)
    add("S2 correlations", sec * p.s2_sweeps / sweeps,
        f"{p.s2_sweeps:.0e} sweeps (+10% warm-up for agents) of 10 networks and of "
        f"ours + authors' agents x 2 envs")
    for env in ENVS:
        sec = stage("S2 correlations", env, max(p.train_sizes) + get_env(env).n_io_units, 10,
                    sweeps, True)
        add("S2 correlations", 2 * sec * 1.1 * p.s2_sweeps / sweeps, "")
    out = ["| protocol part | what (from PRESETS['paper']) | hours |", "|---|---|---|"]
    out += [f"| {k} | {notes[k]} | {v / 3600:.3g} |" for k, v in parts.items()]
    out.append(f"| total | | {sum(parts.values()) / 3600:.3g} |")
    out.append("")
    out.append("Formula: each part = sum over its configurations of (measured seconds of the "
               "timed slice) x (protocol sweeps or controllers / timed ones) (+ the "
               "once-per-run seconds of the histogram rows) x (1 or 2: ours and the authors' "
               "agents or networks). Zipf counts full states in the kernel's dense table "
               "(up to N = 23 for 10 chains within 1 GiB), so its slice rate holds for the "
               "full run (benchmarks/bench_zipf.py measures one full run). First touches of "
               "the dense count tables fall inside the short slices, so those rows lean high. "
               "Learning updates, figures and file I/O are not included.")
    return rows, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="CI-size run (seconds, not minutes)")
    ap.add_argument("--min-time", type=float, default=None, help="seconds per measurement")
    ap.add_argument("--stages-only", action="store_true",
                    help="only the stage timings and the extrapolated protocol")
    ap.add_argument("--torch-compile", action="store_true",
                    help="add torch.compile of the eager sweep as a CPU candidate (~1 min of "
                         "compilation)")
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
        print("\n## The sampler core's overhead (best of 3, direct and core alternated)\n")
        print("\n".join(core_table(args)))
        print("\n## Throughput (spin updates per second)\n")
        print("\n".join(throughput_table(args)))
        print("\n## Block-Gibbs vs sequential sweeps (RBM of 64 + 64 units)\n")
        print("\n".join(block_gibbs_table(args)))
        print("\n## Local field: incremental vs dot product (numba)\n")
        print("\n".join(local_field_table(args)))
        if args.torch_compile:
            print("\n## CPU candidates: torch.compile of the eager sweep\n")
            print("\n".join(compile_table(args)))
    print("\n## Stage timings (numba; timed slices of the paper preset's stages)\n")
    stages, protocol = stage_table(args)
    print("\n".join(stages))
    print("\n## `reproduce --preset paper`, extrapolated\n")
    print("\n".join(protocol))
    print(f"\n(benchmark took {time.perf_counter() - t0:.0f} s; load average at end "
          f"{os.getloadavg()[0]:.1f})")


if __name__ == "__main__":
    main()
