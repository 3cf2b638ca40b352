"""beta sweeps of embodied agents ([protocol: measurements][measurements], paper Figs. 4, 5, 8):
state histograms and heights.

All agents of one size times K betas run as one batch of chains: chain ``a * K + k`` is agent
``a`` at ``betas[k]`` (``params.repeat(K)``). From a random start (network spins and the
environment's random initial condition) each chain runs ``warmup`` unrecorded sweeps, then
records; every ``reset_every`` recorded sweeps (5 * 10^4 in the paper) network and environment
restart from random initial conditions, followed again by ``warmup`` sweeps. After each recorded
sweep the spins of each unit group (hidden, sensors, motors, all) are packed into codes
([`torch_ising.sampler.histograms.pack_states`][]) and counted in a streaming histogram
([`torch_ising.sampler.histograms.StateHistogram`][]); the height of the body is averaged.


Stepping and counting go through the one sampler core: a [`torch_ising.sampler.core.Sampler`][]
restarted at every reset, filling one [`torch_ising.sampler.recorders.Recording`][] with the
[`StateCounts`][torch_ising.sampler.recorders.StateCounts] and
[`Behaviour`][torch_ising.sampler.recorders.Behaviour] recorders. On the CPU with a built-in
environment the sampler runs a kernel session ([`torch_ising.sampler.backends.sessions`][]) and the
kernel itself counts the states of every group of <= 16 units into dense tables (a larger group too
while the tables fit the sessions' ``KERNEL_DENSE_BYTES``), sums the height and writes the codes of
at most one remaining group; ``config.chunk`` sweeps per call. A session is much faster than a
loop of one-sweep calls through the public sweep API, which pays a tensor-to-array conversion
and a numba parallel-region launch per call (measured: benchmarks/README.md). On a GPU with the
numba-cuda package the same happens on device tensors (same seeding, so the same chain streams as
the CPU kernel; checked under numba's CUDA simulator). Otherwise (``backend="auto"`` with a user
environment, or CUDA without numba-cuda) the sampler steps the backend's form one sweep at a
time and counts in torch: the result's ``path`` says "loop". An explicit "numba" /
"numba-cuda" that cannot run the chains is an error, never a silent change of path.
``kernel_histograms=False`` makes the kernel path count in torch too: same chain streams and
the same counts (``histograms`` "kernel" vs "torch" in the result); the height sums differ
only by float rounding order.

Defaults (the paper's protocol): 101 betas log-spaced over [0.1, 10], 10^6 recorded sweeps,
reset every 5 * 10^4. Hidden units are histogrammed for N_h <= 16 (2^16 states), the full
state for N <= 16; sensors and motors always.

Files: one ``DIR/nhNN.npz`` per size (atomic), holding ``betas`` (K,), ``names`` (A,),
``mean_height`` (A, K), and per group g ``entropy_<g>`` (A, K) plug-in entropy in nats,
``entropy_per_unit_<g>`` (A, K) = H / n_units(g), ``n_states_<g>`` (A, K) distinct states seen,
``miller_madow_<g>`` (A, K); settings record the protocol. A size whose file exists with the same
settings is not recomputed ([`run_beta_sweeps`][]).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.analysis.entropy import miller_madow_entropy, plugin_entropy
from torch_ising.analysis.splines import (
    DEFAULT_SMOOTHING,
    heat_capacity_from_entropy,
    susceptibility,
)
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.runs.checkpoints import check_same_settings
from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import Behaviour, Recording, StateCounts
from torch_ising.sampler.core import Chains, Sampler

__all__ = ["SweepConfig", "unit_groups", "log_betas", "record_beta_sweep",
           "BetaSweepResult", "run_beta_sweeps", "sweep_path", "load_sweep", "curves",
           "noise_scaled_smoothing", "smoothed_derivative",
           "GROUPS", "MAX_DENSE_UNITS"]

GROUPS = ("hidden", "sensors", "motors", "all")
# Histogram a group only up to 2^16 states per chain: the paper's limit for the hidden units.
MAX_DENSE_UNITS = 16
FORMAT = "torch-ising beta sweep v1"


def log_betas(count: int = 101, beta_min: float = 0.1, beta_max: float = 10.0) -> np.ndarray:
    """(count,) betas log-spaced over [beta_min, beta_max] ([protocol: measurements][measurements]:
    101 over [0.1, 10])."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be an int >= 1, got {count!r}")
    if not (0 < beta_min <= beta_max) or not math.isfinite(beta_max):
        raise ValueError(f"need 0 < beta_min <= beta_max, got {beta_min}, {beta_max}")
    return np.logspace(math.log10(beta_min), math.log10(beta_max), int(count))


