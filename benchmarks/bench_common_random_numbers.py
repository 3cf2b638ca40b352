"""How much sharing a scan order across the betas of one agent (the lane kernel's beta-sweep
layout) changes the spread of a beta sweep's curves over seeds.

    python benchmarks/bench_common_random_numbers.py            # 16 seeds per backend
    python benchmarks/bench_common_random_numbers.py --quick    # CI-size

One agent (the authors' Mountain Car agent with N_h = 4 when their data folder is found, else a
fixed random agent of that size) is swept over K log-spaced betas at S seeds on each backend:
``"numba"`` (every chain its own stream: independent chains) and ``"numba-lanes"`` (the K
betas of the agent in groups of 8 lanes that share each sweep's order: common random
numbers). From each run: the hidden units' entropy per unit H(beta), the heat capacity
C(beta) = -beta dH/dbeta (``analysis.beta_sweep.curves``, noise-scaled smoothing as the
reproduction uses), its peak height and the beta of the peak. Printed per backend: the spread
over seeds (standard deviation) of H and C averaged over the grid, of dH between neighbouring
betas (what the derivative reads), and of the peak; then lanes / numba for each.
Common random numbers can only lower the spread of differences between lanes of one group
(neighbouring betas): a ratio below 1 there is the gain, ~1 on H itself is expected.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from torch_ising.analysis.beta_sweep import SweepConfig, curves, log_betas, record_beta_sweep


def _agent(n_hidden: int):
    from torch_ising.agents.embodied import EmbodiedAgents
    from torch_ising.model.params import IsingParams
    folder = os.environ.get("TORCH_ISING_REFERENCE_DATA", "../shared/reference-data")
    try:
        agents = EmbodiedAgents.from_authors(folder, "mountain-car", n_hidden=n_hidden)
        return agents.params.select([0]), agents.embodiment, "the authors' agent 0"
    except (FileNotFoundError, OSError, ValueError):
        agents = EmbodiedAgents.new("mountain-car", n_hidden, 1, torch.Generator().manual_seed(0))
        params = IsingParams.random(1, agents.topology, torch.Generator().manual_seed(1),
                                    coupling_scale=0.6)
        return params, agents.embodiment, "a fixed random agent (no reference data found)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--betas", type=int, default=41)
    ap.add_argument("--sweeps", type=int, default=20000)
    ap.add_argument("--reset-every", type=int, default=5000)
    ap.add_argument("--n-hidden", type=int, default=4)
    ap.add_argument("--quick", action="store_true", help="3 seeds, 11 betas, 2000 sweeps")
    a = ap.parse_args()
    if a.quick:
        a.seeds, a.betas, a.sweeps, a.reset_every = 3, 11, 2000, 1000
    params, body, who = _agent(a.n_hidden)
    betas = log_betas(a.betas)
    print(f"{who}, N_h = {a.n_hidden}: {a.betas} betas in [0.1, 10], {a.sweeps} sweeps "
          f"(reset every {a.reset_every}), {a.seeds} seeds per backend")
    rows = {}
    for backend in ("numba", "numba-lanes"):
        H, C, wall = [], [], 0.0
        for seed in range(a.seeds):
            cfg = SweepConfig(n_betas=a.betas, sweeps=a.sweeps, reset_every=a.reset_every,
                              seed=seed, backend=backend)
            t = time.perf_counter()
            res = record_beta_sweep(params, body, betas, cfg,
                                    torch.Generator().manual_seed(1000 + seed))
            wall += time.perf_counter() - t
            c = curves(res, "hidden", smoothing="auto")
            H.append(c["entropy"][0])
            C.append(c["heat_capacity"][0])
        H, C = np.array(H), np.array(C)
        peak = C.argmax(1)
        rows[backend] = {
            "sd H": H.std(0, ddof=1).mean(),
            "sd dH": np.diff(H, axis=1).std(0, ddof=1).mean(),
            "sd C": C.std(0, ddof=1).mean(),
            "sd C peak": C.max(1).std(ddof=1),
            "sd log beta*": np.log(betas[peak]).std(ddof=1),
            "mean C peak": C.max(1).mean(),
            "wall s": wall,
        }
    keys = list(rows["numba"])
    print("| quantity | numba (independent) | numba-lanes (shared orders) | lanes / numba |")
    print("|---|---|---|---|")
    for k in keys:
        x, y = rows["numba"][k], rows["numba-lanes"][k]
        print(f"| {k} | {x:.4g} | {y:.4g} | {y / x if x else float('nan'):.2f} |")


if __name__ == "__main__":
    main()
