"""Heat capacity C/N against beta of isolated networks ([protocol: measurements][measurements],
paper Fig. 2A).

[`heat_capacity_curves`][] computes the curves of one batch of models;
[`write_heat_capacity`][] runs them for network files into a guarded ``.npz`` file, and
``torch-ising heat-capacity`` is an argument parser over it (``torch-ising reproduce`` calls
it directly). Reading and plotting the file: [`torch_ising.analysis.heat_capacity`][].

For every network file and each of ``betas`` log-spaced values of beta in
[``beta_min``, ``beta_max``]: a chain from a random state, ``warmup`` sweeps, then ``sweeps``
measured sweeps; C/N = beta^2 Var(E) / N. All networks of one size and all betas run as one
batch of chains (network m at beta k is chain m * K + k). ``exact`` computes the same
quantity by enumeration (N <= 20).

Reads our ``learn-networks`` files and the authors' ``.npz`` files alike (``h`` (N,), ``J``
(N, N) upper-triangular). Writes ``betas`` (K,), ``heat_capacity`` (M, K) = C/N,
``names`` (M,) unicode, ``sizes`` (M,) and the settings; rows follow the order of the files.

The output may not be one of the inputs. Its folder is guarded here (torch_ising.
output_folder): one run at a time, and the folder's manifest records the settings and the
inputs' hashes behind the file; a rerun with other settings or inputs stops before computing
unless ``overwrite``. Error messages name the command-line flags (``--betas``, ``--out``,
...): the arguments here carry the same names without the dashes.
"""

from __future__ import annotations

import time
from pathlib import Path
from collections.abc import Callable, Sequence

import numpy as np
import torch

from torch_ising.authors.networks import load_authors_npz
from torch_ising.model.exact import MAX_EXACT_UNITS, exact_statistics
from torch_ising.sampler.registry import select_backend
from torch_ising._utils.io import (
    FileFormatError,
    check_input_file,
    load_npz,
    save_npz_atomic,
    settings_of,
)
from torch_ising.runs.shards import shard_function
from torch_ising.runs.output_folder import OutputFolder, same_file
from torch_ising.runs.memory import check_memory
from torch_ising.runs.errors import OutputGuardError
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import EnergyMoments, Recording
from torch_ising.sampler.core import Chains, run
from torch_ising._utils.bounds import check, check_total
from torch_ising._utils.validation import check_device, check_seed
from torch_ising.model.topology import fully_connected
from torch_ising.runs.shards import Shard, shard_seed
from torch_ising.runs.shards import InProcess, ShardCache, run_shards

__all__ = ["heat_capacity_curves", "write_heat_capacity", "log_betas", "memory_estimate",
           "heat_capacity_shard", "COMMAND", "PER_SHARD"]

#: Networks per shard (torch_ising.runs.shards): the partition, and so each shard's seed, is fixed
#: by the files and this number, never by how many workers run the shards.
PER_SHARD = 2

COMMAND = "heat-capacity"


def log_betas(count: int, beta_min: float, beta_max: float) -> np.ndarray:
    """``count`` log-spaced inverse temperatures over [beta_min, beta_max], (K,)."""
    if count < 1:
        raise ValueError(f"--betas must be >= 1, got {count}")
    if not (0 < beta_min <= beta_max) or not np.isfinite(beta_max):
        raise ValueError(f"need 0 < --beta-min <= --beta-max, got --beta-min {beta_min} and "
                         f"--beta-max {beta_max}")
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
        recording = Recording.of([EnergyMoments()], m * k, n, params.device)
        run(Chains.start(rep, generator), rep, beta, sweeps, warmup=warmup,
            recording=recording, backend=backend, progress=progress)
        c = recording.statistics.heat_capacity(beta)
    return (c / n).reshape(m, k)


@shard_function("heat-capacity")
def heat_capacity_shard(*, seed: int, h: np.ndarray, J: np.ndarray, betas: np.ndarray,
                        sweeps: int, warmup: int, exact: bool, dtype: str = "float64",
                        backend: str = "auto") -> dict[str, np.ndarray]:
    """One shard of [`write_heat_capacity`][]: C/N (M, K) of the networks ``h`` (M, N),
    symmetric ``J`` (M, N, N) at ``betas``, from a generator seeded ``seed`` (CPU)."""

    torch_dtype = torch.float64 if dtype == "float64" else torch.float32
    params = IsingParams(torch.as_tensor(h, dtype=torch_dtype),
                         torch.as_tensor(J, dtype=torch_dtype), fully_connected(h.shape[-1]))
    c = heat_capacity_curves(params, torch.as_tensor(betas, dtype=torch_dtype), sweeps=sweeps,
                             warmup=warmup, generator=torch.Generator().manual_seed(int(seed)),
                             exact=exact, backend=backend)
    return {"heat_capacity": c.cpu().numpy()}


