"""``torch-ising train``: critical learning of embodied agents (SPEC 4, paper Figs. 3-6).

For each N_h in ``--hidden``, ``--agents`` agents (one batch) learn for ``--trials`` trials of
``--sweeps`` embodied sweeps each (paper: 10 agents, 1000 trials, 5000 sweeps, mu = 0.01,
clip 2, reset every 10 trials). When a size finishes, each agent is written to
``OUT/nhNN-agentK.npz`` (h, J upper-triangular, references, m_target, per-trial logs
fit_error, mean_height, max_height, settings). Checkpoints go to ``OUT/checkpoints/`` every
``--checkpoint-every`` trials; ``--resume`` continues an interrupted run bit-identically
(same seed, same device and backend). Without ``--resume`` an existing checkpoint is an error.

The folder is guarded (torch_ising.output_folder): one run at a time, and its manifest
``OUT/.torch-ising-manifest.json`` records the settings behind each agent file; a run that
would write over agents made with other settings (a resumed run may ask for more trials)
stops before computing. ``--overwrite`` starts afresh instead.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from torch_ising.envs.registry import get_env, registered_envs, registered_specs

PAPER_SIZES = (1, 2, 4, 8, 16, 32, 64)


def memory_estimate(config) -> int:
    """Bytes of the main arrays of the largest size: per agent J (N, N) and its update's
    temporaries in the run's dtype, the float64 correlation sums and their copy for the
    checkpoint (N = N_h + the body's sensor and motor units)."""
    item = 8 if config.dtype == "float64" else 4
    n = max(config.sizes) + get_env(config.env).n_io_units
    return config.n_agents * n * n * (4 * item + 3 * 8)


def _env_argument(text: str) -> str:
    """``--env``: the canonical name of a registered body (so "mountain_car" is accepted);
    an unknown name is left as it is for argparse's ``invalid choice`` error."""
    try:
        return get_env(text).name
    except ValueError:
        return text


def _agent_settings_in_file(path: Path) -> dict | None:
    """The training configuration an agent file records (files from before the manifest)."""
    from torch_ising.io import FileFormatError, load_npz, settings_of

    try:
        found = settings_of(load_npz(path)).get("training")
    except FileFormatError:
        return None
    return found if isinstance(found, dict) else None


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising train`` from parsed arguments; returns 0."""
    from torch_ising.agents import agent_file_name
    from torch_ising.embodied_training import (TrainingConfig, _check_same_config,
                                               train_embodied)
    from torch_ising.io import FileFormatError, load_npz, settings_of
    from torch_ising.output_folder import OutputFolder, check_memory, command_line
    from torch_ising.reference import ReferenceCorrelations
    from torch_ising.validation import check_device

    config = TrainingConfig(env=args.env, sizes=tuple(args.hidden), n_agents=args.agents,
                            trials=args.trials, sweeps=args.sweeps, seed=args.seed,
                            reset_every=args.reset_every, preset=args.preset,
                            dtype=args.dtype, backend=args.backend)
    if args.overwrite and args.resume:
        raise ValueError("--overwrite starts the run afresh and --resume continues it; "
                         "pass one of them")
    if args.checkpoint_every < 1:
        raise ValueError(f"--checkpoint-every must be >= 1, got {args.checkpoint_every}")
    device = check_device(args.device)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    reference = (ReferenceCorrelations.from_file(args.reference) if args.reference
                 else ReferenceCorrelations.default())
    check_memory(memory_estimate(config),
                 f"{config.n_agents} agents (--agents) of N_h = {max(config.sizes)} (--hidden)",
                 device, fix="use fewer --agents or smaller --hidden (the paper's largest N_h "
                             "is 64)")
    # What made an agent file, for the output folder's manifest: the run's configuration,
    # the device (its generator draws other numbers) and the reference file's content.
    settings = {**config.as_settings(), "device": device.type}
    inputs = {"--reference": args.reference} if args.reference else {}
    # A resumed run may go on for more trials (its first trials are the same); never fewer.
    tolerate = ({"trials": lambda old, new: isinstance(old, int) and isinstance(new, int)
                 and new >= old} if args.resume else None)
    with OutputFolder(out, command="train", overwrite=args.overwrite,
                      argv=command_line(args)) as folder:
        existing = sorted(out.glob("nh*-agent*.npz"))
        if existing and not args.resume and not args.overwrite:
            raise ValueError(f"--out {out} already holds agent files ({existing[0].name}, ...); "
                             f"pass --resume to continue that run, --overwrite to start it "
                             f"afresh, or choose another folder")
        if args.resume:
            # A checkpoint from another configuration is the more telling error: say it first
            # (train_embodied checks them again, as it does for any caller).
            for p in sorted((out / "checkpoints").glob("nh*.npz")):
                try:
                    found = settings_of(load_npz(p))
                except FileFormatError as exc:
                    raise FileFormatError(str(exc) if str(p) in str(exc) else f"{p}: {exc}"
                                          ) from exc
                _check_same_config(p, found, config)
        # Before any computation: no agent file made by other settings is written over (with
        # --resume the checkpoints may be gone, and the files then say what made them).
        for nh in config.sizes:
            for k in range(config.n_agents):
                folder.check(agent_file_name(nh, k), settings, inputs,
                             legacy=_agent_settings_in_file, tolerate=tolerate)
        if args.overwrite:
            # Starting afresh: the old run's checkpoints would otherwise be refused (or
            # resumed) by train_embodied.
            for p in sorted((out / "checkpoints").glob("nh*.npz")):
                p.unlink()

        def write(n_hidden, agents):
            names = [f"{name}.npz" for name in agents.names]
            folder.claim(names, settings, inputs)
            paths = agents.save(out)
            folder.written(names)
            if not args.quiet:
                fit = agents.logs["fit_error"][-1].mean().item() \
                    if agents.logs["fit_error"].numel() else float("nan")
                print(f"N_h={n_hidden}: wrote {len(paths)} agents to {out} "
                      f"(final fit error {fit:.4f}, mean |J| "
                      f"{agents.mean_abs_coupling().mean().item():.4f})")

        start = time.perf_counter()
        train_embodied(config, checkpoint_dir=out / "checkpoints", resume=args.resume,
                       checkpoint_every=args.checkpoint_every, reference=reference,
                       device=device, progress=not args.quiet, on_size_done=write)
    if not args.quiet:
        print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``train`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "train", help="critical learning of embodied agents (Mountain Car, Acrobot)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, type=_env_argument, choices=sorted(registered_envs()),
                   help="environment (a registered body; _ and - spellings alike)")
    p.add_argument("--hidden", type=int, nargs="+", default=list(PAPER_SIZES),
                   help="hidden-layer sizes N_h (default 1 2 4 8 16 32 64)")
    p.add_argument("--agents", type=int, default=10, help="agents per size (default 10)")
    p.add_argument("--trials", type=int, default=1000, help="learning steps (default 1000)")
    p.add_argument("--sweeps", type=int, default=5000, help="sweeps per trial (default 5000)")
    p.add_argument("--reset-every", type=int, default=10,
                   help="trials between resets of network and environment (default 10)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    presets = tuple(dict.fromkeys(p for spec in registered_specs() for p in spec.presets))
    p.add_argument("--preset", choices=presets, default="paper",
                   help="environment constants (default: the paper's)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--backend", default="auto",
                   help="embodied sweep backend: auto, torch, numba, ... (default auto)")
    p.add_argument("--device", default=None, help="torch device (default cpu)")
    p.add_argument("--reference", default=None,
                   help="reference correlations file (.npz/.npy; default: the shipped P(c))")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints/")
    p.add_argument("--overwrite", action="store_true",
                   help="start afresh: replace agent files made with other settings and "
                        "delete OUT/checkpoints/ (without it such files are an error)")
    p.add_argument("--checkpoint-every", type=int, default=10,
                   help="trials between checkpoints (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bars or summary")
    p.set_defaults(func=run)
