"""CUDA backends compiled with numba.cuda, behind the functional API of
[`torch_ising.sampler.rules.glauber`][] and [`torch_ising.sampler.rules.embodied`][].

Registered as ``"numba-cuda"`` (the ``"auto"`` choice for CUDA tensors when a device is
usable). One kernel launch runs every sweep of every chain, one chain per thread
(`_cuda_kernels`), with the environment step inside the sweep. The chains draw the same
xoshiro256** streams as the ``"numba"`` CPU backend, seeded the same way (one draw of the torch
generator per call), so both give the same trajectory up to the rounding of exp, cos and sin
(which can flip a spin whose uniform falls within rounding of its probability, and makes the
chaotic Acrobot drift apart over long runs). [`numba_cuda_sweeps_with_randomness`][] and
[`numba_cuda_embodied_sweeps_with_randomness`][] take the eager path's draws instead.

Tensors stay on the device: they are handed to the kernel zero-copy (``__cuda_array_interface__``)
and the kernel runs on torch's current stream. Work is in float64; results come back as tensors
of the inputs' dtypes and device. Under numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``, for
tests without a GPU) CPU tensors stand in for device ones.
"""

from __future__ import annotations

import contextlib
import importlib.util
import warnings

import numpy as np
import torch
from numba import cuda

from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.sampler.statistics import BehaviourStatistics
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.sampler.backends._cuda_kernels import (
    SIMULATOR,
    THREADS_PER_BLOCK,
    run_cuda_kernel,
    sweep_kernel_for,
)
from torch_ising.sampler.backends.numba_cpu import (
    _Accumulators,
    _chunks,
    _given_draws,
    _local_field_flag,
    _seed,
    kernel_environment,
)

__all__ = ["numba_cuda_backend", "numba_cuda_embodied_backend",
           "numba_cuda_sweeps_with_randomness", "numba_cuda_embodied_sweeps_with_randomness",
           "cuda_usable", "body_cuda_kernel", "compiles", "THREADS_PER_BLOCK"]


def cuda_usable() -> bool:
    """True when numba can launch on a real CUDA device (not the simulator) through the
    numba-cuda package: numba's own deprecated ``numba.cuda`` fails to compile ``min``/``max``
    inside the reused @njit physics (seen with numba 0.68)."""
    if SIMULATOR or importlib.util.find_spec("numba_cuda") is None:
        return False
    try:
        from numba.cuda.cudadrv import nvvm  # the kernel is compiled on first use: needs NVVM
        return bool(cuda.is_available()) and bool(nvvm.is_available())
    except Exception:  # a broken driver or toolkit: the eager path stays
        return False


def _check_device(*tensors: torch.Tensor | None) -> None:
    for t in tensors:
        if t is None:
            continue
        if SIMULATOR and t.device.type == "cpu":
            continue
        if t.device.type != "cuda":
            raise ValueError(f"the numba-cuda backend runs on CUDA tensors, got a tensor on "
                             f"{t.device}")


def _array(t: torch.Tensor):
    """The kernel's view of a contiguous tensor: zero-copy device array (numpy in the simulator)."""
    if t.device.type == "cpu":
        return t.numpy()
    # No sync: the kernel runs on the stream that produced the tensor (torch's current one).
    return cuda.as_cuda_array(t, sync=False)


def _f64(x: torch.Tensor, device: torch.device) -> torch.Tensor:
    """A contiguous float64 copy of ``x`` on ``device`` that the kernel may write."""
    return x.detach().to(device=device, dtype=torch.float64, copy=True).contiguous()


def _read_only_f64(x: torch.Tensor, device: torch.device) -> torch.Tensor:
    """Contiguous float64 on ``device``, copied only when needed (the kernel only reads it)."""
    return x.detach().to(device=device, dtype=torch.float64).contiguous()


