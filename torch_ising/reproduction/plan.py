"""``torch-ising reproduce --plan``: the shards of a preset, their updates and the expected
wall time on W workers of C cores, from rates measured here in short timed slices.

Every long stage (isolated learning and heat capacity, training, beta sweeps, Zipf) lists its
shards ([`torch_ising.runs.shards`][]): per size, groups of ``per_shard`` networks or agents. A
shard's time is its spin updates over (the measured per-core rate x min(C, its chains)); the shards
of a stage are placed on W workers longest first, and stages run one after another. Nothing is
written.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from torch_ising.reproduction.presets import Preset
from torch_ising.envs.registry import get_env
import torch
from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.experiments.heat_capacity import heat_capacity_shard
from torch_ising.model.params import IsingParams
from torch_ising.reproduction.sharded import sweep_shard, zipf_shard
from torch_ising.model.topology import fully_connected
from torch_ising._utils.bounds import check

__all__ = ["StagePlan", "stage_plans", "measure_rates", "expected_wall", "format_plan",
           "duration_text"]

AUTHORS_PER_SIZE = 10   # the authors' published agents and networks per size


@dataclass(frozen=True)
class StagePlan:
    """One long stage of a plan: its shards and the spin updates each has to do."""

    name: str
    kind: str                    # "sweeps", "zipf" or "isolated": which measured rate applies
    shards: int
    updates_per_shard: int       # the largest shard's
    updates: int                 # all shards together
    chains_per_shard: int
    sharded: bool = True
    shard_updates: tuple[int, ...] = ()
    shard_units: tuple[int, ...] = ()   # N of each shard's networks


def _groups(count: int, per: int) -> list[int]:
    return [min(per, count - a) for a in range(0, count, per)]


def stage_plans(p: Preset, whos: tuple[str, ...]) -> list[StagePlan]:
    """What each long stage of ``p`` computes, in running order."""

    plans = []

    def add(name, kind, pieces, chains, sharded=True):
        ups = tuple(u for u, _ in pieces)
        if ups:
            plans.append(StagePlan(name, kind, len(ups), max(ups), sum(ups), chains, sharded,
                                   ups, tuple(n for _, n in pieces)))

    add("isolated: learning", "isolated",
        [(g * p.iso_steps * p.iso_sweeps_per_unit * n * n, n) for n in p.iso_sizes
         for g in _groups(p.iso_networks, p.per_shard)], min(p.per_shard, p.iso_networks))

    def hc(label, sizes, count):
        add(f"isolated: heat capacity {label}", "isolated",
            [(g * p.hc_betas * (p.hc_sweeps + p.hc_warmup) * n, n) for n in sizes
             for g in _groups(count, p.per_shard)], p.per_shard * p.hc_betas)

    if not p.hc_exact:
        hc("ours", p.iso_sizes, p.iso_networks)
    if p.authors_iso_sizes:
        hc("authors", p.authors_iso_sizes, AUTHORS_PER_SIZE)
    for env in p.envs:
        io = get_env(env).n_io_units
        add(f"train-{env}", "sweeps",
            [(g * p.train_trials * p.train_sweeps * (nh + io + 1), nh + io)
             for nh in p.train_sizes for g in _groups(p.train_agents, p.per_shard)],
            min(p.per_shard, p.train_agents))
    for who in whos:
        ours = who == "ours"
        count = p.train_agents if ours else AUTHORS_PER_SIZE
        sizes = p.train_sizes if ours else p.authors_sweep_sizes
        zsizes = tuple(n for n in p.zipf_sizes if n in p.train_sizes) if ours \
            else p.authors_zipf_sizes
        for env in p.envs:
            io = get_env(env).n_io_units
            add(f"sweeps-{who}-{env}", "sweeps",
                [(g * p.sweep_betas * p.sweep_sweeps * (nh + io + 1), nh + io) for nh in sizes
                 for g in _groups(count, p.per_shard)], p.per_shard * p.sweep_betas)
            add(f"zipf-{who}-{env}", "zipf",
                [(g * p.zipf_sweeps * (nh + io + 1), nh + io) for nh in zsizes
                 for g in _groups(count, p.per_shard)], p.per_shard)
    return plans


def _threads() -> int:
    try:
        import numba
        return int(numba.get_num_threads())
    except ImportError:  # pragma: no cover
        return 1


def measure_rates(p: Preset, whos: tuple[str, ...], budget: float = 1e7) -> dict:
    """Spin updates per second per core, measured here on short slices shaped like the
    preset's shards (about ``budget`` updates each, at two lengths): one per kind of stage
    and network size. Keys ``(kind, N)``: the marginal rate (the longer slice's extra
    updates over its extra time); ``"overheads"``: ``(kind, N)`` -> a shard's fixed seconds;
    ``"threads"``: the numba threads used."""


    threads = _threads()
    overheads: dict = {}
    rates: dict = {"threads": threads, "overheads": overheads}
    g = torch.Generator().manual_seed(0)
    env = p.envs[0]
    io = get_env(env).n_io_units
    needed = {(x.kind, n) for x in stage_plans(p, whos) for n in x.shard_units}
    for kind, n in sorted(needed):
        if kind == "isolated":
            net = IsingParams.random(p.per_shard, fully_connected(n), g, coupling_scale=0.3)
            betas = np.logspace(-1, 1, p.hc_betas)
            chains = p.per_shard * betas.size
            kw = dict(seed=1, h=net.h.numpy(), J=net.J.numpy(), betas=betas, warmup=0,
                      exact=False)
            fn, per = heat_capacity_shard, n
        else:
            a = EmbodiedAgents.new(env, n - io, p.per_shard, g)
            kw = dict(seed=1, env=a.env, preset=a.preset, n_hidden=n - io,
                      h=a.params.h.numpy(), J=a.params.J.numpy())
            if kind == "sweeps":
                betas = np.logspace(-1, 1, p.sweep_betas)
                kw.update(betas=betas, reset_every=10 ** 9, warmup=0, max_group_units=16)
                fn, chains = sweep_shard, p.per_shard * betas.size
            else:
                kw.update(reset_every=10 ** 9)
                fn, chains = zipf_shard, p.per_shard
            per = n + 1
        sweeps = max(200, int(budget / (chains * per)))
        fn(sweeps=10, **kw)                                 # compile / load the kernels
        # Two lengths: the difference is the sweeping alone, the rest a shard's fixed cost
        # (rebuilding agents, opening a session, zeroing and reading the count tables), which
        # one short slice spreads over its few updates: a 1e7-update slice made the paper's
        # Zipf stages look 2-3x slower than they run.
        spent = []
        for length in (sweeps // 2, 3 * sweeps // 2):
            t = time.perf_counter()
            fn(sweeps=length, **kw)
            spent.append(time.perf_counter() - t)
        marginal = max(spent[1] - spent[0], 1e-9) / (sweeps * chains * per)  # s per update
        rates[(kind, n)] = 1.0 / (marginal * max(1, min(threads, chains)))
        overheads[(kind, n)] = max(0.0, spent[0] - marginal * (sweeps // 2) * chains * per)
    return rates


def _makespan(times: list[float], workers: int) -> float:
    load = [0.0] * max(1, workers)
    for t in sorted(times, reverse=True):
        i = int(np.argmin(load))
        load[i] += t
    return max(load)


def expected_wall(plan: StagePlan, rates: dict[str, float], workers: int, cores: int) -> float:
    """Seconds the stage takes on ``workers`` workers of ``cores`` cores (unsharded stages:
    one process of ``cores`` cores)."""
    speed = max(1, min(cores, plan.chains_per_shard))
    fixed = rates.get("overheads", {})
    times = [fixed.get((plan.kind, n), 0.0) + u / (rates[(plan.kind, n)] * speed)
             for u, n in zip(plan.shard_updates, plan.shard_units, strict=True)]
    return _makespan(times, workers if plan.sharded else 1)


def duration_text(s: float) -> str:
    """Seconds as the plan and the report print them: "8.2 s", "42 s", "5.7 min", "2.03 h"."""
    if s < 10:
        return f"{s:.1f} s"
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.2f} h"


def format_plan(p: Preset, whos: tuple[str, ...], rates: dict[str, float],
                cores: int | None = None, workers: tuple[int, ...] = (1, 2, 4, 16, 64)) -> str:
    """The plan as a table (one row per stage) and the total for each worker count."""
    cores = cores or os.cpu_count() or 1
    plans = stage_plans(p, whos)
    head = " | ".join(f"W={w}" for w in workers)
    lines = [f"preset {p.name}: {sum(x.shards for x in plans if x.sharded)} shards of "
             f"{p.per_shard} agents/networks (per_shard) in the sharded stages",
             "measured here (spin updates/s per core, " + str(rates["threads"]) + " threads): "
             + ", ".join(f"{k[0]} N={k[1]} {v:.2g}" for k, v in sorted(
                 (k, v) for k, v in rates.items() if isinstance(k, tuple)))
             + "; fixed cost per shard: " + ", ".join(
                 f"{k[0]} N={k[1]} {v:.2g} s" for k, v in sorted(
                     rates.get("overheads", {}).items())),
             f"expected wall time on W workers of C = {cores} cores:", "",
             f"| stage | shards | updates per shard | updates | {head} |",
             "|---|---|---|---|" + "---|" * len(workers)]
    totals = [0.0] * len(workers)
    for x in plans:
        walls = [expected_wall(x, rates, w, cores) for w in workers]
        totals = [a + b for a, b in zip(totals, walls, strict=True)]
        shards = str(x.shards) if x.sharded else f"{x.shards} (one process)"
        lines.append(f"| {x.name} | {shards} | {x.updates_per_shard:.2e} | {x.updates:.2e} | "
                     + " | ".join(duration_text(w) for w in walls) + " |")
    lines.append("| **total** | | | "
                 f"{sum(x.updates for x in plans):.2e} | "
                 + " | ".join(f"**{duration_text(t)}**" for t in totals) + " |")
    lines += ["", "Figures, behaviour and task difficulty add minutes at most. One shard runs on "
              "one worker: past (shards) workers a stage gets no faster."]
    return "\n".join(lines)


def plan_text(preset: Preset, whos: tuple[str, ...], cores: int | None = None,
              workers: int | None = None) -> str:
    """Measure and format (what ``--plan`` prints); ``cores`` and ``workers`` are checked
    against their declared bounds (``torch_ising._utils.bounds``) before measuring."""

    cores = None if cores is None else check("cores", cores)
    workers = None if workers is None else check("workers", workers)
    rates = measure_rates(preset, whos)
    counts = (1, 2, 4, 16, 64) if workers is None else tuple(sorted({1, workers}))
    return format_plan(preset, whos, rates, cores, counts)

