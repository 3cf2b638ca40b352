"""Compiled bodies against each other and against eager: embodied unit updates per second.

Rows, all at beta = 1 with random couplings, through the public sampler on the same machine in
the same run:
  * Mountain Car and the Acrobot (paper presets), the built-in bodies, on the compiled backend;
  * CartPole (``torch_ising.envs.cartpole``, a user-style body with a ``KernelBody``) compiled,
    and eager (``backend="torch"``, fewer sweeps).
The table gives unit updates per second (chains x N x sweeps / s, best of ``--repeats``). The
one-off compile (or disk-cache load) of each body's kernel is done before timing and printed.

The script runs on this tree (``torch_ising.sampler.core.run``) and on trees before the sampler
core (``torch_ising.embodied_sweep.run_embodied_sweeps``), so one script measures a change:

    PYTHONPATH=/path/to/old/tree python benchmarks/bench_bodies.py
    python benchmarks/bench_bodies.py [--quick] [--chains 100] [--hidden 4 64]
"""

from __future__ import annotations

import argparse
import time

import torch

try:  # this tree
    from torch_ising.agents.embodied import make_embodiment
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import embodied
    from torch_ising.sampler.core import Chains, run
    from torch_ising.sampler.rules.glauber import random_state

    def sweeps(state, env_state, field, params, g, n, emb, backend):
        run(Chains(state, g, env_state, field), params, 1.0, n, embodiment=emb,
            backend=backend)
except ImportError:  # a tree before the package layout and the sampler core
    from torch_ising.agents import make_embodiment
    from torch_ising.embodied_sweep import run_embodied_sweeps
    from torch_ising.glauber import random_state
    from torch_ising.params import IsingParams
    from torch_ising.topology import embodied

    def sweeps(state, env_state, field, params, g, n, emb, backend):
        run_embodied_sweeps(state, env_state, field, params, 1.0, g, n, emb, backend=backend)

import torch_ising.envs.cartpole  # noqa: E402,F401  (registers "cartpole")


def _setup(env: str, n_hidden: int, chains: int):
    emb = make_embodiment(env, n_hidden=n_hidden)
    top = embodied(n_hidden)
    g = torch.Generator().manual_seed(0)
    params = IsingParams.random(chains, top, g)
    state = random_state(chains, top.n_units, g)
    env_state = emb.reset(chains, g, torch.float64)
    field = emb.input_field(env_state, top.n_units)
    return emb, top, g, params, state, env_state, field


def _rate(env: str, n_hidden: int, chains: int, n_sweeps: int, backend: str,
          repeats: int) -> tuple[float, float]:
    """(best wall-clock rate, best CPU-time rate) in unit updates per second. The CPU-time
    rate (updates / CPU seconds of all the process's threads) is the steadier one on a shared
    machine, where the wall clock also counts the time other processes hold the cores."""
    emb, top, g, params, state, env_state, field = _setup(env, n_hidden, chains)
    sweeps(state, env_state, field, params, g, 2, emb, backend)
    best = best_cpu = 0.0
    updates = chains * top.n_units * n_sweeps
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        sweeps(state, env_state, field, params, g, n_sweeps, emb, backend)
        best = max(best, updates / (time.perf_counter() - t0))
        best_cpu = max(best_cpu, updates / max(time.process_time() - c0, 1e-9))
    return best, best_cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI size: few sweeps, one repeat")
    ap.add_argument("--chains", type=int, default=100)
    ap.add_argument("--hidden", type=int, nargs="+", default=[4, 64])
    ap.add_argument("--backend", default="numba", help="the compiled backend (numba, "
                    "numba-lanes)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--eager", action="store_true", help="add CartPole on the eager backend")
    ap.add_argument("--bodies", nargs="+", default=["mountain-car", "acrobot", "cartpole"])
    args = ap.parse_args()
    eager_sweeps, fast_sweeps, repeats = (5, 200, 1) if args.quick else (40, 4000,
                                                                         args.repeats)
    bodies = tuple(args.bodies)
    for env in bodies:
        t0 = time.perf_counter()
        _rate(env, 1, 2, 1, args.backend, 1)  # compiles (or loads) the body's kernel
        print(f"{env}: kernel ready in {time.perf_counter() - t0:.1f} s")
    print(f"\n## Embodied unit updates per second (wall / CPU time), {args.chains} chains, "
          f"backend {args.backend!r}\n")
    print("| N | " + " | ".join(bodies) + (" | cartpole eager |" if args.eager else " |"))
    print("|---|" + "---|" * (len(bodies) + args.eager))
    for nh in args.hidden:
        row = [_rate(env, nh, args.chains, fast_sweeps, args.backend, repeats)
               for env in bodies]
        if args.eager:
            row.append(_rate("cartpole", nh, args.chains, eager_sweeps, "torch", 1))
        print(f"| {nh + 6} | " + " | ".join(f"{w:.3e} / {c:.3e}" for w, c in row) + " |",
              flush=True)


if __name__ == "__main__":
    main()