class _Launch:
    """One backend call's device, stream and the kernel arguments it shares between chunks."""

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.cpu = device.type == "cpu"  # the simulator
        self._dummies: dict = {}

    def dummy(self, dtype: torch.dtype, ndim: int):
        """A one-element array for an unused argument of the kernel (typed like the used one)."""
        key = (dtype, ndim)
        if key not in self._dummies:
            self._dummies[key] = torch.zeros((1,) * ndim, dtype=dtype, device=self.device)
        return _array(self._dummies[key])

    @contextlib.contextmanager
    def context(self):
        """numba's context for the tensors' GPU, launching on torch's current stream."""
        if self.cpu:
            yield 0
            return
        index = self.device.index if self.device.index is not None else \
            torch.cuda.current_device()
        with cuda.gpus[index], warnings.catch_warnings():
            # small batches leave the GPU idle, which numba reports on every launch
            warnings.filterwarnings("ignore", message=".*[Gg]rid size.*")
            yield cuda.external_stream(torch.cuda.current_stream(self.device).cuda_stream)

    def rng(self, states: np.ndarray, stream):
        """The chains' xoshiro states (B, 4) uint64 on the device (kept there between chunks)."""
        return states if self.cpu else cuda.to_device(states, stream=stream)

    def no_recording(self) -> tuple:
        i1, i2, i3 = (self.dummy(torch.int64, k) for k in (1, 2, 3))
        return (False, i2, i1, i1, i2, False, i1, i3)


def _accumulator_arrays(launch: _Launch, acc: _Accumulators) -> tuple:
    """``acc``'s kernel arguments, with typed one-element dummies for the unused sums (so every
    call uses the one compiled kernel, and no empty tensor is handed to numba)."""
    def pick(use: bool, t: torch.Tensor):
        return _array(t) if use else launch.dummy(t.dtype, t.ndim)

    st, beh = acc.do_stats, acc.do_behaviour
    return (st, acc.do_corr, pick(st, acc.sum_s), pick(acc.do_corr, acc.sum_ss),
            pick(st, acc.e_shift), pick(st, acc.sum_e), pick(st, acc.sum_e2), beh,
            pick(beh, acc.sum_height), pick(beh, acc.max_height))


def _drive(launch: _Launch, s, J, h, I, two_beta, clamped, n_sweeps, rng_states, given, order,
           uniforms, incremental, env, e, sensors, motors, statistics, behaviour, progress):
    """Launch the kernel over ``n_sweeps`` (in chunks if ``progress``), folding the sums.

    Tensors s, J, h, I, two_beta, e (float64), clamped (bool), sensors / motors (int64) and,
    when ``given``, order (T, B, slots) int64 / uniforms (T, B, slots) float64, all contiguous
    on the launch's device (env, e, sensors, motors None for the isolated network);
    rng_states (B, 4) uint64 numpy.
    """
    b, n = s.shape
    done = 0
    with launch.context() as stream:  # every device array is made in the tensors' context
        f1, i1 = launch.dummy(torch.float64, 1), launch.dummy(torch.int64, 1)
        if env is None:
            packed, kernel = f1, None
            e_arr, sensor_arr, motor_arr = launch.dummy(torch.float64, 2), i1, i1
        else:
            packed = _array(_read_only_f64(torch.from_numpy(env.packed), launch.device))
            e_arr, sensor_arr, motor_arr = _array(e), _array(sensors), _array(motors)
            kernel = body_cuda_kernel(env)
        rng = launch.rng(rng_states, stream)
        arrays = (_array(s), _array(J), _array(h), _array(I), _array(two_beta),
                  _array(clamped))
        for size in _chunks(n_sweeps, progress):
            acc = _Accumulators(b, n, statistics, behaviour, device=launch.device)
            if given:
                o, u = _array(order[done:done + size]), _array(uniforms[done:done + size])
            else:
                o, u = launch.dummy(torch.int64, 3), launch.dummy(torch.float64, 3)
            run_cuda_kernel(*arrays, size, rng, given, o, u, incremental, env is not None,
                            e_arr, packed, sensor_arr, motor_arr,
                            *_accumulator_arrays(launch, acc), *launch.no_recording(),
                            stream=stream, kernel=kernel)
            acc.fold(size)
            done += size


