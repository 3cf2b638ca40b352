"""``torch-ising lattice-correlations``: the reference correlations of the critical lattice.

Paper protocol (SPEC 2): L x L periodic lattice, h = 0, J = log(1 + sqrt 2) / 2, beta = 1,
random initial state, ``--warmup`` sweeps, then ``--sweeps`` measured sweeps (default 10^6).

Warm-up default: 10^5 *sweeps*. The paper says "an initial run of 10^5 updates"; read as
single-spin updates that would be only 250 sweeps of the 20 x 20 lattice, less than a few
autocorrelation times at criticality, so we take the safe reading (it costs 10% of the run).

Replicas: with ``--replicas R`` each of R independent chains runs its own warm-up and S
measured sweeps; <s_i> and <s_i s_j> pool over all R * S samples.

Writes an ``.npz`` with ``correlations`` (L^2 (L^2 - 1) / 2,) float64 (C_ij, i < j row-major,
site = x + L y), ``nearest_neighbour`` (mean C over the 2 L^2 bonds), ``nearest_neighbour_exact``
(Kaufman), ``energy_per_site``, ``heat_capacity_per_site`` (sampled) and the settings.

The folder of ``--out`` is guarded (torch_ising.output_folder): one run at a time, and its
manifest records the settings behind the file; a rerun with other settings stops before
computing unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np
import torch

from torch_ising import lattice
from pathlib import Path

from torch_ising.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.output_folder import (OutputFolder, OutputGuardError, check_device,
                                       check_memory, command_line)
from torch_ising.reference import upper_triangle_values

DEFAULT_SWEEPS = 10 ** 6
DEFAULT_WARMUP = 10 ** 5


def _validate(size: int, sweeps: int, warmup: int, replicas: int, beta: float) -> None:
    if size < 2:
        raise ValueError(f"--size (lattice side L) must be >= 2, got {size}")
    if sweeps < 1:
        raise ValueError(f"--sweeps must be >= 1, got {sweeps}")
    if warmup < 0:
        raise ValueError(f"--warmup must be >= 0, got {warmup}")
    if replicas < 1:
        raise ValueError(f"--replicas must be >= 1, got {replicas}")
    if not math.isfinite(beta) or beta <= 0:
        raise ValueError(f"--beta must be finite and > 0, got {beta}")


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
             quiet: bool = False) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run the protocol; return (arrays, settings) as written by the command."""
    coupling = lattice.CRITICAL_COUPLING if coupling is None else float(coupling)
    _validate(size, sweeps, warmup, replicas, float(beta))
    device = torch.device("cpu") if device is None else torch.device(device)
    generator = torch.Generator(device=device).manual_seed(int(seed))
    from tqdm.auto import tqdm

    start = time.perf_counter()
    with tqdm(total=warmup + sweeps, unit="sweep", disable=quiet,
              desc=f"lattice L={size} R={replicas}") as bar:
        stats = lattice.sample_lattice(size, sweeps, warmup, replicas, generator, beta=beta,
                                       coupling=coupling, sampler=sampler, device=device,
                                       progress=bar.update)
    wall = time.perf_counter() - start
    corr = upper_triangle_values(stats.correlation_matrix()).cpu().numpy()
    used_sampler = _sampler_name(size, sampler)
    arrays = {
        "correlations": corr.astype(np.float64),
        "nearest_neighbour": np.float64(stats.nearest_neighbour_connected()),
        "nearest_neighbour_exact": np.float64(
            lattice.nearest_neighbour_correlation_exact(size, beta, coupling)),
        "energy_per_site": np.float64(stats.energy_per_site()),
        "heat_capacity_per_site": np.float64(stats.heat_capacity_per_site()),
    }
    settings = {
        "size": int(size), "sweeps": int(sweeps), "warmup": int(warmup),
        "replicas": int(replicas), "seed": int(seed), "beta": float(beta),
        "coupling": float(coupling), "sampler": f"{used_sampler} glauber (heat bath)",
        "wall_time_s": round(wall, 3), "torch_version": torch.__version__,
        "device": str(device),
    }
    return arrays, settings


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising lattice-correlations`` from parsed arguments; returns 0."""
    # Every check before the (long) simulation: arguments, device, memory, output folder.
    _validate(args.size, args.sweeps, args.warmup, args.replicas, float(args.beta))
    device = check_device(args.device)
    check_memory(memory_estimate(args.size, args.replicas),
                 f"the correlations of a {args.size} x {args.size} lattice (--size)", device)
    out = Path(args.out)
    if out.is_dir():
        raise OutputGuardError(f"--out {out} is a folder; lattice-correlations writes one "
                               f".npz file")
    # The settings simulate() records, less the ones that do not change the result.
    made_by = {"size": int(args.size), "sweeps": int(args.sweeps), "warmup": int(args.warmup),
               "replicas": int(args.replicas), "seed": int(args.seed),
               "beta": float(args.beta), "coupling": float(lattice.CRITICAL_COUPLING),
               "sampler": f"{_sampler_name(args.size, args.sampler)} glauber (heat bath)",
               "device": str(device)}
    with OutputFolder(out.parent, command="lattice-correlations", overwrite=args.overwrite,
                      argv=command_line(args)) as folder:
        folder.check(out.name, made_by, legacy=_settings_in_file)
        arrays, settings = simulate(size=args.size, sweeps=args.sweeps, warmup=args.warmup,
                                    replicas=args.replicas, seed=args.seed, beta=args.beta,
                                    sampler=args.sampler, device=device, quiet=args.quiet)
        folder.claim([out.name], made_by)
        path = save_npz_atomic(out, arrays, settings=settings)
        folder.written([out.name])
    if not args.quiet:
        print(f"wrote {path}: {arrays['correlations'].size} correlations, "
              f"nearest neighbour {float(arrays['nearest_neighbour']):.5f} "
              f"(exact {float(arrays['nearest_neighbour_exact']):.5f}), "
              f"{settings['wall_time_s']:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``lattice-correlations`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "lattice-correlations",
        help="connected correlations of the critical L x L periodic lattice (paper Fig. 1)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=20, help="lattice side L (default 20)")
    p.add_argument("--sweeps", type=int, default=DEFAULT_SWEEPS,
                   help="measured sweeps per replica (default 10^6)")
    p.add_argument("--warmup", type=int, default=DEFAULT_WARMUP,
                   help="warm-up sweeps per replica (default 10^5)")
    p.add_argument("--replicas", type=int, default=1, help="independent chains (default 1)")
    p.add_argument("--seed", type=int, default=0, help="torch.Generator seed (default 0)")
    p.add_argument("--beta", type=float, default=1.0, help="inverse temperature (default 1)")
    p.add_argument("--sampler", choices=("auto", "checkerboard", "sequential"), default="auto",
                   help="auto: checkerboard for even L, random-order sequential for odd L")
    p.add_argument("--device", default=None, help="torch device (default cpu)")
    p.add_argument("--out", required=True, help="output .npz file")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out made with other settings")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)
