"""The critical-lattice protocol behind the reference distribution P(c)
([protocol: reference correlations][reference-correlations], paper Fig. 1).

[`simulate`][] runs it and returns the arrays; [`write_correlations`][] runs it into a
guarded ``.npz`` file (one run at a time on its folder, the folder's manifest records the
settings, checkpoints and resume). ``torch-ising lattice-correlations`` is an argument parser
over [`write_correlations`][], and
[`torch_ising.lattice.reference.ReferenceCorrelations.from_lattice`][] calls [`simulate`][].

Paper protocol: L x L periodic lattice, h = 0, J = log(1 + sqrt 2) / 2, beta = 1, random
initial state, ``warmup`` sweeps, then ``sweeps`` measured sweeps (default 10^6).

Warm-up default: 10^5 *sweeps*. The paper says "an initial run of 10^5 updates"; read as
single-spin updates that would be only 250 sweeps of the 20 x 20 lattice, less than a few
autocorrelation times at criticality, so we take the safe reading (it costs 10% of the run).

Replicas: each of R independent chains runs its own warm-up and S measured sweeps; <s_i> and
<s_i s_j> pool over all R * S samples.

The file holds ``correlations`` (L^2 (L^2 - 1) / 2,) float64 (C_ij, i < j row-major,
site = x + L y), ``nearest_neighbour`` (mean C over the 2 L^2 bonds), ``nearest_neighbour_exact``
(Kaufman), ``energy_per_site``, ``heat_capacity_per_site`` (sampled) and the settings.

Resuming: every ``checkpoint_every`` sweeps the run's state (spins, running sums, sweep
counts, the generator's state and the settings) goes atomically to the output's checkpoint,
``x.checkpoint.npz`` beside ``x.npz`` (a plain .npz, no pickles). Rerunning continues from
there, bit-identically to an uninterrupted run; other settings are refused (the checkpoint is
left untouched). The checkpoint is removed once the output is written.

Error messages name the command-line flags (``--size``, ``--sweeps``, ...): the arguments of
the functions here carry the same names without the dashes.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np
import torch

from torch_ising.lattice import critical as lattice
from torch_ising.lattice import exact as lattice_exact
from torch_ising.runs.checkpoints import (
    CheckpointKind,
    check_same_settings,
    load_checkpoint,
    save_checkpoint,
)
from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.runs.output_folder import OutputFolder
from torch_ising.runs.memory import check_memory
from torch_ising.runs.errors import OutputGuardError
from torch_ising.lattice.critical import upper_triangle_values
from torch_ising._utils.bounds import check, check_total
from torch_ising._utils.validation import check_device
from tqdm.auto import tqdm

DEFAULT_SWEEPS = 10 ** 6
DEFAULT_WARMUP = 10 ** 5
DEFAULT_CHECKPOINT_EVERY = 10 ** 5
CHECKPOINT_FORMAT = "torch-ising lattice-correlations checkpoint v1"
_CHUNK = 1000  # measured sweeps per accumulation; part of the settings a resume must match
_KIND = CheckpointKind("format", CHECKPOINT_FORMAT, "a lattice-correlations checkpoint")


def _validate(size: int, sweeps: int, warmup: int, replicas: int, beta: float,
              device: torch.device | None = None) -> None:
    """The declared bounds (``torch_ising._utils.bounds``), the total work, the memory."""
    size, sweeps, warmup = check("size", size), check("sweeps", sweeps), check("warmup", warmup)
    replicas, beta = check("replicas", replicas), check("beta", beta)
    check_total((warmup + sweeps) * replicas, f"(--warmup {warmup} + --sweeps {sweeps}) x "
                                              f"--replicas {replicas}")
    n = size * size
    pairs = 4 * 8 * n * n
    if memory_estimate(size, replicas) - pairs > pairs:      # the replicas' buffer dominates
        what = (f"--replicas {replicas} chains of --size {size} (N = L^2 = {n} sites, a "
                f"buffer of their sweeps)")
        fix = "use fewer --replicas"
    else:
        what = f"--size {size} (N = L^2 = {n} sites, {n}^2 pair sums)"
        fix = "use a smaller --size (the paper's is 20)"
    check_memory(memory_estimate(size, replicas), what, device, fix=fix)


def checkpoint_path(out: str | Path) -> Path:
    """Where the checkpoint of a run writing ``out`` lives: ``x.checkpoint.npz`` for ``x.npz``."""
    out = Path(out)
    stem = out.name[:-4] if out.name.endswith(".npz") else out.name
    return out.with_name(f"{stem}.checkpoint.npz")


def _run_settings(size: int, sweeps: int, warmup: int, replicas: int, seed: int, beta: float,
                  coupling: float, sampler: str, device: torch.device) -> dict[str, Any]:
    """What a checkpoint must match to be resumed (anything else changes the numbers)."""
    return {"size": int(size), "sweeps": int(sweeps), "warmup": int(warmup),
            "replicas": int(replicas), "seed": int(seed), "beta": float(beta),
            "coupling": float(coupling), "sampler": sampler, "device": device.type,
            "dtype": "float32", "chunk": _CHUNK}


def _save_checkpoint(path: Path, chain: lattice.LatticeChain, generator: torch.Generator,
                     settings: dict[str, Any], wall_time_s: float) -> None:
    st = chain.stats
    save_checkpoint(path, {
        "spins": chain.spins.to(torch.int8), "warmup_done": np.int64(chain.warmup_done),
        "count": np.int64(st.count), "sum_s": st.sum_s, "sum_ss": st.sum_ss,
        "sum_bond": st.sum_bond, "sum_bond2": st.sum_bond2,
        "wall_time_s": np.float64(wall_time_s)},
        kind=_KIND, settings={"run": settings, "torch_version": torch.__version__},
        generator=generator)


def _load_checkpoint(path: Path, settings: dict[str, Any], device: torch.device
                     ) -> tuple[lattice.LatticeChain, float, torch.Generator]:
    """The chain saved in ``path``, its wall time so far and the generator to go on with.

    Refuses, leaving the file untouched, a checkpoint of other settings (ValueError naming
    each difference) or one whose contents are not a possible state of the run.
    """
    ckpt = load_checkpoint(path, kind=_KIND, required=(
        "spins", "warmup_done", "count", "sum_s", "sum_ss", "sum_bond", "sum_bond2",
        "generator_state"))
    if not isinstance(ckpt.settings.get("run"), dict):
        raise FileFormatError(f"{path}: not a lattice-correlations checkpoint (no run settings)")
    check_same_settings(path, ckpt.settings["run"], settings,
                        problem="is from a run with other settings")
    size, replicas, n = settings["size"], settings["replicas"], settings["size"] ** 2
    ckpt.check_shapes({"spins": (replicas, size, size), "sum_s": (n,), "sum_ss": (n, n),
                       "sum_bond": (replicas,), "sum_bond2": (replicas,)})
    data = ckpt.arrays
    spins = data["spins"]
    if not np.isin(spins, (-1, 1)).all():
        raise FileFormatError(f"{path}: spins must be -1 or +1")
    count, warm = ckpt.integer("count"), ckpt.integer("warmup_done")
    samples = count * replicas
    for key in ("sum_s", "sum_ss", "sum_bond", "sum_bond2"):
        if not np.isfinite(data[key]).all():
            raise FileFormatError(f"{path}: {key} contains NaN or inf")
    # Sums of +-1 products: |sum_s| <= samples, diag(sum_ss) = samples exactly (s_i^2 = 1).
    if (np.abs(data["sum_s"]) > samples).any() or (np.abs(data["sum_ss"]) > samples).any() \
            or not (np.diagonal(data["sum_ss"]) == samples).all() or (data["sum_bond2"] < 0).any():
        raise FileFormatError(f"{path}: the running sums do not fit {count} sweeps of "
                              f"{replicas} replicas")
    generator = ckpt.generator(device)
    f64 = lambda key: torch.as_tensor(data[key], dtype=torch.float64)  # noqa: E731
    stats = lattice.LatticeStatistics(size=size, replicas=replicas,
                                      coupling=settings["coupling"], beta=settings["beta"],
                                      count=count, sum_s=f64("sum_s"), sum_ss=f64("sum_ss"),
                                      sum_bond=f64("sum_bond"), sum_bond2=f64("sum_bond2"))
    chain = lattice.LatticeChain(torch.as_tensor(spins, dtype=torch.float32, device=device),
                                 warm, stats)
    try:
        lattice._check_resume(chain, size, settings["sweeps"], settings["warmup"], replicas,
                              _CHUNK)
    except ValueError as exc:
        raise FileFormatError(f"{path}: {exc}") from exc
    wall = float(data["wall_time_s"]) if "wall_time_s" in data else 0.0
    return chain, wall, generator


def _sampler_name(size: int, sampler: str) -> str:
    """The sampler ``auto`` stands for: checkerboard for even L, sequential for odd L."""
    return sampler if sampler != "auto" else ("checkerboard" if size % 2 == 0 else "sequential")


def memory_estimate(size: int, replicas: int) -> int:
    """Bytes of the main arrays: the float64 (L^2, L^2) sum of products, the correlation
    matrix computed from it and its temporaries (about 4 such matrices), and the float32
    buffer of up to 1000 sweeps of all replicas with its copy."""
    n = size * size
    chunk = max(1, min(1000, (2 ** 24 - 1) // replicas))
    return 4 * 8 * n * n + 2 * 4 * chunk * replicas * n


def _settings_in_file(path: Path) -> dict[str, Any] | None:
    """The settings a correlations file records (for files older than manifests)."""
    try:
        found = settings_of(load_npz(path, required=("correlations",)))
    except FileFormatError:
        return None
    if "size" not in found or "sampler" not in found:
        return None
    return {k: v for k, v in found.items() if k not in ("wall_time_s", "torch_version")}


def simulate(size: int, sweeps: int = DEFAULT_SWEEPS, warmup: int = DEFAULT_WARMUP,
             replicas: int = 1, seed: int = 0, beta: float = 1.0,
             coupling: float | None = None, sampler: str = "auto",
             device: torch.device | str | None = None,
             quiet: bool = False, checkpoint: str | Path | None = None,
             checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY, raw: bool = False
             ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run the protocol; return (arrays, settings) as written by the command.

    ``raw``: also return ``raw_correlations`` (<s_i s_j>, same pair order) and
    ``site_magnetization`` (<s_i>, (L^2,)), which the command does not write.

    ``checkpoint``: a file to save the run's state to every ``checkpoint_every`` sweeps and,
    when it exists, to continue from (same settings only; see the module docstring). It is
    not removed here: the caller does that once the result is safely written.
    """
    coupling = lattice_exact.CRITICAL_COUPLING if coupling is None else float(coupling)
    device = torch.device("cpu") if device is None else torch.device(device)
    _validate(size, sweeps, warmup, replicas, beta, device)
    generator = torch.Generator(device=device).manual_seed(int(seed))
    used_sampler = _sampler_name(size, sampler)
    run_settings = _run_settings(size, sweeps, warmup, replicas, seed, beta, coupling,
                                 used_sampler, device)
    resume, wall_before = None, 0.0
    if checkpoint is not None and Path(checkpoint).is_file():
        resume, wall_before, generator = _load_checkpoint(Path(checkpoint), run_settings,
                                                          device)

    start = time.perf_counter()

    def save(chain: lattice.LatticeChain) -> None:
        assert checkpoint is not None  # save is handed over only with a checkpoint
        _save_checkpoint(Path(checkpoint), chain, generator, run_settings,
                         wall_before + time.perf_counter() - start)

    with tqdm(total=warmup + sweeps, initial=resume.sweeps_done if resume else 0, unit="sweep",
              disable=quiet, desc=f"lattice L={size} R={replicas}") as bar:
        stats = lattice.sample_lattice(size, sweeps, warmup, replicas, generator, beta=beta,
                                       coupling=coupling, sampler=sampler, chunk=_CHUNK,
                                       device=device, progress=bar.update, resume=resume,
                                       checkpoint=save if checkpoint is not None else None,
                                       checkpoint_every=checkpoint_every)
    wall = wall_before + time.perf_counter() - start
    corr = torch.as_tensor(upper_triangle_values(stats.correlation_matrix())).cpu().numpy()
    arrays = {
        "correlations": corr.astype(np.float64),
        "nearest_neighbour": np.float64(stats.nearest_neighbour_connected()),
        "nearest_neighbour_exact": np.float64(
            lattice_exact.nearest_neighbour_correlation_exact(size, beta, coupling)),
        "energy_per_site": np.float64(stats.energy_per_site()),
        "heat_capacity_per_site": np.float64(stats.heat_capacity_per_site()),
    }
    if raw:
        m = stats.mean_spin()
        connected = stats.correlation_matrix()
        arrays["raw_correlations"] = torch.as_tensor(upper_triangle_values(
            connected + torch.outer(m, m))).cpu().numpy().astype(np.float64)
        arrays["site_magnetization"] = m.cpu().numpy().astype(np.float64)
    settings = {
        "size": int(size), "sweeps": int(sweeps), "warmup": int(warmup),
        "replicas": int(replicas), "seed": int(seed), "beta": float(beta),
        "coupling": float(coupling), "sampler": f"{used_sampler} glauber (heat bath)",
        "wall_time_s": round(wall, 3), "torch_version": torch.__version__,
        "device": str(device),
    }
    return arrays, settings