def _int64(values, device: torch.device) -> torch.Tensor:
    return torch.as_tensor(np.asarray(values, dtype=np.int64), device=device).contiguous()


def _isolated(state, params, beta, field, clamped, n_sweeps, rng, given, order, uniforms,
              statistics, local_field, progress=False):
    _check_device(state, params.h, field)
    dev = state.device
    b, n = state.shape
    s = _f64(state, dev)
    I = torch.zeros(b, n, dtype=torch.float64, device=dev) if field is None else _f64(field, dev)
    clamp = (torch.zeros(n, dtype=torch.bool, device=dev) if clamped is None else
             clamped.detach().to(device=dev, dtype=torch.bool).contiguous())
    incremental = _local_field_flag(local_field)
    _drive(_Launch(dev), s, _read_only_f64(params.J, dev), _read_only_f64(params.h, dev), I,
           _f64(2.0 * beta.to(torch.float64), dev), clamp, n_sweeps, rng, given, order,
           uniforms, incremental, None, None, None, None, statistics, None, progress)
    return s.to(state.dtype)


def numba_cuda_backend(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                       generator: torch.Generator, n_sweeps: int, field: torch.Tensor | None,
                       clamped: torch.Tensor | None, statistics: SweepStatistics | None,
                       progress: bool = False, local_field: str | None = None) -> torch.Tensor:
    """The ``"numba-cuda"`` sweep backend (signature of the ``"numba"`` one).

    state (B, N), beta (B,), field (B, N) or None, clamped (N,) bool or None, on a CUDA
    device. One launch runs all ``n_sweeps`` (``progress``: ~100 launches behind a tqdm bar,
    same trajectory). Raises ValueError for tensors not on a CUDA device.
    """
    _check_device(state)
    if n_sweeps == 0:
        return state.clone()
    rng = _seed(generator, state.shape[0])
    return _isolated(state, params, beta, field, clamped, n_sweeps, rng, False, None, None,
                     statistics, local_field, progress)


