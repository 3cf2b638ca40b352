"""CPU backends compiled with numba, behind the functional API of
[`torch_ising.sampler.rules.glauber`][] and [`torch_ising.sampler.rules.embodied`][].

Registered as ``"numba"`` (the ``"auto"`` choice on CPU), implementing the ``"glauber"``
and ``"embodied"`` rules of [`torch_ising.sampler.core.run`][]. Chains run in parallel threads; each
chain draws its own random numbers (xoshiro256** seeded from one draw of the torch generator per
call), so a seed gives the same result whatever the thread count. The streams differ from the
torch backend's; [`numba_sweeps_with_randomness`][] and
[`numba_embodied_sweeps_with_randomness`][] take the eager path's draws instead, to check the
kernel trajectory for trajectory.

The kernel works in float64 and returns tensors of the inputs' dtypes. CUDA tensors are refused
here; [`torch_ising.sampler.backends.numba_cuda`][] runs the same kernel algorithm on the GPU.
"""

from __future__ import annotations

import contextlib

import numba
import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.sampler.kernel_body import KernelForm
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.sampler.statistics import BehaviourStatistics
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.sampler.backends._rng import seed_states
from torch_ising.sampler.backends.histogram_layout import HistogramLayout
from torch_ising.sampler.backends._sweep_kernels import run_kernel

__all__ = ["numba_backend", "numba_embodied_backend", "numba_sweeps_with_randomness",
           "numba_embodied_sweeps_with_randomness", "kernel_environment", "LOCAL_FIELD",
           "HistogramLayout", "NO_RECORDING"]

# How the kernel gets sum_j J_ij s_j: "incremental" (update on flips) or "dot" (recompute).
# The local-field table of benchmarks/bench_sweeps.py measures both: incremental won at
# N = 10 and 70 (isolated and embodied).
LOCAL_FIELD = "incremental"

_EMPTY_F1 = np.zeros(0)
_EMPTY_F2 = np.zeros((0, 0))
_EMPTY_F3 = np.zeros((0, 0, 0))
_EMPTY_I1 = np.zeros(0, dtype=np.int64)
_EMPTY_I2 = np.zeros((0, 0), dtype=np.int64)
_EMPTY_I3 = np.zeros((0, 0, 0), dtype=np.int64)


def _f64(x: torch.Tensor) -> np.ndarray:
    """A contiguous float64 numpy copy-if-needed of a tensor (no copy when already so on CPU)."""
    return np.ascontiguousarray(x.detach().to(torch.float64).cpu().numpy())


def _check_cpu(*tensors: torch.Tensor | None) -> None:
    for t in tensors:
        if t is not None and t.device.type != "cpu":
            raise ValueError(f"the numba backend runs on CPU tensors, got a tensor on {t.device}")


def _seed(generator: torch.Generator, batch: int) -> np.ndarray:
    # One torch draw per call: the run is a deterministic function of the generator state.
    seed = int(torch.randint(0, 2**62, (1,), generator=generator, device=generator.device))
    return seed_states(seed, batch)


def _local_field_flag(local_field: str | None) -> bool:
    name = LOCAL_FIELD if local_field is None else local_field
    if name not in ("incremental", "dot"):
        raise ValueError(f"local_field must be 'incremental' or 'dot', got {name!r}")
    return name == "incremental"


