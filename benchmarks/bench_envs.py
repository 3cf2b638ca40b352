"""Env steps per second: our batched torch envs against gymnasium's SyncVectorEnv.

For each environment (paper presets) and batch size (1, 100, 10,000) it times
  * ``step()``        our pure batched step function (input checks on),
  * ``step(nocheck)`` the same with ``check=False`` (no device syncs for the checks),
  * ``TorchVectorEnv`` our gymnasium VectorEnv (numpy in/out, autoreset bookkeeping),
  * ``gym Sync``      gymnasium's own ``SyncVectorEnv`` of MountainCar-v0 / Acrobot-v1,
and prints env steps per second (batch size x steps / seconds) with ratios to gymnasium measured
in the same run. Each cell runs whole steps until ``--seconds`` have passed (at least 3 steps).
``--quick`` uses less time per cell and caps gymnasium at 1,000 envs (it is slow to build and
step 10,000); the 10,000 row then compares against the 1,000-env gymnasium rate, which is
per-env constant for SyncVectorEnv (a Python loop over envs).

    python benchmarks/bench_envs.py [--quick] [--device cpu|cuda] [--threads 1]
                                    [--sizes 1 100 10000] [--seconds S]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

import torch_ising.envs as envs

# gymnasium's own env that each built-in body's classic preset reproduces (the comparison)
GYM_TWINS = {envs.MountainCarParams: "MountainCar-v0", envs.AcrobotParams: "Acrobot-v1"}
def _rate(fn, batch: int, seconds: float, min_steps: int = 3) -> float:
    fn()  # warm-up (allocations, lazy init)
    steps, t0 = 0, time.perf_counter()
    while True:
        fn()
        steps += 1
        elapsed = time.perf_counter() - t0
        if steps >= min_steps and elapsed >= seconds:
            return batch * steps / elapsed


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def bench_ours(name: str, n: int, seconds: float, device: torch.device, check: bool) -> float:
    module, params = envs.resolve(name)
    g = torch.Generator(device=device).manual_seed(0)
    state = module.reset(params, n, g, device=device)
    actions = torch.randint(-1, 2, (64, n), generator=g, device=device)
    box = {"s": state, "t": 0}

    def one() -> None:
        box["s"] = module.step(box["s"], actions[box["t"] % 64], params, check=check)
        box["t"] += 1
        _sync(device)

    return _rate(one, n, seconds)


def bench_vector(name: str, n: int, seconds: float, device: torch.device) -> float:
    venv = envs.TorchVectorEnv(n, name, device=device)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 3, size=(64, n))
    box = {"t": 0}

    def one() -> None:
        venv.step(acts[box["t"] % 64])
        box["t"] += 1

    return _rate(one, n, seconds)


def bench_gym(gym_id: str, n: int, seconds: float) -> float:
    venv = gym.make_vec(gym_id, num_envs=n, vectorization_mode="sync")
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 3, size=(64, n))
    box = {"t": 0}

    def one() -> None:
        venv.step(acts[box["t"] % 64])
        box["t"] += 1

    rate = _rate(one, n, seconds)
    venv.close()
    return rate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short timings, gymnasium capped at 1000")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 100, 10_000])
    ap.add_argument("--seconds", type=float, default=None, help="time per cell")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch intra-op threads (default 1, like gymnasium's single Python "
                         "thread; on a busy machine more threads can be far slower)")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    seconds = args.seconds if args.seconds is not None else (0.3 if args.quick else 1.5)
    gym_cap = 1000 if args.quick else None
    device = torch.device(args.device)
    print(f"torch {torch.__version__}, gymnasium {gym.__version__}, device {device}, "
          f"torch threads {torch.get_num_threads()}, {seconds:g} s per cell"
          + (f", gymnasium capped at {gym_cap} envs" if gym_cap else ""))
    header = (f"{'env':<13}{'n':>7}{'step()':>13}{'step(nocheck)':>15}{'TorchVectorEnv':>16}"
              f"{'gym Sync':>12}{'step/gym':>10}{'vec/gym':>9}")
    print(header)
    print("-" * len(header))
    bodies = [(f"{spec.snake_name}_paper", GYM_TWINS[spec.params_type])
              for spec in envs.registered_specs() if spec.params_type in GYM_TWINS]
    for name, gym_id in bodies:
        for n in args.sizes:
            ours = bench_ours(name, n, seconds, device, check=True)
            fast = bench_ours(name, n, seconds, device, check=False)
            vec = bench_vector(name, n, seconds, device)
            n_gym = min(n, gym_cap) if gym_cap else n
            theirs = bench_gym(gym_id, n_gym, seconds)
            note = "" if n_gym == n else f"  (gym at n={n_gym})"
            print(f"{name.split('_paper')[0]:<13}{n:>7}{ours:>13.3g}{fast:>15.3g}{vec:>16.3g}"
                  f"{theirs:>12.3g}{ours / theirs:>10.3g}{vec / theirs:>9.3g}{note}")
    print("env steps per second (batch size x steps / s); ratios are ours / gymnasium.")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
