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
8. ``fig-lattice`` (Fig. 1: P(c), the authors' two runs overlaid), ``fig-isolated`` (Fig. 2A:
   C/N against beta per N, ours and the authors'; Fig. 2B: clustered coupling matrices of our
   largest isolated network and the authors' N = 64 one), ``fig-correlations`` (Fig. S2:
   learned correlations against P(c), isolated networks and agents of both environments).
9. ``figures`` and ``report``: ``DIR/figures/*.png|pdf`` (Figs. 4-8), ``DIR/report.md``,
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
    s2_sweeps: int = 10 ** 4                 # Fig. S2: sweeps at beta = 1 per correlation set
    notes: tuple[str, ...] = field(default_factory=tuple)


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        "smoke", None, (4, 8), 2, 20, 20, 11, 200, 100, True, (4, 8),
        (1, 2), 2, 20, 200, 10, 11, 600, 300, 0, (1, 2), 2000, (2,), (2,), 200, 2, 50, 4,
        authors_agents=False, s2_sweeps=300,
        notes=("smoke: a pipeline check only; the numbers mean nothing; the authors' agents "
               "are skipped (their isolated networks are included)",)),
    "quick": Preset(
        "quick", None, (4, 8, 16), 4, 200, 200, 41, 5000, 1000, True, (4, 8, 16, 32, 64),
        (1, 2, 4, 8), 4, 200, 1000, 10, 31, 10000, 5000, 0, (1, 2, 4, 8, 16, 64), 40000, (4, 8),
        (4, 8), 1000, 64, 1000, 4, s2_sweeps=10 ** 4,
        notes=("quick: reduced sizes, agents, trials and sweeps (see the protocol); curves "
               "are noisier and agents less trained than the paper's",)),
    "paper": Preset(
        "paper", {"size": 20, "sweeps": 10 ** 6, "warmup": 10 ** 5}, (4, 8, 16, 32, 64), 10,
        1000, 1000, 101, 10 ** 5, 10 ** 4, False, (4, 8, 16, 32, 64),
        (1, 2, 4, 8, 16, 32, 64), 10, 1000, 5000, 10, 101, 10 ** 6, 5 * 10 ** 4, 0,
        (1, 2, 4, 8, 16, 32, 64), 10 ** 8, (4, 8, 16), (4, 8, 16), 5000, 64, 1000, 4,
        s2_sweeps=10 ** 5),
}


# ----- stage bookkeeping ------------------------------------------------------------------
class Stages:
    """Runs named stages, caching each one's summary in ``DIR/stages/<name>.json`` together
    with everything that made it and everything it wrote.

    A stage's cache key is the preset, the stage's own settings (backend, the reference data's
    content hash, ...) and the output digests of the stages it reads (``after``), so a stage
    whose inputs changed reruns, and so does everything downstream of it. The cache records the
    sha256 of every file under the stage's ``outputs`` (paths or glob patterns relative to DIR;
    a folder means every file in it): a missing or changed output reruns the stage (a changed
    file is removed first, so the stage's own resume cannot pick it up). A stage whose key
    changed (or that was interrupted under another key) has its outputs removed before it
    reruns, so nothing made with other settings is mixed in.
    """

    def __init__(self, out: Path, preset: Preset, quiet: bool) -> None:
        from torch_ising.io import write_text_atomic

        self.out, self.preset, self.quiet = out, preset, quiet
        self.dir = out / "stages"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.log_path = out / "stage-log.txt"
        self._write = write_text_atomic
        self.events: list[tuple[str, str, float]] = []
        self._digests: dict[str, str] = {}
        self._log(f"run start preset={preset.name}")

    def _log(self, line: str) -> None:
        with open(self.log_path, "a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {line}\n")

    def _say(self, line: str) -> None:
        if not self.quiet:
            print(line, flush=True)

    def _files(self, outputs: tuple[str, ...]) -> list[Path]:
        """Every file under the output patterns (dot files: locks and manifests, skipped)."""
        found: set[Path] = set()
        for pattern in outputs:
            for path in self.out.glob(pattern):
                if path.is_dir():
                    found.update(f for f in path.rglob("*") if f.is_file())
                elif path.is_file():
                    found.add(path)
        return sorted(f for f in found if not any(part.startswith(".")
                                                  for part in f.relative_to(self.out).parts))

    def _hashes(self, outputs: tuple[str, ...]) -> dict[str, str]:
        from torch_ising.output_folder import file_sha256

        return {f.relative_to(self.out).as_posix(): file_sha256(f) for f in self._files(outputs)}

    def _clear(self, outputs: tuple[str, ...]) -> None:
        import shutil

        for pattern in outputs:
            for path in self.out.glob(pattern):
                if path.is_dir():
                    shutil.rmtree(path)
                elif path.exists():
                    path.unlink()

    def _stale_outputs(self, recorded: dict[str, str]) -> list[str]:
        """Recorded outputs that are missing or changed (changed ones are removed)."""
        from torch_ising.output_folder import file_sha256

        stale = []
        for rel, digest in recorded.items():
            path = self.out / rel
            if not path.is_file():
                stale.append(f"{rel} missing")
            elif file_sha256(path) != digest:
                stale.append(f"{rel} changed")
                path.unlink()
        return stale

    def digest(self, name: str) -> str:
        """Content digest of stage ``name``'s outputs and summary (what downstream reads)."""
        return self._digests[name]

    def run(self, name: str, fn: Callable[[], dict], settings: dict | None = None,
            outputs: tuple[str, ...] = (), after: tuple[str, ...] = ()) -> dict:
        """The summary of stage ``name``: from the cache when its key and outputs still hold,
        else ``fn()`` (then cached). ``after``: stages (already run) whose results it reads."""
        import hashlib

        path = self.dir / f"{name}.json"
        key = {"preset": asdict(self.preset), **(settings or {}),
               "upstream": {u: self.digest(u) for u in after}}
        key = json.loads(json.dumps(key, default=str))
        stored: dict = {}
        if path.is_file():
            try:
                stored = json.loads(path.read_text())
            except json.JSONDecodeError:
                stored = {}
        summary = None
        if stored.get("settings") == key and stored.get("summary") is not None:
            stale = self._stale_outputs(stored.get("outputs", {}))
            if not stale:
                summary = stored["summary"]
                self.events.append((name, "cached", 0.0))
                self._log(f"stage {name} cached")
                self._say(f"[{name}] cached")
            else:
                shown = ", ".join(stale[:3]) + (f" and {len(stale) - 3} more"
                                                if len(stale) > 3 else "")
                self._log(f"stage {name} outputs stale: {shown}")
                self._say(f"[{name}] outputs stale ({shown}): rerunning")
        elif stored and stored.get("settings") != key:
            # Made (or begun) under other settings: its files must not feed this run.
            self._clear(outputs)
            what = ", ".join(_changed(stored.get("settings") or {}, key))
            self._log(f"stage {name} changed ({what}): outputs removed")
            self._say(f"[{name}] changed since it last ran ({what}): rerunning")
        if summary is None:
            self._write(path, json.dumps({"settings": key, "summary": None,
                                          "status": "running"}))
            self._say(f"[{name}] running ...")
            start = time.perf_counter()
            summary = json.loads(json.dumps(fn(), default=_jsonable))
            seconds = time.perf_counter() - start
            stored = {"settings": key, "summary": summary, "outputs": self._hashes(outputs),
                      "seconds": round(seconds, 2)}
            self._write(path, json.dumps(stored))
            self.events.append((name, "ran", seconds))
            self._log(f"stage {name} ran {seconds:.1f} s")
            self._say(f"[{name}] done in {seconds:.1f} s")
        self._digests[name] = hashlib.sha256(json.dumps(
            [stored.get("outputs", {}), summary], sort_keys=True).encode()).hexdigest()
        return summary

    def seconds(self, name: str) -> float:
        """Wall seconds the stage ``name`` took when it last ran (read from its cache file; 0 when
        it has not run)."""
        path = self.dir / f"{name}.json"
        return float(json.loads(path.read_text()).get("seconds", 0.0)) if path.is_file() else 0.0


def _changed(old: dict, new: dict) -> list[str]:
    """What differs between two stage keys, named: settings, preset fields, upstream stages."""
    names = []
    for k in sorted(set(old) | set(new)):
        if old.get(k) == new.get(k):
            continue
        if k in ("preset", "upstream") and isinstance(old.get(k), dict) \
                and isinstance(new.get(k), dict):
            inner = sorted(j for j in set(old[k]) | set(new[k]) if old[k].get(j) != new[k].get(j))
            names += [f"{'preset ' if k == 'preset' else 'upstream stage '}{j}" for j in inner]
        else:
            names.append(k)
    return names


def _jsonable(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


class StageFailed(ValueError):
    """A command that a stage ran failed; its own message was printed just before."""


def _cli(argv: list[str]) -> None:
    from torch_ising.cli import main

    rc = main(argv)
    if rc != 0:  # a ValueError, so the CLI prints one line instead of a traceback
        raise StageFailed(f"`torch-ising {' '.join(argv)}` failed with exit status {rc} (its "
                          f"error is printed above); fix that and rerun this reproduce "
                          f"command: finished stages are kept")


# ----- stages -----------------------------------------------------------------------------
def stage_lattice(p: Preset, out: Path, quiet: bool) -> dict:
    """Stage ``lattice``: the reference distribution P(c) (Fig. 1); returns its summary."""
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
    from torch_ising.analysis.report import peak_summary

    d = load_npz(path, required=("betas", "heat_capacity", "sizes"))
    out = {}
    for n in sorted(set(d["sizes"].tolist())):
        rows = d["heat_capacity"][d["sizes"] == n]
        out[str(n)] = peak_summary(d["betas"], rows)
    return out


def stage_isolated(p: Preset, out: Path, ref_dir: Path | None, quiet: bool) -> dict:
    """Stage ``isolated``: learn-networks and heat-capacity, ours and the authors' (Fig. 2A)."""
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
    """Stage ``train-<env>``: critical learning of embodied agents of every preset size."""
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
    from torch_ising.analysis.beta_sweep import SweepConfig

    return SweepConfig(n_betas=p.sweep_betas, sweeps=p.sweep_sweeps,
                       reset_every=p.sweep_reset_every, warmup=p.sweep_warmup, backend=backend)


def _source(out: Path, who: str, env: str, ref_dir: Path | None) -> tuple[Path, bool]:
    return (out / "agents" / env, False) if who == "ours" else (ref_dir, True)


def stage_sweeps(p: Preset, out: Path, who: str, env: str, sizes: tuple[int, ...],
                 ref_dir: Path | None, quiet: bool, backend: str) -> dict:
    """Stage ``sweeps-<who>-<env>``: beta sweeps (entropies, heights) of one set of agents."""
    from torch_ising.analysis.beta_sweep import curves, load_agents, run_beta_sweeps
    from torch_ising.analysis.report import peak_summary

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
    """Stage ``zipf-<who>-<env>``: full-state counts at beta = 1 and their Zipf slopes (Fig. 6)."""
    from torch_ising.analysis.beta_sweep import load_agents, zipf_counts
    from torch_ising.analysis.zipf import zipf_deviation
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
    """Stage ``behaviour-<who>-<env>``: trajectories at beta = 0.75, 1, 1.2 (Fig. 7)."""
    from torch_ising.analysis.beta_sweep import load_agents, trajectories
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
    """Stage ``task-difficulty``: success rates of random controllers (Methods)."""
    from torch_ising.analysis.task_difficulty import PAPER_RATES, PROTOCOL, task_difficulty

    out = {}
    for env in ENVS:
        r = task_difficulty(env, p.td_controllers, p.td_hidden, progress=not quiet)
        out[env] = {"rate": r.rate, "stderr": r.stderr, "n_controllers": p.td_controllers,
                    "n_hidden": p.td_hidden, "sweeps": PROTOCOL[env], "paper": PAPER_RATES[env]}
    return out


# ----- figure stages of Figs. 1, 2A, 2B and S2 ----------------------------------------------
def _distribution_summary(values: np.ndarray, reference: np.ndarray | None = None) -> dict:
    """count, median, mean, and (given a reference (M,)) the two-sample KS statistic."""
    from scipy.stats import ks_2samp

    v = np.asarray(values, dtype=np.float64)
    row = {"count": int(v.size), "median": float(np.median(v)), "mean": float(v.mean())}
    if reference is not None:
        row["ks_vs_reference"] = float(ks_2samp(v, reference).statistic)
    return row


def _reference_values(out: Path, p: Preset):
    from torch_ising.reference import ReferenceCorrelations

    return (ReferenceCorrelations.default() if p.lattice is None
            else ReferenceCorrelations.from_file(out / "lattice" / "correlations.npz"))


def stage_fig_lattice(p: Preset, out: Path, ref_dir: Path | None) -> dict:
    """Fig. 1: P(c), with the authors' two runs as outlines when present."""
    from torch_ising.analysis import figures as F
    from scipy.stats import ks_2samp
    from torch_ising.authors import authors_lattice_runs
    from torch_ising.lattice import nearest_neighbour_correlation_exact

    ref = _reference_values(out, p)
    ours = np.asarray(ref.values, dtype=np.float64)
    runs = authors_lattice_runs(ref_dir) if ref_dir is not None else {}
    size = int(ref.settings.get("size", 20))
    exact = float(nearest_neighbour_correlation_exact(size, float(ref.settings.get("beta", 1.0))))
    sweeps = int(ref.settings.get("sweeps", 0) or 0)
    fig = F.fig_lattice_correlations(
        ours, {f"authors, {k}": v for k, v in runs.items()},
        label=f"torch-ising ({sweeps:,} sweeps)", nearest_neighbour=exact,
        title=f"P(c): {size}x{size} periodic lattice at $\\beta_c$")
    paths = [str(x.relative_to(out)) for x in F.save_figure(fig, out / "figures",
                                                            "fig1_correlations")]
    summary = {"figures": {"fig1_correlations": paths}, "nearest_neighbour_exact": exact,
               "ours": _distribution_summary(ours)}
    for k, v in runs.items():
        summary[k] = {**_distribution_summary(v),
                      "ks_vs_ours": float(ks_2samp(ours, v).statistic)}
    if len(runs) == 2:
        summary["ks_run_a_vs_run_b"] = float(ks_2samp(runs["run-a"], runs["run-b"]).statistic)
    return summary


def _coupling_summary(J: np.ndarray) -> dict:
    i, j = np.triu_indices(J.shape[0], k=1)
    v = J[i, j]
    return {"n": int(J.shape[0]), "mean_abs": float(np.abs(v).mean()),
            "max_abs": float(np.abs(v).max()), "fraction_positive": float((v > 0).mean()),
            "std": float(v.std())}


def stage_fig_isolated(p: Preset, out: Path, ref_dir: Path | None) -> dict:
    """Fig. 2A (C/N against beta per N, ours and the authors') and Fig. 2B (clustered coupling
    matrices of our largest isolated network and the authors' N = 64 one)."""
    from torch_ising.analysis import figures as F
    from torch_ising.analysis.couplings import network_files, symmetric_couplings
    from torch_ising.analysis.heat_capacity import load_heat_capacity, peak_table

    iso = out / "isolated"
    figs: dict[str, list[str]] = {}
    curves, peaks = {}, {}
    for who, name in (("ours", "ours"), ("authors", "authors")):
        f = iso / f"heat-capacity-{who}.npz"
        if f.is_file():
            hc = load_heat_capacity(f)
            curves[name] = (hc.betas, hc.heat_capacity, hc.sizes)
            peaks[who] = peak_table(hc.betas, hc.heat_capacity, hc.sizes)
    if curves:
        figs["fig2a_heat_capacity"] = [str(x.relative_to(out)) for x in F.save_figure(
            F.fig_isolated_heat_capacity(curves), out / "figures", "fig2a_heat_capacity")]
    n_ours = max(p.iso_sizes)
    matrices, couplings = {}, {}
    ours = network_files(iso / "networks", n_ours)
    if ours:
        J = symmetric_couplings(ours[0])
        matrices[f"ours: N = {n_ours}, {ours[0].stem}"] = J
        couplings["ours"] = {**_coupling_summary(J), "file": ours[0].name}
    theirs = network_files(ref_dir / "isolated-networks", 64) if ref_dir else []
    if theirs:
        J = symmetric_couplings(theirs[0])
        matrices[f"authors: N = 64, {theirs[0].stem}"] = J
        couplings["authors"] = {**_coupling_summary(J), "file": theirs[0].name}
    if matrices:
        figs["fig2b_couplings"] = [str(x.relative_to(out)) for x in F.save_figure(
            F.fig_coupling_matrices(matrices), out / "figures", "fig2b_couplings")]
    return {"figures": figs, "heat_capacity_peaks": peaks, "couplings": couplings}


def _sampled_correlations(files: list[Path], sweeps: int) -> np.ndarray:
    """Raw <s_i s_j> (i < j) at beta = 1 of isolated networks given by (h, J) files, pooled:
    (F N (N - 1) / 2,), from ``sweeps`` Glauber sweeps after ``sweeps // 10`` of warm-up."""
    from torch_ising.authors import load_authors_npz
    from torch_ising.glauber import GlauberChain
    from torch_ising.params import IsingParams

    params = IsingParams.concatenate([load_authors_npz(f, embodied_agent=False).params
                                      for f in files])
    stats = GlauberChain(params, 1.0, seed=0, backend="auto").sample(sweeps, sweeps // 10)
    c = stats.correlations.cpu().numpy()
    i, j = np.triu_indices(c.shape[-1], k=1)
    return c[:, i, j].reshape(-1)


def _embodied_correlations(agents: Any, sweeps: int, backend: str) -> np.ndarray:
    """Raw <s_i s_j> at beta = 1 of embodied agents over their learnable pairs (i < j),
    pooled over agents, from ``sweeps`` sweeps after ``sweeps // 10`` of warm-up."""
    import torch
    from torch_ising.embodied_sweep import run_embodied_sweeps
    from torch_ising.glauber import random_state
    from torch_ising.statistics import SweepStatistics

    par, emb = agents.params, agents.embodiment
    b, n = par.batch_size, par.n_units
    gen = torch.Generator(device=par.device).manual_seed(0)
    state = random_state(b, n, gen, par.dtype)
    env = emb.reset(b, gen, par.dtype)
    field = emb.input_field(env, n)
    state, env, field = run_embodied_sweeps(state, env, field, par, 1.0, gen, sweeps // 10, emb,
                                            backend=backend)
    stats = SweepStatistics(b, n, state.device)
    run_embodied_sweeps(state, env, field, par, 1.0, gen, sweeps, emb, statistics=stats,
                        backend=backend)
    # only the pairs the rule learns (sensor-sensor, sensor-motor, motor-motor stay at J = 0)
    mask = agents.topology.coupling_mask.triu(1).cpu().numpy()
    return stats.correlations.cpu().numpy()[:, mask].reshape(-1)


def stage_fig_correlations(p: Preset, out: Path, ref_dir: Path | None, whos: list[str],
                           backend: str) -> dict:
    """Fig. S2: learned correlations against P(c), isolated networks and embodied agents."""
    from torch_ising.analysis import figures as F
    from torch_ising.analysis.beta_sweep import load_agents
    from torch_ising.analysis.couplings import learned_correlations, network_files

    reference = np.asarray(_reference_values(out, p).values, dtype=np.float64)
    panels: dict[str, dict[str, np.ndarray]] = {}
    numbers: dict[str, dict[str, Any]] = {}
    n_ours = max(p.iso_sizes)
    ours = network_files(out / "isolated" / "networks", n_ours)
    iso: dict[str, np.ndarray] = {}
    if ours:
        iso[f"ours, N = {n_ours} ({len(ours)} nets, last step)"] = learned_correlations(ours)
        numbers.setdefault("isolated", {})["ours"] = {
            **_distribution_summary(iso[next(iter(iso))], reference), "n": n_ours,
            "networks": len(ours), "source": "last learning step (raw <s_i s_j>)"}
    theirs = network_files(ref_dir / "isolated-networks", 64) if ref_dir else []
    if theirs:
        c = _sampled_correlations(theirs, p.s2_sweeps)
        iso[f"authors, N = 64 ({len(theirs)} nets)"] = c
        numbers.setdefault("isolated", {})["authors"] = {
            **_distribution_summary(c, reference), "n": 64, "networks": len(theirs),
            "source": f"{p.s2_sweeps} Glauber sweeps at beta = 1"}
    if iso:
        panels["isolated networks"] = iso
    for env in ENVS:
        sets: dict[str, np.ndarray] = {}
        for who in whos:
            nh = max(p.train_sizes) if who == "ours" else 64
            src, authors = _source(out, who, env, ref_dir)
            try:
                agents = load_agents(src, env, nh, authors)
            except FileNotFoundError:
                continue
            c = _embodied_correlations(agents, p.s2_sweeps, backend)
            sets[f"{who}, $N_h$ = {nh} ({agents.n_agents} agents)"] = c
            numbers.setdefault(env, {})[who] = {
                **_distribution_summary(c, reference), "n_hidden": nh,
                "agents": agents.n_agents, "source": f"{p.s2_sweeps} sweeps at beta = 1"}
        if sets:
            panels[F.ENV_TITLES.get(env, env)] = sets
    figs = {}
    if panels:
        figs["figS2_correlations"] = [str(x.relative_to(out)) for x in F.save_figure(
            F.fig_learned_correlations(panels, reference), out / "figures",
            "figS2_correlations")]
    return {"figures": figs, "correlations": numbers,
            "reference": _distribution_summary(reference)}



# ----- figures and report -----------------------------------------------------------------
# stem -> (paper figure id of its claims, caption, drawn once per "who")
FIGURES: dict[str, tuple[str, str, bool]] = {
    "fig1_correlations": ("1", "Fig. 1: distribution P(c) of the lattice correlations "
                          "(grey: ours; outlines: the authors' two runs)", False),
    "fig2a_heat_capacity": ("2A", "Fig. 2A: heat capacity C/N of isolated networks against "
                            "beta (solid with min-max band: ours; dashed: the authors' "
                            "networks)", False),
    "fig2b_couplings": ("2B", "Fig. 2B: coupling matrix of the largest isolated network, "
                        "ordered by hierarchical clustering (ours; the authors' N = 64)",
                        False),
    "fig4_hidden_entropy": ("4", "Fig. 4: hidden-unit entropy per unit and heat capacity",
                            True),
    "fig5_sensor_entropy": ("5", "Fig. 5: sensor entropy per unit and heat capacity", True),
    "fig6_zipf": ("6", "Fig. 6: Zipf plot of full network states at beta = 1", True),
    "fig7_behaviour": ("7", "Fig. 7: trajectories at beta = 0.75, 1, 1.2", True),
    "fig8_height_susceptibility": ("8", "Fig. 8: mean height and susceptibility", True),
    "figS2_correlations": ("S2", "Fig. S2: learned raw correlations c_ij at beta = 1 against "
                           "P(c): isolated networks and embodied agents", False),
}


# what the ``figures`` stage draws (Figs. 4-8, each ours and the authors'); the others have
# stages of their own
FIGURE_STAGE_STEMS = tuple(stem for stem, (_, _, per_who) in FIGURES.items() if per_who)


def _figure_order(stem: str) -> tuple[int, str]:
    base = stem.replace("_authors", "")
    keys = list(FIGURES)
    return (keys.index(base) if base in keys else len(keys), stem)

def _load_curves(out: Path, who: str, group: str, smoothing: float) -> dict:
    from torch_ising.analysis.beta_sweep import curves, load_sweep

    data: dict[str, dict[int, Any]] = {}
    for env in ENVS:
        folder = out / "beta-sweeps" / who / env
        for f in sorted(folder.glob("nh*.npz")):
            res = load_sweep(f)
            data.setdefault(env, {})[res.n_hidden] = curves(res, group, smoothing)
    return data


def stage_figures(p: Preset, out: Path, whos: list[str]) -> dict:
    """Stage ``figures``: Figs. 4-8 from the cached stage outputs (PNG and PDF)."""
    from torch_ising.analysis import figures as F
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
    from torch_ising.analysis.report import Claim, fmt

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
    f1 = s.get("fig-lattice", {})
    runs = [k for k in ("run-a", "run-b") if k in f1]
    authors_1 = "; ".join(f"{k}: median {fmt(f1[k]['median'])}, KS vs ours "
                          f"{fmt(f1[k]['ks_vs_ours'], 2)}" for k in runs)
    if "ks_run_a_vs_run_b" in f1:
        authors_1 += f"; KS run-a vs run-b {fmt(f1['ks_run_a_vs_run_b'], 2)}"
    claims = [Claim("1", "P(c) of the critical 20x20 lattice: median about 0.50, top 1% "
                    "(nearest neighbours) about 0.72", "median 0.50, range 0.48-0.73 (SPEC 2)",
                    f"median {fmt(lat['median'])}, range {fmt(lat['min'])}-{fmt(lat['max'])}, "
                    f"top 1% {fmt(lat['top1pct_mean'])}"
                    + (f"; exact nearest-neighbour c {fmt(f1['nearest_neighbour_exact'])}"
                       if "nearest_neighbour_exact" in f1 else ""),
                    authors_1 or "run-a 0.503, run-b 0.499 (SPEC 2)")]
    iso = s.get("isolated", {})
    claims.append(Claim("2A", "heat capacity C/N of isolated networks peaks near beta = 1 "
                        "and grows with N", "divergence near beta = 1",
                        "; ".join(f"N={n}: beta*={fmt(v['beta_peak'])} ({fmt(v['peak'])})"
                                  for n, v in sorted(iso.get("ours", {}).items(),
                                                     key=lambda kv: int(kv[0]))) or "-",
                        "; ".join(f"N={n}: beta*={fmt(v['beta_peak'])} ({fmt(v['peak'])})"
                                  for n, v in sorted(iso.get("authors", {}).items(),
                                                     key=lambda kv: int(kv[0]))) or "-"))
    cp = s.get("fig-isolated", {}).get("couplings", {})

    def coup(d):
        return (f"N={d['n']}: mean abs(J) {fmt(d['mean_abs'])}, max {fmt(d['max_abs'])}, "
                f"{100 * d['fraction_positive']:.0f}% positive") if d else "-"
    claims.append(Claim("2B", "couplings of a learned isolated network (N = 64) take both "
                        "signs and show block structure under hierarchical clustering",
                        "mixed-sign J, clustered blocks (figure)", coup(cp.get("ours")),
                        coup(cp.get("authors"))))
    s2 = s.get("fig-correlations", {}).get("correlations", {})

    def dist(d):
        return (f"median {fmt(d['median'])}, KS vs P(c) {fmt(d['ks_vs_reference'], 2)} "
                f"[{d.get('networks', d.get('agents'))} x N"
                f"{'_h' if 'n_hidden' in d else ''}={d.get('n_hidden', d.get('n'))}]"
                ) if d else "-"
    claims.append(Claim("S2", "isolated networks: learned raw correlations c_ij follow P(c) "
                        "at beta = 1", "learned distribution matches P(c)",
                        dist(s2.get("isolated", {}).get("ours")),
                        dist(s2.get("isolated", {}).get("authors"))))
    for env in ENVS:
        claims.append(Claim("S2", f"{env}: agents' correlations at beta = 1 follow P(c) "
                            "(learnable pairs)", "consistent with P(c) (S2.C-D)",
                            dist(s2.get(env, {}).get("ours")),
                            dist(s2.get(env, {}).get("authors"))))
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
             f"Fig. S2: correlations at beta = 1 from {p.s2_sweeps} sweeps (+ 10% warm-up) of "
             f"all agents of N_h = {max(p.train_sizes)} (ours) and N_h = 64 (authors'), and of "
             f"the authors' 10 N = 64 isolated networks; ours isolated (N = {max(p.iso_sizes)}) "
             "from their last learning step",
             "heights: code form y = sin(3x) for Mountain Car; tip height for the Acrobot",
             "authors' agents: " + ("included" if "authors" in whos else
                                    "not run (their columns are empty)")]
    return lines + list(p.notes)


def reproduce(preset: str, out: str | Path, reference_data: str | Path | None = None,
              backend: str = "auto", quiet: bool = False, argv: str | None = None) -> dict:
    """Run every stage of ``preset`` into ``out``; returns the results dict (also written).

    The folder is locked for the run (a second run on it stops at once, naming this one);
    ``argv`` is the command line the lock names (default: this process's).
    """
    from torch_ising.authors import reference_data_dir
    from torch_ising.output_folder import OutputFolder

    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    p = PRESETS[preset]
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    if reference_data is not None:
        ref_dir: Path | None = Path(reference_data)
        if not ref_dir.is_dir():
            raise FileNotFoundError(f"--reference-data {ref_dir}: no such folder")
    else:
        ref_dir = reference_data_dir()
    whos = ["ours"] + (["authors"] if ref_dir is not None and p.authors_agents else [])
    with OutputFolder(out, command=COMMAND, argv=argv,
                      hint="rerun the same command to continue it, or use another --out"):
        return _run_stages(p, out, ref_dir, whos, backend, quiet)


def _run_stages(p: Preset, out: Path, ref_dir: Path | None, whos: list[str], backend: str,
                quiet: bool) -> dict:
    from torch_ising.analysis.report import write_report
    from torch_ising.authors import reference_data_digest

    st = Stages(out, p, quiet)
    t0 = time.perf_counter()
    # What the cached results made from the authors' data depend on: their files' content.
    authors_key = {"reference_data": reference_data_digest(ref_dir)}
    s: dict[str, Any] = {}
    s["lattice"] = st.run("lattice", lambda: stage_lattice(p, out, quiet), outputs=("lattice",))
    s["isolated"] = st.run("isolated", lambda: stage_isolated(p, out, ref_dir, quiet),
                           authors_key, outputs=("isolated",), after=("lattice",))
    for env in ENVS:
        s[f"train-{env}"] = st.run(f"train-{env}", lambda: stage_train(p, out, env, quiet,
                                                                         backend),
                                   {"backend": backend}, outputs=(f"agents/{env}",),
                                   after=("lattice",))
    largest = max(p.train_sizes)
    for who in whos:
        for env in ENVS:
            sizes = p.train_sizes if who == "ours" else p.authors_sweep_sizes
            reads = (f"train-{env}",) if who == "ours" else ()
            key = {} if who == "ours" else authors_key
            s[f"sweeps-{who}-{env}"] = st.run(
                f"sweeps-{who}-{env}",
                lambda: stage_sweeps(p, out, who, env, sizes, ref_dir, quiet, backend),
                {**key, "backend": backend}, outputs=(f"beta-sweeps/{who}/{env}",),
                after=reads)
            zs = tuple(n for n in p.zipf_sizes if n in p.train_sizes) if who == "ours" \
                else p.authors_zipf_sizes
            s[f"zipf-{who}-{env}"] = st.run(
                f"zipf-{who}-{env}", lambda: stage_zipf(p, out, who, env, zs, ref_dir, quiet),
                key, outputs=(f"zipf/{who}/{env}-nh*.npz",), after=reads)
            nb = largest if who == "ours" else p.authors_behaviour_size
            s[f"behaviour-{who}-{env}"] = st.run(
                f"behaviour-{who}-{env}", lambda: stage_behaviour(p, out, who, env, nb, ref_dir),
                key, outputs=(f"behaviour/{who}/{env}.npz",), after=reads)
    s["task-difficulty"] = st.run("task-difficulty", lambda: stage_task_difficulty(p, quiet))
    s["fig-lattice"] = st.run("fig-lattice", lambda: stage_fig_lattice(p, out, ref_dir),
                              authors_key, outputs=("figures/fig1_correlations.*",),
                              after=("lattice",))
    s["fig-isolated"] = st.run("fig-isolated", lambda: stage_fig_isolated(p, out, ref_dir),
                               authors_key, outputs=("figures/fig2a_heat_capacity.*",
                                                     "figures/fig2b_couplings.*"),
                               after=("isolated",))
    s["fig-correlations"] = st.run(
        "fig-correlations", lambda: stage_fig_correlations(p, out, ref_dir, whos, backend),
        {**authors_key, "whos": whos, "backend": backend},
        outputs=("figures/figS2_correlations.*",),
        after=("lattice", "isolated") + tuple(f"train-{env}" for env in ENVS))
    figs = st.run("figures", lambda: stage_figures(p, out, whos), {"whos": whos},
                  outputs=tuple(f"figures/{stem}*.*" for stem in FIGURE_STAGE_STEMS),
                  after=tuple(f"{kind}-{who}-{env}" for kind in ("sweeps", "zipf", "behaviour")
                              for who in whos for env in ENVS))
    for name in ("fig-lattice", "fig-isolated", "fig-correlations"):
        figs = {**figs, **s[name]["figures"]}
    fig_links, fig_ids = {}, {}
    for stem, paths in sorted(figs.items(), key=lambda kv: _figure_order(kv[0])):
        base = stem.replace("_authors", "")
        fig_id, caption, per_who = FIGURES.get(base, (stem, stem, False))
        if per_who:
            caption += " (authors' agents)" if stem.endswith("_authors") else " (ours)"
        fig_links[caption], fig_ids[caption] = paths, fig_id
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
    write_report(out, results, _claims(s, p), fig_links, figure_claims=fig_ids,
                 title=f"torch-ising reproduction (preset {p.name})",
                 protocol=_protocol(p, whos), notes=notes)
    st._log(f"run end {time.perf_counter() - t0:.1f} s")
    return results


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising reproduce`` from parsed arguments; returns 0."""
    from torch_ising.output_folder import command_line

    start = time.perf_counter()
    reproduce(args.preset, args.out, args.reference_data, args.backend, args.quiet,
              argv=command_line(args))
    if not args.quiet:
        print(f"wrote {Path(args.out) / 'report.md'} in {time.perf_counter() - start:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand to ``subparsers``."""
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
