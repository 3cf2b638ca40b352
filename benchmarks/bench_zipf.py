"""One Zipf stage at full length, timed: the paper's 10^8 sweeps at beta = 1 for the 10 agents
of one size, full network states counted (Fig. 6), against the extrapolation from a slice.

    python benchmarks/bench_zipf.py                        # Mountain Car, N_h = 16, 10^8 sweeps
    python benchmarks/bench_zipf.py --sweeps 1000000 --n-hidden 8 --env acrobot

Uses the authors' agents of that size when their data folder is present (``reference_data_dir``),
else 10 agents trained here first (``--train-trials`` trials of critical learning, seed 0;
untrained agents, h = J = 0, would visit all 2^N states evenly and give no Zipf curve). Prints the slice's rate and extrapolated time, then the measured
wall time of the full run, the distinct states per agent and the Zipf slopes. The run is the
library's own ``torch_ising.analysis.agent_runs.zipf_counts`` (resets every 5 * 10^4 sweeps, the numba
kernel counting the full states), so its time is the reproduce stage's.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from torch_ising.analysis.agent_runs import zipf_counts
from torch_ising.analysis.zipf import zipf_deviation
from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.authors.networks import reference_data_dir
from torch_ising.agents.training import TrainingConfig, train_embodied
from torch_ising.envs.registry import registered_envs


def agents_for(env: str, n_hidden: int, count: int, trials: int) -> tuple[EmbodiedAgents, str]:
    """The authors' agents of this size if their data is here, else ``count`` agents trained
    here for ``trials`` trials of the paper's 5000 sweeps."""
    folder = reference_data_dir()
    if folder is not None:
        try:
            return EmbodiedAgents.from_authors(folder, env, n_hidden=n_hidden), "authors'"
        except (FileNotFoundError, ValueError) as exc:
            print(f"# the authors' agents are not usable here ({exc}); training new ones")
    config = TrainingConfig(env=env, sizes=(n_hidden,), n_agents=count, trials=trials, seed=0)
    return train_embodied(config)[n_hidden], f"trained-in-place ({trials} trials)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env", default=registered_envs()[0], choices=registered_envs())
    ap.add_argument("--n-hidden", type=int, default=16)
    ap.add_argument("--sweeps", type=int, default=10 ** 8, help="full-run length (paper 10^8)")
    ap.add_argument("--slice", type=int, default=10 ** 6, help="sweeps of the timed slice")
    ap.add_argument("--train-trials", type=int, default=200,
                    help="trials of critical learning when the authors' agents are absent")
    args = ap.parse_args()
    agents, which = agents_for(args.env, args.n_hidden, 10, args.train_trials)
    print(f"# bench_zipf: {which} {args.env} agents, N_h = {args.n_hidden} "
          f"(N = {agents.n_units}), {agents.params.batch_size} agents, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")
    zipf_counts(agents, 1000, seed=1)  # compile
    w0 = time.perf_counter()
    zipf_counts(agents, args.slice, seed=1)
    sl = time.perf_counter() - w0
    print(f"slice: {args.slice} sweeps in {sl:.1f} s; extrapolated to {args.sweeps} sweeps: "
          f"{sl * args.sweeps / args.slice:.0f} s")
    w0 = time.perf_counter()
    counts = zipf_counts(agents, args.sweeps, seed=0, progress=True)
    wall = time.perf_counter() - w0
    updates = args.sweeps * agents.params.batch_size * agents.n_units
    print(f"full run: {args.sweeps} sweeps in {wall:.0f} s ({updates / wall:.3g} unit updates/s, "
          f"load average {os.getloadavg()[0]:.1f})")
    distinct = [c.size for c in counts]
    print(f"distinct states per agent: min {min(distinct)}, max {max(distinct)}")
    try:
        slopes = [zipf_deviation(c).slope for c in counts]
    except ValueError as exc:  # too short a run for a slope: say so, it is not a failure
        print(f"Zipf slope: not measured ({exc}); run more --sweeps")
        return
    print(f"Zipf slope mean {np.mean(slopes):.3f} (range {min(slopes):.3f} to "
          f"{max(slopes):.3f})")


if __name__ == "__main__":
    main()