def made_by(size: int, sweeps: int, warmup: int, replicas: int, seed: int, beta: float,
            sampler: str, device: torch.device) -> dict[str, Any]:
    """The settings [`simulate`][] records, less the ones that do not change the result
    (what the output folder's manifest keeps for the file)."""
    return {"size": int(size), "sweeps": int(sweeps), "warmup": int(warmup),
            "replicas": int(replicas), "seed": int(seed), "beta": float(beta),
            "coupling": float(lattice_exact.CRITICAL_COUPLING),
            "sampler": f"{_sampler_name(size, sampler)} glauber (heat bath)",
            "device": str(device)}


def write_correlations(out: str | Path, *, size: int = 20, sweeps: int = DEFAULT_SWEEPS,
                       warmup: int = DEFAULT_WARMUP, replicas: int = 1, seed: int = 0,
                       beta: float = 1.0, sampler: str = "auto",
                       device: torch.device | str | None = None, overwrite: bool = False,
                       checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY, quiet: bool = False,
                       argv: str | None = None, report: Callable[[str], None] | None = None
                       ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run the protocol into the ``.npz`` file ``out``, guarded; returns (arrays, settings)
    as written.

    Every check comes before the (long) simulation: arguments, device, memory, the output
    folder ([`OutputFolder`][torch_ising.runs.output_folder.OutputFolder] on ``out``'s folder: its
    lock, and a file made with other settings is refused unless ``overwrite``). A checkpoint beside
    ``out`` is resumed; it is removed once ``out`` is safely written. ``argv``: the command
    line the lock names (default: this process's); ``quiet``: no progress bar; ``report``:
    called with one line saying what was written (``print`` for the command line).
    """
    device = check_device(device)
    _validate(size, sweeps, warmup, replicas, beta, device)
    out = Path(out)
    if out.is_dir():
        raise OutputGuardError(f"--out {out} is a folder; give the name of the .npz file to "
                               f"write")
    checkpoint_every = check("checkpoint-every", checkpoint_every)
    recorded = made_by(size, sweeps, warmup, replicas, seed, beta, sampler, device)
    with OutputFolder(out.parent, command="lattice-correlations", overwrite=overwrite,
                      argv=argv) as folder:
        folder.check(out.name, recorded, legacy=_settings_in_file)
        ckpt = checkpoint_path(out)
        resuming = ckpt.is_file()
        arrays, settings = simulate(size=size, sweeps=sweeps, warmup=warmup,
                                    replicas=replicas, seed=seed, beta=beta, sampler=sampler,
                                    device=device, quiet=quiet, checkpoint=ckpt,
                                    checkpoint_every=checkpoint_every)
        folder.claim([out.name], recorded)
        path = save_npz_atomic(out, arrays, settings=settings)
        folder.written([out.name])
        ckpt.unlink(missing_ok=True)  # only once the result is safely in place
    if report is not None:
        report(f"wrote {path}{' (resumed from its checkpoint)' if resuming else ''}: "
               f"{arrays['correlations'].size} correlations, "
               f"nearest neighbour {float(arrays['nearest_neighbour']):.5f} "
               f"(exact {float(arrays['nearest_neighbour_exact']):.5f}), "
               f"{settings['wall_time_s']:.1f} s")
    return arrays, settings
