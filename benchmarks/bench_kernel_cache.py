"""A compiled user body in a fresh process: the first sweep with a cold and a warm kernel cache.

Each row is a new Python process that imports the library, makes the CartPole embodiment
(``torch_ising.envs.cartpole``, a user-style body with a ``KernelBody``) and times its first
``backend="numba"`` call of 10 sweeps of 10 chains: generating the body's kernel, compiling it
(or loading it from the disk cache) and running it. Run 1 starts with an empty cache folder
(``TORCH_ISING_CACHE`` set to a fresh temporary folder), run 2 finds what run 1 left there.
``--also PATH`` adds the same two runs on another tree (e.g. one before the cache, which
compiles in every process; its API is detected as in ``bench_bodies.py``).

    python benchmarks/bench_kernel_cache.py [--env cartpole] [--also /path/to/old/tree]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import torch
try:
    from torch_ising.agents.embodied import make_embodiment
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import embodied
    from torch_ising.sampler.core import Chains, run
    from torch_ising.sampler.rules.glauber import random_state

    def sweeps(state, env_state, field, params, g, n, emb):
        run(Chains(state, g, env_state, field), params, 1.0, n, embodiment=emb,
            backend="numba")
except ImportError:
    from torch_ising.agents import make_embodiment
    from torch_ising.embodied_sweep import run_embodied_sweeps
    from torch_ising.glauber import random_state
    from torch_ising.params import IsingParams
    from torch_ising.topology import embodied

    def sweeps(state, env_state, field, params, g, n, emb):
        run_embodied_sweeps(state, env_state, field, params, 1.0, g, n, emb, backend="numba")
import torch_ising.envs.cartpole
emb = make_embodiment(sys.argv[1], n_hidden=4)
top = embodied(4)
g = torch.Generator().manual_seed(0)
params = IsingParams.random(10, top, g)
state = random_state(10, top.n_units, g)
env_state = emb.reset(10, g, torch.float64)
field = emb.input_field(env_state, top.n_units)
t1 = time.perf_counter()
sweeps(state, env_state, field, params, g, 10, emb)
t2 = time.perf_counter()
sweeps(state, env_state, field, params, g, 10, emb)
t3 = time.perf_counter()
import torch_ising
print(json.dumps({"import": t1 - t0, "first": t2 - t1, "second": t3 - t2,
                  "tree": torch_ising.__file__}))
"""


def _child(tree: Path, cache: Path, env: str) -> dict:
    environ = dict(os.environ, PYTHONPATH=str(tree), TORCH_ISING_CACHE=str(cache))
    # cwd = the tree: ``python -c`` puts the working folder first on sys.path
    out = subprocess.run([sys.executable, "-c", CHILD, env], env=environ, check=True,
                         capture_output=True, text=True, cwd=tree)
    if "torch_ising" not in out.stdout:
        raise RuntimeError(f"the child did not report which tree it ran: {out.stdout!r}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="cartpole")
    ap.add_argument("--also", type=Path, default=None, help="another tree to time the same way")
    args = ap.parse_args()
    here = Path(__file__).resolve().parents[1]
    trees = [("this tree", here)] + ([("--also", args.also.resolve())] if args.also else [])
    print(f"## {args.env}: the first numba call (10 sweeps, 10 chains) in a fresh process\n")
    print("| tree | run | cache folder | import + setup (s) | first call (s) | "
          "second call (s) |")
    print("|---|---|---|---|---|---|")
    for label, tree in trees:
        with tempfile.TemporaryDirectory(prefix="kernel-cache-") as cache:
            for run, state in ((1, "empty (cold)"), (2, "run 1's (warm)")):
                t = _child(tree, Path(cache), args.env)
                if not t["tree"].startswith(str(tree)):
                    raise RuntimeError(f"{label}: imported {t['tree']}, not {tree}")
                print(f"| {label} | {run} | {state} | {t['import']:.1f} | {t['first']:.1f} | "
                      f"{t['second']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
