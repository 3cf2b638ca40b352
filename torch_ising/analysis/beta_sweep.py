"""beta sweeps of embodied agents (SPEC 5, paper Figs. 4, 5, 8): state histograms and heights.

All agents of one size times K betas run as one batch of chains: chain ``a * K + k`` is agent
``a`` at ``betas[k]`` (``params.repeat(K)``). From a random start (network spins and the
environment's random initial condition) each chain runs ``warmup`` unrecorded sweeps, then
records; every ``reset_every`` recorded sweeps (5 * 10^4 in the paper) network and environment
restart from random initial conditions, followed again by ``warmup`` sweeps. After each recorded
sweep the spins of each unit group (hidden, sensors, motors, all) are packed into codes
(:func:`torch_ising.analysis.entropy.pack_states`) and counted in a streaming histogram
(:class:`torch_ising.analysis.entropy.StateHistogram`); the height of the body is averaged.

Stepping: :class:`SweepRecorder` advances all chains one sweep at a time. On the CPU with a
built-in environment it runs a kernel session (:mod:`torch_ising.backends.sessions`), which
keeps the chains' arrays and calls the compiled numba kernel on them, one call per sweep on one
numba thread. The public
:func:`~torch_ising.embodied_sweep.run_embodied_sweeps` with ``n_sweeps=1`` is correct too but
pays per call a tensor-to-array conversion, an environment probe and a numba parallel-region
launch: ~2 ms per call on an idle 2-core machine (30 chains), up to ~25 ms when other processes
load the cores (the launch waits for descheduled threads). Measured here (sweeps/s of the
whole batch, idle machine): Mountain Car N_h = 4, 1010 chains: public loop 192, recorder 2862
(7502 unrecorded, 200 sweeps per call); 30 chains: 488 vs 58807; Acrobot N_h = 64, 1010
chains: 289 vs 359. Under load the public loop fell to 38-72 sweeps/s. On a GPU with the
numba-cuda package the recorder launches the numba-cuda kernel the same way on device tensors
(same seeding, so the same chain streams as the CPU kernel; checked under numba's CUDA
simulator). Otherwise (``backend="auto"`` with a user environment, or CUDA without
numba-cuda) the recorder calls ``run_embodied_sweeps(..., n_sweeps=1, backend=...)``, and its
``path`` says "loop"; an explicit "numba" / "numba-cuda" that cannot run the chains is an
error, never a silent change of path.

Histograms in the kernel (default on the kernel path, ``record_beta_sweep(...,
kernel_histograms=True)``): the kernel itself counts the codes of every group of <= 16 units
into dense (B, 2^k) tables (a larger group too while the tables fit ``KERNEL_DENSE_BYTES``:
Zipf's full state up to N = 23 for 10 agents), sums the height, and writes the code words of at
most one remaining group into a (chunk, B, W) array counted afterwards by a sparse
:class:`StateHistogram`; ``config.chunk`` sweeps per call on numba's threads. Same seed, same
chain streams and the same counts as the sweep-by-sweep path (``histograms`` "kernel" vs
"torch" in the result); the height sums differ only by float rounding order.

Defaults (the paper's protocol): 101 betas log-spaced over [0.1, 10], 10^6 recorded sweeps,
reset every 5 * 10^4. Hidden units are histogrammed for N_h <= 16 (2^16 states), the full
state for N <= 16; sensors and motors always.

Files: one ``DIR/nhNN.npz`` per size (atomic), holding ``betas`` (K,), ``names`` (A,),
``mean_height`` (A, K), and per group g ``entropy_<g>`` (A, K) plug-in entropy in nats,
``entropy_per_unit_<g>`` (A, K) = H / n_units(g), ``n_states_<g>`` (A, K) distinct states seen,
``miller_madow_<g>`` (A, K); settings record the protocol. A size whose file exists with the same
settings is not recomputed (:func:`run_beta_sweeps`).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.analysis.entropy import (StateHistogram, counts_from_table, miller_madow_entropy,
                              pack_states, plugin_entropy)
from torch_ising.analysis.splines import DEFAULT_SMOOTHING, heat_capacity_from_entropy, susceptibility
from torch_ising.backends.sessions import (SESSION_BACKENDS, CudaKernelSession, KernelSession,
                                           open_session)
from torch_ising.embodied_sweep import Embodiment, run_embodied_sweeps
from torch_ising.glauber import random_state
from torch_ising.io import load_npz, save_npz_atomic, settings_of
from torch_ising.params import IsingParams

__all__ = ["SweepConfig", "SweepRecorder", "unit_groups", "log_betas", "record_beta_sweep",
           "BetaSweepResult", "run_beta_sweeps", "sweep_path", "load_sweep", "curves",
           "zipf_counts", "trajectories", "load_agents", "single_numba_thread",
           "noise_scaled_smoothing",
           "GROUPS", "MAX_DENSE_UNITS", "KERNEL_DENSE_BYTES"]

GROUPS = ("hidden", "sensors", "motors", "all")
# Histogram a group only up to 2^16 states per chain: the paper's limit for the hidden units.
MAX_DENSE_UNITS = 16
# On the kernel path a larger group (Zipf's full state) is still counted in a dense table when
# the table (chains x 2^units x 8 bytes) fits this budget: a Zipf run of N = 22 units (N_h =
# 16), 10 chains, takes 336 MB. A sparse histogram of the kernel's codes does the rest.
KERNEL_DENSE_BYTES = 1 << 30
FORMAT = "torch-ising beta sweep v1"


def log_betas(count: int = 101, beta_min: float = 0.1, beta_max: float = 10.0) -> np.ndarray:
    """(count,) betas log-spaced over [beta_min, beta_max] (SPEC 5: 101 over [0.1, 10])."""
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count must be an int >= 1, got {count!r}")
    if not (0 < beta_min <= beta_max) or not math.isfinite(beta_max):
        raise ValueError(f"need 0 < beta_min <= beta_max, got {beta_min}, {beta_max}")
    return np.logspace(math.log10(beta_min), math.log10(beta_max), int(count))


@dataclass(frozen=True)
class SweepConfig:
    """The protocol of a beta sweep (SPEC 5); defaults are the paper's.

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


