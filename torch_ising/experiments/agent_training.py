"""Embodied training into a guarded folder of agent files
([protocol: embodied agents][embodied-agents], paper Figs. 3-6).

[`train_agents`][] is the whole run behind ``torch-ising train`` (an argument parser over
it) and the ``train-<env>`` stages of ``torch-ising reproduce``: the checks made before any
computation, [`torch_ising.agents.training.train_embodied`][] with its checkpoints in
``OUT/checkpoints/``, and one ``OUT/nhNN-agentK.npz`` per agent as each size finishes.
With ``per_shard`` smaller than the agents of a size, or an executor (Dask workers), each
size's agents train as shards ([`training_shards`][], [`train_shard`][]: train_embodied
on one size and group, wrapped, not changed) merged into the same files.

The folder guard lives here, not in the command: [`torch_ising.runs.output_folder.OutputFolder`][]
on ``out`` (one run at a time; the manifest ``OUT/.torch-ising-manifest.json``
records the settings behind each agent file; a run that would write over agents made with
other settings stops before computing, though a resumed run may ask for more trials;
``overwrite`` starts afresh instead, deleting the old checkpoints). Error messages name the
command-line flags (``--resume``, ``--overwrite``, ...): the arguments here carry the same
names without the dashes.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
import torch

from torch_ising.agents import training as embodied_training
from torch_ising.agents.training import TrainingConfig, check_checkpoint_config
from torch_ising._utils.io import FileFormatError, load_npz, settings_of
from torch_ising.runs.output_folder import OutputFolder
from torch_ising.runs.memory import check_memory
from torch_ising._utils.bounds import check
from torch_ising.experiments._checks import check_backend
from torch_ising.runs.shards import shard_function
from torch_ising._utils.validation import check_device
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.runs.shards import InProcess, make_executor
from torch_ising.agents.embodied import agent_file_name
from torch_ising.runs.shards import ShardCache, run_shards
from torch_ising.agents.embodied import body_if_unregistered
from torch_ising.agents.training import checkpoint_path
from torch_ising.runs.shards import Shard, shard_seed
from torch_ising.agents.embodied import LOG_KEYS, EmbodiedAgents, make_embodiment
from torch_ising.model.params import IsingParams

__all__ = ["train_agents", "memory_estimate", "training_shards", "train_shard", "SHARDING"]

#: Recorded in the settings of runs with several shards per size: how their seeds are made.
SHARDING = "shard seeds v1 (SeedSequence of run seed and shard key)"


def memory_estimate(config: TrainingConfig) -> int:
    """Bytes of the main arrays of the largest size: per agent J (N, N) and its update's
    temporaries in the run's dtype, the float64 correlation sums and their copy for the
    checkpoint (N = N_h + the body's sensor and motor units)."""
    item = 8 if config.dtype == "float64" else 4
    n = max(config.topology_for(nh).n_units for nh in config.sizes)  # any body, any controller
    return config.n_agents * n * n * (4 * item + 3 * 8)


def _agent_settings_in_file(path: Path) -> dict | None:
    """The training configuration an agent file records (files from before the manifest)."""
    try:
        found = settings_of(load_npz(path)).get("training")
    except FileFormatError:
        return None
    return found if isinstance(found, dict) else None


def train_agents(config: TrainingConfig, out: str | Path, *, reference: str | Path | None = None,
                 resume: bool = False, overwrite: bool = False, checkpoint_every: int = 10,
                 device: torch.device | str | None = None, progress: bool = True,
                 argv: str | None = None, report: Callable[[str], None] | None = None,
                 per_shard: int | None = None, executor: Any = None,
                 workers: int | None = None, scheduler: str | None = None) -> None:
    """Train every size of ``config`` into the folder ``out`` (see the module docstring).

    ``reference``: the P(c) file (.npz/.npy; None: the shipped one); ``resume``: continue
    from ``OUT/checkpoints/`` (without it, agent files already in ``out`` are an error);
    ``argv``: the command line the folder's lock names; ``report``: called with one line
    per size once its agent files are written (``print`` for the command line).

    Shards: each size's agents train in groups of ``per_shard`` (default: all of a size in
    one shard, which draws the numbers of earlier versions: ``size_seed(seed, N)``; smaller
    shards get their own seeds from ``seed`` and their keys,
    [`torch_ising.runs.shards.shard_seed`][]). The agent files depend on ``per_shard``, never on
    what runs the shards:
    this process (default), ``executor``, a Dask ``LocalCluster`` of ``workers`` processes
    or the cluster at ``scheduler`` (registered bodies and the default controller; CPU).
    In this process the shards checkpoint into ``OUT/checkpoints/`` (``nhNN.npz`` for a
    whole size, ``nhNN-aA-B/nhNN.npz`` for agents A..B); on workers they do not, and
    finished shards wait in ``OUT/shards/train-<env>/`` until their size's files are
    written, so ``resume`` continues a run whose client died from them.
    """

    if overwrite and resume:
        raise ValueError("--overwrite starts the run afresh and --resume continues it; "
                         "pass one of them")
    checkpoint_every = check("checkpoint-every", checkpoint_every)
    device = check_device(device)
    check_backend(config.backend, "embodied", device)
    if per_shard is not None:
        per_shard = check("per-shard", per_shard)
    per = config.n_agents if per_shard is None else min(int(per_shard), config.n_agents)
    if executor is not None and (workers is not None or scheduler is not None):
        raise ValueError("give executor, or workers / scheduler, not both")
    remote = (workers is not None or scheduler is not None
              or (executor is not None and not isinstance(executor, InProcess)))
    if remote:
        _check_remote(config, device)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    ref = (ReferenceCorrelations.from_file(reference, "--reference") if reference
           else ReferenceCorrelations.default())
    check_memory(memory_estimate(config),
                 f"{config.n_agents} agents (--agents) of N_h = {max(config.sizes)} (--hidden)",
                 device, fix="use fewer --agents or smaller --hidden (the paper's largest N_h "
                             "is 64)")
    # What made an agent file, for the output folder's manifest: the run's configuration,
    # the device (its generator draws other numbers) and the reference file's content.
    sharding = {"per_shard": per, "sharding": SHARDING} if per < config.n_agents else {}
    settings = {**config.as_settings(), "device": device.type, **sharding}
    inputs = {"--reference": reference} if reference else {}
    # A resumed run may go on for more trials (its first trials are the same); never fewer.
    tolerate = ({"trials": lambda old, new: isinstance(old, int) and isinstance(new, int)
                 and new >= old} if resume else None)
    stage = f"train-{config.env}"
    own = remote and executor is None
    if own:                 # before the folder is touched: a bad --scheduler writes nothing
        executor = make_executor(workers, scheduler)
    try:
        _train_in_folder(config, out, settings, inputs, tolerate, ref, resume, overwrite,
                         checkpoint_every, device, progress, argv, report, per, sharding,
                         stage, executor if remote else None)
    finally:
        if own:
            executor.close()


def _train_in_folder(config, out, settings, inputs, tolerate, ref, resume, overwrite,
                     checkpoint_every, device, progress, argv, report, per, sharding, stage,
                     executor) -> None:

    with OutputFolder(out, command="train", overwrite=overwrite, argv=argv) as folder:
        existing = sorted(out.glob("nh*-agent*.npz"))
        if existing and not resume and not overwrite:
            raise ValueError(f"--out {out} already holds agent files ({existing[0].name}, ...); "
                             f"pass --resume to continue that run, --overwrite to start it "
                             f"afresh, or choose another folder")
        shards = training_shards(config, per, ref, stage)
        cdir = out / "checkpoints"
        cached = out / "shards" / stage
        # one shard per size in this process is the unsharded run, unless an interrupted
        # run left shards to continue from
        sharded = executor is not None or per < config.n_agents \
            or (resume and cached.is_dir() and any(cached.glob("*.npz")))
        if resume:
            # A checkpoint from another configuration is the more telling error: say it first
            # (train_embodied checks them again, as it does for any caller).
            for p in sorted(cdir.glob("nh*.npz")):
                check_checkpoint_config(p, config)
            for shard, cfg in shards:
                p = _shard_checkpoint(cdir, shard, config)
                if p is not None and p.is_file():
                    check_checkpoint_config(p, cfg)
        elif not overwrite:
            if cached.is_dir() and any(cached.glob("*.npz")):
                raise ValueError(f"--out {out} holds finished shards of an interrupted run "
                                 f"({cached}); pass --resume to continue it, --overwrite to "
                                 f"start afresh, or choose another folder")
            if sharded and cdir.is_dir() and any(cdir.glob("nh*")):
                raise ValueError(f"{cdir} already holds checkpoints; pass resume=True "
                                 f"(--resume) to continue that run, or use another output "
                                 f"folder")
        # Before any computation: no agent file made by other settings is written over (with
        # resume the checkpoints may be gone, and the files then say what made them).
        for nh in config.sizes:
            for k in range(config.n_agents):
                folder.check(agent_file_name(nh, k), settings, inputs,
                             legacy=_agent_settings_in_file, tolerate=tolerate)
        if overwrite:
            # Starting afresh: the old run's checkpoints would otherwise be refused (or
            # resumed) by train_embodied, and its cached shards are of other settings.
            for p in sorted(cdir.glob("nh*.npz")):
                p.unlink()
            for p in sorted(cdir.glob("nh*-a*")):
                if p.is_dir():
                    shutil.rmtree(p)
            shutil.rmtree(cached, ignore_errors=True)

        def write(n_hidden, agents):
            names = [f"{name}.npz" for name in agents.names]
            folder.claim(names, settings, inputs)
            paths = agents.save(out)
            folder.written(names)
            if report is not None:
                fit = agents.logs["fit_error"][-1].mean().item() \
                    if agents.logs["fit_error"].numel() else float("nan")
                report(f"N_h={n_hidden}: wrote {len(paths)} agents to {out} "
                       f"(final fit error {fit:.4f}, mean |J| "
                       f"{agents.mean_abs_coupling().mean().item():.4f})")

        if not sharded:
            # one shard per size in this process: the whole run through train_embodied, its
            # checkpoints OUT/checkpoints/nhNN.npz (called through the module, so a test may
            # stand in for it)
            embodied_training.train_embodied(config, checkpoint_dir=cdir,
                                             resume=resume, checkpoint_every=checkpoint_every,
                                             reference=ref, device=device, progress=progress,
                                             on_size_done=write)
            return
        cache = ShardCache(out / "shards")
        runner = executor or _TrainHere(config, cdir, checkpoint_every, device, progress)
        # In this process sizes run one after another (each written when done); on a
        # cluster all shards are submitted together.
        batches = [[nh] for nh in config.sizes] if executor is None else [list(config.sizes)]
        for batch in batches:
            mine = [s for s, _ in shards if s.inputs["n_hidden"] in batch]
            results = run_shards(mine, runner, cache, desc=stage,
                                 progress=progress and executor is not None)
            for nh in batch:
                parts = [r for s, r in zip(mine, results, strict=True)
                         if s.inputs["n_hidden"] == nh]
                write(nh, _merge_agents(config, nh, parts, sharding))
        cache.clear(stage)


def _check_remote(config: TrainingConfig, device: torch.device) -> None:
    """Workers rebuild the run from its settings: a registered body, the default controller
    and the default (critical) learning rule."""

    if device.type != "cpu":
        raise ValueError("--workers / --scheduler run the shards on the workers' CPUs; leave "
                         "--device at cpu")
    if body_if_unregistered(config.spec) is not None or config.topology is not None \
            or config.rule is not None:
        raise ValueError("--workers / --scheduler train registered bodies with the default "
                         "controller and learning rule (workers rebuild the run from its "
                         "settings); train this one in this process")


def _shard_range(shard) -> tuple[int, int]:
    a, b = shard.key.rsplit("-a", 1)[1].split("-")
    return int(a), int(b) + 1


def _shard_checkpoint(cdir: Path, shard, config: TrainingConfig) -> Path | None:
    """A shard's checkpoint in this process: ``CDIR/nhNN-aA-B/nhNN.npz`` (None for a whole
    size, which train_embodied keeps in ``CDIR/nhNN.npz``)."""

    if shard.inputs["count"] == config.n_agents:
        return None
    return checkpoint_path(cdir / shard.key, shard.inputs["n_hidden"])


def _shard_config(config: TrainingConfig, n_hidden: int, count: int, seed: int
                  ) -> TrainingConfig:
    return dataclasses.replace(config, env=config.spec, sizes=(int(n_hidden),),
                               n_agents=int(count), seed=int(seed))


def training_shards(config: TrainingConfig, per_shard: int, reference: Any,
                    stage: str) -> list[tuple[Any, TrainingConfig]]:
    """(shard, its configuration) per size and group of ``per_shard`` agents. A shard of all
    the agents of a size keeps the run's seed (its generator ``size_seed(seed, N)``, as
    before shards); smaller ones get their own ([`torch_ising.runs.shards.shard_seed`][])."""

    values = np.asarray(reference.values, dtype=np.float64)
    training = config.as_settings()
    out = []
    for nh in config.sizes:
        n = config.topology_for(nh).n_units
        for a in range(0, config.n_agents, per_shard):
            b = min(config.n_agents, a + per_shard)
            key = f"nh{nh:02d}-a{a}-{b - 1}"
            whole = (a, b) == (0, config.n_agents)
            seed = config.seed if whole else shard_seed(config.seed, stage, key)
            inputs = dict(training=training, n_hidden=int(nh), count=int(b - a),
                          reference=values)
            updates = (b - a) * config.trials * config.sweeps * (n + 1)
            out.append((Shard(stage, key, seed, "train-agents",
                              inputs, updates), _shard_config(config, nh, b - a, seed)))
    return out


@shard_function("train-agents")
def train_shard(*, seed: int, training: dict, n_hidden: int, count: int,
                reference: np.ndarray, config: TrainingConfig | None = None,
                checkpoint_dir: Path | None = None, checkpoint_every: int = 10,
                device: Any = None, progress: bool = False) -> dict[str, np.ndarray]:
    """Train ``count`` agents of size ``n_hidden`` of the run ``training`` (its settings)
    seeded ``seed`` (one shard): train_embodied on one size. Returns h (B, N), J (B, N, N),
    references, m_target, the logs (T, B), trials_done and wall_time_s. ``config`` (this
    process): the shard's TrainingConfig itself (any body, any controller), checkpointing
    into ``checkpoint_dir``."""

    if config is None:
        base = TrainingConfig(**{k: v for k, v in training.items() if k != "sizes"},
                              sizes=(int(n_hidden),))
        config = _shard_config(base, n_hidden, count, seed)
    resume = checkpoint_dir is not None and any(Path(checkpoint_dir).glob("nh*.npz"))
    agents = embodied_training.train_embodied(
        config, checkpoint_dir=checkpoint_dir, resume=resume,
        checkpoint_every=checkpoint_every, reference=ReferenceCorrelations(reference),
        device=device, progress=progress)[int(n_hidden)]
    out = {"h": agents.params.h, "J": agents.params.J, "references": agents.references,
           "m_target": agents.m_target,
           "trials_done": np.int64(agents.settings.get("trials_done", config.trials)),
           "wall_time_s": np.float64(agents.settings.get("wall_time_s", 0.0))}
    out.update({f"log_{k}": v for k, v in agents.logs.items()})
    return {k: (v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v))
            for k, v in out.items()}


