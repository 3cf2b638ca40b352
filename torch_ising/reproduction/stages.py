"""The experiment stages of ``torch-ising reproduce``: each runs one part of the paper's
protocol through the library (typed arguments, no command line) and returns its summary.

Every function writes under ``out`` (the reproduction's folder) and returns a JSON-ready dict;
[`torch_ising.reproduction.pipeline`][] declares which stage runs which, with what cache key
and outputs. ``argv`` is the command line the output folders' locks name.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np

from torch_ising.reproduction.presets import BEHAVIOUR_BETAS, BEHAVIOUR_GOAL_RUNS, Preset
from torch_ising.lattice.correlations import write_correlations
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.analysis.intervals import peak_summary
from torch_ising._utils.io import load_npz
from torch_ising.experiments.heat_capacity import write_heat_capacity
from torch_ising.experiments.isolated_learning import learn_networks
from torch_ising.experiments.agent_training import train_agents
from torch_ising.agents.training import TrainingConfig
from torch_ising.analysis.beta_sweep import SweepConfig
from torch_ising.analysis.beta_sweep import curves
from torch_ising.analysis.curve_peaks import (curve_peak_summary, fine_betas, heat_capacity_curves,
                                              susceptibility_curves)
from torch_ising.analysis.splines import spline_fit
from torch_ising.analysis.agent_runs import load_agents
from torch_ising.reproduction.sharded import sharded_beta_sweeps
from torch_ising.runs.shards import ShardCache
from torch_ising.analysis.beta_sweep import load_sweep, sweep_path
from torch_ising.analysis.negative_heat_capacity import explain_negative
from torch_ising.analysis.intervals import bootstrap_interval
from torch_ising.analysis.zipf import zipf_deviation
from torch_ising._utils.io import save_npz_atomic
from torch_ising.reproduction.sharded import SHARDING, sharded_zipf_counts
import torch
from torch_ising.agents.embodied import env_params
from torch_ising.envs.registry import get_env
from torch_ising.analysis.agent_runs import goal_rate, trajectories
from torch_ising.analysis.task_difficulty import PAPER_RATES, PROTOCOL, task_difficulty

__all__ = ["stage_lattice", "stage_isolated", "stage_train", "stage_sweeps", "stage_zipf",
           "stage_behaviour", "stage_task_difficulty", "reference_file", "agents_source",
           "explain_negative_heat_capacities"]


def _report(quiet: bool):
    return None if quiet else print


def reference_file(out: Path, p: Preset) -> Path | None:
    """The P(c) file learning reads: ours in ``out/lattice`` (paper), None for the shipped one."""
    return None if p.lattice is None else out / "lattice" / "correlations.npz"


def agents_source(out: Path, who: str, env: str, ref_dir: Path | None) -> tuple[Path, bool]:
    """Where the agents of ``who`` ("ours" or "authors") are, and whether they are the authors'."""
    return (out / "agents" / env, False) if who == "ours" else (ref_dir, True)