# ----- stepping ---------------------------------------------------------------------------
class SweepRecorder:
    """B embodied chains advanced one sweep at a time, state readable after every sweep.

    Args:
        params: (B, N) fields, (B, N, N) couplings.
        beta: (B,) inverse temperatures.
        embodiment: the environment.
        generator: drives resets (and every draw of the fallback path); its device is the
            chains' device.
        backend: "auto" (a kernel session of :mod:`torch_ising.backends.sessions` when the
            chains' device has one that can run the embodiment: numba on CPU, numba-cuda on a
            GPU; else the loop), "numba" / "numba-cuda" (that kernel; an error when it cannot
            run the embodiment), or another backend name of :func:`run_embodied_sweeps` to
            force the loop path.

    Attributes after :meth:`reset`: ``state`` (B, N), ``env_state`` (B, D) tensors (on the
    kernel path they share memory with the kernel's arrays: copy before keeping them).
    ``path`` is "kernel" or "loop".
    """

    def __init__(self, params: IsingParams, beta: torch.Tensor, embodiment: Embodiment,
                 generator: torch.Generator, backend: str = "auto") -> None:
        if not isinstance(params, IsingParams):
            raise TypeError(f"params must be IsingParams, got {type(params).__name__}")
        beta = torch.as_tensor(beta, dtype=params.dtype, device=params.device)
        if beta.shape != (params.batch_size,):
            raise ValueError(f"beta must have shape ({params.batch_size},), got "
                             f"{tuple(beta.shape)}")
        self.params, self.beta, self.embodiment = params, beta, embodiment
        self.generator, self.backend = generator, backend
        self.path = "loop"
        self._kernel = None
        self.state = self.env_state = self.field = None

    def reset(self) -> None:
        """Random spins and the environment's random start (drawn from the generator)."""
        b, n = self.params.batch_size, self.params.n_units
        state = random_state(b, n, self.generator, self.params.dtype)
        env = self.embodiment.reset(b, self.generator, self.params.dtype)
        field = self.embodiment.input_field(env, n)
        self._kernel = None
        if self.backend in ("auto",) + SESSION_BACKENDS:
            self._kernel = open_session(self.backend, self.params, self.beta, self.embodiment,
                                        state, env, field, self.generator)
            if self._kernel is None and self.backend != "auto":
                raise ValueError(f"backend {self.backend!r} cannot run embodiment "
                                 f"{self.embodiment.name!r} on {state.device} (no kernel form "
                                 f"of its environment there); use backend='auto' or 'torch'")
        if self._kernel is not None:
            self.path = "kernel"
            self.state, self.env_state = self._kernel.state, self._kernel.env_state
            self.field = None
        else:
            self.path = "loop"
            self.state, self.env_state, self.field = state, env, field

    def sweep(self) -> None:
        """Advance every chain by one embodied sweep."""
        if self.state is None:
            raise ValueError("call reset() before sweep()")
        if self._kernel is not None:
            self._kernel.step()
            return
        self.state, self.env_state, self.field = run_embodied_sweeps(
            self.state, self.env_state, self.field, self.params, self.beta, self.generator, 1,
            self.embodiment, backend=self.backend)


