"""Critical learning of embodied agents ([protocol: embodied agents][embodied-agents]), resumable
from checkpoints.

Per size N_h, all ``n_agents`` agents run as one batch. Each trial (learning step): ``sweeps``
embodied sweeps measure the means, raw correlations and the height of the body, then the
learning rule (``TrainingConfig.rule``; the paper's critical rule by default) moves h and J
(mu = 0.01, clipped to [-2, 2]; sensor fields and forbidden couplings stay 0 through the
topology's masks). Every ``reset_every`` trials (10 in
the paper) the network state and the environment restart from random initial conditions,
including at trial 0; between resets the chain carries on. Sizes differ in N, so they are a
loop; each size's generator is seeded from (seed, N), so a size's result does not depend on
which other sizes are trained.

Random draws of one size, from its generator, in this order: the references
(``sample_sorted``), then at each reset ``random_state`` and ``embodiment.reset``, then the
sweeps' own draws. Checkpoints (``checkpoint_dir/nhNN.npz``, atomic) hold everything needed
to continue bit-identically: parameters, chain state, env state, sensor input, trial count,
logs, references, target means and the generator's state.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.agents.embodied import (
    LOG_KEYS,
    EmbodiedAgents,
    body_if_unregistered,
    make_embodiment,
)
from torch_ising.sampler.registry import select_backend
from torch_ising.runs.checkpoints import CheckpointKind, check_same_settings
from torch_ising.runs.checkpoints import load_checkpoint as _read_checkpoint
from torch_ising.runs.checkpoints import save_checkpoint as _write_checkpoint
from torch_ising._utils.io import FileFormatError
from torch_ising.learning.learner import size_seed
from torch_ising.learning.rules import boltzmann_update
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import Behaviour, EnergyMoments, Moments, Recording
from torch_ising.sampler.core import Chains, run
from torch_ising.agents.training_config import TrainingConfig

__all__ = ["TrainingConfig", "TrainingState", "train_embodied", "train_size",
           "checkpoint_path", "load_checkpoint", "save_checkpoint", "check_checkpoint_config",
           "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "torch-ising embodied checkpoint v1"
_KIND = CheckpointKind("format", CHECKPOINT_FORMAT, "an embodied-training checkpoint")


@dataclass
class TrainingState:
    """One size in the middle of training: agents plus the chains that carry on.

    ``state`` (B, N) spins, ``env_state`` (B, D), ``field`` (B, N) the current sensor input,
    ``trial`` the number of completed trials, ``generator`` the size's generator.
    """

    agents: EmbodiedAgents
    state: torch.Tensor
    env_state: torch.Tensor
    field: torch.Tensor
    trial: int
    generator: torch.Generator
    wall_time_s: float = 0.0
    logs: dict[str, list[torch.Tensor]] = field(default_factory=dict)


def checkpoint_path(checkpoint_dir: str | os.PathLike, n_hidden: int) -> Path:
    """``checkpoint_dir/nhNN.npz``."""
    return Path(checkpoint_dir) / f"nh{int(n_hidden):02d}.npz"


def _fresh_state(config: TrainingConfig, n_hidden: int, reference: Any,
                 device: torch.device | str | None) -> TrainingState:
    n = config.topology_for(n_hidden).n_units  # the body's sensors, N_h hidden, its motors
    gen = torch.Generator(device=device or "cpu").manual_seed(size_seed(config.seed, n))
    agents = EmbodiedAgents.new(config.spec, n_hidden, config.n_agents, gen, reference=reference,
                                preset=config.preset, dtype=config.torch_dtype,
                                topology=config.topology_for(n_hidden))
    agents.settings = {"training": config.as_settings()}
    dev = gen.device
    b = config.n_agents
    # Placeholders: trial 0 is a reset, which draws the real initial conditions.
    empty = torch.zeros(b, n, dtype=config.torch_dtype, device=dev)
    return TrainingState(agents, empty.clone(), torch.zeros(b, 1, dtype=config.torch_dtype,
                                                            device=dev),
                         empty.clone(), 0, gen, logs={k: [] for k in LOG_KEYS})


def _run_trial(ts: TrainingState, config: TrainingConfig, progress: bool = False) -> None:
    agents, gen = ts.agents, ts.generator
    b, n = agents.n_agents, agents.n_units
    emb = agents.embodiment
    if ts.trial % config.reset_every == 0:
        start = Chains.start(agents.params, gen, emb)
        ts.state, ts.env_state, ts.field = start.spins, start.env_state, start.field
    recording = Recording.of([Moments(), EnergyMoments(), Behaviour()], b, n, ts.state.device)
    out = run(Chains(ts.state, gen, ts.env_state, ts.field), agents.params, config.beta,
              config.sweeps, embodiment=emb, recording=recording, backend=config.backend,
              progress=progress)
    ts.state, ts.env_state, ts.field = out.spins, out.env_state, out.field
    stats, behaviour = recording.statistics, recording.behaviour
    means, corr = stats.means, stats.correlations
    rule = config.rule_for(agents)
    ts.logs["fit_error"].append(rule.fit_error(means, corr).cpu())
    ts.logs["mean_height"].append(behaviour.mean_height.cpu())
    ts.logs["max_height"].append(behaviour.max_height.cpu())
    agents.params = boltzmann_update(agents.params, means, corr, rule, config.learning_rate,
                                     config.clip)
    ts.trial += 1


def _stacked_logs(ts: TrainingState) -> dict[str, torch.Tensor]:
    b = ts.agents.n_agents
    return {k: (torch.stack(v) if v else torch.zeros(0, b, dtype=torch.float64))
            for k, v in ts.logs.items()}


def save_checkpoint(path: str | os.PathLike, ts: TrainingState, config: TrainingConfig,
                    n_hidden: int) -> Path:
    """Write ``ts`` atomically to ``path`` (see the module docstring for the contents)."""
    arrays = {"h": ts.agents.params.h, "J": ts.agents.params.J, "state": ts.state,
              "env_state": ts.env_state, "field": ts.field,
              "references": ts.agents.references, "m_target": ts.agents.m_target,
              "trial": np.int64(ts.trial), "wall_time_s": np.float64(ts.wall_time_s)}
    arrays.update(_stacked_logs(ts))
    settings = {"config": config.as_settings(), "n_hidden": int(n_hidden),
                "generator_device": str(ts.generator.device)}
    return _write_checkpoint(path, arrays, kind=_KIND, settings=settings,
                             generator=ts.generator)


_REQUIRED = ("h", "J", "state", "env_state", "field", "references", "m_target", "trial",
             "generator_state") + LOG_KEYS


def load_checkpoint(path: str | os.PathLike, config: TrainingConfig, n_hidden: int,
                    device: torch.device | str | None = None) -> TrainingState:
    """Read a checkpoint of size ``n_hidden`` of run ``config`` (never modifies the file).

    Raises FileFormatError for an unreadable or foreign file and ValueError naming the
    differing settings when it comes from another configuration.
    """
    path = Path(path)
    ckpt = _read_checkpoint(path, kind=_KIND, required=_REQUIRED)
    _check_same_config(path, ckpt.settings, config)
    if ckpt.settings.get("n_hidden") != n_hidden:
        raise ValueError(f"{path}: checkpoint is for N_h = {ckpt.settings.get('n_hidden')}, "
                         f"expected {n_hidden}")
    dt = config.torch_dtype
    topo = config.topology_for(n_hidden)
    n, b = topo.n_units, config.n_agents
    trial = ckpt.integer("trial")
    if not 0 <= trial <= config.trials:
        raise ValueError(f"{path}: checkpoint has {trial} trials done, more than trials="
                         f"{config.trials}")
    shapes = {"h": (b, n), "J": (b, n, n), "state": (b, n), "field": (b, n),
              "references": (b, n, n - 1), "m_target": (b, n)}
    ckpt.check_shapes({**shapes, **{k: (trial, b) for k in LOG_KEYS}})
    ckpt.check_shapes({"env_state": (b, config.spec.state_dim)}, context=f"for {config.env}")
    data = ckpt.arrays
    device = torch.device(device or "cpu")
    t = {k: torch.as_tensor(data[k], dtype=dt, device=device)
         for k in ("h", "J", "state", "env_state", "field", "references", "m_target")}
    try:
        params = IsingParams(t["h"], t["J"], topo)
    except ValueError as exc:
        raise FileFormatError(f"{path}: {exc}") from exc
    _check_checkpoint_values(path, t, data, config, topo)
    gen = ckpt.generator(device)
    agents = EmbodiedAgents(config.env, params, t["references"], t["m_target"],
                            make_embodiment(config.spec, n_hidden=n_hidden, preset=config.preset,
                                            topology=topo), config.preset,
                            names=[f"nh{n_hidden:02d}-agent{k}" for k in range(b)],
                            settings={"training": config.as_settings()},
                            body=body_if_unregistered(config.spec))
    logs = {k: list(torch.as_tensor(data[k], dtype=torch.float64).unbind(0)) for k in LOG_KEYS}
    wall = float(data["wall_time_s"]) if "wall_time_s" in data else 0.0
    return TrainingState(agents, t["state"], t["env_state"], t["field"], trial, gen, wall, logs)


def _check_checkpoint_values(path: Path, t: dict[str, torch.Tensor],
                             data: dict[str, np.ndarray], config: TrainingConfig,
                             topo: Any) -> None:
    """Refuse values training can never produce (an edited or corrupted checkpoint).

    Everything is compared in the checkpoint's dtype, as training computes: clipping to
    ``clip`` and to the environment's limits happens in that dtype, so a float32 value at a
    bound equals the bound cast to float32.
    """
    def bad(msg: str) -> FileFormatError:
        return FileFormatError(f"{path}: {msg}; this is not a state training can reach (an "
                               f"edited or corrupted checkpoint): delete it to start that "
                               f"size over")

    for key, x in t.items():
        if not bool(torch.isfinite(x).all()):
            raise bad(f"{key} contains NaN or inf")
    for key in LOG_KEYS + ("wall_time_s",):
        if key in data and not np.isfinite(data[key]).all():
            raise bad(f"{key} contains NaN or inf")
    clip = torch.tensor(config.clip, dtype=t["h"].dtype)
    for key in ("h", "J"):
        if bool((t[key].abs() > clip).any()):
            raise bad(f"{key} exceeds the clip bound {config.clip}")
    for key in ("references", "m_target"):
        if bool((t[key].abs() > 1).any()):
            raise bad(f"{key} must lie in [-1, 1] (correlations and means of +-1 spins)")
    if not bool(((t["state"] == 1) | (t["state"] == -1)).all()):
        raise bad("state (the spins) must be exactly -1 or +1")
    sensors = list(topo.group("sensors"))
    others = [i for i in range(topo.n_units) if i not in set(sensors)]
    field = t["field"]
    if not bool(((field[:, sensors] == 1) | (field[:, sensors] == -1)).all()) \
            or not bool((field[:, others] == 0).all()):
        raise bad("field must be +-1 on the sensor units and 0 elsewhere (the sensor input)")
    spec = config.spec
    if getattr(spec.module, "state_bounds", None) is None:  # a body that declares none
        low, high = np.full(spec.state_dim, -np.inf), np.full(spec.state_dim, np.inf)
    else:
        low, high = spec.state_bounds(spec.params(config.preset))
    env = t["env_state"]
    low_t = torch.as_tensor(low, dtype=env.dtype, device=env.device)
    high_t = torch.as_tensor(high, dtype=env.dtype, device=env.device)
    outside = (env < low_t) | (env > high_t)
    if bool(outside.any()):
        row, col = (int(i) for i in outside.nonzero()[0])
        raise bad(f"env_state[{row}, {col}] = {float(env[row, col])} is outside the "
                  f"{config.env} ({config.preset}) limits [{low[col]}, {high[col]}]")
    if (data["fit_error"] < 0).any():
        raise bad("fit_error must be >= 0")


def check_checkpoint_config(path: str | os.PathLike, config: TrainingConfig) -> None:
    """Refuse (files untouched) a checkpoint that is not of this library or comes from
    another configuration than ``config``: FileFormatError, or ValueError naming every
    differing setting. The size is not checked: every size of a run shares its config."""
    _check_same_config(Path(path), _read_checkpoint(path, kind=_KIND).settings, config)


def _check_same_config(path: Path, settings: dict[str, Any], config: TrainingConfig) -> None:
    stored = settings.get("config")
    if not isinstance(stored, dict):
        raise FileFormatError(f"{path}: checkpoint settings lack the run configuration")
    # More trials may be asked for on resume (training simply goes on); nothing else may differ.
    check_same_settings(path, stored, config.as_settings(), free=("trials",),
                        problem="comes from another training configuration",
                        fix="use another output folder or the same settings")


def _existing_checkpoints(checkpoint_dir: Path) -> list[Path]:
    if not checkpoint_dir.is_dir():
        return []
    return sorted(p for p in checkpoint_dir.glob("nh*.npz") if p.is_file())


def train_size(ts: TrainingState, config: TrainingConfig, n_hidden: int, *,
               checkpoint_dir: str | os.PathLike | None = None, checkpoint_every: int = 10,
               max_trials: int | None = None, progress: bool = False,
               callback: Callable[[int, TrainingState], None] | None = None) -> TrainingState:
    """Continue one size until ``config.trials`` (or ``max_trials`` more trials) are done.

    Writes a checkpoint every ``checkpoint_every`` trials and when stopping. ``callback(n_hidden,
    ts)`` runs after every trial (after any checkpoint of that trial).
    """
    target = config.trials if max_trials is None else min(config.trials, ts.trial + max_trials)
    path = checkpoint_path(checkpoint_dir, n_hidden) if checkpoint_dir is not None else None
    with tqdm(total=config.trials, initial=ts.trial, disable=not progress, unit="trial",
              desc=f"{config.env} N_h={n_hidden}") as bar:
        while ts.trial < target:
            start = time.perf_counter()
            _run_trial(ts, config)
            ts.wall_time_s += time.perf_counter() - start
            if path is not None and (ts.trial % checkpoint_every == 0 or ts.trial == target):
                save_checkpoint(path, ts, config, n_hidden)
            bar.set_postfix(fit=f"{float(ts.logs['fit_error'][-1].mean()):.4f}",
                            height=f"{float(ts.logs['mean_height'][-1].mean()):.3f}",
                            refresh=False)
            bar.update(1)
            if callback is not None:
                callback(n_hidden, ts)
    if path is not None and not path.exists():
        save_checkpoint(path, ts, config, n_hidden)
    ts.agents.logs = _stacked_logs(ts)
    ts.agents.settings = {"training": config.as_settings(), "trials_done": ts.trial,
                          "wall_time_s": round(ts.wall_time_s, 3)}
    return ts


def train_embodied(config: TrainingConfig, *, checkpoint_dir: str | os.PathLike | None = None,
                   resume: bool = False, checkpoint_every: int = 10,
                   reference: Any = None, device: torch.device | str | None = None,
                   max_trials: int | None = None, progress: bool = False,
                   on_size_done: Callable[[int, EmbodiedAgents], None] | None = None,
                   callback: Callable[[int, TrainingState], None] | None = None
                   ) -> dict[int, EmbodiedAgents]:
    """Train every size of ``config``; returns N_h -> trained [`EmbodiedAgents`][].

    Args:
        config: the run (see [`TrainingConfig`][]).
        checkpoint_dir: folder for ``nhNN.npz`` checkpoints (None: no checkpoints).
        resume: continue from the checkpoints there. Without it, existing checkpoints are an
            error (nothing is overwritten). Every checkpoint in the folder must belong to
            ``config`` (else ValueError, files untouched).
        checkpoint_every: trials between checkpoints (>= 1).
        reference: [`ReferenceCorrelations`][torch_ising.lattice.reference.ReferenceCorrelations] to
            draw the references from (None: the shipped default); unused for resumed sizes.
        device: where the agents run (default CPU).
        max_trials: stop each size after this many new trials in this call (for time-limited
            jobs; resume later). None: run to ``config.trials``.
        progress: tqdm bar per size over trials.
        on_size_done: ``(n_hidden, agents)`` when a size reaches ``config.trials``.
        callback: ``(n_hidden, training_state)`` after every trial.
    Logs of the returned agents are (T, B) float64 per trial: ``fit_error`` (mean over units
    of |sorted measured c - references|), ``mean_height``, ``max_height``.
    """
    if not isinstance(config, TrainingConfig):
        raise TypeError(f"config must be a TrainingConfig, got {type(config).__name__}")
    if isinstance(checkpoint_every, bool) or not isinstance(checkpoint_every, int) \
            or checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be an int >= 1, got {checkpoint_every!r}")
    if max_trials is not None and (not isinstance(max_trials, int) or max_trials < 0):
        raise ValueError(f"max_trials must be None or an int >= 0, got {max_trials!r}")
    select_backend(config.backend, "embodied", device or "cpu")  # a clear error, before work
    states: dict[int, TrainingState] = {}
    if checkpoint_dir is not None:
        cdir = Path(checkpoint_dir)
        existing = _existing_checkpoints(cdir)
        if existing and not resume:
            raise ValueError(f"{cdir} already holds checkpoints ({existing[0].name}, ...); pass "
                             f"resume=True (--resume) to continue that run, or use another "
                             f"output folder")
        # Validate every checkpoint before running (or writing) anything.
        known = {checkpoint_path(cdir, nh).name: nh for nh in config.sizes}
        for p in existing:
            if p.name not in known:
                check_checkpoint_config(p, config)
                continue
            states[known[p.name]] = load_checkpoint(p, config, known[p.name], device)
    elif resume:
        raise ValueError("resume=True needs a checkpoint_dir")
    out: dict[int, EmbodiedAgents] = {}
    for nh in config.sizes:
        ts = states.get(nh) or _fresh_state(config, nh, reference, device)
        ts = train_size(ts, config, nh, checkpoint_dir=checkpoint_dir,
                        checkpoint_every=checkpoint_every, max_trials=max_trials,
                        progress=progress, callback=callback)
        out[nh] = ts.agents
        if ts.trial >= config.trials and on_size_done is not None:
            on_size_done(nh, ts.agents)
    return out
