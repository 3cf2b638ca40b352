"""The authors' Mountain Car agents in our environment, beside ours: how well they fit their own
reference correlations, and where the car spends its time.

The speed sensor's bin edges decide whether the authors' agents behave here as they did in their
experiments (see the protocol: embodied agents; a car pinned at a wall has v = 0 exactly, which
the published coding puts in bin 7). This script measures, for each N_h:

* fit error (mean over units of |sorted measured c - reference|, beta = 1):
  - ours: trained here (``--trials`` x ``--sweeps``, the paper's protocol by default), the mean
    over the last reset period of training (10 trials), and measured again after training the
    way the authors' agents are measured;
  - the authors': their agents run from a random reset for 10 windows of ``--sweeps`` sweeps,
    fit error per window against their own ``c_reference``, averaged; this is repeated from
    ``--fit-runs`` independent resets and averaged (one run's agent-to-agent spread is large
    at N_h = 64);
* occupancy at each of ``--betas``: the fraction of sweeps the car sits at the right wall
  (x = pi/6) and at the left wall (x = -pi/2), and the mean of sin(3x) (the code's height),
  over ``--runs`` runs of ``--occupancy-sweeps`` sweeps from random starts (the paper resets
  every 5 x 10^4 sweeps), the car's position read every ``--record-every`` sweeps (a pinned
  car stays at a wall for many sweeps, so sampling every 25th loses little and saves the
  per-call cost of a one-sweep run); values are means over agents, with the min-max over
  agents.

    python scripts/report_mountain_car_sensor.py --out runs/mc-sensor           # paper scale
    python scripts/report_mountain_car_sensor.py --hidden 8 --trials 20 --runs 1 --occupancy-sweeps 2000

Our agents and their checkpoints go to ``--out`` (rerunning resumes); the tables are printed
and written to ``--out/report.md`` and ``--out/results.json``. Without the authors' data the
script measures ours only and says so.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import torch

from report_embodied import measure_fit
from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.authors.networks import reference_data_dir
from torch_ising.agents.training import TrainingConfig, train_embodied
from torch_ising._utils.io import write_text_atomic
from torch_ising.agents.rollout import rollout

ENV = "mountain-car"
WINDOW = 10  # trials of one reset period


def occupancy(agents: EmbodiedAgents, beta: float, sweeps: int, runs: int, seed: int,
              backend: str, record_every: int) -> dict[str, torch.Tensor]:
    """Per agent (B,): fractions of sweeps at the right and left walls, mean sin(3x)."""
    params = agents.spec.params(agents.preset)
    gen = torch.Generator().manual_seed(seed)
    right = left = height = 0.0
    for _ in range(runs):  # each run starts from fresh random spins and a car in the valley
        x = rollout(agents, sweeps, beta, generator=gen, backend=backend,
                    record_every=record_every).env_states[..., 0]
        right = right + (x == params.max_position).double().mean(0)
        left = left + (x == params.min_position).double().mean(0)
        height = height + torch.sin(3 * x).mean(0)
    return {"right_wall": right / runs, "left_wall": left / runs, "mean_sin3x": height / runs}


def _summary(x: torch.Tensor) -> dict[str, float]:
    return {"mean": float(x.mean()), "min": float(x.min()), "max": float(x.max())}


def _cell(s: dict[str, float], digits: int = 3) -> str:
    return f"{s['mean']:.{digits}f} ({s['min']:.{digits}f}-{s['max']:.{digits}f})"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--hidden", type=int, nargs="+", default=[8, 16, 32, 64])
    p.add_argument("--agents", type=int, default=10)
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--sweeps", type=int, default=5000)
    p.add_argument("--betas", type=float, nargs="+", default=[0.75, 1.0, 1.2])
    p.add_argument("--occupancy-sweeps", type=int, default=50_000)
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--record-every", type=int, default=25)
    p.add_argument("--fit-runs", type=int, default=10,
                   help="independent resets the measured fit error is averaged over")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", default="auto")
    p.add_argument("--out", default="runs/mc-sensor")
    args = p.parse_args(argv)
    out = Path(args.out)
    config = TrainingConfig(ENV, tuple(args.hidden), n_agents=args.agents, trials=args.trials,
                            sweeps=args.sweeps, seed=args.seed, backend=args.backend)
    ckpt = out / "checkpoints"
    resume = ckpt.is_dir() and any(ckpt.glob("nh*.npz"))
    t0 = time.perf_counter()
    ours_all = train_embodied(config, checkpoint_dir=ckpt, resume=resume, progress=True)
    train_s = time.perf_counter() - t0
    authors_dir = reference_data_dir()
    if authors_dir is None or not (authors_dir / ENV).is_dir():
        print("# the authors' data are absent: measuring our agents only")
    results: dict = {"settings": vars(args), "training_wall_s": round(train_s, 1), "sizes": {}}
    for nh in args.hidden:
        who = {"ours": ours_all[nh]}
        if authors_dir is not None and (authors_dir / ENV).is_dir():
            who["authors"] = EmbodiedAgents.from_authors(authors_dir, ENV, n_hidden=nh)
        row: dict = {}
        for name, agents in who.items():
            fit = torch.stack([measure_fit(agents, args.sweeps, WINDOW, args.seed + r,
                                           args.backend)[0] for r in range(args.fit_runs)])
            fit = fit.mean(0)
            entry = {"fit_measured": _summary(fit)}
            if name == "ours":
                entry["fit_training"] = _summary(agents.logs["fit_error"][-WINDOW:].mean(0))
            for beta in args.betas:
                occ = occupancy(agents, beta, args.occupancy_sweeps, args.runs, args.seed,
                                args.backend, args.record_every)
                entry[f"beta={beta:g}"] = {k: _summary(v) for k, v in occ.items()}
            row[name] = entry
            print(f"N_h = {nh} {name}: fit {entry['fit_measured']['mean']:.4f}", flush=True)
        results["sizes"][str(nh)] = row
    first = ours_all[args.hidden[0]]
    coding = first.spec.sensor_coding(first.spec.params(first.preset)).name
    lines = [f"Mountain Car (paper preset, speed coding `{coding}`), "
             f"{args.agents} agents per size, ours trained {args.trials} x {args.sweeps} sweeps "
             f"(seed {args.seed}); mean over agents (min-max). Measured fit: {args.fit_runs} "
             f"runs from independent resets, each 10 x {args.sweeps} sweeps.", "",
             "| N_h | fit ours (training) | fit ours (measured) | fit authors (measured) "
             "| authors / ours |", "|---|---|---|---|---|"]
    for nh in args.hidden:
        row = results["sizes"][str(nh)]
        ours, theirs = row["ours"], row.get("authors")
        ratio = (f"{theirs['fit_measured']['mean'] / ours['fit_measured']['mean']:.2f}"
                 if theirs else "n/a")
        lines.append(f"| {nh} | {_cell(ours['fit_training'], 4)} | "
                     f"{_cell(ours['fit_measured'], 4)} | "
                     f"{_cell(theirs['fit_measured'], 4) if theirs else 'n/a'} | {ratio} |")
    lines += ["", f"Occupancy: {args.runs} runs x {args.occupancy_sweeps} sweeps per beta from "
              f"random starts, position read every {args.record_every} sweeps.", "",
              "| N_h | beta | who | at right wall x = pi/6 | at left wall x = -pi/2 "
              "| mean sin(3x) |", "|---|---|---|---|---|---|"]
    for nh in args.hidden:
        for beta in args.betas:
            for name, entry in results["sizes"][str(nh)].items():
                occ = entry[f"beta={beta:g}"]
                lines.append(f"| {nh} | {beta:g} | {name} | {_cell(occ['right_wall'])} | "
                             f"{_cell(occ['left_wall'])} | {_cell(occ['mean_sin3x'])} |")
    report = "\n".join(lines) + "\n"
    print("\n" + report)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "report.md", report)
    write_text_atomic(out / "results.json", json.dumps(results, indent=1, sort_keys=True))
    print(f"written {out / 'report.md'} and {out / 'results.json'} "
          f"({time.perf_counter() - t0:.0f} s in all)")
    return 0 if all(math.isfinite(r["ours"]["fit_measured"]["mean"])
                    for r in results["sizes"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
