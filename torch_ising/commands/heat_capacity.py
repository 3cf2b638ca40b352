"""``torch-ising heat-capacity``: C/N against beta for isolated networks (SPEC 5, paper Fig. 2A).

For every network file and each of ``--betas`` log-spaced values of beta in
[``--beta-min``, ``--beta-max``]: a chain from a random state, ``--warmup`` sweeps, then
``--sweeps`` measured sweeps; C/N = beta^2 Var(E) / N. All networks of one size and all betas
run as one batch of chains (network m at beta k is chain m * K + k). ``--exact`` computes the
same quantity by enumeration (N <= 20).

Reads our ``learn-networks`` files and the authors' ``.npz`` files alike (``h`` (N,), ``J``
(N, N) upper-triangular). Writes ``betas`` (K,), ``heat_capacity`` (M, K) = C/N,
``names`` (M,) unicode, ``sizes`` (M,) and the settings; rows follow the order of FILES.

``--out`` may not be one of FILES. Its folder is guarded (torch_ising.output_folder): one run
at a time, and the folder's manifest records the settings and the inputs' hashes behind the
file; a rerun with other settings or inputs stops before computing unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.authors import load_authors_npz
from torch_ising.exact import MAX_EXACT_UNITS, exact_statistics
from torch_ising.backend_registry import select_backend
from torch_ising.glauber import random_state, run_sweeps
from torch_ising.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.output_folder import (OutputFolder, OutputGuardError, check_memory,
                                       command_line, same_file)
from torch_ising.params import IsingParams
from torch_ising.statistics import SweepStatistics
from torch_ising.validation import check_device

COMMAND = "heat-capacity"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``heat-capacity`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(COMMAND, help="heat capacity C/N against beta (Fig. 2A)",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", type=Path, nargs="+", help="network .npz files (h, J upper-tri.)")
    p.add_argument("--betas", type=int, default=101, help="number of betas (default 101)")
    p.add_argument("--beta-min", type=float, default=0.1)
    p.add_argument("--beta-max", type=float, default=10.0)
    p.add_argument("--sweeps", type=int, default=10 ** 5, help="measured sweeps (default 1e5)")
    p.add_argument("--warmup", type=int, default=10 ** 4, help="warm-up sweeps (default 1e4)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True, help="output .npz")
    p.add_argument("--exact", action="store_true",
                   help=f"exact enumeration instead of sampling (N <= {MAX_EXACT_UNITS})")
    p.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    p.add_argument("--device", default="cpu")
    p.add_argument("--backend", default="auto", help="sweep backend (default auto)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out made with other settings or inputs")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def log_betas(count: int, beta_min: float, beta_max: float) -> np.ndarray:
    """``count`` log-spaced inverse temperatures over [beta_min, beta_max], (K,)."""
    if count < 1:
        raise ValueError(f"--betas must be >= 1, got {count}")
    if not (0 < beta_min <= beta_max) or not np.isfinite(beta_max):
        raise ValueError(f"need 0 < beta-min <= beta-max, got {beta_min}, {beta_max}")
    if count == 1:
        if beta_min != beta_max:
            raise ValueError(f"--betas 1 takes a single beta, but --beta-min {beta_min} and "
                             f"--beta-max {beta_max} differ; give both the same value")
        return np.array([beta_min])
    return np.logspace(np.log10(beta_min), np.log10(beta_max), count)


def heat_capacity_curves(params: IsingParams, betas: torch.Tensor, *, sweeps: int, warmup: int,
                         generator: torch.Generator | None = None, exact: bool = False,
                         backend: str = "auto", progress: bool = False) -> torch.Tensor:
    """C/N (M, K) float64 of M models (one size) at K betas.

    Sampling: chain m * K + k runs model m at betas[k] from a random state, ``warmup`` sweeps,
    then ``sweeps`` measured sweeps; C = beta^2 Var E. ``exact``: by enumeration.
    """
    m, n, k = params.batch_size, params.n_units, int(betas.numel())
    rep = params.repeat(k)
    beta = betas.to(params.device, params.dtype).repeat(m)      # chain m*K + j -> betas[j]
    if exact:
        if n > MAX_EXACT_UNITS:
            raise ValueError(f"--exact: N = {n} exceeds the enumeration limit {MAX_EXACT_UNITS}")
        c = exact_statistics(rep, beta).heat_capacity
    else:
        if sweeps < 1 or warmup < 0:
            raise ValueError(f"need sweeps >= 1 and warmup >= 0, got {sweeps}, {warmup}")
        state = random_state(m * k, n, generator, params.dtype)
        state = run_sweeps(state, rep, beta, generator, warmup, backend=backend,
                           progress=progress)
        stats = SweepStatistics(m * k, n, params.device, correlations=False)
        run_sweeps(state, rep, beta, generator, sweeps, statistics=stats, backend=backend,
                   progress=progress)
        c = stats.heat_capacity(beta)
    return (c / n).reshape(m, k)


def memory_estimate(sizes: np.ndarray, n_betas: int, exact: bool, dtype: str) -> int:
    """Bytes of the main arrays of the largest size group (groups run one after another):
    the parameters repeated per chain (networks x betas chains of N x N), their float64 copy
    and the 2^N x N table of states with ``--exact``."""
    item = 8 if dtype == "float64" else 4
    worst = 0
    for n in set(sizes.tolist()):
        chains = int((sizes == n).sum()) * n_betas
        need = chains * n * (n + 3) * item
        if exact:
            need += chains * n * n * 8 + 3 * 8 * n * 2 ** n
        worst = max(worst, need)
    return worst


def _settings_in_file(path: Path) -> dict | None:
    """What a heat-capacity file records about its making (for files older than manifests)."""
    try:
        data = load_npz(path)
        found = settings_of(data)
    except FileFormatError:
        return None
    if found.get("command") != COMMAND or "betas" not in data:
        return None
    found = {k: v for k, v in found.items() if k not in ("files", "wall_time_s")}
    return dict(found, betas=int(np.asarray(data["betas"]).size))


def run(args: argparse.Namespace) -> int:
    """Run ``torch-ising heat-capacity`` from parsed arguments; returns 0."""
    if args.betas < 1:
        raise ValueError(f"--betas must be >= 1, got {args.betas}")
    check_memory(8 * args.betas, f"--betas {args.betas}",                # before allocating them
                 fix="use fewer --betas (the paper's is 101)")
    dtype = torch.float64 if args.dtype == "float64" else torch.float32
    device = check_device(args.device)
    out = Path(args.out)
    if out.is_dir():
        raise OutputGuardError(f"--out {out} is a folder; heat-capacity writes one .npz file")
    for f in args.files:      # before reading anything: the result would replace its input
        if same_file(f, out):
            raise OutputGuardError(f"--out {out} is also the input file {f}: the result would "
                                   f"replace its own input; choose another --out")
    models = [load_authors_npz(f, embodied_agent=False, dtype=dtype) for f in args.files]
    sizes = np.array([mdl.params.n_units for mdl in models])
    betas = log_betas(args.betas, args.beta_min, args.beta_max)
    if args.exact and sizes.max() > MAX_EXACT_UNITS:
        bad = [str(f) for f, s in zip(args.files, sizes) if s > MAX_EXACT_UNITS]
        raise ValueError(f"--exact handles N <= {MAX_EXACT_UNITS}; too large: {bad}")
    backend = "exact" if args.exact else select_backend(args.backend, "isolated", device).name
    check_memory(memory_estimate(sizes, betas.size, args.exact, args.dtype),
                 f"{len(models)} networks (FILES) of up to N = {sizes.max()} at {betas.size} "
                 f"betas (--betas)", device, fix="use fewer --betas or fewer files at once")
    # What makes the output, for the folder's manifest (the inputs by content, in order).
    made_by = {"command": COMMAND, "betas": int(betas.size), "beta_min": args.beta_min,
               "beta_max": args.beta_max, "sweeps": args.sweeps, "warmup": args.warmup,
               "seed": args.seed, "exact": bool(args.exact), "dtype": args.dtype,
               "backend": backend, "device": device.type}
    inputs = {f"FILES[{i}]": f for i, f in enumerate(args.files)}
    with OutputFolder(out.parent, command=COMMAND, overwrite=args.overwrite,
                      argv=command_line(args)) as folder:
        folder.check(out.name, made_by, inputs, legacy=_settings_in_file)
        hc = np.zeros((len(models), betas.size))
        beta_t = torch.as_tensor(betas, dtype=dtype, device=device)
        t0 = time.perf_counter()
        groups = sorted(set(sizes.tolist()))
        for n in tqdm(groups, desc="sizes", disable=args.quiet or len(groups) == 1):
            rows = np.flatnonzero(sizes == n)
            params = IsingParams.concatenate([models[r].params for r in rows]).to(device)
            gen = torch.Generator(device=device).manual_seed((args.seed * 1_000_003 + n)
                                                             % 2 ** 63)
            t = time.perf_counter()
            hc[rows] = heat_capacity_curves(params, beta_t, sweeps=args.sweeps,
                                            warmup=args.warmup, generator=gen, exact=args.exact,
                                            backend=args.backend,
                                            progress=not args.quiet).cpu().numpy()
            if not args.quiet:
                peak = hc[rows].mean(0)
                print(f"N={n}: {rows.size} networks, mean C/N peaks at beta="
                      f"{betas[peak.argmax()]:.3f} ({peak.max():.3f}); "
                      f"{time.perf_counter() - t:.1f} s")
        settings = {"command": COMMAND, "sweeps": args.sweeps, "warmup": args.warmup,
                    "seed": args.seed, "exact": bool(args.exact), "dtype": args.dtype,
                    "beta_min": args.beta_min, "beta_max": args.beta_max, "backend": backend,
                    "files": [str(f) for f in args.files],
                    "wall_time_s": round(time.perf_counter() - t0, 3)}
        folder.claim([out.name], made_by, inputs)
        save_npz_atomic(out, {"betas": betas, "heat_capacity": hc,
                              "names": np.array([mdl.name for mdl in models], dtype=str),
                              "sizes": sizes}, settings=settings)
        folder.written([out.name])
    return 0