def _code_weights(groups: dict[str, tuple[int, ...]], n_units: int,
                  device: torch.device) -> torch.Tensor:
    """(N, G) float64 with code_g = sum_j [s_j > 0] W[j, g]: the codes of
    :func:`torch_ising.analysis.entropy.pack_states` (first unit of a group is the most significant bit),
    as one matmul. Exact: groups have <= 52 units, codes below float64's 2^53."""
    w = torch.zeros(n_units, len(groups), dtype=torch.float64, device=device)
    for col, units in enumerate(groups.values()):
        for pos, unit in enumerate(units):
            w[unit, col] += 2.0 ** (len(units) - 1 - pos)
    return w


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
        path: "kernel" or "loop" (see :class:`SweepRecorder`).
        counts: group -> (A*K, M) zero-padded counts, only when ``keep_counts``.
        histograms: who packed and counted the states: "kernel" (inside the numba kernel) or
            "torch" (states copied out every sweep); "" when loaded from a file.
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
    ``groups``: name -> unit indices (default :func:`unit_groups`). Returns
    :class:`BetaSweepResult` with (A, K) arrays (row a, column k: agent a at betas[k]).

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
    rec = SweepRecorder(chains, beta, embodiment, generator, backend=config.backend)
    hists = {g: StateHistogram(a * k, len(u)) for g, u in groups.items()}
    # groups up to 52 units: one matmul gives every code; larger ones use pack_states
    small = {g: u for g, u in groups.items() if len(u) <= 52}
    large = {g: torch.as_tensor(u, dtype=torch.int64, device=params.device)
             for g, u in groups.items() if len(u) > 52}
    weights = _code_weights(small, n, params.device)            # (N, G_small)
    sum_height = torch.zeros(a * k, dtype=torch.float64, device=params.device)
    done = 0
    buf_s = torch.empty(config.chunk, a * k, n, dtype=params.dtype, device=params.device)
    buf_e: torch.Tensor | None = None
    dense_groups = {g: u for g, u in groups.items() if len(u) <= MAX_DENSE_UNITS}
    big_groups = {g: u for g, u in groups.items() if len(u) > MAX_DENSE_UNITS}
    # the kernel counts big groups densely too while the tables fit the memory budget
    for g in sorted(big_groups, key=lambda g: len(big_groups[g])):
        width = sum(2 ** len(u) for u in dense_groups.values()) + 2 ** len(big_groups[g])
        if len(big_groups[g]) <= 30 and 8 * a * k * width <= KERNEL_DENSE_BYTES:
            dense_groups[g] = big_groups.pop(g)
    khist = None
    if kernel_histograms and len(big_groups) <= 1 and params.device.type in ("cpu", "cuda"):
        try:
            khist = _KernelHistograms(dense_groups, big_groups, a * k, config.chunk)
        except ImportError:  # no numba: the torch path packs the states
            khist = None
    start = time.perf_counter()
    with tqdm(total=config.sweeps, disable=not progress, desc=desc, unit="sweep",
              leave=False) as bar:
        while done < config.sweeps:
            rec.reset()
            segment = min(config.reset_every, config.sweeps - done)
            if khist is not None and rec.path == "kernel" and rec._kernel.height_ok:
                khist.record(rec._kernel, config.warmup, segment, bar)
                done += segment
                continue
            if khist is not None and khist.used:
                # a later reset's environment probe refused the kernel: the counts so far
                # cannot be merged with the torch path's, so stop rather than mix paths
                raise ValueError("the numba kernel refused an environment state after a "
                                 "reset; rerun with kernel_histograms=False")
            khist = None
            for _ in range(config.warmup):
                rec.sweep()
            left = segment
            while left > 0:
                t = min(config.chunk, left)
                if buf_e is None or buf_e.shape[2] != rec.env_state.shape[1]:
                    buf_e = torch.empty(config.chunk, a * k, rec.env_state.shape[1],
                                        dtype=rec.env_state.dtype, device=params.device)
                for i in range(t):
                    rec.sweep()
                    buf_s[i].copy_(rec.state)
                    buf_e[i].copy_(rec.env_state)
                s = buf_s[:t].transpose(0, 1)                   # (B, t, N)
                env = buf_e[:t].reshape(-1, buf_e.shape[2])      # (t * B, D)
                sum_height += embodiment.height(env).reshape(t, a * k).to(torch.float64).sum(0)
                codes = ((s > 0).to(torch.float64) @ weights).to(torch.int64)  # (B, t, G)
                for col, g in enumerate(small):
                    hists[g].update(codes[:, :, col:col + 1])
                for g, idx in large.items():
                    hists[g].update(pack_states(s.index_select(2, idx)))
                left -= t
                bar.update(t)
            done += segment
    wall = time.perf_counter() - start
    histograms = "torch"
    if khist is not None and khist.used:
        histograms = "kernel"
        sum_height = khist.sum_height
        hist_counts = khist.counts()
    else:
        hist_counts = {g: hist.counts for g, hist in hists.items()}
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
                           (sum_height / config.sweeps).reshape(a, k).cpu().numpy(),
                           out_h, out_mm, out_n, {g: len(u) for g, u in groups.items()},
                           config.sweeps * a * k / wall if wall > 0 else float("nan"),
                           rec.path, counts if keep_counts else None, histograms)


