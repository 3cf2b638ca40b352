"""The sharded stages of ``torch-ising reproduce``: beta sweeps and Zipf counts, cut into
shards of ``Preset.per_shard`` agents (all betas of a size in one shard), each shard seeded
from the run's seed and its key ([`torch_ising.runs.shards`][]).

Shard functions (``*_shard``) are top level and take arrays: a worker rebuilds the agents
from ``h`` (A, N) and symmetric ``J`` (A, N, N), the body's name, preset and N_h. The client
merges the shards' arrays in shard order (agents in file order) and writes the stage's files
with the existing atomic writers, so the files do not depend on who ran the shards.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

import numpy as np

from torch_ising.runs.shards import (
    Executor,
    Shard,
    ShardCache,
    run_shards,
    shard_function,
    shard_seed,
)
import torch
from torch_ising.agents.embodied import make_embodiment
from torch_ising.envs.registry import get_env
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied
from torch_ising.analysis.beta_sweep import SweepConfig, record_beta_sweep
from torch_ising.analysis.beta_sweep import BetaSweepResult
from torch_ising.analysis.beta_sweep import FORMAT, _save, load_sweep, sweep_path
from torch_ising.runs.checkpoints import check_same_settings
from torch_ising._utils.io import FileFormatError, load_npz, settings_of
from torch_ising.analysis.agent_runs import zipf_chunk

__all__ = ["agent_groups", "sweep_shard", "zipf_shard", "sweep_shards", "zipf_shards",
           "sharded_beta_sweeps", "sharded_zipf_counts", "SHARDING"]

#: Recorded in the files' settings: how a stage's seeds are made.
SHARDING = "shard seeds v1 (SeedSequence of run seed and shard key)"


def agent_groups(n: int, per_shard: int) -> list[tuple[int, int]]:
    """[start, stop) rows of ``n`` agents in groups of ``per_shard`` (the last may be
    smaller): the shard partition, fixed by the preset, never by the number of workers."""
    if per_shard < 1:
        raise ValueError(f"per_shard must be >= 1, got {per_shard}")
    return [(a, min(n, a + per_shard)) for a in range(0, n, per_shard)]


def _agent_arrays(agents: Any, start: int, stop: int) -> dict[str, Any]:
    p = agents.params
    return {"env": agents.env, "preset": agents.preset, "n_hidden": int(agents.n_hidden),
            "h": p.h[start:stop].detach().cpu().numpy().astype(np.float64),
            "J": p.J[start:stop].detach().cpu().numpy().astype(np.float64)}


def _rebuild(env: str, preset: str, n_hidden: int, h: np.ndarray, J: np.ndarray):
    """(params, embodiment) of agents sent as arrays."""


    spec = get_env(env)
    topo = embodied(int(n_hidden), spec.n_sensors, spec.n_motors)
    params = IsingParams(torch.as_tensor(h), torch.as_tensor(J), topo)
    return params, make_embodiment(env, n_hidden=int(n_hidden), preset=preset)


# ----- beta sweeps --------------------------------------------------------------------------
@shard_function("beta-sweep")
def sweep_shard(*, seed: int, env: str, preset: str, n_hidden: int, h: np.ndarray,
                J: np.ndarray, betas: np.ndarray, sweeps: int, reset_every: int, warmup: int,
                max_group_units: int, backend: str = "auto") -> dict[str, np.ndarray]:
    """A beta sweep of the agents ``h``, ``J`` at ``betas``: (A, K) arrays per group."""


    params, emb = _rebuild(env, preset, n_hidden, h, J)
    betas = np.asarray(betas, dtype=np.float64)
    cfg = SweepConfig(n_betas=int(betas.size), beta_min=float(betas[0]),
                      beta_max=float(betas[-1]), sweeps=int(sweeps),
                      reset_every=int(reset_every), warmup=int(warmup),
                      max_group_units=int(max_group_units), backend=backend)
    t = time.perf_counter()
    res = record_beta_sweep(params, emb, betas, cfg, torch.Generator().manual_seed(int(seed)))
    out: dict[str, np.ndarray] = {"mean_height": res.mean_height,
                                  "group_names": np.array(list(res.group_sizes), dtype=str),
                                  "group_sizes": np.array(list(res.group_sizes.values())),
                                  "path": np.array(res.path), "n_hidden": np.int64(res.n_hidden)}
    for g in res.entropy:
        out[f"entropy_{g}"] = res.entropy[g]
        out[f"miller_madow_{g}"] = res.miller_madow[g]
        out[f"n_states_{g}"] = res.n_states[g]
    out["wall_s"] = np.float64(time.perf_counter() - t)
    return out


def sweep_shards(stage: str, agents: Any, config: Any, per_shard: int) -> list[Shard]:
    """The shards of one size's beta sweep (``config``: a SweepConfig; its seed is the run's)."""
    betas = config.betas
    shards = []
    for a, b in agent_groups(agents.n_agents, per_shard):
        key = f"nh{agents.n_hidden:02d}-a{a}-{b - 1}"
        inputs = dict(_agent_arrays(agents, a, b), betas=betas, sweeps=config.sweeps,
                      reset_every=config.reset_every, warmup=config.warmup,
                      max_group_units=config.max_group_units, backend=config.backend)
        updates = (b - a) * betas.size * (config.sweeps + config.warmup
                                          * -(-config.sweeps // config.reset_every)) \
            * (agents.n_units + 1)
        shards.append(Shard(stage, key, shard_seed(config.seed, stage, key),
                            "beta-sweep", inputs, updates))
    return shards


def _merge_sweep(parts: list[dict[str, np.ndarray]], betas: np.ndarray, names: list[str]):

    groups = [str(g) for g in parts[0]["group_names"]]
    sizes = {g: int(s) for g, s in zip(groups, parts[0]["group_sizes"], strict=True)}
    cat = lambda key: np.concatenate([p[key] for p in parts], axis=0)  # noqa: E731
    wall = float(sum(float(p["wall_s"]) for p in parts))
    chain_sweeps = cat("mean_height").size
    return BetaSweepResult(np.asarray(betas), list(names), int(parts[0]["n_hidden"]),
                           cat("mean_height"),
                           {g: cat(f"entropy_{g}") for g in groups},
                           {g: cat(f"miller_madow_{g}") for g in groups},
                           {g: cat(f"n_states_{g}") for g in groups}, sizes,
                           float("nan") if wall <= 0 else chain_sweeps / wall,
                           str(parts[0]["path"]))


def sharded_beta_sweeps(load: Callable[[int], Any], sizes: Sequence[int], config: Any,
                        out_dir: str | Path, *, stage: str, per_shard: int,
                        executor: Executor | None = None, cache: ShardCache | None = None,
                        label: str = "", progress: bool = False,
                        log: Callable[[str], None] | None = None) -> dict[int, Any]:
    """[`torch_ising.analysis.beta_sweep.run_beta_sweeps`][], sharded: the sizes missing
    from ``out_dir`` are cut into shards of ``per_shard`` agents, all run together by
    ``executor`` and merged per size into ``out_dir/nhNN.npz``. Returns N_h -> result."""

    settings = dict(config.as_settings(), label=label, sharding=SHARDING,
                    per_shard=int(per_shard))
    out: dict[int, Any] = {}
    todo: dict[int, tuple[Any, list[Shard]]] = {}
    for nh in sizes:
        path = sweep_path(out_dir, nh)
        if path.is_file():
            found = settings_of(load_npz(path))
            if found.get("format") != FORMAT:
                raise FileFormatError(f"{path}: not a beta-sweep file; use another folder")
            check_same_settings(path, {k: found.get(k) for k in settings}, settings,
                                stored_as="file", fix="use another folder")
            out[nh] = load_sweep(path)
            continue
        agents = load(nh)
        todo[nh] = agents, sweep_shards(stage, agents, config, per_shard)
    shards = [s for _, group in todo.values() for s in group]
    results = run_shards(shards, executor, cache, desc=stage, progress=progress, log=log)
    i = 0
    for nh, (agents, group) in todo.items():
        parts, i = results[i:i + len(group)], i + len(group)
        res = _merge_sweep(parts, config.betas, agents.names)
        _save(sweep_path(out_dir, nh), res, settings)
        out[nh] = res
    return {nh: out[nh] for nh in sizes}


# ----- Zipf -------------------------------------------------------------------------------
@shard_function("zipf-counts")
def zipf_shard(*, seed: int, env: str, preset: str, n_hidden: int, h: np.ndarray,
               J: np.ndarray, sweeps: int, reset_every: int, warmup: int = 0,
               beta: float = 1.0) -> dict[str, np.ndarray]:
    """Full-state counts of each agent at ``beta``: ``counts`` (A, M) sorted decreasing,
    zero-padded."""


    params, emb = _rebuild(env, preset, n_hidden, h, J)
    # as zipf_counts: calls large enough for both cores (the counts do not depend on it)
    cfg = SweepConfig(n_betas=1, beta_min=beta, beta_max=beta, sweeps=int(sweeps),
                      reset_every=int(reset_every), warmup=int(warmup),
                      chunk=zipf_chunk(params.batch_size, params.n_units))
    res = record_beta_sweep(params, emb, [beta], cfg, torch.Generator().manual_seed(int(seed)),
                            groups={"all": tuple(range(params.n_units))}, keep_counts=True)
    return {"counts": _sorted_padded([row[row > 0] for row in
                                      res.counts["all"].cpu().numpy()])}


def _sorted_padded(counts: list[np.ndarray], width: int | None = None) -> np.ndarray:
    width = max([c.size for c in counts] + [width or 0])
    padded = np.zeros((len(counts), width), dtype=np.int64)
    for i, c in enumerate(counts):
        padded[i, :c.size] = np.sort(c)[::-1]
    return padded


def zipf_shards(stage: str, agents: Any, sweeps: int, reset_every: int, per_shard: int,
                seed: int = 0) -> list[Shard]:
    """The shards of one size's Zipf counts."""
    shards = []
    for a, b in agent_groups(agents.n_agents, per_shard):
        key = f"nh{agents.n_hidden:02d}-a{a}-{b - 1}"
        inputs = dict(_agent_arrays(agents, a, b), sweeps=int(sweeps),
                      reset_every=int(reset_every))
        shards.append(Shard(stage, key, shard_seed(seed, stage, key),
                            "zipf-counts", inputs,
                            (b - a) * int(sweeps) * (agents.n_units + 1)))
    return shards


def sharded_zipf_counts(load: Callable[[int], Any], sizes: Sequence[int], sweeps: int,
                        reset_every: int, *, stage: str, per_shard: int,
                        executor: Executor | None = None, cache: ShardCache | None = None,
                        seed: int = 0, progress: bool = False,
                        log: Callable[[str], None] | None = None) -> dict[int, np.ndarray]:
    """N_h -> (A, M) counts of every full state, sorted decreasing per agent, zero-padded."""
    plan = {nh: zipf_shards(stage, load(nh), sweeps, reset_every, per_shard, seed)
            for nh in sizes}
    shards = [s for group in plan.values() for s in group]
    results = run_shards(shards, executor, cache, desc=stage, progress=progress, log=log)
    out, i = {}, 0
    for nh, group in plan.items():
        parts, i = results[i:i + len(group)], i + len(group)
        rows = [row[row > 0] for p in parts for row in p["counts"]]
        out[nh] = _sorted_padded(rows)
    return out