class _TrainHere:
    """Runs training shards one after another in this process (any body and controller),
    each checkpointing into ``CDIR/<key>/``."""

    description = "in-process"
    dashboard = None
    workers = 1

    def __init__(self, config: TrainingConfig, cdir: Path, checkpoint_every: int,
                 device: torch.device, progress: bool) -> None:
        self.config, self.cdir, self.every = config, cdir, checkpoint_every
        self.device, self.progress = device, progress

    def run(self, shards, on_result) -> None:
        for shard in shards:
            inp = shard.inputs
            cfg = _shard_config(self.config, inp["n_hidden"], inp["count"], shard.seed)
            on_result(shard, train_shard(seed=shard.seed, **dict(inp), config=cfg,
                                         checkpoint_dir=self.cdir / shard.key,
                                         checkpoint_every=self.every, device=self.device,
                                         progress=self.progress))

    def close(self) -> None:
        pass


def _merge_agents(config: TrainingConfig, n_hidden: int, parts: list[dict[str, np.ndarray]],
                  sharding: dict) -> Any:
    """The agents of one size from its shards' arrays (in shard order: file order)."""

    dt = config.torch_dtype
    cat = lambda key: torch.as_tensor(np.concatenate([p[key] for p in parts]),  # noqa: E731
                                      dtype=dt)
    topo = config.topology_for(n_hidden)
    params = IsingParams(cat("h"), cat("J"), topo)
    logs = {k: torch.as_tensor(np.concatenate([p[f"log_{k}"] for p in parts], axis=1),
                               dtype=torch.float64) for k in LOG_KEYS}
    spec = config.spec
    agents = EmbodiedAgents(spec.name, params, cat("references"), cat("m_target"),
                            make_embodiment(spec, n_hidden=n_hidden, preset=config.preset,
                                            topology=topo),
                            config.preset, logs=logs,
                            names=[agent_file_name(n_hidden, k)[:-4]
                                   for k in range(params.batch_size)],
                            body=body_if_unregistered(spec))
    agents.settings = {"training": config.as_settings(),
                       "trials_done": int(min(int(p["trials_done"]) for p in parts)),
                       "wall_time_s": round(float(sum(float(p["wall_time_s"]) for p in parts)),
                                            3), **sharding}
    return agents
