"""``reproduce()``: every experiment of the paper, its figures and a report, as a list of stages.

[`stage_list`][] declares the stages of a preset ([`Stage`][]: name, the library call it
makes, the run-wide settings in its cache key, its outputs and the stages it reads) and
[`reproduce`][] walks them in order through the cache [`torch_ising.runs.stage_cache.Stages`][] (a
stage whose key and outputs still hold is not rerun), then writes ``report.md`` and
``results.json`` (text: [`torch_ising.reproduction.claims`][]). Every stage calls library
functions with typed arguments ([`torch_ising.reproduction.stages`][],
[`torch_ising.reproduction.figure_stages`][]); nothing goes through the command line.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable

from torch_ising._utils.validation import InputError
from torch_ising.reproduction.stages import (
    stage_behaviour,
    stage_isolated,
    stage_lattice,
    stage_sweeps,
    stage_task_difficulty,
    stage_train,
    stage_zipf,
)
from torch_ising.reproduction.figure_stages import (
    stage_fig_correlations,
    stage_fig_isolated,
    stage_fig_lattice,
    stage_figures,
)
from torch_ising.reproduction.presets import BEHAVIOUR_GOAL_RUNS, PRESETS, Preset
from torch_ising.reproduction.claims import FIGURE_STAGE_STEMS
from torch_ising.authors.networks import reference_data_dir, reference_data_digest
from torch_ising.runs.output_folder import OutputFolder
from torch_ising.sampler.registry import select_backend
from torch_ising.runs.shards import make_executor
from torch_ising.runs.errors import SettingsConflictError
from torch_ising.runs.stage_cache import finished_under_other_settings
import os
import platform
import numpy
import torch
from torch_ising.reproduction.arrays import (ARRAYS_DIR, SCHEMA_VERSION, provenance,
                                             read_report_inputs, write_report_inputs)
from torch_ising.reproduction.rebuild import compute_lines, write_run_report
from torch_ising.runs.stage_cache import Stages

logger = logging.getLogger(__name__)

__all__ = ["reproduce", "stage_list", "Stage", "Run", "StageFailed", "KEY_SETTINGS", "COMMAND",
           "compute_lines", "machine"]

COMMAND = "reproduce"


class StageFailed(InputError):
    """A stage could not run as asked (bad input, a missing or foreign file); finished stages
    are kept. A ValueError, so the command line reports it in one line (exit status 2)."""


@dataclass(frozen=True)
class Run:
    """What every stage of one reproduction shares."""

    preset: Preset
    out: Path
    reference_data: Path | None          # the authors' data folder, None when absent
    reference_digest: str | None         # its content hash (torch_ising.authors.networks)
    whos: tuple[str, ...]                # "ours", and "authors" when their agents run
    backend: str = "auto"                # embodied sweep backend
    quiet: bool = False
    argv: str | None = None              # the command line the output folders' locks name
    executor: Any = None                 # runs the shards (torch_ising.runs.shards); None: here


@dataclass(frozen=True)
class Stage:
    """One declared stage.

    ``run(r)`` makes its summary (a JSON-ready dict); ``keys``: the run-wide settings of
    [`KEY_SETTINGS`][] in its cache key, besides the preset; ``outputs``: what it writes
    (paths or globs under the reproduction's folder, hashed by the cache); ``after``: the
    stages whose results it reads (their digests join its key). ``figures``: where its
    summary lists the figures it drew ("summary": the summary is stem -> paths; "entry": its
    ``figures`` entry is; None: it draws none). ``in_results``: its summary goes into
    ``results.json["stages"]``.
    """

    name: str
    run: Callable[[Run], dict]
    keys: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()
    after: tuple[str, ...] = ()
    figures: str | None = None
    in_results: bool = True


#: The run-wide settings a stage may put in its cache key, by name.
KEY_SETTINGS: dict[str, Callable[[Run], Any]] = {
    "reference_data": lambda r: r.reference_digest,
    "backend": lambda r: r.backend,
    "whos": lambda r: list(r.whos),
    "goal_runs": lambda r: BEHAVIOUR_GOAL_RUNS,
    # the layout of the summaries and arrays: stages made by an older layout rerun
    "schema": lambda r: SCHEMA_VERSION,
}


def stage_list(p: Preset, whos: tuple[str, ...]) -> list[Stage]:
    """The stages of preset ``p`` in the order they run (``whos``: whose agents)."""
    authors = ("reference_data",)
    stages = [
        Stage("lattice", lambda r: stage_lattice(r.preset, r.out, r.quiet, r.argv),
              outputs=("lattice",)),
        Stage("isolated", lambda r: stage_isolated(r.preset, r.out, r.reference_data, r.quiet,
                                                   r.argv, r.executor),
              keys=authors + ("schema",), outputs=("isolated",), after=("lattice",)),
    ]
    for env in p.envs:
        stages.append(Stage(f"train-{env}", lambda r, env=env: stage_train(
            r.preset, r.out, env, r.quiet, r.backend, r.argv, r.executor),
            keys=("backend",), outputs=(f"agents/{env}",), after=("lattice",)))
    for who in whos:
        ours = who == "ours"
        sizes = p.train_sizes if ours else p.authors_sweep_sizes
        zipf_sizes = tuple(n for n in p.zipf_sizes if n in p.train_sizes) if ours \
            else p.authors_zipf_sizes
        n_behaviour = max(p.train_sizes) if ours else p.authors_behaviour_size
        keys = () if ours else authors
        for env in p.envs:
            reads = (f"train-{env}",) if ours else ()
            stages += [
                Stage(f"sweeps-{who}-{env}", lambda r, who=who, env=env, sizes=sizes:
                      stage_sweeps(r.preset, r.out, who, env, sizes, r.reference_data,
                                   r.quiet, r.backend, r.executor),
                      keys=keys + ("backend", "schema"),
                      outputs=(f"beta-sweeps/{who}/{env}",),
                      after=reads),
                Stage(f"zipf-{who}-{env}", lambda r, who=who, env=env, sizes=zipf_sizes:
                      stage_zipf(r.preset, r.out, who, env, sizes, r.reference_data, r.quiet,
                                 r.executor),
                      keys=keys, outputs=(f"zipf/{who}/{env}-nh*.npz",), after=reads),
                Stage(f"behaviour-{who}-{env}", lambda r, who=who, env=env, n=n_behaviour:
                      stage_behaviour(r.preset, r.out, who, env, n, r.reference_data),
                      keys=keys + ("goal_runs",), outputs=(f"behaviour/{who}/{env}.npz",),
                      after=reads),
            ]

    stages += [
        Stage("task-difficulty", lambda r: stage_task_difficulty(r.preset, r.quiet)),
        Stage("fig-lattice", lambda r: stage_fig_lattice(r.preset, r.out, r.reference_data),
              keys=authors + ("schema",), outputs=("figures/fig1_correlations.*",
                                                   "arrays/fig-lattice.npz"),
              after=("lattice",),
              figures="entry"),
        Stage("fig-isolated", lambda r: stage_fig_isolated(r.preset, r.out, r.reference_data),
              keys=authors + ("schema",), outputs=("figures/fig2a_heat_capacity.*",
                                                   "figures/fig2b_couplings.*",
                                                   "arrays/fig-isolated.npz"),
              after=("isolated",), figures="entry"),
        Stage("fig-correlations", lambda r: stage_fig_correlations(
            r.preset, r.out, r.reference_data, r.whos, r.backend),
            keys=authors + ("whos", "backend", "schema"),
            outputs=("figures/figS2_correlations.*", "arrays/fig-correlations.npz"),
            after=("lattice", "isolated") + tuple(f"train-{env}" for env in p.envs),
            figures="entry"),
        Stage("figures", lambda r: stage_figures(r.preset, r.out, r.whos),
              keys=("whos", "schema"),
              outputs=tuple(f"figures/{stem}.*" for stem in FIGURE_STAGE_STEMS)
              + ("arrays/figures.npz",),
              after=tuple(f"{kind}-{who}-{env}" for kind in ("sweeps", "zipf", "behaviour")
                          for who in whos for env in p.envs),
              figures="summary", in_results=False),
    ]
    return stages


def reproduce(preset: str | Preset, out: str | Path, reference_data: str | Path | None = None,
              backend: str = "auto", quiet: bool = False, argv: str | None = None, *,
              workers: int | None = None, scheduler: str | None = None,
              executor: Any = None, overwrite: bool = False) -> dict:
    """Run every stage of ``preset`` (a name in [`PRESETS`][], or a [`Preset`][]) into
    ``out``; returns the results dict (also written to ``out/results.json``).

    The folder is locked for the run (a second run on it stops at once, naming this one);
    ``argv`` is the command line the locks name (default: this process's). A stage that
    cannot run as asked raises [`StageFailed`][], naming the stage; finished stages stay
    cached for the next run.

    Sharded stages (isolated learning and heat capacity, training, beta sweeps, Zipf) run
    their shards on ``executor`` (a
    [`torch_ising.runs.shards`][] executor), or on a Dask ``LocalCluster`` of ``workers``
    processes, or on the Dask cluster at ``scheduler``; default in this process. The results
    do not depend on which. An unreachable scheduler is an error before anything is written.

    Every setting is checked before the first stage runs (preset, backend, folders). A folder
    holding finished stages made with another preset or another ``backend`` is refused
    ([`SettingsConflictError`][torch_ising.runs.errors.SettingsConflictError], naming the stages and
    what
    differs) unless ``overwrite``; a changed input or upstream result still reruns the stages
    it invalidates, as the stage cache decides.
    """

    if isinstance(preset, Preset):
        p = preset
    elif preset in PRESETS:
        p = PRESETS[preset]
    else:
        raise ValueError(f"--preset must be one of {sorted(PRESETS)}, got {preset!r}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")

    try:   # the stages' sweeps would refuse it only after the first stages ran
        select_backend(backend, "embodied", "cpu")
    except (ValueError, TypeError) as exc:
        raise InputError(f"--backend: {exc}") from None
    if reference_data is not None:
        ref_dir: Path | None = Path(reference_data)
        if not ref_dir.is_dir():
            raise FileNotFoundError(f"--reference-data {ref_dir}: no such folder")
    else:
        ref_dir = reference_data_dir()
    whos = ("ours",)
    if ref_dir is not None and p.authors_agents:
        missing = [env for env in p.envs if not any((ref_dir / env).glob("nh*-agent*.npz"))]
        if missing:
            # a folder without their agents (empty, or another one): their stages would
            # fail an hour in; run without them and say so now
            warnings.warn(f"reference data {ref_dir}: no authors' agents for {missing} "
                          f"(nhNN-agentK.npz under {ref_dir}/<env>/); the stages on the "
                          f"authors' agents are skipped", UserWarning, stacklevel=2)
        else:
            whos += ("authors",)

    own = executor is None
    if own:   # before the folder is touched: a bad --scheduler writes nothing
        executor = make_executor(workers, scheduler)
    elif workers is not None or scheduler is not None:
        raise ValueError("give executor, or workers / scheduler, not both")
    try:
        if not quiet and executor.description != "in-process":
            logger.info("shards run on a %s%s", executor.description,
                        f"; dashboard {executor.dashboard}" if executor.dashboard else "")
        with OutputFolder(out, command=COMMAND, argv=argv,
                          hint="rerun the same command to continue it, or use another --out"):
            # What the cached results made from the authors' data depend on: their content.
            run = Run(preset=p, out=out, reference_data=ref_dir,
                      reference_digest=reference_data_digest(ref_dir), whos=whos,
                      backend=backend, quiet=quiet, argv=argv, executor=executor)
            _check_earlier_results(run, overwrite)
            return _walk(run)
    finally:
        if own:
            executor.close()


#: The run-wide settings the user chooses (besides the preset): results made with other
#: values are replaced only with ``overwrite``. The others in KEY_SETTINGS are inputs.
USER_SETTINGS = ("backend",)


def _check_earlier_results(r: Run, overwrite: bool) -> None:
    """Refuse, before any stage runs, to replace finished stages made with another preset or
    other settings (unless ``overwrite``, which lets the stage cache replace them)."""

    other = finished_under_other_settings(r.out, r.preset,
                                          {k: KEY_SETTINGS[k](r) for k in USER_SETTINGS})
    if not other or overwrite:
        return
    what = sorted({d for diffs in other.values() for d in diffs})
    names = sorted(other)
    shown = ", ".join(names[:4]) + (f" and {len(names) - 4} more" if len(names) > 4 else "")
    raise SettingsConflictError(
        f"--out {r.out} holds finished results made with other settings ({', '.join(what)}; "
        f"stages {shown}); rerun with the settings that made them to continue, use another "
        f"--out, or pass --overwrite to replace them", [(d, None, None) for d in what])


def machine() -> dict[str, Any]:
    """What this run ran on: CPU model, cores, memory, GPU (if torch sees one), versions."""

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next((line.split(":", 1)[1].strip() for line in fh
                        if line.startswith("model name")), cpu)
    except OSError:
        pass
    try:
        memory = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2 ** 30, 1)
    except (ValueError, OSError, AttributeError):
        memory = None
    try:
        import numba
        numba_version = numba.__version__
    except ImportError:
        numba_version = None
    return {"cpu": cpu, "cores": os.cpu_count(), "memory_gib": memory,
            "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
            "platform": platform.platform(), "python": platform.python_version(),
            "torch": torch.__version__, "numpy": numpy.__version__, "numba": numba_version}


def _walk(r: Run) -> dict:

    p, out = r.preset, r.out
    st = Stages(out, p, r.quiet)
    t0 = time.perf_counter()
    s: dict[str, Any] = {}
    figs: dict[str, list[str]] = {}
    for stage in stage_list(p, r.whos):
        settings = {k: KEY_SETTINGS[k](r) for k in stage.keys}
        try:
            summary = st.run(stage.name, lambda stage=stage: stage.run(r), settings,
                             outputs=stage.outputs, after=stage.after)
        except StageFailed:
            raise
        except (ValueError, TypeError, FileNotFoundError) as exc:
            # what the command line reports in one line; anything else (Ctrl-C, memory, a
            # bug) goes up as it is
            raise StageFailed(f"stage {stage.name} failed: {exc}; fix that and rerun this "
                              f"reproduce command: finished stages are kept") from exc
        if stage.in_results:
            s[stage.name] = summary
        if stage.figures == "summary":
            figs.update(summary)
        elif stage.figures == "entry":
            figs.update(summary["figures"])
    ran = {f.stem for f in (out / "stages").glob("*.json")}
    order = [stage.name for stage in stage_list(p, r.whos)]
    stage_seconds = {name: st.seconds(name) for name in
                     order + sorted(ran - set(order)) if name in ran}
    # everything the report is written from, beside the figures' arrays: `torch-ising
    # report` rebuilds the same report from arrays/ alone
    inputs = {"preset": asdict(p), "whos": list(r.whos), "stages": s,
              "stage_seconds": stage_seconds, "machine": machine(),
              "provenance": {**provenance(p, r.reference_data, out),
                             "reference_digest": r.reference_digest}}
    write_report_inputs(out, inputs)
    folder = out / ARRAYS_DIR
    results = write_run_report(read_report_inputs(folder), folder, out, figs,
                               time.perf_counter() - t0)
    st.log(f"run end {time.perf_counter() - t0:.1f} s")
    return results
