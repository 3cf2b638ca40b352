"""The runs behind the beyond-the-paper study: embodied agents from N_h = 1 to 1024.

[`run_beyond`][] trains agents of every size and body ([`BeyondRun`][]) and sweeps their
sensor units (and, up to ``hidden_max``, their hidden units) over beta, writing one
compact file per body, size and beta grid under ``OUT/sweeps/``. Everything resumes: the
training from its checkpoints ([`torch_ising.experiments.agent_training.train_agents`][]),
a sweep from its file (written atomically once the sweep is done), so a killed run loses at
most the size it was on. ``torch_ising.reproduction.beyond_report`` reads only the sweep
files and the agents' fit errors, and writes the report, figures and compact arrays.

The protocol, and where it departs from the paper's ([protocol: embodied agents][embodied-agents]):

* sizes up to N_h = 64 are trained exactly as the paper's (1000 trials of 5000 sweeps,
  mu = 0.01), so they can be checked against the paper run;
* from N_h = 128 on, the learning rate is scaled as mu = 0.01 x 134 / N (N = N_h + 6 units;
  N_h = 128 keeps 0.01). With the paper's fixed mu, one update moves every coupling of a
  unit by about mu x (c* - c), and the unit's field, a sum over N partners, by N times that:
  past N ~ 150 one trial overshoots from the disordered phase into the ordered one and back,
  and the fit error oscillates at ~0.4-0.5 instead of falling (the ``lr-check`` stage
  records this, at N_h = 256 and 512). Scaling mu by 1/N keeps mu x N, the step of the
  fields, at the paper's largest converging value;
* those sizes train ``trials_new`` trials (default 60): the fit error reaches its final
  level within ~20 trials at every new size (the report shows the fit error against trials
  per size, the evidence for stopping there), and a resumed run may ask for more;
* the sensor sweep records ``sweeps`` sweeps per agent and beta (default 10^4 against the
  paper's 10^6; 4 sensor units have 16 joint states) on a log grid of ``log_betas`` points
  over [0.1, 10] plus ``refined_betas`` log-spaced points around the agent-mean peak of the
  sensors' C (within a factor ``refine_factor`` of it).
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from collections.abc import Callable, Sequence

import numpy as np
import torch

from torch_ising._utils.io import load_npz, save_npz_atomic, settings_of
from torch_ising._utils.validation import InputError
from torch_ising.agents.training import TrainingConfig
from torch_ising.analysis.agent_runs import load_agents
from torch_ising.analysis.beta_sweep import (BetaSweepResult, SweepConfig, log_betas,
                                             record_beta_sweep, unit_groups)
from torch_ising.analysis.entropy import plugin_entropy
from torch_ising.analysis.nsb import nsb_entropy
from torch_ising.analysis.curve_peaks import fine_betas, heat_capacity_curves
from torch_ising.analysis.beta_sweep import noise_scaled_smoothing
from torch_ising.analysis.splines import spline_fit
from torch_ising.experiments.spin_bath_agents import (spin_bath_heat_capacity,
                                                      train_spin_bath_agents)
from torch_ising.experiments.agent_training import train_agents

logger = logging.getLogger(__name__)

__all__ = ["BeyondRun", "learning_rate", "run_beyond", "sweep_file", "agents_folder",
           "PAPER_SIZES", "NEW_SIZES", "BODIES", "FORMAT"]

PAPER_SIZES = (1, 2, 4, 8, 16, 32, 64)
NEW_SIZES = (128, 256, 512, 1024)
BODIES = ("mountain-car", "acrobot", "cartpole")
FORMAT = "torch-ising beyond sweep v1"
IO_UNITS = 6
#: N of the largest size trained with the paper's mu (N_h = 128); mu x N stays at 0.01 x 134
SCALE_FROM_UNITS = 134


def learning_rate(n_hidden: int, base: float = 0.01) -> float:
    """mu = base x min(1, 134 / N), N = N_h + 6: the paper's up to N_h = 128, then mu x N
    fixed (see the module docstring)."""
    n = int(n_hidden) + IO_UNITS
    return float(base) * min(1.0, SCALE_FROM_UNITS / n)


@dataclass(frozen=True)
class BeyondRun:
    """The protocol of one beyond-the-paper run (see the module docstring).

    Attributes:
        bodies: body names. paper_sizes, new_sizes: the N_h trained with the paper's
            protocol and with the size-scaled learning rate.
        agents: agents per body and size. trials_paper, trials_new: trials of each group.
        sweeps_per_trial: sweeps per trial (paper 5000).
        sweeps: recorded sweeps per agent and beta of the sweeps; reset_every: sweeps
            between resets of agent and body.
        log_betas, refined_betas, refine_factor: the two beta grids.
        hidden_max: hidden units are histogrammed (for the plug-in, Miller-Madow and NSB
            entropies) up to this N_h.
        seed: the run's seed (training: the library's per-size seeds from it; sweeps:
            one generator per body, size and grid from it).
    """

    bodies: tuple[str, ...] = BODIES
    paper_sizes: tuple[int, ...] = PAPER_SIZES
    new_sizes: tuple[int, ...] = NEW_SIZES
    agents: int = 10
    trials_paper: int = 1000
    trials_new: int = 60
    sweeps_per_trial: int = 5000
    sweeps: int = 10_000
    reset_every: int = 5000
    log_betas: int = 41
    refined_betas: int = 15
    refine_factor: float = 1.6
    hidden_max: int = 128
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("agents", "trials_paper", "trials_new", "sweeps_per_trial", "sweeps",
                     "reset_every", "log_betas", "hidden_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if self.log_betas < 4:
            raise ValueError(f"log_betas must be >= 4 (a cubic spline), got {self.log_betas}")
        if isinstance(self.refined_betas, bool) or not isinstance(self.refined_betas, int) \
                or self.refined_betas < 0:
            raise ValueError(f"refined_betas must be an int >= 0, got {self.refined_betas!r}")
        if not self.refine_factor > 1:
            raise ValueError(f"refine_factor must be > 1, got {self.refine_factor!r}")
        if not self.bodies:
            raise ValueError("bodies must name at least one body")
        sizes = self.sizes
        if not sizes or any(int(s) < 1 for s in sizes) or len(set(sizes)) != len(sizes):
            raise ValueError(f"sizes must be distinct N_h >= 1, got {sizes}")

    @property
    def sizes(self) -> tuple[int, ...]:
        """Every N_h, ascending."""
        return tuple(sorted(set(self.paper_sizes) | set(self.new_sizes)))

    def training(self, body: str, n_hidden: int) -> TrainingConfig:
        """The training configuration of one body and size."""
        new = n_hidden not in self.paper_sizes
        return TrainingConfig(env=body, sizes=(int(n_hidden),), n_agents=self.agents,
                              trials=self.trials_new if new else self.trials_paper,
                              sweeps=self.sweeps_per_trial, seed=self.seed, reset_every=10,
                              learning_rate=learning_rate(n_hidden) if new else 0.01)

    def as_settings(self) -> dict:
        """JSON form (what a sweep file records)."""
        return asdict(self)


def agents_folder(out: Path, body: str, n_hidden: int) -> Path:
    """``OUT/agents/<body>/nhNNNN``: one training folder per body and size."""
    return Path(out) / "agents" / body / f"nh{int(n_hidden):04d}"


def sweep_file(out: Path, body: str, n_hidden: int, grid: str) -> Path:
    """``OUT/sweeps/<body>/nhNNNN-<grid>.npz`` (grid "log" or "refined")."""
    return Path(out) / "sweeps" / body / f"nh{int(n_hidden):04d}-{grid}.npz"


def _seed(seed: int, *parts: object) -> int:
    text = json.dumps([int(seed), *[str(p) for p in parts]])
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "little") >> 1


def _train(run: BeyondRun, out: Path, body: str, nh: int, progress: bool) -> float:
    folder = agents_folder(out, body, nh)
    files = list(folder.glob(f"nh{nh:02d}-agent*.npz"))
    if len(files) >= run.agents:
        return 0.0
    start = time.perf_counter()
    train_agents(run.training(body, nh), folder, resume=(folder / "checkpoints").is_dir(),
                 progress=progress)
    return time.perf_counter() - start


def _peak_beta(betas: np.ndarray, entropy_per_unit: np.ndarray) -> float:
    """beta at the maximum of the agent-mean C(beta), read on the fine grid of the splines."""
    fine, c = heat_capacity_curves(betas, entropy_per_unit)
    return float(fine[int(np.argmax(c.mean(0)))])


def _done(path: Path, run: BeyondRun) -> bool:
    """Whether ``path`` holds this run's result; a file of another protocol is an error
    (its agents or sweeps would silently mix with this run's)."""
    if not path.is_file():
        return False
    found = settings_of(load_npz(path)).get("run")
    if found != json.loads(json.dumps(run.as_settings())):
        raise InputError(f"{path} was written by a run of other settings ({found}); this run "
                         f"is {run.as_settings()}: use another folder")
    return True


def _sweep(run: BeyondRun, out: Path, body: str, nh: int, grid: str, progress: bool
           ) -> float:
    path = sweep_file(out, body, nh, grid)
    if _done(path, run):
        return 0.0
    if grid == "log":
        betas = log_betas(run.log_betas, 0.1, 10.0)
    else:
        coarse = load_npz(sweep_file(out, body, nh, "log"))
        peak = _peak_beta(coarse["betas"], coarse["entropy_sensors"] / 4.0)
        lo, hi = max(0.1, peak / run.refine_factor), min(10.0, peak * run.refine_factor)
        betas = np.exp(np.linspace(np.log(lo), np.log(hi), run.refined_betas))
    agents = load_agents(agents_folder(out, body, nh), body, nh)
    emb = agents.embodiment
    all_groups = unit_groups(agents.params.n_units, emb.sensor_units, emb.motor_units, 10 ** 9)
    groups = {"sensors": all_groups["sensors"]}
    if nh <= run.hidden_max:
        groups["hidden"] = all_groups["hidden"]
    config = SweepConfig(n_betas=len(betas), sweeps=run.sweeps, reset_every=run.reset_every,
                         seed=run.seed)
    gen = torch.Generator().manual_seed(_seed(run.seed, body, nh, grid))
    start = time.perf_counter()
    res: BetaSweepResult = record_beta_sweep(
        agents.params, emb, betas, config, gen, names=agents.names, groups=groups,
        keep_counts="hidden" in groups, progress=progress,
        desc=f"{body} N_h={nh} {grid} grid")
    wall = time.perf_counter() - start
    a, k = agents.params.batch_size, len(betas)
    arrays: dict[str, np.ndarray] = {"betas": betas, "mean_height": res.mean_height,
                                     "n_hidden": np.int64(nh)}
    for g in groups:
        arrays[f"entropy_{g}"] = res.entropy[g]
        arrays[f"miller_madow_{g}"] = res.miller_madow[g]
        arrays[f"n_states_{g}"] = res.n_states[g]
    if "hidden" in groups and res.counts is not None:
        counts = res.counts["hidden"]
        est = nsb_entropy(counts, 2.0 ** nh)
        arrays["nsb_hidden"] = est.entropy.reshape(a, k).cpu().numpy()
        arrays["nsb_std_hidden"] = est.std.reshape(a, k).cpu().numpy()
        arrays["coincidences_hidden"] = est.coincidences.reshape(a, k).cpu().numpy()
        # a check the file can carry: the plug-in entropy from the kept counts
        assert np.allclose(plugin_entropy(counts).reshape(a, k).cpu().numpy(),
                           res.entropy["hidden"])
    settings = {"format": FORMAT, "body": body, "n_hidden": nh, "grid": grid,
                "run": run.as_settings(), "wall_s": round(wall, 1),
                "groups": {g: len(u) for g, u in groups.items()}, "path": res.path}
    save_npz_atomic(path, arrays, settings=settings)
    return wall


def _log_times(out: Path, entry: dict) -> None:
    path = Path(out) / "stage-times.jsonl"
    with path.open("a") as f:
        f.write(json.dumps(entry) + "\n")


def _lr_check(run: BeyondRun, out: Path, progress: bool) -> None:
    """The paper's fixed mu = 0.01 at N_h = 256 and 512 (2 agents, 40 trials): the evidence
    that it does not converge there."""
    for nh in (256, 512):
        folder = Path(out) / "lr-check" / f"nh{nh:04d}"
        if len(list(folder.glob("nh*-agent*.npz"))) >= 2:
            continue
        cfg = TrainingConfig(env=run.bodies[0], sizes=(nh,), n_agents=2, trials=40,
                             sweeps=run.sweeps_per_trial, seed=run.seed, reset_every=10,
                             learning_rate=0.01)
        start = time.perf_counter()
        train_agents(cfg, folder, resume=(folder / "checkpoints").is_dir(), progress=progress)
        _log_times(out, {"stage": "lr-check", "body": run.bodies[0], "n_hidden": nh,
                         "seconds": round(time.perf_counter() - start, 1)})


def run_beyond(run: BeyondRun, out: str | Path, *, progress: bool = False,
               log: Callable[[str], None] | None = None) -> None:
    """Train and sweep every body and size of ``run`` into ``out`` (see the module
    docstring), smallest sizes first so that a run cut short has whole sizes; resumable."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "run.json").write_text(json.dumps(run.as_settings(), indent=1))
    say = log or logger.info
    _lr_check(run, out, progress)
    # the paper's sizes are cheap: all of them per body; then the new sizes one at a time
    groups: list[Sequence[int]] = [tuple(run.paper_sizes)] + [(n,) for n in run.new_sizes]
    for sizes in groups:
        for body in run.bodies:
            for nh in sizes:
                seconds = _train(run, out, body, nh, progress)
                if seconds:
                    _log_times(out, {"stage": "train", "body": body, "n_hidden": nh,
                                     "seconds": round(seconds, 1)})
                    say(f"trained {body} N_h={nh} in {seconds:.0f} s")
                for grid in ("log",) + (("refined",) if run.refined_betas else ()):
                    seconds = _sweep(run, out, body, nh, grid, progress)
                    if seconds:
                        _log_times(out, {"stage": f"sweep-{grid}", "body": body,
                                         "n_hidden": nh, "seconds": round(seconds, 1)})
                        say(f"swept {body} N_h={nh} ({grid} grid) in {seconds:.0f} s")


def sweep_check_file(out: Path, body: str, n_hidden: int) -> Path:
    """``OUT/sweep-check/<body>/nhNNNN.npz``: the log grid again with 10x the sweeps."""
    return Path(out) / "sweep-check" / body / f"nh{int(n_hidden):04d}.npz"


def run_sweep_check(run: BeyondRun, out: str | Path, body: str = "mountain-car",
                    sizes: Sequence[int] = (16, 128), factor: int = 10, *,
                    progress: bool = False, log: Callable[[str], None] | None = None) -> None:
    """The sensor sweep of ``sizes`` on the log grid with ``factor`` x the sweeps (and the
    reset interval): how the heat-capacity peaks read from the sweeps depend on the sampling
    effort (the report compares the two). Resumable as [`run_beyond`][]."""
    out = Path(out)
    say = log or logger.info
    for nh in sizes:
        path = sweep_check_file(out, body, nh)
        if _done(path, run):
            continue
        agents = load_agents(agents_folder(out, body, nh), body, nh)
        emb = agents.embodiment
        groups = {"sensors": unit_groups(agents.params.n_units, emb.sensor_units,
                                         emb.motor_units, 10 ** 9)["sensors"]}
        betas = log_betas(run.log_betas, 0.1, 10.0)
        config = SweepConfig(n_betas=len(betas), sweeps=run.sweeps * factor,
                             reset_every=run.reset_every * factor, seed=run.seed)
        gen = torch.Generator().manual_seed(_seed(run.seed, body, nh, "check", factor))
        start = time.perf_counter()
        res = record_beta_sweep(agents.params, emb, betas, config, gen, names=agents.names,
                                groups=groups, progress=progress,
                                desc=f"{body} N_h={nh} check x{factor}")
        wall = time.perf_counter() - start
        save_npz_atomic(path, {"betas": betas, "entropy_sensors": res.entropy["sensors"],
                               "n_hidden": np.int64(nh)},
                        settings={"format": FORMAT, "body": body, "n_hidden": nh,
                                  "grid": "check", "factor": factor,
                                  "run": run.as_settings(), "wall_s": round(wall, 1)})
        _log_times(out, {"stage": "sweep-check", "body": body, "n_hidden": nh,
                         "seconds": round(wall, 1)})
        say(f"swept {body} N_h={nh} with {factor}x the sweeps in {wall:.0f} s")


def spin_bath_folder(out: Path, n_hidden: int) -> Path:
    """``OUT/spin-bath/nhNNNN``: the spin-bath agents of one size."""
    return Path(out) / "spin-bath" / f"nh{int(n_hidden):04d}"


def spin_bath_file(out: Path, n_hidden: int, grid: str) -> Path:
    """``OUT/spin-bath-sweeps/nhNNNN-<grid>.npz``: C(beta) of agent + environment."""
    return Path(out) / "spin-bath-sweeps" / f"nh{int(n_hidden):04d}-{grid}.npz"


def _spin_bath_peak(betas: np.ndarray, c: np.ndarray) -> float:
    fine = fine_betas(betas)
    s = noise_scaled_smoothing(c)
    curves = np.stack([spline_fit(betas, row, float(si)).evaluate(fine)
                       for row, si in zip(c, s, strict=True)])
    return float(fine[int(np.argmax(curves.mean(0)))])


def run_spin_bath(run: BeyondRun, out: str | Path, sizes: Sequence[int], *,
                  trials_small: int = 200, progress: bool = False,
                  log: Callable[[str], None] | None = None) -> None:
    """The spin-bath agents of ``sizes``: trained through their joint network
    ([`torch_ising.experiments.spin_bath_agents`][]) with the run's learning rates
    (``trials_small`` trials up to N_h = 64, ``run.trials_new`` beyond), then the whole
    system's C(beta) = beta^2 Var(E_total) on the log grid and a refined grid around its
    agent-mean peak; resumable as [`run_beyond`][]."""
    out = Path(out)
    say = log or logger.info
    for nh in sizes:
        new = nh not in run.paper_sizes
        start = time.perf_counter()
        params = train_spin_bath_agents(
            nh, spin_bath_folder(out, nh), n_agents=run.agents,
            trials=run.trials_new if new else trials_small, sweeps=run.sweeps_per_trial,
            learning_rate=learning_rate(nh) if new else 0.01, seed=run.seed,
            progress=progress)
        seconds = time.perf_counter() - start
        if seconds > 5:
            _log_times(out, {"stage": "spin-bath-train", "body": "spin-bath", "n_hidden": nh,
                             "seconds": round(seconds, 1)})
            say(f"trained spin-bath N_h={nh} in {seconds:.0f} s")
        for grid in ("log", "refined"):
            path = spin_bath_file(out, nh, grid)
            if _done(path, run):
                continue
            if grid == "log":
                betas = log_betas(run.log_betas, 0.1, 10.0)
            else:
                coarse = load_npz(spin_bath_file(out, nh, "log"))
                peak = _spin_bath_peak(coarse["betas"], coarse["heat_capacity"])
                betas = np.exp(np.linspace(np.log(max(0.1, peak / run.refine_factor)),
                                           np.log(min(10.0, peak * run.refine_factor)),
                                           run.refined_betas))
            gen = torch.Generator().manual_seed(_seed(run.seed, "spin-bath", nh, grid))
            start = time.perf_counter()
            res = spin_bath_heat_capacity(params, betas, sweeps=run.sweeps,
                                          warmup=1000, generator=gen, progress=progress)
            wall = time.perf_counter() - start
            save_npz_atomic(path, dict(res, betas=betas, n_hidden=np.int64(nh)),
                            settings={"format": FORMAT, "body": "spin-bath", "n_hidden": nh,
                                      "grid": grid, "run": run.as_settings(),
                                      "wall_s": round(wall, 1), "warmup": 1000})
            _log_times(out, {"stage": f"spin-bath-sweep-{grid}", "body": "spin-bath",
                             "n_hidden": nh, "seconds": round(wall, 1)})
            say(f"swept spin-bath N_h={nh} ({grid} grid) in {wall:.0f} s")