def _device_draws(order: torch.Tensor, uniforms: torch.Tensor, b: int, slots: int,
                  device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Checked (T, B, slots) int64 order and float64 uniforms on ``device``."""
    o, u = _given_draws(order, uniforms, b, slots)
    return torch.from_numpy(o).to(device), torch.from_numpy(u).to(device)


def numba_cuda_sweeps_with_randomness(state: torch.Tensor, params: IsingParams,
                                      beta: torch.Tensor | float, order: torch.Tensor,
                                      uniforms: torch.Tensor,
                                      field: torch.Tensor | None = None,
                                      clamped: torch.Tensor | None = None,
                                      statistics: SweepStatistics | None = None,
                                      local_field: str | None = None) -> torch.Tensor:
    """The CUDA kernel driven by given draws, as
    [`torch_ising.sampler.rules.glauber.sweep_with_randomness`][].

    order (B, N) int64 / uniforms (B, N) for one sweep, or (T, B, N) for T sweeps in a row.
    ``statistics`` (optional) takes the state after every sweep. Returns the state (B, N) after
    the sweeps; the inputs are not modified.
    """
    _check_device(state)
    b, n = state.shape
    beta = torch.as_tensor(beta, dtype=torch.float64, device=state.device).expand(b)
    o, u = _device_draws(order, uniforms, b, n, state.device)
    rng = np.zeros((b, 4), dtype=np.uint64)
    return _isolated(state, params, beta, field, clamped, o.shape[0], rng, True, o, u,
                     statistics, local_field)


# ----- embodied ----------------------------------------------------------------------------
def _embodied(state, env_state, field, params, beta, n_sweeps, embodiment, env, rng, given,
              order, uniforms, statistics, behaviour, local_field, progress=False):
    _check_device(state, env_state, field, params.h)
    dev = state.device
    n = state.shape[1]
    s, I, e = _f64(state, dev), _f64(field, dev), _f64(env_state, dev)
    incremental = _local_field_flag(local_field)
    _drive(_Launch(dev), s, _read_only_f64(params.J, dev), _read_only_f64(params.h, dev), I,
           _f64(2.0 * beta.to(torch.float64), dev), torch.zeros(n, dtype=torch.bool, device=dev),
           n_sweeps, rng, given, order, uniforms, incremental, env, e,
           _int64(embodiment.sensor_units, dev), _int64(embodiment.motor_units, dev),
           statistics, behaviour, progress)
    return s.to(state.dtype), e.to(env_state.dtype), I.to(field.dtype)


def numba_cuda_embodied_backend(state: torch.Tensor, env_state: torch.Tensor,
                                field: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                                generator: torch.Generator, n_sweeps: int,
                                embodiment: Embodiment, statistics: SweepStatistics | None,
                                behaviour: BehaviourStatistics | None, progress: bool = False,
                                local_field: str | None = None):
    """The ``"numba-cuda"`` embodied backend (signature of the ``"numba"`` one).

    Returns (state (B, N), env_state (B, D), field (B, N)), or NotImplemented when the
    embodiment has no compiled form (``kernel``), its functions do not compile for CUDA, or
    the tensors are not on a CUDA device.
    """
    if state.device.type != "cuda" and not (SIMULATOR and state.device.type == "cpu"):
        return NotImplemented
    env = kernel_environment(embodiment, env_state)
    if env is None:
        return NotImplemented
    if n_sweeps == 0:
        return state.clone(), env_state.clone(), field.clone()
    rng = _seed(generator, state.shape[0])
    result: list = []
    if not compiles(lambda: result.append(_embodied(
            state, env_state, field, params, beta, n_sweeps, embodiment, env, rng, False, None,
            None, statistics, behaviour, local_field, progress)), embodiment):
        return NotImplemented
    return result[0]


def body_cuda_kernel(env) -> object:
    """The CUDA kernel of a kernel environment's body (``numba_cpu.KernelEnvironment``):
    the launch of its generated chain function."""
    return sweep_kernel_for(env.kernels.run_chain)


def compiles(launch, embodiment: Embodiment) -> bool:
    """Run ``launch()`` (a first launch of a body's CUDA kernel); False, with a warning, when
    numba cannot compile the body's functions for CUDA (e.g. they allocate arrays), so the
    caller runs the body elsewhere."""
    from numba.core.errors import NumbaError
    try:
        launch()
    except NumbaError as err:
        warnings.warn(f"the compiled form of {embodiment.name!r} does not compile for CUDA "
                      f"({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}); "
                      f"it runs on another backend", RuntimeWarning, stacklevel=2)
        return False
    return True


def numba_cuda_embodied_sweeps_with_randomness(state: torch.Tensor, env_state: torch.Tensor,
                                               field: torch.Tensor, params: IsingParams,
                                               beta: torch.Tensor | float, order: torch.Tensor,
                                               uniforms: torch.Tensor, embodiment: Embodiment,
                                               statistics: SweepStatistics | None = None,
                                               behaviour: BehaviourStatistics | None = None,
                                               local_field: str | None = None):
    """The fused CUDA kernel driven by given draws, as ``embodied_sweep_with_randomness``.

    order / uniforms (B, N + 1) for one sweep or (T, B, N + 1) for T sweeps (slot N = env step).
    ``statistics`` / ``behaviour`` (optional) take every sweep. Returns (state, env_state,
    field); raises ValueError when the embodiment has no compiled form (``kernel``).
    """
    _check_device(state)
    b, n = state.shape
    env = kernel_environment(embodiment, env_state)
    if env is None:
        raise ValueError(f"embodiment {embodiment.name!r} has no compiled form (kernel)")
    beta = torch.as_tensor(beta, dtype=torch.float64, device=state.device).expand(b)
    o, u = _device_draws(order, uniforms, b, n + 1, state.device)
    rng = np.zeros((b, 4), dtype=np.uint64)
    return _embodied(state, env_state, field, params, beta, o.shape[0], embodiment, env, rng,
                     True, o, u, statistics, behaviour, local_field)
