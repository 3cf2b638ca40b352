"""Embodied training into a guarded folder of agent files (SPEC 4, paper Figs. 3-6).

:func:`train_agents` is the whole run behind ``torch-ising train`` (an argument parser over
it) and the ``train-<env>`` stages of ``torch-ising reproduce``: the checks made before any
computation, :func:`torch_ising.embodied_training.train_embodied` with its checkpoints in
``OUT/checkpoints/``, and one ``OUT/nhNN-agentK.npz`` per agent as each size finishes.

The folder guard lives here, not in the command: :class:`torch_ising.output_folder.
OutputFolder` on ``out`` (one run at a time; the manifest ``OUT/.torch-ising-manifest.json``
records the settings behind each agent file; a run that would write over agents made with
other settings stops before computing, though a resumed run may ask for more trials;
``overwrite`` starts afresh instead, deleting the old checkpoints). Error messages name the
command-line flags (``--resume``, ``--overwrite``, ...): the arguments here carry the same
names without the dashes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import torch

from torch_ising import embodied_training
from torch_ising.embodied_training import TrainingConfig, check_checkpoint_config
from torch_ising.io import FileFormatError, load_npz, settings_of
from torch_ising.output_folder import OutputFolder, check_memory
from torch_ising.validation import check_device

__all__ = ["train_agents", "memory_estimate"]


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
                 argv: str | None = None, report: Callable[[str], None] | None = None) -> None:
    """Train every size of ``config`` into the folder ``out`` (see the module docstring).

    ``reference``: the P(c) file (.npz/.npy; None: the shipped one); ``resume``: continue
    from ``OUT/checkpoints/`` (without it, agent files already in ``out`` are an error);
    ``argv``: the command line the folder's lock names; ``report``: called with one line
    per size once its agent files are written (``print`` for the command line).
    """
    from torch_ising.agents import agent_file_name
    from torch_ising.reference import ReferenceCorrelations

    if overwrite and resume:
        raise ValueError("--overwrite starts the run afresh and --resume continues it; "
                         "pass one of them")
    if checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1, got {checkpoint_every}")
    device = check_device(device)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    ref = (ReferenceCorrelations.from_file(reference) if reference
           else ReferenceCorrelations.default())
    check_memory(memory_estimate(config),
                 f"{config.n_agents} agents (--agents) of N_h = {max(config.sizes)} (--hidden)",
                 device, fix="use fewer --agents or smaller --hidden (the paper's largest N_h "
                             "is 64)")
    # What made an agent file, for the output folder's manifest: the run's configuration,
    # the device (its generator draws other numbers) and the reference file's content.
    settings = {**config.as_settings(), "device": device.type}
    inputs = {"--reference": reference} if reference else {}
    # A resumed run may go on for more trials (its first trials are the same); never fewer.
    tolerate = ({"trials": lambda old, new: isinstance(old, int) and isinstance(new, int)
                 and new >= old} if resume else None)
    with OutputFolder(out, command="train", overwrite=overwrite, argv=argv) as folder:
        existing = sorted(out.glob("nh*-agent*.npz"))
        if existing and not resume and not overwrite:
            raise ValueError(f"--out {out} already holds agent files ({existing[0].name}, ...); "
                             f"pass --resume to continue that run, --overwrite to start it "
                             f"afresh, or choose another folder")
        if resume:
            # A checkpoint from another configuration is the more telling error: say it first
            # (train_embodied checks them again, as it does for any caller).
            for p in sorted((out / "checkpoints").glob("nh*.npz")):
                check_checkpoint_config(p, config)
        # Before any computation: no agent file made by other settings is written over (with
        # resume the checkpoints may be gone, and the files then say what made them).
        for nh in config.sizes:
            for k in range(config.n_agents):
                folder.check(agent_file_name(nh, k), settings, inputs,
                             legacy=_agent_settings_in_file, tolerate=tolerate)
        if overwrite:
            # Starting afresh: the old run's checkpoints would otherwise be refused (or
            # resumed) by train_embodied.
            for p in sorted((out / "checkpoints").glob("nh*.npz")):
                p.unlink()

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

        # called through the module, so a test may stand in for it
        embodied_training.train_embodied(config, checkpoint_dir=out / "checkpoints",
                                         resume=resume, checkpoint_every=checkpoint_every,
                                         reference=ref, device=device, progress=progress,
                                         on_size_done=write)