class _KernelHistograms:
    """State recording inside the numba kernel (``run_kernel``'s ``do_hist`` / ``do_codes``):
    dense counts of the ``dense`` groups, per-sweep codes of at most one ``big`` group (counted
    by a sparse :class:`StateHistogram` after every call), heights summed by the kernel."""

    def __init__(self, dense: dict[str, tuple[int, ...]], big: dict[str, tuple[int, ...]],
                 batch: int, chunk: int) -> None:
        from torch_ising.backends.numba_cpu import HistogramLayout
        self.dense_names = list(dense)
        self.layout = HistogramLayout(list(dense.values()))
        self.big_name = next(iter(big), None)
        units = big.get(self.big_name, ())
        self.code_units = np.asarray(units, dtype=np.int64)
        self.big_hist = StateHistogram(batch, len(units)) if units else None
        self.batch, self.chunk = batch, chunk
        # allocated on first use, where the kernel's arrays live: the fallback needs none
        self.table = self.codes = self.sum_height = self.max_height = None
        self.used = False

    def record(self, kernel: "KernelSession | CudaKernelSession", warmup: int, sweeps: int,
               bar) -> None:
        """``warmup`` unrecorded then ``sweeps`` recorded sweeps of ``kernel``'s chains."""
        if not self.used:
            self.used = True
            # arrays the kernel does not use (no dense group, no big group) get one element:
            # a device array may not be empty
            self.table = kernel.zeros((self.batch, self.layout.width) if self.layout.width
                                      else (1, 1), torch.int64)
            n_words = -(-len(self.code_units) // 63)
            self.codes = kernel.zeros((self.chunk, self.batch, n_words) if n_words
                                      else (1, 1, 1), torch.int64)
            self.sum_height = kernel.zeros((self.batch,), torch.float64)
            self.max_height = kernel.zeros((self.batch,), torch.float64).fill_(-math.inf)
            # the kernel reads the layout from its own memory too
            self._layout = tuple(
                kernel.array(kernel.zeros(x.shape, torch.int64).copy_(torch.from_numpy(x))
                             if x.size else kernel.zeros((1,) * x.ndim, torch.int64))
                for x in (self.layout.units, self.layout.sizes, self.layout.offsets,
                          self.code_units))
        if warmup:
            kernel.call(warmup)
        units, sizes, offsets, code_units = self._layout
        recording = (len(self.dense_names) > 0, units, sizes, offsets,
                     kernel.array(self.table), self.big_hist is not None, code_units,
                     kernel.array(self.codes))
        left = sweeps
        while left > 0:
            t = min(self.chunk, left)
            kernel.call(t, self.sum_height, self.max_height, recording)
            if self.big_hist is not None:
                self.big_hist.update(self.codes[:t].transpose(0, 1).contiguous())
            left -= t
            bar.update(t)

    def counts(self) -> dict[str, torch.Tensor]:
        """group -> (B, K) compacted counts (as ``StateHistogram.counts``)."""
        out = {g: counts_from_table(c).counts
               for g, c in zip(self.dense_names, self.layout.split(self.table))}
        if self.big_hist is not None:
            out[self.big_name] = self.big_hist.counts
        return out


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
    """Read a ``nhNN.npz`` written by :func:`run_beta_sweeps`."""
    data = load_npz(path, required=("betas", "names", "mean_height", "n_hidden"),
                    real=("betas", "mean_height", "n_hidden"))
    s = settings_of(data)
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
        agents_by_size: N_h -> :class:`~torch_ising.agents.EmbodiedAgents`, or a callable
            returning them (called only for sizes that must be computed).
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
            theirs = {k: found.get(k) for k in settings}
            if theirs != settings:
                raise ValueError(f"{path} was written with other settings ({theirs} vs "
                                 f"{settings}); use another folder")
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


def _derivative(fn, betas: np.ndarray, y: np.ndarray, smoothing) -> np.ndarray:
    if isinstance(smoothing, str):
        if smoothing != "auto":
            raise ValueError(f"smoothing must be a float, None or 'auto', got {smoothing!r}")
        s = noise_scaled_smoothing(y)
        return np.stack([fn(betas, row, float(si)) for row, si in zip(y, s)])
    return fn(betas, y, smoothing)


def curves(result: BetaSweepResult, group: str = "hidden",
           smoothing: float | str | None = DEFAULT_SMOOTHING) -> dict[str, np.ndarray]:
    """Per-unit entropy, heat capacity, mean height and susceptibility curves, (A, K) each.

    C = -beta dH/dbeta of the per-unit entropy and chi_y = beta d<y>/dbeta of the mean height,
    by :mod:`torch_ising.analysis.splines`. ``smoothing``: splrep's s applied to every curve (default 1.0,
    the paper's, on the per-unit entropy and on <y>), None (scipy's default: interpolation),
    or "auto" (:func:`noise_scaled_smoothing`, per curve). Keys: ``betas`` (K,), ``entropy``,
    ``heat_capacity`` (absent when ``group`` was not recorded), ``height``,
    ``susceptibility``.
    """
    out = {"betas": result.betas, "height": result.mean_height,
           "susceptibility": _derivative(susceptibility, result.betas, result.mean_height,
                                         smoothing)}
    if group in result.entropy:
        h = result.entropy_per_unit(group)
        out["entropy"] = h
        out["heat_capacity"] = _derivative(heat_capacity_from_entropy, result.betas, h,
                                           smoothing)
    return out


# ----- long runs at one beta: Zipf counts and trajectories ----------------------------------
def zipf_counts(agents: Any, sweeps: int, reset_every: int = 5 * 10 ** 4, beta: float = 1.0,
                seed: int = 0, warmup: int = 0, progress: bool = False) -> list[np.ndarray]:
    """Counts of every full network state visited by each agent at ``beta`` (paper Fig. 6).

    ``agents``: :class:`~torch_ising.agents.EmbodiedAgents` (A agents). Network and
    environment reset every ``reset_every`` sweeps (as in training). Returns A arrays of
    positive counts (M_a,), unordered.
    """
    cfg = SweepConfig(n_betas=1, beta_min=beta, beta_max=beta, sweeps=sweeps,
                      reset_every=reset_every, warmup=warmup, seed=seed, chunk=2048)
    gen = torch.Generator(device=agents.params.device).manual_seed(
        (seed * 1_000_003 + agents.n_hidden) % 2 ** 63)
    res = record_beta_sweep(agents.params, agents.embodiment, [beta], cfg, gen,
                            groups={"all": tuple(range(agents.n_units))}, keep_counts=True,
                            progress=progress, desc=f"zipf {agents.env} N_h={agents.n_hidden}")
    counts = res.counts["all"].cpu().numpy()
    return [row[row > 0] for row in counts]


class single_numba_thread:
    """Context manager: numba's parallel regions on one thread (restored on exit).

    The public sweep API launches a parallel region per call; on a loaded 2-core machine the
    launch costs up to ~25 ms, which dominates calls of one sweep (rollouts recording every
    sweep: 14 ms vs 2.1 ms per sweep of one N_h = 64 agent, measured under load).
    """

    def __enter__(self) -> "single_numba_thread":
        try:
            import numba
            self._numba, self._threads = numba, numba.get_num_threads()
            numba.set_num_threads(1)
        except ImportError:
            self._numba = None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._numba is not None:
            self._numba.set_num_threads(self._threads)


def trajectories(agents: Any, betas: Sequence[float], n_sweeps: int, agent_index: int = 0,
                 seed: int = 0, record_every: int = 1, backend: str = "auto"
                 ) -> dict[float, np.ndarray]:
    """One agent's environment states (T, D) at each beta, via :func:`torch_ising.rollout.rollout`.

    Each beta starts from the same seed (random spins, the environment's random start).
    """
    from torch_ising.rollout import rollout

    one = agents.to()  # shallow copy
    one.params = agents.params.select([agent_index])
    one.references = agents.references[agent_index:agent_index + 1]
    one.m_target = agents.m_target[agent_index:agent_index + 1]
    one.names = [agents.names[agent_index]]
    out = {}
    with single_numba_thread():
        for beta in betas:
            gen = torch.Generator(device=agents.params.device).manual_seed(int(seed))
            r = rollout(one, n_sweeps, beta=float(beta), generator=gen,
                        record_every=record_every, backend=backend)
            out[float(beta)] = r.env_states[:, 0].detach().cpu().numpy()
    return out


def load_agents(source: str | os.PathLike, env: str, n_hidden: int, authors: bool = False
                ) -> Any:
    """Agents of one size: ours from ``source/nhNN-agent*.npz`` (``torch-ising train``
    output), or the authors' from their data folder (``EmbodiedAgents.from_authors``)."""
    from torch_ising.agents import EmbodiedAgents

    if authors:
        return EmbodiedAgents.from_authors(source, env, n_hidden=n_hidden)
    files = sorted(Path(source).glob(f"nh{int(n_hidden):02d}-agent*.npz"),
                   key=lambda p: int(p.stem.split("agent")[-1]))
    if not files:
        raise FileNotFoundError(f"{source}: no nh{int(n_hidden):02d}-agent*.npz files")
    return EmbodiedAgents.load(files, env=env)
