"""``torch-ising reproduce``: every experiment of the paper, its figures and a report.

    torch-ising reproduce --preset smoke|quick|paper --out DIR [--reference-data PATH]

Stages, in order (each caches its outputs in DIR and is skipped on a rerun with the same
preset; outputs are written atomically; ``DIR/stage-log.txt`` says per run which stages ran
and which came from the cache):

1. ``lattice``: the reference distribution P(c) (Fig. 1). smoke/quick reuse the shipped one
   (20x20, 10^6 sweeps, made by ``torch-ising lattice-correlations``); paper reruns it.
2. ``isolated``: critical learning of isolated networks (``learn-networks``) and their heat
   capacity (``heat-capacity``), also on the authors' 50 networks (Fig. 2A).
3. ``train-<env>``: critical learning of embodied agents (``train``), both environments.
4. ``sweeps-<who>-<env>``: beta sweeps: hidden/sensor entropies, heat capacities, mean height
   and susceptibility (Figs. 4, 5, 8), ours and the authors' agents.
5. ``zipf-<who>-<env>``: full-state counts at beta = 1 (Fig. 6).
6. ``behaviour-<who>-<env>``: trajectories at beta = 0.75, 1, 1.2 (Fig. 7).
7. ``task-difficulty``: random controllers' success rates (Methods).
8. ``figures`` and ``report``: ``DIR/figures/*.png|pdf``, ``DIR/report.md``,
   ``DIR/results.json``.

``<who>`` is ``ours`` or ``authors``; the authors' stages run when their data folder is found
(``--reference-data``, $TORCH_ISING_REFERENCE_DATA or ../shared/reference-data). The presets'
sizes and sweeps are listed in the report (``quick`` < 10 min on 2 cores; ``smoke`` for CI).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

COMMAND = "reproduce"
ENVS = ("mountain-car", "acrobot")
BEHAVIOUR_BETAS = (0.75, 1.0, 1.2)


@dataclass(frozen=True)
class Preset:
    """Sizes and sweeps of one reproduction (paper: the published protocol)."""

    name: str
    lattice: dict | None                     # None: reuse the shipped P(c)
    iso_sizes: tuple[int, ...]
    iso_networks: int
    iso_steps: int
    iso_sweeps_per_unit: int
    hc_betas: int
    hc_sweeps: int
    hc_warmup: int
    hc_exact: bool                           # our isolated networks by enumeration
    authors_iso_sizes: tuple[int, ...]
    train_sizes: tuple[int, ...]
    train_agents: int
    train_trials: int
    train_sweeps: int
    train_reset_every: int
    sweep_betas: int
    sweep_sweeps: int
    sweep_reset_every: int
    sweep_warmup: int
    authors_sweep_sizes: tuple[int, ...]
    zipf_sweeps: int
    zipf_sizes: tuple[int, ...]              # ours: those of train_sizes also listed here
    authors_zipf_sizes: tuple[int, ...]
    behaviour_sweeps: int
    authors_behaviour_size: int
    td_controllers: int
    td_hidden: int
    hidden_max: int = 16                     # Fig. 4: hidden units up to N_h = 16
    authors_agents: bool = True              # run the stages on the authors' agents too
    # splrep s for C and chi_y: "auto" = noise-scaled per curve (analysis.beta_sweep.
    # noise_scaled_smoothing); the paper's s = 1 is reported beside it (results "..._s1")
    smoothing: float | str = "auto"
    notes: tuple[str, ...] = field(default_factory=tuple)


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        "smoke", None, (4, 8), 2, 20, 20, 11, 200, 100, True, (4, 8),
        (1, 2), 2, 20, 200, 10, 11, 600, 300, 0, (1, 2), 2000, (2,), (2,), 200, 2, 50, 4,
        authors_agents=False,
        notes=("smoke: a pipeline check only; the numbers mean nothing; the authors' agents "
               "are skipped (their isolated networks are included)",)),
    "quick": Preset(
        "quick", None, (4, 8, 16), 4, 200, 200, 41, 5000, 1000, True, (4, 8, 16, 32, 64),
        (1, 2, 4, 8), 4, 200, 1000, 10, 31, 10000, 5000, 0, (1, 2, 4, 8, 16, 64), 40000, (4, 8),
        (4, 8), 1000, 64, 1000, 4,
        notes=("quick: reduced sizes, agents, trials and sweeps (see the protocol); curves "
               "are noisier and agents less trained than the paper's",)),
    "paper": Preset(
        "paper", {"size": 20, "sweeps": 10 ** 6, "warmup": 10 ** 5}, (4, 8, 16, 32, 64), 10,
        1000, 1000, 101, 10 ** 5, 10 ** 4, False, (4, 8, 16, 32, 64),
        (1, 2, 4, 8, 16, 32, 64), 10, 1000, 5000, 10, 101, 10 ** 6, 5 * 10 ** 4, 0,
        (1, 2, 4, 8, 16, 32, 64), 10 ** 8, (4, 8, 16), (4, 8, 16), 5000, 64, 1000, 4),
}


# ----- stage bookkeeping ------------------------------------------------------------------
class Stages:
    """Runs named stages, caching each one's JSON summary in ``DIR/stages/<name>.json``."""

    def __init__(self, out: Path, preset: Preset, quiet: bool) -> None:
        from analysis.report import write_text_atomic

        self.out, self.preset, self.quiet = out, preset, quiet
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.log_path = out / "stage-log.txt"
        self._write = write_text_atomic
        self.events: list[tuple[str, str, float]] = []
        self._log(f"run start preset={preset.name}")

    def _log(self, line: str) -> None:
        with open(self.log_path, "a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}\n")

    def run(self, name: str, fn: Callable[[], dict], settings: dict | None = None) -> dict:
        """The summary of stage ``name``: from the cache, else ``fn()`` (then cached)."""
        path = self.dir / f"{name}.json"
        key = {"preset": asdict(self.preset), **(settings or {})}
        key = json.loads(json.dumps(key, default=str))
        if path.is_file():
            try:
                stored = json.loads(path.read_text())
            except json.JSONDecodeError:
                stored = {}
            if stored.get("settings") == key:
                self.events.append((name, "cached", 0.0))
                self._log(f"stage {name} cached")
                if not self.quiet:
                    print(f"[{name}] cached")
                return stored["summary"]
        if not self.quiet:
            print(f"[{name}] running ...", flush=True)
        start = time.perf_counter()
        summary = fn()
        seconds = time.perf_counter() - start
        self._write(path, json.dumps({"settings": key, "summary": summary,
                                      "seconds": round(seconds, 2)}, default=_jsonable))
        self.events.append((name, "ran", seconds))
        self._log(f"stage {name} ran {seconds:.1f} s")
        if not self.quiet:
            print(f"[{name}] done in {seconds:.1f} s", flush=True)
        return json.loads(json.dumps(summary, default=_jsonable))

    def seconds(self, name: str) -> float:
        path = self.dir / f"{name}.json"
        return float(json.loads(path.read_text()).get("seconds", 0.0)) if path.is_file() else 0.0


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _cli(argv: list[str]) -> None:
    from torch_ising.cli import main

    rc = main(argv)
    if rc != 0:
        raise RuntimeError(f"torch-ising {' '.join(argv)} failed with exit status {rc}")