def stage_lattice(p: Preset, out: Path, quiet: bool, argv: str | None = None) -> dict:
    """Stage ``lattice``: the reference distribution P(c) (Fig. 1); returns its summary."""

    if p.lattice is None:
        ref = ReferenceCorrelations.default()
        source = "shipped default (torch_ising/data)"
    else:
        path = reference_file(out, p)
        if not path.is_file():
            write_correlations(path, size=p.lattice["size"], sweeps=p.lattice["sweeps"],
                               warmup=p.lattice["warmup"], quiet=quiet, argv=argv,
                               report=_report(quiet))
        ref = ReferenceCorrelations.from_file(path)
        source = str(path.relative_to(out))
    v = np.asarray(ref.values)
    top = np.sort(v)[-max(1, v.size // 100):]
    return {"source": source, "count": int(v.size), "median": float(np.median(v)),
            "min": float(v.min()), "max": float(v.max()), "top1pct_mean": float(top.mean()),
            "settings": {k: ref.settings.get(k) for k in ("size", "sweeps", "warmup")}}


def _hc_summary(path: Path) -> dict:
    """Per size, the peak of C/N read between the grid points: each network's C/N (computed
    at the grid's betas, exactly or sampled) interpolated by a cubic spline in log(beta) on
    the fine grid of [`torch_ising.analysis.curve_peaks`][], the peak of the network mean
    there, with its bootstrap interval over networks."""

    d = load_npz(path, required=("betas", "heat_capacity", "sizes"))
    out = {}
    betas = np.asarray(d["betas"], dtype=np.float64)
    for n in sorted(set(d["sizes"].tolist())):
        rows = d["heat_capacity"][d["sizes"] == n]
        if betas.size >= 4:
            fine = fine_betas(betas)
            out[str(n)] = curve_peak_summary(fine, spline_fit(betas, rows, None).evaluate(fine))
        else:
            out[str(n)] = peak_summary(betas, rows)
    return out


def stage_isolated(p: Preset, out: Path, ref_dir: Path | None, quiet: bool,
                   argv: str | None = None, executor: Any = None) -> dict:
    """Stage ``isolated``: critical learning of isolated networks and their heat capacity,
    ours and the authors' networks (Fig. 2A)."""

    iso = out / "isolated"
    learn_networks(iso / "networks", sizes=p.iso_sizes, networks=p.iso_networks,
                   steps=p.iso_steps, sweeps_per_unit=p.iso_sweeps_per_unit,
                   reference=reference_file(out, p), progress=not quiet, argv=argv,
                   report=_report(quiet), per_shard=p.per_shard, executor=executor)
    files = sorted((iso / "networks").glob("n*-net*.npz"))
    hc = dict(betas=p.hc_betas, sweeps=p.hc_sweeps, warmup=p.hc_warmup, progress=not quiet,
              argv=argv, report=_report(quiet), executor=executor, per_shard=p.per_shard,
              seed=p.seed)
    write_heat_capacity(files, iso / "heat-capacity-ours.npz", exact=p.hc_exact, **hc)
    summary = {"ours": _hc_summary(iso / "heat-capacity-ours.npz")}
    if ref_dir is not None and (ref_dir / "isolated-networks").is_dir():
        theirs = [f for n in p.authors_iso_sizes
                  for f in sorted((ref_dir / "isolated-networks").glob(f"n{n:02d}-net*.npz"))]
        if theirs:
            write_heat_capacity(theirs, iso / "heat-capacity-authors.npz", **hc)
            summary["authors"] = _hc_summary(iso / "heat-capacity-authors.npz")
    return summary


def stage_train(p: Preset, out: Path, env: str, quiet: bool, backend: str,
                argv: str | None = None, executor: Any = None) -> dict:
    """Stage ``train-<env>``: critical learning of embodied agents of every preset size, in
    shards of ``p.per_shard`` agents run by ``executor`` (default in-process)."""

    folder = out / "agents" / env
    have = all(len(list(folder.glob(f"nh{nh:02d}-agent*.npz"))) >= p.train_agents
               for nh in p.train_sizes)
    if not have:
        config = TrainingConfig(env=env, sizes=tuple(p.train_sizes), n_agents=p.train_agents,
                                trials=p.train_trials, sweeps=p.train_sweeps,
                                reset_every=p.train_reset_every, backend=backend)
        train_agents(config, folder, reference=reference_file(out, p),
                     resume=(folder / "checkpoints").is_dir() or (folder / "shards").is_dir(),
                     progress=not quiet, argv=argv, report=_report(quiet),
                     per_shard=p.per_shard, executor=executor)
    fit = {}
    for nh in p.train_sizes:
        errs = [load_npz(f)["fit_error"] for f in sorted(folder.glob(f"nh{nh:02d}-agent*.npz"))]
        last = max(1, p.train_reset_every)
        fit[str(nh)] = {"first": float(np.mean([e[:last].mean() for e in errs])),
                        "final": float(np.mean([e[-last:].mean() for e in errs]))}
    return {"fit_error": fit}


def _sweep_config(p: Preset, backend: str):

    return SweepConfig(n_betas=p.sweep_betas, sweeps=p.sweep_sweeps,
                       reset_every=p.sweep_reset_every, warmup=p.sweep_warmup, backend=backend,
                       seed=p.seed)


def stage_sweeps(p: Preset, out: Path, who: str, env: str, sizes: tuple[int, ...],
                 ref_dir: Path | None, quiet: bool, backend: str, executor: Any = None) -> dict:
    """Stage ``sweeps-<who>-<env>``: beta sweeps (entropies, heights) of one set of agents,
    in shards of ``p.per_shard`` agents run by ``executor`` (default in-process)."""

    src, authors = agents_source(out, who, env, ref_dir)
    stage = f"sweeps-{who}-{env}"
    cache = ShardCache(out / "shards")
    results = sharded_beta_sweeps(lambda nh: load_agents(src, env, nh, authors), sizes,
                                  _sweep_config(p, backend), out / "beta-sweeps" / who / env,
                                  stage=stage, per_shard=p.per_shard, executor=executor,
                                  cache=cache, label=who, progress=not quiet,
                                  log=_report(quiet))
    cache.clear(stage)
    summary: dict[str, Any] = {}
    for nh, res in results.items():
        row: dict[str, Any] = {"sweeps_per_s": res.sweeps_per_s, "path": res.path}
        for group in ("hidden", "sensors"):
            if group == "hidden" and nh > p.hidden_max:
                continue
            c = curves(res, group, p.smoothing)
            if "heat_capacity" in c:
                # the peaks between the grid points: the splines on a fine grid
                row[f"C_{group}"] = curve_peak_summary(
                    *heat_capacity_curves(c["betas"], c["entropy"], p.smoothing))
                row[f"C_{group}_s1"] = curve_peak_summary(
                    *heat_capacity_curves(c["betas"], c["entropy"], 1.0))
                k1 = int(np.argmin(np.abs(c["betas"] - 1.0)))
                row[f"H_{group}_at_1"] = float(c["entropy"][:, k1].mean())
        c = curves(res, "sensors", p.smoothing)
        row["chi_y"] = curve_peak_summary(
            *susceptibility_curves(c["betas"], c["height"], p.smoothing), signed=True)
        row["chi_y_s1"] = curve_peak_summary(
            *susceptibility_curves(c["betas"], c["height"], 1.0), signed=True)
        k1 = int(np.argmin(np.abs(c["betas"] - 1.0)))
        row["height_at_1"] = float(c["height"][:, k1].mean())
        summary[str(nh)] = row
    return summary


def explain_negative_heat_capacities(p: Preset, out: Path, summaries: dict[str, Any],
                                     curves_of: Callable[[str, str, int, str], dict | None]
                                     | None = None) -> int:
    """Add to every heat-capacity peak of the beta-sweep stages in ``summaries`` whose
    agent-mean curve goes below zero a ``negative`` entry saying why
    ([`torch_ising.analysis.negative_heat_capacity.explain_negative`][], on the stage's
    output curves). Done when the report is written, not inside the stages, so that cached
    stages get it too. ``curves_of(who, env, n_hidden, group)``: the curves (``betas``,
    ``entropy``, ``heat_capacity``, as [`torch_ising.analysis.beta_sweep.curves`][] with the
    preset's smoothing) or None; default: read from the sweep files under ``out``. Returns
    how many curves were explained."""

    def from_files(who: str, env: str, nh: int, group: str) -> dict | None:
        path = sweep_path(out / "beta-sweeps" / who / env, nh)
        if not path.exists():
            return None
        c = curves(load_sweep(path), group, p.smoothing)
        return c if "heat_capacity" in c else None  # None: the group was not recorded

    source = curves_of or from_files
    explained = 0
    for name, summary in summaries.items():
        parts = name.split("-", 2)
        if parts[0] != "sweeps" or len(parts) != 3 or not isinstance(summary, dict):
            continue
        _, who, env = parts
        for nh, row in summary.items():
            if not isinstance(row, dict) or not str(nh).isdigit():
                continue
            groups = [g for g in ("hidden", "sensors") if isinstance(row.get(f"C_{g}"), dict)
                      and row[f"C_{g}"].get("min", 0) < 0]
            for g in groups:
                c = source(who, env, int(nh), g)
                if c is None:
                    continue
                why = explain_negative(c["betas"], c["entropy"], c["heat_capacity"])
                if why is not None:
                    row[f"C_{g}"]["negative"] = why
                    explained += 1
    return explained


def stage_zipf(p: Preset, out: Path, who: str, env: str, sizes: tuple[int, ...],
               ref_dir: Path | None, quiet: bool, executor: Any = None) -> dict:
    """Stage ``zipf-<who>-<env>``: full-state counts at beta = 1 and their Zipf slopes (Fig. 6),
    in shards of ``p.per_shard`` agents run by ``executor`` (default in-process)."""

    src, authors = agents_source(out, who, env, ref_dir)
    stage = f"zipf-{who}-{env}"
    cache = ShardCache(out / "shards")
    by_size = sharded_zipf_counts(lambda nh: load_agents(src, env, nh, authors), sizes,
                                  p.zipf_sweeps, p.sweep_reset_every, stage=stage,
                                  per_shard=p.per_shard, executor=executor, cache=cache,
                                  seed=p.seed, progress=not quiet, log=_report(quiet))
    summary = {}
    for nh in sizes:
        padded = by_size[nh]
        counts = [row[row > 0] for row in padded]
        save_npz_atomic(out / "zipf" / who / f"{env}-nh{nh:02d}.npz", {"counts": padded},
                        settings={"sweeps": p.zipf_sweeps, "beta": 1.0, "sharding": SHARDING,
                                  "per_shard": p.per_shard})
        fits = []
        for c in counts:
            try:
                fits.append(zipf_deviation(c).slope)
            except ValueError:
                pass
        summary[str(nh)] = {"slope_mean": float(np.mean(fits)) if fits else None,
                            "slope_ci": bootstrap_interval(np.asarray(fits)[:, None],
                                                           lambda r: r.mean()) if fits else None,
                            "slope_min": float(np.min(fits)) if fits else None,
                            "slope_max": float(np.max(fits)) if fits else None,
                            "distinct_states_mean": float(np.mean([c.size for c in counts]))}
    cache.clear(stage)
    return summary


def stage_behaviour(p: Preset, out: Path, who: str, env: str, n_hidden: int,
                    ref_dir: Path | None) -> dict:
    """Stage ``behaviour-<who>-<env>``: trajectories at beta = 0.75, 1, 1.2 (Fig. 7)."""


    src, authors = agents_source(out, who, env, ref_dir)
    agents = load_agents(src, env, n_hidden, authors)
    traj = trajectories(agents, BEHAVIOUR_BETAS, p.behaviour_sweeps)
    arrays = {f"beta_{b:g}": s for b, s in traj.items()}
    save_npz_atomic(out / "behaviour" / who / f"{env}.npz", arrays,
                    settings={"n_hidden": n_hidden, "agent": agents.names[0],
                              "betas": list(BEHAVIOUR_BETAS), "sweeps": p.behaviour_sweeps})
    spec = get_env(env)
    module, params = spec.module, env_params(env, "paper")
    summary = {"n_hidden": n_hidden, "agent": agents.names[0]}
    for b, s in traj.items():
        y = module.height(torch.as_tensor(s), params).numpy()
        summary[f"{b:g}"] = {"max_height": float(y.max()), "mean_height": float(y.mean()),
                             "goal_reached": bool(module.goal_reached(torch.as_tensor(s),
                                                                      params).any())}
        if spec.progress is not None:  # how far along the track (Mountain Car: max x)
            label, column = spec.progress
            summary[f"{b:g}"][f"max_{label}"] = float(s[:, column].max())
    # the figure shows agent 0; how many of the size's agents reach the goal in the same run
    reached = {f"{b:g}": 0 for b in BEHAVIOUR_BETAS}
    for a in range(agents.n_agents):
        runs = traj if a == 0 else trajectories(agents, BEHAVIOUR_BETAS, p.behaviour_sweeps,
                                                agent_index=a)
        for b, s in runs.items():
            reached[f"{b:g}"] += bool(module.goal_reached(torch.as_tensor(s), params).any())
    summary["agents"] = agents.n_agents
    summary["agents_reaching_goal"] = reached
    # that count reads one run per agent; the probability behind it, from independent runs
    rate = goal_rate(agents, BEHAVIOUR_BETAS, p.behaviour_sweeps, runs=BEHAVIOUR_GOAL_RUNS,
                     seed=p.seed)
    summary["goal_rate"] = {"runs": BEHAVIOUR_GOAL_RUNS, **{
        f"{b:g}": {"mean": float(rate[:, k].mean()), "per_agent": rate[:, k].tolist(),
                   "ci": bootstrap_interval(rate[:, k], np.mean)}
        for k, b in enumerate(BEHAVIOUR_BETAS)}}
    return summary


def stage_task_difficulty(p: Preset, quiet: bool) -> dict:
    """Stage ``task-difficulty``: success rates of random controllers (Methods)."""

    out = {}
    for env in p.envs:
        r = task_difficulty(env, p.td_controllers, p.td_hidden, progress=not quiet)
        out[env] = {"rate": r.rate, "stderr": r.stderr, "n_controllers": p.td_controllers,
                    "n_hidden": p.td_hidden, "sweeps": PROTOCOL[env], "paper": PAPER_RATES[env]}
    return out
