"""The wall-time plan of agents beyond the paper's sizes (N_h = 128 .. 1024), from measured costs.

Training agents with the paper's protocol (1000 trials of 5000 sweeps, 10 agents per size) and
sweeping their sensor units' C(beta) costs spin updates: an agent of N = N_h + 6 units does N
updates per sweep. Given the measured cost of one update at each N (ns, one core:
``benchmarks/bench_large_agents.py --json``), a stage's wall time on C cores is its updates x
cost / C: the agents and betas of a stage are independent chains, so they split over the
cores with no communication (the per-core cost is measured on one thread; a loaded machine
makes it larger, and the plan says so rather than correcting for it).

The environment step costs one body step per sweep, against N spin updates: at N >= 134 it is
below 1% of a sweep, so one body's per-update cost (Mountain Car's) stands for all three.

[`fit_budget`][] then shrinks the protocol to a wall-time budget, in the order that loses
least: first the sweeps per beta of the sensor C(beta) sweep (4 sensor units have 16 joint
states, so their entropy is well estimated from far fewer than the paper's 10^6 sweeps), then
the number of trials (training is resumable, and convergence is read from the fit error
against trials, so a run that stops early can be extended), last the largest sizes; the
sweeps per trial stay at 5000, since the learning rule's statistics (N^2 correlations) get
noisier with fewer.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from collections.abc import Mapping, Sequence

__all__ = ["BeyondProtocol", "StageTime", "PerUpdateCost", "load_costs", "stage_times",
           "duration", "fit_budget", "format_plan", "PAPER_PROTOCOL", "BODIES", "SIZES"]

BODIES = ("mountain-car", "acrobot", "cartpole")
SIZES = (128, 256, 512, 1024)
IO_UNITS = 6  # 4 sensors + 2 motors


@dataclass(frozen=True)
class BeyondProtocol:
    """What is run per body and size.

    Attributes:
        agents: agents per size. trials, sweeps_per_trial: the training protocol.
        betas: beta values of the sensor C(beta) sweep (a log grid plus a refined one around
            the peak). sweeps_per_beta: sweeps per agent and beta.
        sizes: N_h values. bodies: the bodies.
    """

    agents: int = 10
    trials: int = 1000
    sweeps_per_trial: int = 5000
    betas: int = 101 + 30
    sweeps_per_beta: int = 1_000_000
    sizes: tuple[int, ...] = SIZES
    bodies: tuple[str, ...] = BODIES

    def __post_init__(self) -> None:
        for name in ("agents", "trials", "sweeps_per_trial", "betas", "sweeps_per_beta"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if not self.sizes or any(int(s) < 1 for s in self.sizes):
            raise ValueError(f"sizes must be N_h values >= 1, got {self.sizes!r}")
        if not self.bodies:
            raise ValueError("bodies must name at least one body")


#: the paper's protocol at the new sizes (1000 trials x 5000 sweeps; 10^6 sweeps per beta)
PAPER_PROTOCOL = BeyondProtocol()


class PerUpdateCost:
    """ns per unit update on one core as a function of N: linear interpolation between the
    measured N (and linear extrapolation from the two nearest outside them).

    Args:
        points: N -> ns per update (at least one point; one point means a constant)."""

    def __init__(self, points: Mapping[int, float]) -> None:
        if not points:
            raise ValueError("points must hold at least one measured (N, ns) pair")
        bad = {n: c for n, c in points.items() if not (int(n) >= 1 and float(c) > 0)}
        if bad:
            raise ValueError(f"points must map N >= 1 to ns > 0, got {bad}")
        self.points = sorted((int(n), float(c)) for n, c in points.items())

    def __call__(self, n_units: int) -> float:
        pts = self.points
        if len(pts) == 1:
            return pts[0][1]
        if n_units <= pts[0][0]:
            (n0, c0), (n1, c1) = pts[0], pts[1]
        elif n_units >= pts[-1][0]:
            (n0, c0), (n1, c1) = pts[-2], pts[-1]
        else:
            i = next(k for k in range(1, len(pts)) if pts[k][0] >= n_units)
            (n0, c0), (n1, c1) = pts[i - 1], pts[i]
        return max(c0 + (c1 - c0) * (n_units - n0) / (n1 - n0), 1e-3)


def load_costs(path: str | Path) -> tuple[PerUpdateCost, PerUpdateCost]:
    """(training cost, sweep cost) from ``bench_large_agents.py --json`` rows: training =
    "numba training" (per-chain J with the learning statistics); sweep = the cheaper of
    "numba shared J repeated" and "numba-lanes shared J" (one agent at many betas)."""
    rows = json.loads(Path(path).read_text())
    if not isinstance(rows, list) or not rows:
        raise ValueError(f"{path}: expected the list of rows bench_large_agents.py writes")
    train = {r["n_units"]: r["numba training"] for r in rows}
    sweep = {r["n_units"]: min(r["numba shared J repeated"], r["numba-lanes shared J"])
             for r in rows}
    return PerUpdateCost(train), PerUpdateCost(sweep)


@dataclass(frozen=True)
class StageTime:
    """One stage of one body and size: its spin updates and its wall hours on ``cores``."""

    stage: str          # "train" or "sensor sweep"
    body: str
    n_hidden: int
    updates: float
    hours: float


def stage_times(protocol: BeyondProtocol, train_cost: PerUpdateCost,
                sweep_cost: PerUpdateCost, cores: int = 2) -> list[StageTime]:
    """Every stage's updates and wall hours (training first, then the sweeps; sizes
    ascending)."""
    if isinstance(cores, bool) or not isinstance(cores, int) or cores < 1:
        raise ValueError(f"cores must be an int >= 1, got {cores!r}")
    # chains split over cores only as far as there are chains: 10 agents on 2 cores use both
    use = min(cores, protocol.agents)
    out = []
    for stage in ("train", "sensor sweep"):
        for body in protocol.bodies:
            for nh in protocol.sizes:
                n = int(nh) + IO_UNITS
                if stage == "train":
                    updates = float(protocol.agents) * protocol.trials \
                        * protocol.sweeps_per_trial * n
                    ns = train_cost(n)
                else:
                    updates = float(protocol.agents) * protocol.betas \
                        * protocol.sweeps_per_beta * n
                    ns = sweep_cost(n)
                out.append(StageTime(stage, body, int(nh), updates,
                                     updates * ns * 1e-9 / use / 3600.0))
    return out


def _total(times: Sequence[StageTime], stage: str | None = None) -> float:
    return sum(t.hours for t in times if stage is None or t.stage == stage)


def fit_budget(train_cost: PerUpdateCost, sweep_cost: PerUpdateCost, budget_hours: float = 3.0,
               cores: int = 2, protocol: BeyondProtocol = PAPER_PROTOCOL,
               min_sweeps_per_beta: int = 10_000) -> tuple[BeyondProtocol, str]:
    """A protocol that fits ``budget_hours`` on ``cores``, and the reasoning in words.

    Cuts, in this order: (1) the sweeps per beta of the sensor sweep, down to
    ``min_sweeps_per_beta`` (10^4 sweeps give a 16-state histogram ~10^3 samples per state
    even after a ~10-sweep autocorrelation); (2) the trials (a multiple of 10, the reset
    period; sweeps per trial stay at the protocol's), down to 10; (3) the sizes, largest
    first. Whatever budget the training leaves goes back to the sweeps per beta (up to the
    protocol's).
    """
    if not budget_hours > 0:
        raise ValueError(f"budget_hours must be > 0, got {budget_hours!r}")
    if isinstance(min_sweeps_per_beta, bool) or not isinstance(min_sweeps_per_beta, int) \
            or min_sweeps_per_beta < 1:
        raise ValueError(f"min_sweeps_per_beta must be an int >= 1, got {min_sweeps_per_beta!r}")
    full = stage_times(protocol, train_cost, sweep_cost, cores)
    notes = [f"the paper's protocol at N_h = {list(protocol.sizes)}: training "
             f"{_total(full, 'train'):.1f} h, sensor sweeps {_total(full, 'sensor sweep'):.1f} h "
             f"on {cores} cores"]
    p = protocol
    while True:
        unit = stage_times(replace(p, trials=1, sweeps_per_beta=1), train_cost, sweep_cost,
                           cores)
        per_trial, per_sweep = _total(unit, "train"), _total(unit, "sensor sweep")
        floor = min(p.sweeps_per_beta, min_sweeps_per_beta)
        trials = min(p.trials, int((budget_hours - floor * per_sweep) / per_trial) // 10 * 10)
        if trials >= min(10, p.trials):
            break
        if len(p.sizes) == 1:
            notes.append("even the smallest size does not fit the budget at the floors; "
                         "run it anyway and extend it across sessions")
            trials = min(10, p.trials)
            break
        notes.append(f"N_h = {p.sizes[-1]} does not fit at {floor} sweeps per beta and 10 "
                     f"trials: dropped (run it in a later session)")
        p = replace(p, sizes=tuple(p.sizes[:-1]))
    left = budget_hours - trials * per_trial
    sweeps = max(floor, min(p.sweeps_per_beta, int(left / per_sweep)))
    fitted = replace(p, trials=trials, sweeps_per_beta=sweeps)
    times = stage_times(fitted, train_cost, sweep_cost, cores)
    notes.append(f"fits {budget_hours:g} h: {fitted.trials} trials x {fitted.sweeps_per_trial} "
                 f"sweeps ({_total(times, 'train'):.2f} h), {fitted.sweeps_per_beta} sweeps "
                 f"per beta x {fitted.betas} betas ({_total(times, 'sensor sweep'):.2f} h)")
    if fitted.trials < protocol.trials:
        notes.append(f"{fitted.trials} of {protocol.trials} trials: check the fit error "
                     f"against trials per size and resume the training (it is checkpointed) "
                     f"where it has not converged")
    return fitted, "; ".join(notes)


def format_plan(protocol: BeyondProtocol, train_cost: PerUpdateCost, sweep_cost: PerUpdateCost,
                cores: int = 2) -> str:
    """A markdown table of every stage (hours per body and size) with the totals."""
    times = stage_times(protocol, train_cost, sweep_cost, cores)
    lines = [f"agents {protocol.agents}, {protocol.trials} trials x {protocol.sweeps_per_trial} "
             f"sweeps; sensor sweep {protocol.betas} betas x {protocol.sweeps_per_beta} "
             f"sweeps; {cores} cores", "",
             "| stage | body | N_h | N | ns/update | updates | hours |",
             "|---|---|---|---|---|---|---|"]
    for t in times:
        n = t.n_hidden + IO_UNITS
        ns = (train_cost if t.stage == "train" else sweep_cost)(n)
        lines.append(f"| {t.stage} | {t.body} | {t.n_hidden} | {n} | {ns:.1f} | "
                     f"{t.updates:.3g} | {t.hours:.2f} |")
    lines.append(f"| total train | | | | | | {_total(times, 'train'):.2f} |")
    lines.append(f"| total sensor sweep | | | | | | {_total(times, 'sensor sweep'):.2f} |")
    lines.append(f"| total | | | | | | {_total(times):.2f} |")
    return "\n".join(lines)


def duration(hours: float) -> str:
    """Hours as "1 d 3.2 h", "3.2 h" or "12 min"."""
    if not math.isfinite(hours):
        return "inf"
    if hours >= 24:
        return f"{int(hours // 24)} d {hours % 24:.1f} h"
    return f"{hours:.1f} h" if hours >= 1 else f"{hours * 60:.0f} min"


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m torch_ising.reproduction.beyond COSTS.json [BUDGET_HOURS] [CORES]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        raise SystemExit("usage: python -m torch_ising.reproduction.beyond COSTS.json "
                         "[BUDGET_HOURS=3] [CORES=2]   (COSTS.json: bench_large_agents.py --json)")
    train, sweep = load_costs(args[0])
    budget = float(args[1]) if len(args) > 1 else 3.0
    cores = int(args[2]) if len(args) > 2 else 2
    print("## The paper's protocol at N_h = 128..1024\n")
    print(format_plan(PAPER_PROTOCOL, train, sweep, cores))
    fitted, why = fit_budget(train, sweep, budget, cores)
    print(f"\n## What fits {budget:g} h on {cores} cores\n")
    print(format_plan(fitted, train, sweep, cores))
    print("\n" + why.replace("; ", ".\n") + ".")


if __name__ == "__main__":
    main()