def _shards(models, sizes: np.ndarray, betas: np.ndarray, seed: int, per_shard: int,
            stage: str, **settings):
    """The shards of a heat-capacity run: per size, networks in file order in groups of
    ``per_shard``; returns [(rows, Shard)]."""

    out = []
    for n in sorted(set(sizes.tolist())):
        rows = np.flatnonzero(sizes == n)
        for a in range(0, rows.size, per_shard):
            part = rows[a:a + per_shard]
            key = f"n{n:02d}-m{a}-{a + part.size - 1}"
            p = IsingParams.concatenate([models[r].params for r in part])
            inputs = dict(h=p.h.cpu().numpy(), J=p.J.cpu().numpy(), betas=betas, **settings)
            updates = part.size * betas.size * (settings["sweeps"] + settings["warmup"]) * n
            out.append((part, Shard(stage, key, shard_seed(seed, COMMAND, key),
                                    "heat-capacity",
                                    inputs, 0 if settings["exact"] else updates)))
    return out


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


def write_heat_capacity(files: Sequence[str | Path], out: str | Path, *, betas: int = 101,
                        beta_min: float = 0.1, beta_max: float = 10.0, sweeps: int = 10 ** 5,
                        warmup: int = 10 ** 4, seed: int = 0, exact: bool = False,
                        dtype: str = "float64", device: torch.device | str | None = "cpu",
                        backend: str = "auto", overwrite: bool = False, progress: bool = True,
                        argv: str | None = None,
                        report: Callable[[str], None] | None = None,
                        executor=None, per_shard: int = PER_SHARD) -> Path:
    """C/N of the networks in ``files`` at ``betas`` log-spaced betas, into the ``.npz``
    ``out`` (guarded; see the module docstring); returns ``out``.

    The networks of each size are cut into shards of ``per_shard`` (file order), each seeded
    from ``seed`` and its key ([`torch_ising.runs.shards`][]) and run by ``executor`` (default
    in this process; a Dask executor runs them on workers, on the CPU, with the same
    result); finished shards wait in ``OUT_FOLDER/shards/`` until the file is written, so an
    interrupted run continues from them. ``argv``: the command line the folder's lock names;
    ``report``: called with one line per size (where its mean C/N peaks; ``print`` for the
    command line).
    """
    files = [Path(f) for f in files]
    # The declared bounds (torch_ising._utils.bounds), shared with the flags, before anything
    # is read or allocated.
    betas, sweeps, warmup = check("betas", betas), check("sweeps", sweeps), check("warmup", warmup)
    beta_min, beta_max = check("beta-min", beta_min), check("beta-max", beta_max)
    if not exact:
        check_total(warmup + sweeps, f"--warmup {warmup} + --sweeps {sweeps}")
    check_memory(8 * betas, f"--betas {betas}",                # before allocating them
                 fix="use fewer --betas (the paper's is 101)")
    if dtype not in ("float64", "float32"):
        raise ValueError(f"--dtype must be float64 or float32, got {dtype!r}")
    torch_dtype = torch.float64 if dtype == "float64" else torch.float32
    seed = check_seed(seed)
    device = check_device(device)
    out = Path(out)
    if out.is_dir():
        raise OutputGuardError(f"--out {out} is a folder; heat-capacity writes one .npz file")
    for i, f in enumerate(files):   # no such file, a folder, a loop of links: named at once
        try:
            check_input_file(f, ".npz network file")
        except FileFormatError as exc:
            raise FileFormatError(f"FILES[{i}]: {exc}") from None
    for f in files:      # before reading anything: the result would replace its input
        if same_file(f, out):
            raise OutputGuardError(f"--out {out} is also the input file {f}: the result would "
                                   f"replace its own input; choose another --out")
    models = [load_authors_npz(f, embodied_agent=False, dtype=torch_dtype) for f in files]
    sizes = np.array([mdl.params.n_units for mdl in models])
    beta_values = log_betas(betas, beta_min, beta_max)
    if exact and sizes.max() > MAX_EXACT_UNITS:
        bad = [str(f) for f, s in zip(files, sizes, strict=True) if s > MAX_EXACT_UNITS]
        raise ValueError(f"--exact handles N <= {MAX_EXACT_UNITS}; too large: {bad}")
    used_backend = "exact" if exact else select_backend(backend, "glauber", device).name
    check_memory(memory_estimate(sizes, beta_values.size, exact, dtype),
                 f"{len(models)} networks (FILES) of up to N = {sizes.max()} at "
                 f"{beta_values.size} betas (--betas)", device,
                 fix="use fewer --betas or fewer files at once")
    # What makes the output, for the folder's manifest (the inputs by content, in order).
    made_by = {"command": COMMAND, "betas": int(beta_values.size), "beta_min": beta_min,
               "beta_max": beta_max, "sweeps": sweeps, "warmup": warmup,
               "seed": seed, "exact": bool(exact), "dtype": dtype,
               "backend": used_backend, "device": device.type, "per_shard": int(per_shard)}
    inputs = {f"FILES[{i}]": f for i, f in enumerate(files)}
    with OutputFolder(out.parent, command=COMMAND, overwrite=overwrite, argv=argv) as folder:
        folder.check(out.name, made_by, inputs, legacy=_settings_in_file)

        if per_shard < 1:
            raise ValueError(f"per_shard must be >= 1, got {per_shard}")
        if executor is not None and not isinstance(executor, InProcess) and device.type != "cpu":
            raise ValueError("--workers / --scheduler run the shards on the workers' CPUs; "
                             "leave --device at cpu")
        hc = np.zeros((len(models), beta_values.size))
        t0 = time.perf_counter()
        plan = _shards(models, sizes, beta_values, seed, per_shard, f"heat-capacity-{out.stem}",
                       sweeps=sweeps, warmup=warmup, exact=bool(exact), dtype=dtype,
                       backend=backend)
        cache = ShardCache(out.parent / "shards")
        if executor is None and device.type != "cpu":
            executor = _OnDevice(device)
        results = run_shards([s for _, s in plan], executor, cache, desc=COMMAND,
                             progress=progress, log=report)
        for (rows, _), res in zip(plan, results, strict=True):
            hc[rows] = res["heat_capacity"]
        if report is not None:
            for n in sorted(set(sizes.tolist())):
                peak = hc[sizes == n].mean(0)
                report(f"N={n}: {int((sizes == n).sum())} networks, mean C/N peaks at beta="
                       f"{beta_values[peak.argmax()]:.3f} ({peak.max():.3f})")
        settings = {"command": COMMAND, "sweeps": sweeps, "warmup": warmup,
                    "seed": seed, "exact": bool(exact), "dtype": dtype,
                    "beta_min": beta_min, "beta_max": beta_max, "backend": used_backend,
                    "per_shard": int(per_shard), "files": [str(f) for f in files],
                    "wall_time_s": round(time.perf_counter() - t0, 3)}
        folder.claim([out.name], made_by, inputs)
        save_npz_atomic(out, {"betas": beta_values, "heat_capacity": hc,
                              "names": np.array([mdl.name for mdl in models], dtype=str),
                              "sizes": sizes}, settings=settings)
        folder.written([out.name])
        cache.clear(f"heat-capacity-{out.stem}")
    return out


class _OnDevice:
    """Runs heat-capacity shards in this process on a GPU ``device`` (same seeds)."""

    description = "in-process"
    dashboard = None

    def __init__(self, device: torch.device) -> None:
        self.device = device

    def run(self, shards, on_result) -> None:
        for s in shards:
            i = dict(s.inputs)
            torch_dtype = torch.float64 if i["dtype"] == "float64" else torch.float32
            n = i["h"].shape[-1]

            params = IsingParams(torch.as_tensor(i["h"], dtype=torch_dtype),
                                 torch.as_tensor(i["J"], dtype=torch_dtype),
                                 fully_connected(n)).to(self.device)
            gen = torch.Generator(device=self.device).manual_seed(int(s.seed))
            c = heat_capacity_curves(params, torch.as_tensor(i["betas"], dtype=torch_dtype,
                                                             device=self.device),
                                     sweeps=i["sweeps"], warmup=i["warmup"], generator=gen,
                                     exact=i["exact"], backend=i["backend"])
            on_result(s, {"heat_capacity": c.cpu().numpy()})

    def close(self) -> None:
        pass