@dataclass(frozen=True)
class SweepConfig:
    """The protocol of a beta sweep ([protocol: measurements][measurements]); defaults are the
    paper's.

    Attributes:
        n_betas, beta_min, beta_max: the log-spaced betas.
        sweeps: recorded sweeps per chain (paper 10^6).
        reset_every: recorded sweeps between resets of network and environment (paper 5e4).
        warmup: unrecorded sweeps after each reset (the paper records from the reset; 0 then).
        seed: base seed; size N_h uses seed * 1_000_003 + N_h.
        max_group_units: groups with more units than this are not histogrammed.
        chunk: sweeps buffered before packing (memory chunk * B * N floats).
        backend: embodied backend name for the fallback path ("auto" picks numba on CPU).
    """

    n_betas: int = 101
    beta_min: float = 0.1
    beta_max: float = 10.0
    sweeps: int = 10 ** 6
    reset_every: int = 5 * 10 ** 4
    warmup: int = 0
    seed: int = 0
    max_group_units: int = MAX_DENSE_UNITS
    chunk: int = 256
    backend: str = "auto"

    def __post_init__(self) -> None:
        for name, low in (("n_betas", 1), ("sweeps", 1), ("reset_every", 1), ("warmup", 0),
                          ("max_group_units", 1), ("chunk", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
        log_betas(self.n_betas, self.beta_min, self.beta_max)

    @property
    def betas(self) -> np.ndarray:
        """(n_betas,) the betas."""
        return log_betas(self.n_betas, self.beta_min, self.beta_max)

    def as_settings(self) -> dict[str, Any]:
        """JSON form; ``chunk`` and ``backend`` do not change the result's meaning."""
        d = asdict(self)
        d.pop("chunk")
        d.pop("backend")
        return d


def unit_groups(n_units: int, sensor_units: Sequence[int], motor_units: Sequence[int],
                max_units: int = MAX_DENSE_UNITS) -> dict[str, tuple[int, ...]]:
    """Unit indices of the groups hidden, sensors, motors, all (those with <= max_units)."""
    sensors, motors = tuple(int(i) for i in sensor_units), tuple(int(i) for i in motor_units)
    hidden = tuple(i for i in range(n_units) if i not in sensors and i not in motors)
    groups = {"hidden": hidden, "sensors": sensors, "motors": motors,
              "all": tuple(range(n_units))}
    return {k: v for k, v in groups.items() if 0 < len(v) <= max_units}


# ----- recording --------------------------------------------------------------------------
@dataclass
class BetaSweepResult:
    """What one beta sweep of A agents at K betas recorded.

    Attributes:
        betas: (K,); names: A labels; n_hidden: N_h.
        mean_height: (A, K) mean height over recorded sweeps.
        entropy: group -> (A, K) plug-in entropy, nats.
        miller_madow: group -> (A, K) plug-in + (K_obs - 1) / 2T.
        n_states: group -> (A, K) distinct states seen.
        group_sizes: group -> number of units.
        sweeps_per_s: recorded sweeps per second of wall time (all chains together).
        path: "kernel" or "loop" (see the module docstring).
        counts: group -> (A*K, M) zero-padded counts, only when ``keep_counts``.
        histograms: who packed and counted the states: "kernel" (inside the numba kernel),
            "torch" (states copied out every sweep), "kernel+torch" when a later reset's
            environment state could not run in the kernel; "" when loaded from a file.
    """

    betas: np.ndarray
    names: list[str]
    n_hidden: int
    mean_height: np.ndarray
    entropy: dict[str, np.ndarray]
    miller_madow: dict[str, np.ndarray]
    n_states: dict[str, np.ndarray]
    group_sizes: dict[str, int]
    sweeps_per_s: float = float("nan")
    path: str = ""
    counts: dict[str, torch.Tensor] | None = None
    histograms: str = ""

    def entropy_per_unit(self, group: str) -> np.ndarray:
        """(A, K) H / n_units of ``group`` (what the paper plots)."""
        return self.entropy[group] / self.group_sizes[group]


def record_beta_sweep(params: IsingParams, embodiment: Embodiment, betas: Sequence[float],
                      config: SweepConfig, generator: torch.Generator, *,
                      names: Sequence[str] | None = None,
                      groups: dict[str, tuple[int, ...]] | None = None,
                      keep_counts: bool = False, progress: bool = False,
                      desc: str = "beta sweep",
                      kernel_histograms: bool = True) -> BetaSweepResult:
    """Run A models (``params`` (A, N)) at K ``betas`` as A*K chains and histogram their states.

    Protocol from ``config`` (its own betas are ignored here: ``betas`` (K,) rules).
    ``groups``: name -> unit indices (default [`unit_groups`][]). Returns
    [`BetaSweepResult`][] with (A, K) arrays (row a, column k: agent a at betas[k]).

    ``kernel_histograms``: on the kernel path, let the numba kernel count the codes of groups
    of <= 16 units (and of larger ones while the dense tables fit ``KERNEL_DENSE_BYTES``) and
    write the codes of (at most one) remaining group itself, ``config.chunk`` sweeps per call
    (result ``histograms == "kernel"``); same trajectories and counts as the sweep-by-sweep
    kernel path (False), which packs states in torch.
    """
    betas = np.asarray(betas, dtype=np.float64)
    if betas.ndim != 1 or betas.size < 1 or np.any(betas <= 0):
        raise ValueError(f"betas must be a non-empty 1-D array of positive values, got "
                         f"{betas!r}")
    a, n, k = params.batch_size, params.n_units, betas.size
    if groups is None:
        groups = unit_groups(n, embodiment.sensor_units, embodiment.motor_units,
                             config.max_group_units)
    for g, units in groups.items():
        if not units or max(units) >= n or min(units) < 0:
            raise ValueError(f"group {g!r} has unit indices {units} outside 0..{n - 1}")
        if len(set(units)) != len(units):
            raise ValueError(f"group {g!r} lists a unit twice: {units}")
    chains = params.repeat(k)
    beta = torch.as_tensor(betas, dtype=params.dtype, device=params.device).repeat(a)
    recording = Recording.of([StateCounts(groups), Behaviour()], a * k, n, params.device)
    sampler = Sampler(chains, beta, embodiment=embodiment, backend=config.backend)
    done = 0
    start = time.perf_counter()
    with tqdm(total=config.sweeps, disable=not progress, desc=desc, unit="sweep",
              leave=False) as bar:
        while done < config.sweeps:
            # network and environment restart from random initial conditions every
            # reset_every recorded sweeps (see the protocol: measurements)
            sampler.start(Chains.start(chains, generator, embodiment))
            segment = min(config.reset_every, config.sweeps - done)
            sampler.sweep(segment, recording, warmup=config.warmup, fuse=kernel_histograms,
                          chunk=config.chunk, bar=bar)
            done += segment
    wall = time.perf_counter() - start
    hist_counts = recording.counts()
    out_h, out_mm, out_n, counts = {}, {}, {}, {}
    for g in groups:
        c = hist_counts[g]
        out_h[g] = plugin_entropy(c).reshape(a, k).cpu().numpy()
        out_mm[g] = miller_madow_entropy(c).reshape(a, k).cpu().numpy()
        out_n[g] = (c > 0).sum(-1).reshape(a, k).cpu().numpy()
        if keep_counts:
            counts[g] = c
    return BetaSweepResult(betas, list(names) if names else [f"agent{i}" for i in range(a)],
                           len(unit_groups(n, embodiment.sensor_units, embodiment.motor_units,
                                           10 ** 9)["hidden"]),
                           recording.behaviour.mean_height.reshape(a, k).cpu().numpy(),
                           out_h, out_mm, out_n, {g: len(u) for g, u in groups.items()},
                           config.sweeps * a * k / wall if wall > 0 else float("nan"),
                           sampler.path, counts if keep_counts else None,
                           recording.counted_by)


# ----- files ------------------------------------------------------------------------------
def sweep_path(directory: str | os.PathLike, n_hidden: int) -> Path:
    """``DIR/nhNN.npz``."""
    return Path(directory) / f"nh{int(n_hidden):02d}.npz"


def _save(path: Path, res: BetaSweepResult, settings: dict[str, Any]) -> Path:
    arrays: dict[str, Any] = {"betas": res.betas, "names": np.array(res.names, dtype=str),
                              "mean_height": res.mean_height,
                              "n_hidden": np.int64(res.n_hidden)}
    for g in res.entropy:
        arrays[f"entropy_{g}"] = res.entropy[g]
        arrays[f"entropy_per_unit_{g}"] = res.entropy_per_unit(g)
        arrays[f"miller_madow_{g}"] = res.miller_madow[g]
        arrays[f"n_states_{g}"] = res.n_states[g]
    full = dict(settings, format=FORMAT, groups={g: int(v) for g, v in res.group_sizes.items()},
                sweeps_per_s=round(float(res.sweeps_per_s), 1), path=res.path)
    return save_npz_atomic(path, arrays, settings=full)


def load_sweep(path: str | os.PathLike) -> BetaSweepResult:
    """Read a ``nhNN.npz`` written by [`run_beta_sweeps`][]."""
    data = load_npz(path, required=("betas", "names", "mean_height", "n_hidden"),
                    real=("betas", "mean_height", "n_hidden"))
    s = settings_of(data)
    if s.get("format") != FORMAT:
        raise FileFormatError(f"{path}: not a beta-sweep file (format {s.get('format')!r})")
    groups = s.get("groups", {})
    return BetaSweepResult(data["betas"], [str(x) for x in data["names"]], int(data["n_hidden"]),
                           data["mean_height"],
                           {g: data[f"entropy_{g}"] for g in groups},
                           {g: data[f"miller_madow_{g}"] for g in groups},
                           {g: data[f"n_states_{g}"] for g in groups},
                           {g: int(v) for g, v in groups.items()},
                           float(s.get("sweeps_per_s", float("nan"))), str(s.get("path", "")))


def run_beta_sweeps(agents_by_size: dict[int, Any] | Callable[[int], Any],
                    sizes: Sequence[int], config: SweepConfig, out_dir: str | os.PathLike, *,
                    label: str = "", progress: bool = False,
                    log: Callable[[str], None] | None = None) -> dict[int, BetaSweepResult]:
    """beta sweeps of every size, one file per size, skipping sizes already on disk.

    Args:
        agents_by_size: N_h -> [`EmbodiedAgents`][torch_ising.agents.embodied.EmbodiedAgents], or a
            callable returning them (called only for sizes that must be computed).
        sizes: the N_h to sweep.
        config: the protocol.
        out_dir: where ``nhNN.npz`` go.
        label: recorded in the settings (e.g. "ours", "authors").
        log: called with one line per size ("computed ..." / "cached ...").
    Returns N_h -> result. A file with other settings is an error (nothing overwritten).
    """
    out: dict[int, BetaSweepResult] = {}
    settings = dict(config.as_settings(), label=label)
    for nh in sizes:
        path = sweep_path(out_dir, nh)
        if path.is_file():
            found = settings_of(load_npz(path))
            if found.get("format") != FORMAT:
                raise FileFormatError(f"{path}: not a beta-sweep file (format "
                                      f"{found.get('format')!r}); use another folder")
            check_same_settings(path, {k: found.get(k) for k in settings}, settings,
                                stored_as="file", fix="use another folder")
            out[nh] = load_sweep(path)
            if log:
                log(f"beta sweep {label} {Path(out_dir).name} N_h={nh}: cached")
            continue
        agents = agents_by_size(nh) if callable(agents_by_size) else agents_by_size[nh]
        gen = torch.Generator(device=agents.params.device).manual_seed(
            (config.seed * 1_000_003 + nh) % 2 ** 63)
        res = record_beta_sweep(agents.params, agents.embodiment, config.betas, config, gen,
                                names=agents.names, progress=progress,
                                desc=f"beta sweep {label} {agents.env} N_h={nh}")
        _save(path, res, settings)
        out[nh] = res
        if log:
            log(f"beta sweep {label} {agents.env} N_h={nh}: computed "
                f"({res.sweeps_per_s:.0f} chain-sweeps/s, "
                f"{res.path})")
    return out


def noise_scaled_smoothing(y: np.ndarray) -> np.ndarray:
    """Per-curve splrep s = K sigma^2, sigma^2 estimated from second differences.

    For white noise of variance sigma^2 on a smooth curve sampled densely, the second
    difference y[k+1] - 2 y[k] + y[k-1] has variance 6 sigma^2, so sigma^2 ~ mean(d2^2) / 6
    (an over-estimate where the curve itself bends sharply). s = K sigma^2 is scipy's
    recommended s for a fit whose residuals are at the noise level. y: (A, K) -> (A,).
    """
    y = np.atleast_2d(np.asarray(y, dtype=np.float64))
    d2 = np.diff(y, 2, axis=-1)
    return y.shape[-1] * np.maximum((d2 ** 2).mean(-1) / 6.0, 1e-12)


def smoothed_derivative(fn: Callable[..., np.ndarray], betas: np.ndarray, y: np.ndarray,
                        smoothing: float | str | None, at: np.ndarray | None = None
                        ) -> np.ndarray:
    """``fn(betas, y, s, at=at)``, a spline derivative of [`torch_ising.analysis.splines`][]
    (``heat_capacity_from_entropy``, ``susceptibility``), of curves y (A, K) at betas (K,):
    one splrep s for all curves (a float, or None), or for "auto" one
    [`noise_scaled_smoothing`][] s per curve. Returns (A, K) or (A, len(at))."""
    if isinstance(smoothing, str):
        if smoothing != "auto":
            raise ValueError(f"smoothing must be a float, None or 'auto', got {smoothing!r}")
        s = noise_scaled_smoothing(y)
        return np.stack([fn(betas, row, float(si), at=at)
                         for row, si in zip(y, s, strict=True)])
    return fn(betas, y, smoothing, at=at)


def curves(result: BetaSweepResult, group: str = "hidden",
           smoothing: float | str | None = DEFAULT_SMOOTHING) -> dict[str, np.ndarray]:
    """Per-unit entropy, heat capacity, mean height and susceptibility curves, (A, K) each.

    C = -beta dH/dbeta of the per-unit entropy and chi_y = beta d<y>/dbeta of the mean height,
    by [`torch_ising.analysis.splines`][]. ``smoothing``: splrep's s applied to every curve (default
    1.0, the paper's, on the per-unit entropy and on <y>), None (scipy's default: interpolation),
    or "auto" ([`noise_scaled_smoothing`][], per curve). Keys: ``betas`` (K,), ``entropy``,
    ``heat_capacity`` (absent when ``group`` was not recorded), ``height``,
    ``susceptibility``.
    """
    out = {"betas": result.betas, "height": result.mean_height,
           "susceptibility": smoothed_derivative(susceptibility, result.betas, result.mean_height,
                                         smoothing)}
    if group in result.entropy:
        h = result.entropy_per_unit(group)
        out["entropy"] = h
        out["heat_capacity"] = smoothed_derivative(heat_capacity_from_entropy, result.betas, h,
                                           smoothing)
    return out


# ----- long runs at one beta: Zipf counts and trajectories ----------------------------------