class _Accumulators:
    """Kernel-side sums for the optional SweepStatistics / BehaviourStatistics.

    The sums are torch tensors on ``device`` (unused ones empty); `arrays` hands them to
    a kernel through ``convert`` (numpy views here, device arrays for the CUDA backend).
    """

    def __init__(self, batch: int, n: int, statistics: SweepStatistics | None,
                 behaviour: BehaviourStatistics | None,
                 device: torch.device | str = "cpu") -> None:
        def zeros(use: bool, *shape: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
            return torch.zeros(shape if use else (0,) * len(shape), dtype=dtype, device=device)

        self.statistics, self.behaviour = statistics, behaviour
        self.do_stats = statistics is not None
        self.do_corr = self.do_stats and statistics.sum_ss is not None
        # Spin sums are exact integer counts in the kernel.
        self.sum_s = zeros(self.do_stats, batch, n, dtype=torch.int64)
        self.sum_ss = zeros(self.do_corr, batch, n, n, dtype=torch.int64)
        self.e_shift = zeros(self.do_stats, batch)
        self.sum_e = zeros(self.do_stats, batch)
        self.sum_e2 = zeros(self.do_stats, batch)
        self.do_behaviour = behaviour is not None
        self.sum_height = zeros(self.do_behaviour, batch)
        self.max_height = zeros(self.do_behaviour, batch).fill_(-torch.inf)

    def fold(self, count: int) -> None:
        """Hand the sums of ``count`` sweeps to the statistics objects."""
        if count <= 0:
            return
        if self.do_stats:
            sum_ss = None
            if self.do_corr:
                # The kernel fills i < j only; mirror it and put count on the diagonal.
                upper = self.sum_ss.to(torch.float64)
                sum_ss = upper + upper.transpose(1, 2)
                sum_ss.diagonal(dim1=1, dim2=2).fill_(float(count))
            self.statistics.merge_sums(count, self.sum_s.to(torch.float64), sum_ss,
                                       self.e_shift, self.sum_e, self.sum_e2)
        if self.do_behaviour:
            self.behaviour.merge_sums(count, self.sum_height, self.max_height)

    def arrays(self, convert) -> tuple:
        """The kernel's accumulator arguments (``do_stats`` ... ``max_height``)."""
        c = convert
        return (self.do_stats, self.do_corr, c(self.sum_s), c(self.sum_ss), c(self.e_shift),
                c(self.sum_e), c(self.sum_e2), self.do_behaviour, c(self.sum_height),
                c(self.max_height))

    def args(self) -> tuple:
        return self.arrays(torch.Tensor.numpy) + NO_RECORDING


# The kernel's trailing state-recording arguments, switched off (see run_kernel).
NO_RECORDING = (False, _EMPTY_I2, _EMPTY_I1, _EMPTY_I1, _EMPTY_I2, False, _EMPTY_I1,
                _EMPTY_I3)


def _clamped_array(clamped: torch.Tensor | None, n: int) -> np.ndarray:
    if clamped is None:
        return np.zeros(n, dtype=np.bool_)
    return np.ascontiguousarray(clamped.detach().cpu().numpy().astype(np.bool_))


def _chunks(n_sweeps: int, progress: bool):
    """Sweep counts per kernel call: one call, or ~100 behind a progress bar. The chains' RNG
    states carry over between calls, so the trajectory does not depend on ``progress``."""
    if not progress or n_sweeps < 2:
        if n_sweeps:
            yield n_sweeps
        return
    size = max(1, n_sweeps // 100)
    with tqdm(total=n_sweeps, desc="sweeps", leave=False) as bar:
        for start in range(0, n_sweeps, size):
            step = min(size, n_sweeps - start)
            yield step
            bar.update(step)


def _drive(s, J, h, I, two_beta, clamped, n_sweeps, rng, given, order, uniforms, incremental,
           env, e, sensors, motors, statistics, behaviour, progress):
    """Run the kernel over ``n_sweeps`` (in chunks if ``progress``), folding the sums."""
    b, n = s.shape
    packed = _EMPTY_F1 if env is None else env.packed
    done = 0
    run = run_kernel if env is None else env.run  # the body's generated kernel
    for size in _chunks(n_sweeps, progress):
        acc = _Accumulators(b, n, statistics, behaviour)
        with _threads_for(b * n * size if b > 1 else 0):
            run(s, J, h, I, two_beta, clamped, size, rng, given,
                order[done:done + size] if given else order,
                uniforms[done:done + size] if given else uniforms, incremental,
                env is not None, e, packed, sensors, motors, *acc.args())
        acc.fold(size)
        done += size


# Below this many unit updates (~2 ms of one core) a call runs on one thread: waking numba's
# other threads costs ~0.05 ms on an idle machine but up to ~25 ms when other processes hold
# the cores, more than a small call can gain (one-sweep calls of 10 chains at N = 70 under
# load: 8.0 ms on 2 threads, 0.5 ms on 1). Chains draw their own streams, so the result is
# the same on any number of threads.
SMALL_CALL_UPDATES = 100_000


@contextlib.contextmanager
def _threads_for(updates: int):
    """numba's thread count for a kernel call of ``updates`` unit updates, restored after."""
    if updates >= SMALL_CALL_UPDATES:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _isolated(state, params, beta, field, clamped, n_sweeps, rng, given, order, uniforms,
              statistics, local_field, progress=False):
    _check_cpu(state, params.h, field)
    b, n = state.shape
    s = _f64(state).copy()
    I = np.zeros((b, n)) if field is None else _f64(field).copy()
    _drive(s, _f64(params.J), _f64(params.h), I, _f64(2.0 * beta.to(torch.float64)),
           _clamped_array(clamped, n), n_sweeps, rng, given, order, uniforms,
           _local_field_flag(local_field), None, _EMPTY_F2, _EMPTY_I1, _EMPTY_I1, statistics,
           None, progress)
    return torch.from_numpy(s).to(state.dtype)


def numba_backend(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                  generator: torch.Generator, n_sweeps: int, field: torch.Tensor | None,
                  clamped: torch.Tensor | None, statistics: SweepStatistics | None,
                  progress: bool = False, local_field: str | None = None) -> torch.Tensor:
    """The ``"numba"`` sweep backend (the ``"glauber"`` rule; signature of
    [`torch_ising.sampler.registry.Backend.rules`][]).

    state (B, N), beta (B,), field (B, N) or None, clamped (N,) bool or None. One kernel call
    runs all ``n_sweeps`` (``progress``: ~100 calls behind a tqdm bar, same trajectory).
    """
    if n_sweeps == 0:
        return state.clone()
    rng = _seed(generator, state.shape[0])
    return _isolated(state, params, beta, field, clamped, n_sweeps, rng, False, _EMPTY_I3,
                     _EMPTY_F3, statistics, local_field, progress)


def _given_draws(order: torch.Tensor, uniforms: torch.Tensor, b: int, slots: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    if order.ndim == 2:
        order, uniforms = order.unsqueeze(0), uniforms.unsqueeze(0)
    if order.ndim != 3 or order.shape[1:] != (b, slots) or uniforms.shape != order.shape:
        raise ValueError(f"order and uniforms must have shape ({b}, {slots}) or (T, {b}, "
                         f"{slots}), got {tuple(order.shape)} and {tuple(uniforms.shape)}")
    o = np.ascontiguousarray(order.detach().cpu().numpy().astype(np.int64))
    if o.size and (np.sort(o, axis=2) != np.arange(slots)).any():
        raise ValueError(f"every order row must be a permutation of 0..{slots - 1}")
    return o, _f64(uniforms)


def numba_sweeps_with_randomness(state: torch.Tensor, params: IsingParams,
                                 beta: torch.Tensor | float, order: torch.Tensor,
                                 uniforms: torch.Tensor, field: torch.Tensor | None = None,
                                 clamped: torch.Tensor | None = None,
                                 statistics: SweepStatistics | None = None,
                                 local_field: str | None = None) -> torch.Tensor:
    """The kernel driven by given draws, as
    [`torch_ising.sampler.rules.glauber.sweep_with_randomness`][].

    order (B, N) int64 / uniforms (B, N) for one sweep, or (T, B, N) for T sweeps in a row.
    ``statistics`` (optional) takes the state after every sweep. Returns the state (B, N) after
    the sweeps; the inputs are not modified.
    """
    b, n = state.shape
    beta = torch.as_tensor(beta, dtype=torch.float64).expand(b)
    o, u = _given_draws(order, uniforms, b, n)
    rng = np.zeros((b, 4), dtype=np.uint64)
    return _isolated(state, params, beta, field, clamped, o.shape[0], rng, True, o, u,
                     statistics, local_field)


# ----- embodied ----------------------------------------------------------------------------
class KernelEnvironment:
    """What the kernels need to run an Embodiment's body (see [`kernel_environment`][]).

    ``form``: the embodiment's [`KernelForm`][torch_ising.sampler.kernel_body.KernelForm];
    ``packed``: its constants, float64 (P,); ``kernels``: the body's generated kernels
    ([`body_kernels.body_kernels`][]: ``run_kernel``, ``run_chain``, ``run_lanes``);
    ``run``: the one-chain CPU kernel."""

    def __init__(self, form: KernelForm) -> None:
        from torch_ising.sampler.backends.body_kernels import body_kernels
        self.form = form
        self.packed = np.array(form.constants, dtype=np.float64)
        self.kernels = body_kernels(form.body)
        self.run = self.kernels.run_kernel


def kernel_environment(embodiment: Embodiment, env_state: torch.Tensor
                       ) -> KernelEnvironment | None:
    """The compiled form of ``embodiment``'s body for the kernels, or None when it has none
    (``embodiment.kernel`` is None) or the form does not fit the chains: env_state (B, D) of
    another D than the form's, or another number of sensor units than its sensors write.

    The form is not checked against the embodiment's torch callables here (the parity check,
    ``torch_ising.envs.check_kernel_body``, does that once per body).
    """
    form = embodiment.kernel
    if form is None:
        return None
    if env_state.ndim != 2 or env_state.shape[1] != form.state_dim \
            or len(embodiment.sensor_units) != form.n_sensors \
            or len(embodiment.motor_units) < 1:
        return None
    return KernelEnvironment(form)


def _embodied(state, env_state, field, params, beta, n_sweeps, embodiment, env, rng, given,
              order, uniforms, statistics, behaviour, local_field, progress=False):
    _check_cpu(state, env_state, field, params.h)
    b, n = state.shape
    s = _f64(state).copy()
    I = _f64(field).copy()
    e = _f64(env_state).copy()
    _drive(s, _f64(params.J), _f64(params.h), I, _f64(2.0 * beta.to(torch.float64)),
           np.zeros(n, dtype=np.bool_), n_sweeps, rng, given, order, uniforms,
           _local_field_flag(local_field), env, e,
           np.asarray(embodiment.sensor_units, dtype=np.int64),
           np.asarray(embodiment.motor_units, dtype=np.int64), statistics, behaviour, progress)
    return (torch.from_numpy(s).to(state.dtype), torch.from_numpy(e).to(env_state.dtype),
            torch.from_numpy(I).to(field.dtype))


def numba_embodied_backend(state: torch.Tensor, env_state: torch.Tensor, field: torch.Tensor,
                           params: IsingParams, beta: torch.Tensor, generator: torch.Generator,
                           n_sweeps: int, embodiment: Embodiment,
                           statistics: SweepStatistics | None,
                           behaviour: BehaviourStatistics | None, progress: bool = False,
                           local_field: str | None = None):
    """The ``"numba"`` embodied backend (the ``"embodied"`` rule; signature of
    [`torch_ising.sampler.registry.Backend.rules`][]).

    Returns (state (B, N), env_state (B, D), field (B, N)), or NotImplemented when the
    embodiment has no compiled form (``kernel``) or the tensors are not on the CPU.
    """
    if state.device.type != "cpu":
        return NotImplemented
    env = kernel_environment(embodiment, env_state)
    if env is None:
        return NotImplemented
    if n_sweeps == 0:
        return state.clone(), env_state.clone(), field.clone()
    rng = _seed(generator, state.shape[0])
    return _embodied(state, env_state, field, params, beta, n_sweeps, embodiment, env, rng,
                     False, _EMPTY_I3, _EMPTY_F3, statistics, behaviour, local_field, progress)


def numba_embodied_sweeps_with_randomness(state: torch.Tensor, env_state: torch.Tensor,
                                          field: torch.Tensor, params: IsingParams,
                                          beta: torch.Tensor | float, order: torch.Tensor,
                                          uniforms: torch.Tensor, embodiment: Embodiment,
                                          statistics: SweepStatistics | None = None,
                                          behaviour: BehaviourStatistics | None = None,
                                          local_field: str | None = None):
    """The fused kernel driven by given draws, as ``embodied_sweep_with_randomness``.

    order / uniforms (B, N + 1) for one sweep or (T, B, N + 1) for T sweeps (slot N = env step).
    ``statistics`` / ``behaviour`` (optional) take every sweep. Returns (state, env_state,
    field); raises ValueError when the embodiment has no compiled form (``kernel``).
    """
    b, n = state.shape
    env = kernel_environment(embodiment, env_state)
    if env is None:
        raise ValueError(f"embodiment {embodiment.name!r} has no compiled form (kernel)")
    beta = torch.as_tensor(beta, dtype=torch.float64).expand(b)
    o, u = _given_draws(order, uniforms, b, n + 1)
    rng = np.zeros((b, 4), dtype=np.uint64)
    return _embodied(state, env_state, field, params, beta, o.shape[0], embodiment, env, rng,
                     True, o, u, statistics, behaviour, local_field)