# ----- stages -----------------------------------------------------------------------------
def stage_lattice(p: Preset, out: Path, quiet: bool) -> dict:
    from torch_ising.reference import ReferenceCorrelations

    if p.lattice is None:
        ref = ReferenceCorrelations.default()
        source = "shipped default (torch_ising/data)"
    else:
        path = out / "lattice" / "correlations.npz"
        if not path.is_file():
            _cli(["lattice-correlations", "--size", str(p.lattice["size"]), "--sweeps",
                  str(p.lattice["sweeps"]), "--warmup", str(p.lattice["warmup"]),
                  "--out", str(path)] + (["--quiet"] if quiet else []))
        ref = ReferenceCorrelations.from_file(path)
        source = str(path.relative_to(out))
    v = np.asarray(ref.values)
    top = np.sort(v)[-max(1, v.size // 100):]
    return {"source": source, "count": int(v.size), "median": float(np.median(v)),
            "min": float(v.min()), "max": float(v.max()), "top1pct_mean": float(top.mean()),
            "settings": {k: ref.settings.get(k) for k in ("size", "sweeps", "warmup")}}


def _reference_arg(out: Path, p: Preset) -> list[str]:
    return [] if p.lattice is None else ["--reference", str(out / "lattice" / "correlations.npz")]


def _hc_summary(path: Path) -> dict:
    from torch_ising.io import load_npz
    from analysis.report import peak_summary

    d = load_npz(path, required=("betas", "heat_capacity", "sizes"))
    out = {}
    for n in sorted(set(d["sizes"].tolist())):
        rows = d["heat_capacity"][d["sizes"] == n]
        out[str(n)] = peak_summary(d["betas"], rows)
    return out


def stage_isolated(p: Preset, out: Path, ref_dir: Path | None, quiet: bool) -> dict:
    q = ["--quiet"] if quiet else []
    iso = out / "isolated"
    _cli(["learn-networks", "--sizes", *map(str, p.iso_sizes), "--networks",
          str(p.iso_networks), "--steps", str(p.iso_steps), "--sweeps-per-unit",
          str(p.iso_sweeps_per_unit), "--out", str(iso / "networks")] + _reference_arg(out, p)
         + q)
    files = sorted((iso / "networks").glob("n*-net*.npz"))
    hc_args = ["--betas", str(p.hc_betas), "--sweeps", str(p.hc_sweeps), "--warmup",
               str(p.hc_warmup)] + q
    _cli(["heat-capacity", *map(str, files), "--out", str(iso / "heat-capacity-ours.npz")]
         + hc_args + (["--exact"] if p.hc_exact else []))
    summary = {"ours": _hc_summary(iso / "heat-capacity-ours.npz")}
    if ref_dir is not None and (ref_dir / "isolated-networks").is_dir():
        theirs = [f for n in p.authors_iso_sizes
                  for f in sorted((ref_dir / "isolated-networks").glob(f"n{n:02d}-net*.npz"))]
        if theirs:
            _cli(["heat-capacity", *map(str, theirs), "--out",
                  str(iso / "heat-capacity-authors.npz")] + hc_args)
            summary["authors"] = _hc_summary(iso / "heat-capacity-authors.npz")
    return summary


def stage_train(p: Preset, out: Path, env: str, quiet: bool, backend: str) -> dict:
    from torch_ising.io import load_npz

    folder = out / "agents" / env
    have = all(len(list(folder.glob(f"nh{nh:02d}-agent*.npz"))) >= p.train_agents
               for nh in p.train_sizes)
    if not have:
        _cli(["train", "--env", env, "--hidden", *map(str, p.train_sizes), "--agents",
              str(p.train_agents), "--trials", str(p.train_trials), "--sweeps",
              str(p.train_sweeps), "--reset-every", str(p.train_reset_every), "--backend",
              backend, "--out", str(folder)] + _reference_arg(out, p)
             + (["--resume"] if (folder / "checkpoints").is_dir() else [])
             + (["--quiet"] if quiet else []))
    fit = {}
    for nh in p.train_sizes:
        errs = [load_npz(f)["fit_error"] for f in sorted(folder.glob(f"nh{nh:02d}-agent*.npz"))]
        last = max(1, p.train_reset_every)
        fit[str(nh)] = {"first": float(np.mean([e[:last].mean() for e in errs])),
                        "final": float(np.mean([e[-last:].mean() for e in errs]))}
    return {"fit_error": fit}


def _sweep_config(p: Preset, backend: str):
    from analysis.beta_sweep import SweepConfig

    return SweepConfig(n_betas=p.sweep_betas, sweeps=p.sweep_sweeps,
                       reset_every=p.sweep_reset_every, warmup=p.sweep_warmup, backend=backend)


def _source(out: Path, who: str, env: str, ref_dir: Path | None) -> tuple[Path, bool]:
    return (out / "agents" / env, False) if who == "ours" else (ref_dir, True)


def stage_sweeps(p: Preset, out: Path, who: str, env: str, sizes: tuple[int, ...],
                 ref_dir: Path | None, quiet: bool, backend: str) -> dict:
    from analysis.beta_sweep import curves, load_agents, run_beta_sweeps
    from analysis.report import peak_summary

    src, authors = _source(out, who, env, ref_dir)
    results = run_beta_sweeps(lambda nh: load_agents(src, env, nh, authors), sizes,
                              _sweep_config(p, backend), out / "beta-sweeps" / who / env,
                              label=who, progress=not quiet)
    summary: dict[str, Any] = {}
    for nh, res in results.items():
        row: dict[str, Any] = {"sweeps_per_s": res.sweeps_per_s, "path": res.path}
        for group in ("hidden", "sensors"):
            if group == "hidden" and nh > p.hidden_max:
                continue
            c = curves(res, group, p.smoothing)
            if "heat_capacity" in c:
                row[f"C_{group}"] = peak_summary(c["betas"], c["heat_capacity"])
                row[f"C_{group}_s1"] = peak_summary(c["betas"],
                                                    curves(res, group, 1.0)["heat_capacity"])
                k1 = int(np.argmin(np.abs(c["betas"] - 1.0)))
                row[f"H_{group}_at_1"] = float(c["entropy"][:, k1].mean())
        c = curves(res, "sensors", p.smoothing)
        row["chi_y"] = peak_summary(c["betas"], c["susceptibility"], signed=True)
        row["chi_y_s1"] = peak_summary(c["betas"], curves(res, "sensors", 1.0)["susceptibility"],
                                       signed=True)
        k1 = int(np.argmin(np.abs(c["betas"] - 1.0)))
        row["height_at_1"] = float(c["height"][:, k1].mean())
        summary[str(nh)] = row
    return summary


def stage_zipf(p: Preset, out: Path, who: str, env: str, sizes: tuple[int, ...],
               ref_dir: Path | None, quiet: bool) -> dict:
    from analysis.beta_sweep import load_agents, zipf_counts
    from analysis.zipf import zipf_deviation
    from torch_ising.io import save_npz_atomic

    src, authors = _source(out, who, env, ref_dir)
    summary = {}
    for nh in sizes:
        agents = load_agents(src, env, nh, authors)
        counts = zipf_counts(agents, p.zipf_sweeps, reset_every=p.sweep_reset_every,
                             progress=not quiet)
        width = max(c.size for c in counts)
        padded = np.zeros((len(counts), width), dtype=np.int64)
        for i, c in enumerate(counts):
            padded[i, :c.size] = np.sort(c)[::-1]
        save_npz_atomic(out / "zipf" / who / f"{env}-nh{nh:02d}.npz", {"counts": padded},
                        settings={"sweeps": p.zipf_sweeps, "beta": 1.0})
        fits = []
        for c in counts:
            try:
                fits.append(zipf_deviation(c).slope)
            except ValueError:
                pass
        summary[str(nh)] = {"slope_mean": float(np.mean(fits)) if fits else None,
                            "slope_min": float(np.min(fits)) if fits else None,
                            "slope_max": float(np.max(fits)) if fits else None,
                            "distinct_states_mean": float(np.mean([c.size for c in counts]))}
    return summary


def stage_behaviour(p: Preset, out: Path, who: str, env: str, n_hidden: int,
                    ref_dir: Path | None) -> dict:
    from analysis.beta_sweep import load_agents, trajectories
    from torch_ising.agents import ENVIRONMENTS, env_params
    from torch_ising.io import save_npz_atomic

    src, authors = _source(out, who, env, ref_dir)
    agents = load_agents(src, env, n_hidden, authors)
    traj = trajectories(agents, BEHAVIOUR_BETAS, p.behaviour_sweeps)
    arrays = {f"beta_{b:g}": s for b, s in traj.items()}
    save_npz_atomic(out / "behaviour" / who / f"{env}.npz", arrays,
                    settings={"n_hidden": n_hidden, "agent": agents.names[0],
                              "betas": list(BEHAVIOUR_BETAS), "sweeps": p.behaviour_sweeps})
    module, params = ENVIRONMENTS[env][0], env_params(env, "paper")
    import torch
    summary = {"n_hidden": n_hidden, "agent": agents.names[0]}
    for b, s in traj.items():
        y = module.height(torch.as_tensor(s), params).numpy()
        summary[f"{b:g}"] = {"max_height": float(y.max()), "mean_height": float(y.mean()),
                             "goal_reached": bool(module.goal_reached(torch.as_tensor(s),
                                                                      params).any())}
        if env == "mountain-car":
            summary[f"{b:g}"]["max_x"] = float(s[:, 0].max())
    return summary


def stage_task_difficulty(p: Preset, quiet: bool) -> dict:
    from analysis.task_difficulty import PAPER_RATES, PROTOCOL, task_difficulty

    out = {}
    for env in ENVS:
        r = task_difficulty(env, p.td_controllers, p.td_hidden, progress=not quiet)
        out[env] = {"rate": r.rate, "stderr": r.stderr, "n_controllers": p.td_controllers,
                    "n_hidden": p.td_hidden, "sweeps": PROTOCOL[env], "paper": PAPER_RATES[env]}
    return out


# ----- figures and report -----------------------------------------------------------------
def _load_curves(out: Path, who: str, group: str, smoothing: float) -> dict:
    from analysis.beta_sweep import curves, load_sweep

    data: dict[str, dict[int, Any]] = {}
    for env in ENVS:
        folder = out / "beta-sweeps" / who / env
        for f in sorted(folder.glob("nh*.npz")):
            res = load_sweep(f)
            data.setdefault(env, {})[res.n_hidden] = curves(res, group, smoothing)
    return data


def stage_figures(p: Preset, out: Path, whos: list[str]) -> dict:
    from analysis import figures as F
    from torch_ising.io import load_npz

    fig_dir = out / "figures"
    made: dict[str, list[str]] = {}

    def save(fig, stem):
        made[stem] = [str(x.relative_to(out)) for x in F.save_figure(fig, fig_dir, stem)]

    for who in whos:
        sfx, title = ("", " (ours)") if who == "ours" else ("_authors", " (authors' agents)")
        hidden = _load_curves(out, who, "hidden", p.smoothing)
        sensors = _load_curves(out, who, "sensors", p.smoothing)
        if hidden:
            save(F.fig_entropy_heat_capacity(hidden, "hidden", p.hidden_max, title),
                 f"fig4_hidden_entropy{sfx}")
            save(F.fig_entropy_heat_capacity(sensors, "sensors", None, title),
                 f"fig5_sensor_entropy{sfx}")
            save(F.fig_height_susceptibility(sensors, None, title),
                 f"fig8_height_susceptibility{sfx}")
        zipf = {}
        for env in ENVS:
            for f in sorted((out / "zipf" / who).glob(f"{env}-nh*.npz")):
                nh = int(f.stem.split("-nh")[-1])
                zipf.setdefault(env, {})[nh] = [row[row > 0] for row in load_npz(f)["counts"]]
        if zipf:
            save(F.fig_zipf(zipf, title), f"fig6_zipf{sfx}")
        beh = {}
        for env in ENVS:
            f = out / "behaviour" / who / f"{env}.npz"
            if f.is_file():
                d = load_npz(f)
                beh[env] = {float(k[5:]): v for k, v in d.items() if k.startswith("beta_")}
        if beh:
            save(F.fig_behaviour(beh, title), f"fig7_behaviour{sfx}")
    return made


def _claims(s: dict, p: Preset) -> list:
    from analysis.report import Claim, fmt

    def per_size(d: dict | None, key: str) -> str:
        if not d:
            return "-"
        parts = []
        for nh in sorted(d, key=int):
            v = d[nh].get(key) if isinstance(d[nh], dict) else None
            if v:
                parts.append(f"N_h={nh}: beta*={fmt(v['beta_peak'])} ({fmt(v['peak'])})")
        return "; ".join(parts) or "-"

    lat = s["lattice"]
    claims = [Claim("1", "P(c) of the critical 20x20 lattice: median about 0.50, top 1% "
                    "(nearest neighbours) about 0.72", "median 0.50, range 0.48-0.73 (SPEC 2)",
                    f"median {fmt(lat['median'])}, range {fmt(lat['min'])}-{fmt(lat['max'])}, "
                    f"top 1% {fmt(lat['top1pct_mean'])}", "run-a 0.503, run-b 0.499 (SPEC 2)")]
    iso = s.get("isolated", {})
    claims.append(Claim("2A", "heat capacity C/N of isolated networks peaks near beta = 1 "
                        "and grows with N", "divergence near beta = 1",
                        "; ".join(f"N={n}: beta*={fmt(v['beta_peak'])} ({fmt(v['peak'])})"
                                  for n, v in sorted(iso.get("ours", {}).items(),
                                                     key=lambda kv: int(kv[0]))) or "-",
                        "; ".join(f"N={n}: beta*={fmt(v['beta_peak'])} ({fmt(v['peak'])})"
                                  for n, v in sorted(iso.get("authors", {}).items(),
                                                     key=lambda kv: int(kv[0]))) or "-"))
    for env in ENVS:
        tr = s.get(f"train-{env}", {}).get("fit_error", {})
        claims.append(Claim("S2", f"{env}: training fits the reference correlations "
                            "(fit error first -> last reset period)", "small error",
                            "; ".join(f"N_h={nh}: {fmt(v['first'])} -> {fmt(v['final'])}"
                                      for nh, v in tr.items()) or "-"))
    for fig, key, what in (("4", "C_hidden", "hidden-unit heat capacity peaks near beta = 1, "
                            "sharper with N_h (N_h <= 16)"),
                           ("5", "C_sensors", "sensor heat capacity peaks near beta = 1, "
                            "sharper with N_h (N_h <= 64)"),
                           ("8", "chi_y", "height susceptibility chi_y is extreme near "
                            "beta = 1 (largest abs(chi_y), signed)")):
        for env in ENVS:
            claims.append(Claim(fig, f"{env}: {what}", "peak near beta = 1",
                                per_size(s.get(f"sweeps-ours-{env}"), key),
                                per_size(s.get(f"sweeps-authors-{env}"), key)))
    for env in ENVS:
        def z(d):
            if not d:
                return "-"
            return "; ".join(f"N_h={nh}: slope {fmt(v['slope_mean'])} "
                             f"[{fmt(v['slope_min'])}, {fmt(v['slope_max'])}]"
                             for nh, v in sorted(d.items(), key=lambda kv: int(kv[0])))
        claims.append(Claim("6", f"{env}: rank-ordered state probabilities follow Zipf "
                            "(log-log slope -1) at beta = 1", "slope about -1",
                            z(s.get(f"zipf-ours-{env}")), z(s.get(f"zipf-authors-{env}"))))
    for env in ENVS:
        def b(d):
            if not d:
                return "-"
            key = "max_x" if env == "mountain-car" else "max_height"
            return "; ".join(f"beta={bt}: max {'x' if key == 'max_x' else 'y'} "
                             f"{fmt(d[bt][key])}{' (top)' if d[bt]['goal_reached'] else ''}"
                             for bt in ("0.75", "1", "1.2") if bt in d) + \
                f" [N_h={d['n_hidden']}]"
        top = "x = pi/6 = 0.524" if env == "mountain-car" else "y > 1.8"
        claims.append(Claim("7", f"{env}: at beta = 1 the agent reaches the top ({top}); "
                            "other betas give less diverse behaviour", "top reached at beta = 1",
                            b(s.get(f"behaviour-ours-{env}")),
                            b(s.get(f"behaviour-authors-{env}"))))
    td = s.get("task-difficulty", {})
    for env in ENVS:
        if env in td:
            t = td[env]
            claims.append(Claim("Methods", f"{env}: random controllers (h, J ~ U[-2, 2]) "
                                f"succeed rarely ({t['sweeps']} sweeps)",
                                f"{100 * t['paper']:.1f}%",
                                f"{100 * t['rate']:.1f}% +- {100 * t['stderr']:.1f}% "
                                f"(N_h={t['n_hidden']}, {t['n_controllers']} controllers)"))
    return claims


def _protocol(p: Preset, whos: list[str]) -> list[str]:
    lines = [f"preset `{p.name}`",
             "lattice P(c): " + ("shipped default (20x20, 10^6 sweeps)" if p.lattice is None
                                 else f"L={p.lattice['size']}, {p.lattice['sweeps']} sweeps"),
             f"isolated networks: N in {list(p.iso_sizes)}, {p.iso_networks} networks, "
             f"{p.iso_steps} steps of {p.iso_sweeps_per_unit}*N sweeps; heat capacity "
             f"{p.hc_betas} betas, " + ("exact enumeration" if p.hc_exact else
                                        f"{p.hc_warmup} + {p.hc_sweeps} sweeps")
             + f"; authors' networks N in {list(p.authors_iso_sizes)}, "
             f"{p.hc_warmup} + {p.hc_sweeps} sweeps",
             f"embodied training: N_h in {list(p.train_sizes)}, {p.train_agents} agents, "
             f"{p.train_trials} trials of {p.train_sweeps} sweeps, reset every "
             f"{p.train_reset_every} trials",
             f"beta sweeps: {p.sweep_betas} betas in [0.1, 10], {p.sweep_sweeps} sweeps per "
             f"chain, reset every {p.sweep_reset_every}; authors' agents N_h in "
             f"{list(p.authors_sweep_sizes)}; spline smoothing s = {p.smoothing}",
             f"Zipf: {p.zipf_sweeps} sweeps at beta = 1, ours N_h in "
             f"{[n for n in p.zipf_sizes if n in p.train_sizes]}, authors' N_h in "
             f"{list(p.authors_zipf_sizes)}",
             f"behaviour: {p.behaviour_sweeps} sweeps at beta = 0.75, 1, 1.2 (agent 0 of the "
             f"largest size; authors' N_h = {p.authors_behaviour_size})",
             f"task difficulty: {p.td_controllers} random controllers, N_h = {p.td_hidden}",
             "heights: code form y = sin(3x) for Mountain Car; tip height for the Acrobot",
             "authors' agents: " + ("included" if "authors" in whos else
                                    "not run (their columns are empty)")]
    return lines + list(p.notes)


def reproduce(preset: str, out: str | Path, reference_data: str | Path | None = None,
              backend: str = "auto", quiet: bool = False) -> dict:
    """Run every stage of ``preset`` into ``out``; returns the results dict (also written)."""
    from analysis.report import write_report
    from torch_ising.authors import reference_data_dir

    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    p = PRESETS[preset]
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    if reference_data is not None:
        ref_dir: Path | None = Path(reference_data)
        if not ref_dir.is_dir():
            raise FileNotFoundError(f"--reference-data {ref_dir}: no such folder")
    else:
        ref_dir = reference_data_dir()
    whos = ["ours"] + (["authors"] if ref_dir is not None and p.authors_agents else [])
    st = Stages(out, p, quiet)
    t0 = time.perf_counter()
    s: dict[str, Any] = {}
    s["lattice"] = st.run("lattice", lambda: stage_lattice(p, out, quiet))
    s["isolated"] = st.run("isolated", lambda: stage_isolated(p, out, ref_dir, quiet),
                           {"authors": ref_dir is not None})
    for env in ENVS:
        s[f"train-{env}"] = st.run(f"train-{env}", lambda: stage_train(p, out, env, quiet,
                                                                         backend))
    largest = max(p.train_sizes)
    for who in whos:
        for env in ENVS:
            sizes = p.train_sizes if who == "ours" else p.authors_sweep_sizes
            s[f"sweeps-{who}-{env}"] = st.run(
                f"sweeps-{who}-{env}",
                lambda: stage_sweeps(p, out, who, env, sizes, ref_dir, quiet, backend))
            zs = tuple(n for n in p.zipf_sizes if n in p.train_sizes) if who == "ours" \
                else p.authors_zipf_sizes
            s[f"zipf-{who}-{env}"] = st.run(
                f"zipf-{who}-{env}", lambda: stage_zipf(p, out, who, env, zs, ref_dir, quiet))
            nb = largest if who == "ours" else p.authors_behaviour_size
            s[f"behaviour-{who}-{env}"] = st.run(
                f"behaviour-{who}-{env}", lambda: stage_behaviour(p, out, who, env, nb, ref_dir))
    s["task-difficulty"] = st.run("task-difficulty", lambda: stage_task_difficulty(p, quiet))
    figs = st.run("figures", lambda: stage_figures(p, out, whos), {"whos": whos})
    captions = {
        "fig4_hidden_entropy": "Fig. 4: hidden-unit entropy per unit and heat capacity",
        "fig5_sensor_entropy": "Fig. 5: sensor entropy per unit and heat capacity",
        "fig6_zipf": "Fig. 6: Zipf plot of full network states at beta = 1",
        "fig7_behaviour": "Fig. 7: trajectories at beta = 0.75, 1, 1.2",
        "fig8_height_susceptibility": "Fig. 8: mean height and susceptibility",
    }
    fig_links = {}
    for stem, paths in sorted(figs.items()):
        base = stem.replace("_authors", "")
        cap = captions.get(base, stem) + (" (authors' agents)" if stem.endswith("_authors")
                                          else " (ours)")
        fig_links[cap] = paths
    stage_seconds = {name: st.seconds(name) for name in
                     [f.stem for f in sorted((out / "stages").glob("*.json"))]}
    results = {"preset": asdict(p), "stages": s, "figures": figs,
               "stage_seconds": stage_seconds,
               "total_stage_seconds": round(sum(stage_seconds.values()), 1),
               "this_run_seconds": round(time.perf_counter() - t0, 1),
               "reference_data": str(ref_dir) if ref_dir else None}
    notes = ["Numbers marked beta* are the beta where the agent-mean curve peaks, with the "
             "peak value in brackets. Heat capacities are per unit (of the group).",
             f"Spline smoothing: figures and the table use s = {p.smoothing!r} "
             "('auto': s = K sigma^2 per curve, sigma^2 from second differences). With the "
             "paper's s = 1 on per-unit entropies the fit is far smoother (C comes out as a "
             "broad hump); those peaks are in results.json as C_hidden_s1, C_sensors_s1, "
             "chi_y_s1.",
             "Plug-in entropies are biased low when the sweeps per chain are not much more "
             "than the states visited: 2^16 hidden states of N_h = 16 need far more than the "
             "quick preset's sweeps (its H/N at small beta is below log 2 for that reason).",
             f"total compute over all stages (cached ones as first run): "
             f"{results['total_stage_seconds']} s"]
    write_report(out, results, _claims(s, p), fig_links,
                 title=f"torch-ising reproduction (preset {p.name})",
                 protocol=_protocol(p, whos), notes=notes)
    st._log(f"run end {time.perf_counter() - t0:.1f} s")
    return results


def run(args: argparse.Namespace) -> int:
    start = time.perf_counter()
    reproduce(args.preset, args.out, args.reference_data, args.backend, args.quiet)
    if not args.quiet:
        print(f"wrote {Path(args.out) / 'report.md'} in {time.perf_counter() - start:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(COMMAND, help="run every experiment, draw the figures, report",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), default="quick",
                   help="smoke (CI), quick (< 10 min on 2 cores) or paper (full protocol)")
    p.add_argument("--out", required=True, help="output folder (stages cache there)")
    p.add_argument("--reference-data", default=None,
                   help="the authors' data folder (default: $TORCH_ISING_REFERENCE_DATA or "
                        "../shared/reference-data when present)")
    p.add_argument("--backend", default="auto", help="embodied sweep backend (default auto)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
