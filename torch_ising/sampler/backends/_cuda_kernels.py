"""The fused sweep on CUDA (numba.cuda): one chain per thread, the algorithm of ``run_kernel``.

A thread runs all ``n_sweeps`` sweeps of its chain, so a call is one launch whatever the number
of sweeps, and the environment step sits inside the sweep (slot N of the Fisher-Yates order).
The per-chain work is ``_sweep_kernels.run_chain`` (or a body's generated twin,
[`body_kernels`][]), the ``@njit`` function the CPU kernel runs for each chain: numba's CUDA
target compiles it (and the ``@njit`` RNG, threshold and body functions it calls) as device
functions, so the GPU runs the very code the CPU kernel
runs and draws the same random streams. Its scratch (base fields, coupling fields, order,
thresholds, packed spin words) lives in (B, slots)-shaped global work arrays, because device
code cannot allocate and local arrays need compile-time sizes; the 4-word xoshiro state is a
local array (registers).

Under numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``) kernels run as Python; the kernel then
hands `run_chain` the plain numpy arrays behind the simulator's wrappers, so the tests run
the compiled chain code at CPU speed.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import cuda, njit, types

from torch_ising.sampler.backends._sweep_kernels import run_chain

THREADS_PER_BLOCK = 128  # chains per block
SIMULATOR = bool(getattr(numba.config, "ENABLE_CUDASIM", 0))

if SIMULATOR:
    def _plain(a):
        """The numpy array behind a simulator kernel argument (the @njit code needs one)."""
        item = getattr(a, "_item", None)
        return a if item is None else item._ary
else:
    @njit
    def _plain(a):
        return a


def sweep_kernel_for(chain: object) -> object:
    """The CUDA kernel running ``chain`` (``_sweep_kernels.run_chain``, or a body's generated
    one, ``body_kernels.BodyKernels.run_chain``): thread b runs chain b; arguments as
    [`run_cuda_kernel`][]'s plus its work arrays. One kernel per chain function (cached)."""
    kernel = _KERNELS.get(chain)
    if kernel is not None:
        return kernel
    run_chain = chain  # a constant of the kernel: numba compiles it as a device function

    @cuda.jit
    def sweep_kernel(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                     uniforms, incremental, embodied, env_all, env_p, sensor_units,
                     motor_units, do_stats, do_corr, sum_s, sum_ss, e_shift, sum_e, sum_e2,
                     do_behaviour, sum_height, max_height, do_hist, hist_units, hist_sizes,
                     hist_offsets, counts, do_codes, code_units, codes, base_all, hc_all,
                     perm_all, u_all, words_all, sensed_all):
        b = cuda.grid(1)
        if b >= s_all.shape[0]:
            return
        st = cuda.local.array(4, types.uint64)
        for w in range(4):
            st[w] = rng[b, w]
        run_chain(b, st, _plain(s_all), _plain(J), _plain(h), _plain(I_all), _plain(base_all),
                  _plain(hc_all), _plain(perm_all), _plain(u_all), _plain(words_all),
                  _plain(sensed_all), _plain(two_beta), _plain(clamped), n_sweeps, given,
                  _plain(order), _plain(uniforms), incremental, embodied, _plain(env_all),
                  _plain(env_p), _plain(sensor_units), _plain(motor_units), do_stats, do_corr,
                  _plain(sum_s), _plain(sum_ss), _plain(e_shift), _plain(sum_e),
                  _plain(sum_e2), do_behaviour, _plain(sum_height), _plain(max_height),
                  do_hist, _plain(hist_units), _plain(hist_sizes), _plain(hist_offsets),
                  _plain(counts), do_codes, _plain(code_units), _plain(codes))
        if not given:
            for w in range(4):
                rng[b, w] = st[w]

    _KERNELS[chain] = sweep_kernel
    return sweep_kernel


_KERNELS: dict = {}  # chain function -> its CUDA kernel
sweep_kernel = sweep_kernel_for(run_chain)  # the isolated network's (no body)


def _check(name: str, a, shape: tuple, dtype) -> None:
    if tuple(a.shape) != tuple(shape) or np.dtype(a.dtype) != np.dtype(dtype):
        raise ValueError(f"{name} must be {np.dtype(dtype).name} of shape {tuple(shape)}, got "
                         f"{np.dtype(a.dtype).name} of shape {tuple(a.shape)}")


