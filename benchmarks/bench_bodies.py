"""A user's body compiled against eager and against a built-in body: embodied unit updates/s.

Rows, all through the public ``run_embodied_sweeps`` at beta = 1 with random couplings, on the
same machine in the same run:
  * CartPole (``torch_ising.envs.cartpole``, a user-style body with a ``KernelBody``), eager
    ``backend="torch"``;
  * CartPole compiled, ``backend="numba"`` (its generated kernel; the one-off compile time is
    printed separately and left out of the rate);
  * Mountain Car (paper preset), ``backend="numba"``, the built-in kernel.
The table gives unit updates per second (chains x N x sweeps / s, best of ``--repeats``) and
the ratios compiled / eager and CartPole compiled / Mountain Car built-in.

    python benchmarks/bench_bodies.py [--quick] [--chains 100] [--hidden 4 64]
"""

from __future__ import annotations

import argparse
import time

import torch

import torch_ising.envs.cartpole as cartpole
from torch_ising.agents.embodied import make_embodiment
from torch_ising.sampler.rules.embodied import run_embodied_sweeps
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied


def _rate(env: str, n_hidden: int, chains: int, sweeps: int, backend: str,
          repeats: int) -> float:
    emb = make_embodiment(env, n_hidden=n_hidden)
    top = embodied(n_hidden)
    g = torch.Generator().manual_seed(0)
    params = IsingParams.random(chains, top, g)
    state = random_state(chains, top.n_units, g)
    env_state = emb.reset(chains, g, torch.float64)
    field = emb.input_field(env_state, top.n_units)
    run_embodied_sweeps(state, env_state, field, params, 1.0, g, 2, emb, backend=backend)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_embodied_sweeps(state, env_state, field, params, 1.0, g, sweeps, emb,
                            backend=backend)
        best = max(best, chains * top.n_units * sweeps / (time.perf_counter() - t0))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI size: few sweeps, one repeat")
    ap.add_argument("--chains", type=int, default=100)
    ap.add_argument("--hidden", type=int, nargs="+", default=[4, 64])
    args = ap.parse_args()
    eager_sweeps, fast_sweeps, repeats = (5, 200, 1) if args.quick else (40, 4000, 3)

    t0 = time.perf_counter()
    _rate("cartpole", 1, 2, 1, "numba", 1)  # generates and compiles CartPole's kernel
    print(f"CartPole kernel generated and compiled in {time.perf_counter() - t0:.1f} s "
          f"(once per process)\n")
    print(f"## A user's body: unit updates per second, {args.chains} chains\n")
    print("| body | N | eager torch | compiled numba | Mountain Car built-in numba | "
          "compiled / eager | compiled / built-in |")
    print("|---|---|---|---|---|---|---|")
    for nh in args.hidden:
        eager = _rate("cartpole", nh, args.chains, eager_sweeps, "torch", repeats)
        fast = _rate("cartpole", nh, args.chains, fast_sweeps, "numba", repeats)
        builtin = _rate("mountain-car", nh, args.chains, fast_sweeps, "numba", repeats)
        print(f"| CartPole | {nh + 6} | {eager:.2e} | {fast:.2e} | {builtin:.2e} | "
              f"{fast / eager:.0f}x | {fast / builtin:.2f} |")
    assert cartpole.SPEC.kernel is cartpole.KERNEL


if __name__ == "__main__":
    main()