def _check_arguments(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                     uniforms, embodied, env_all) -> None:
    """The shapes and dtypes [`run_chain`][] relies on (device code does not bound-check)."""
    if len(s_all.shape) != 2:
        raise ValueError(f"s_all must be (B, N), got shape {tuple(s_all.shape)}")
    b, n = s_all.shape
    slots = n + 1 if embodied else n
    _check("s_all", s_all, (b, n), np.float64)
    _check("J", J, (b, n, n), np.float64)
    _check("h", h, (b, n), np.float64)
    _check("I_all", I_all, (b, n), np.float64)
    _check("two_beta", two_beta, (b,), np.float64)
    _check("clamped", clamped, (n,), np.bool_)
    _check("rng", rng, (b, 4), np.uint64)
    if n_sweeps < 0:
        raise ValueError(f"n_sweeps must be >= 0, got {n_sweeps}")
    if given:
        _check("order", order, (n_sweeps, b, slots), order.dtype)
        _check("uniforms", uniforms, (n_sweeps, b, slots), np.float64)
        if np.dtype(order.dtype).kind not in "iu":
            raise ValueError(f"order must be integer, got {np.dtype(order.dtype).name}")
    if embodied:
        if len(env_all.shape) != 2:
            raise ValueError(f"env_all must be (B, D), got shape {tuple(env_all.shape)}")
        _check("env_all", env_all, (b, env_all.shape[1]), np.float64)


def _scratch(like, shape: tuple, dtype, stream):
    """An uninitialised work array where ``like`` lives (device array or numpy)."""
    if not SIMULATOR and hasattr(like, "__cuda_array_interface__"):
        return cuda.device_array(shape, dtype=dtype, stream=stream)
    return np.empty(shape, dtype=dtype)


def run_cuda_kernel(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                    uniforms, incremental, embodied, env_all, env_p, sensor_units, motor_units,
                    do_stats, do_corr, sum_s, sum_ss, e_shift, sum_e, sum_e2, do_behaviour,
                    sum_height, max_height, do_hist, hist_units, hist_sizes, hist_offsets,
                    counts, do_codes, code_units, codes, stream=0, kernel=None) -> None:
    """``run_kernel`` on the GPU: same arguments, shapes and effect (in place), one launch.

    Arrays are numba device arrays (or anything with ``__cuda_array_interface__``, zero-copy),
    or numpy arrays (numba copies them over and back; the simulator runs on them directly).
    ``given`` draws order / uniforms must have exactly (n_sweeps, B, slots). ``stream``: the
    CUDA stream to launch on (0: the default stream). ``kernel``: the body's CUDA kernel
    ([`sweep_kernel_for`][] of its chain function; default: the one without a body, for the
    isolated network).
    """
    _check_arguments(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                     uniforms, embodied, env_all)
    b, n = s_all.shape
    if b == 0 or n_sweeps == 0:
        return
    slots = n + 1 if embodied else n
    work = (_scratch(s_all, (b, n), np.float64, stream),
            _scratch(s_all, (b, n), np.float64, stream),
            _scratch(s_all, (b, slots), np.int32, stream),
            _scratch(s_all, (b, slots), np.float64, stream),
            _scratch(s_all, (b, n), np.uint64, stream),
            _scratch(s_all, (b, max(1, sensor_units.shape[0])), np.float64, stream))
    threads = min(THREADS_PER_BLOCK, b)
    blocks = -(-b // threads)
    kernel = sweep_kernel if kernel is None else kernel
    kernel[blocks, threads, stream](
        s_all, J, h, I_all, two_beta, clamped, int(n_sweeps), rng, bool(given), order,
        uniforms, bool(incremental), bool(embodied), env_all, env_p, sensor_units, motor_units,
        bool(do_stats),
        bool(do_corr), sum_s, sum_ss, e_shift, sum_e, sum_e2, bool(do_behaviour), sum_height,
        max_height, bool(do_hist), hist_units, hist_sizes, hist_offsets, counts,
        bool(do_codes), code_units, codes, *work)
