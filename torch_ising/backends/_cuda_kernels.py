"""The fused sweep on CUDA (numba.cuda): one chain per thread, the algorithm of ``run_kernel``.

A thread runs all ``n_sweeps`` sweeps of its chain, so a call is one launch whatever the number
of sweeps, and the environment step sits inside the sweep (slot N of the Fisher-Yates order).
The per-chain work is :func:`run_chain`, an ``@njit`` function: numba's CUDA target compiles it
(and the ``@njit`` RNG, physics and coding functions it calls from ``_rng``, ``_env_kernels`` and
``_sweep_kernels``) as device functions, so the GPU runs the very code the CPU kernel runs and
draws the same random streams. Scratch that the CPU kernel allocates per chain (base fields,
coupling fields, order, packed spin words) lives in (B, N)-shaped global work arrays, because
device code cannot allocate and local arrays need compile-time sizes; the 4-word xoshiro state
is a local array (registers).

Under numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``) kernels run as Python; the kernel then
hands :func:`run_chain` the plain numpy arrays behind the simulator's wrappers, so the tests run
the compiled chain code at CPU speed.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import cuda, njit, types

from . import _env_kernels as ek
from ._rng import next_uniform, shuffle
from ._sweep_kernels import CODE_BITS, WORD, _dot, _fold_words, _heat_bath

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


# Not cache=True: a cached copy would keep the callees (from the CPU kernel's modules) it was
# compiled with after they change; compiling these takes a few seconds.
@njit
def _env_sensors(b, env_kind, env, env_p, s, motor_units, sensor_units, n_bits, v_max, h, I,
                 base):
    """Slot N: step the environment with the motors' action, write the sensor inputs into I and
    base. Returns the change of the energy."""
    a = ek.decode_motors(s, motor_units)
    ek.env_step(env_kind, env, a, env_p)
    kbin = ek.speed_bin(ek.env_speed(env_kind, env), v_max, n_bits)
    d_energy = 0.0
    for q in range(sensor_units.shape[0]):
        j = sensor_units[q]
        new_input = ek.encode_bit(kbin, q, n_bits)
        d_energy -= (new_input - I[j]) * s[j]
        I[j] = new_input
        base[j] = h[b, j] + new_input
    return d_energy


@njit
def _record(t, b, s, hist_units, hist_sizes, hist_offsets, counts, do_codes, code_units,
            codes, do_hist):
    """Group-code histograms and packed state codes of sweep t (run_kernel's encoding)."""
    if do_hist:
        for g in range(hist_sizes.shape[0]):
            c = 0
            for p in range(hist_sizes[g]):
                c = 2 * c + (1 if s[hist_units[g, p]] > 0.0 else 0)
            counts[b, hist_offsets[g] + c] += 1
    if do_codes:
        n_code = code_units.shape[0]
        for w in range(codes.shape[2]):
            c = 0
            for p in range(w * CODE_BITS, min(n_code, (w + 1) * CODE_BITS)):
                c = 2 * c + (1 if s[code_units[p]] > 0.0 else 0)
            codes[t, b, w] = c


@njit
def run_chain(b, st, s_all, J, h, I_all, base_all, hc_all, perm_all, words_all, two_beta,
              clamped, n_sweeps, given, order, uniforms, incremental, env_kind, env_all, env_p,
              sensor_units, motor_units, n_bits, v_max, height_offset, height_scale, do_stats,
              do_corr, sum_s, sum_ss, e_shift, sum_e, sum_e2, do_behaviour, sum_height,
              max_height, do_hist, hist_units, hist_sizes, hist_offsets, counts, do_codes,
              code_units, codes):
    """All sweeps of chain b, as one chain of ``run_kernel`` (same arguments, plus scratch).

    st (4,) uint64 is the chain's xoshiro state (advanced in place); base_all / hc_all (B, N)
    float64, perm_all (B, slots) int32 and words_all (B, N) uint64 are scratch rows. The
    uniforms are drawn slot by slot instead of all after the shuffle: nothing else draws in
    between, so the stream and the trajectory are the CPU kernel's.
    """
    N = s_all.shape[1]
    embodied = env_kind >= 0
    n_slots = N + 1 if embodied else N
    s, I = s_all[b], I_all[b]
    base, hc, perm, words = base_all[b], hc_all[b], perm_all[b], words_all[b]
    for i in range(N):
        base[i] = h[b, i] + I[i]
    for i in range(N):
        hc[i] = _dot(J, b, i, s)
    energy = 0.0
    for i in range(N):
        energy -= base[i] * s[i] + 0.5 * hc[i] * s[i]
    if do_stats:
        e_shift[b] = energy
        for i in range(N):
            words[i] = np.uint64(0)
    tb = two_beta[b]
    for t in range(n_sweeps):
        if not given:
            for k in range(n_slots):
                perm[k] = k
            shuffle(st, perm)
        for k in range(n_slots):
            if given:
                i = np.int64(order[t, b, k])
                u = uniforms[t, b, k]
            else:
                i = np.int64(perm[k])
                u = next_uniform(st)
            if i == N:
                energy += _env_sensors(b, env_kind, env_all[b], env_p, s, motor_units,
                                       sensor_units, n_bits, v_max, h, I, base)
                continue
            if clamped[i]:
                continue
            field = base[i] + (hc[i] if incremental else _dot(J, b, i, s))
            new = _heat_bath(tb * field, u)
            if new != s[i]:
                delta = new - s[i]
                energy -= delta * field
                s[i] = new
                if incremental:
                    for j in range(N):
                        hc[j] += delta * J[b, i, j]
        if do_stats:
            bit = np.uint64(1) << np.uint64(t % WORD)
            for i in range(N):
                if s[i] > 0.0:
                    words[i] |= bit
            if t % WORD == WORD - 1 or t == n_sweeps - 1:
                _fold_words(words, t % WORD + 1, N, b, sum_s, sum_ss, do_corr)
            d = energy - e_shift[b]
            sum_e[b] += d
            sum_e2[b] += d * d
        if do_hist or do_codes:
            _record(t, b, s, hist_units, hist_sizes, hist_offsets, counts, do_codes,
                    code_units, codes, do_hist)
        if do_behaviour:
            y = ek.env_height(env_kind, env_all[b], height_offset, height_scale)
            sum_height[b] += y
            if y > max_height[b]:
                max_height[b] = y


@cuda.jit
def sweep_kernel(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order, uniforms,
                 incremental, env_kind, env_all, env_p, sensor_units, motor_units, n_bits,
                 v_max, height_offset, height_scale, do_stats, do_corr, sum_s, sum_ss, e_shift,
                 sum_e, sum_e2, do_behaviour, sum_height, max_height, do_hist, hist_units,
                 hist_sizes, hist_offsets, counts, do_codes, code_units, codes, base_all,
                 hc_all, perm_all, words_all):
    """Thread b runs chain b (:func:`run_chain`); arguments as :func:`run_cuda_kernel`'s."""
    b = cuda.grid(1)
    if b >= s_all.shape[0]:
        return
    st = cuda.local.array(4, types.uint64)
    for w in range(4):
        st[w] = rng[b, w]
    run_chain(b, st, _plain(s_all), _plain(J), _plain(h), _plain(I_all), _plain(base_all),
              _plain(hc_all), _plain(perm_all), _plain(words_all), _plain(two_beta),
              _plain(clamped), n_sweeps, given, _plain(order), _plain(uniforms), incremental,
              env_kind, _plain(env_all), _plain(env_p), _plain(sensor_units), _plain(motor_units),
              n_bits, v_max, height_offset, height_scale, do_stats, do_corr, _plain(sum_s),
              _plain(sum_ss), _plain(e_shift), _plain(sum_e), _plain(sum_e2), do_behaviour,
              _plain(sum_height), _plain(max_height), do_hist, _plain(hist_units),
              _plain(hist_sizes), _plain(hist_offsets), _plain(counts), do_codes,
              _plain(code_units), _plain(codes))
    if not given:
        for w in range(4):
            rng[b, w] = st[w]


def _check(name: str, a, shape: tuple, dtype) -> None:
    if tuple(a.shape) != tuple(shape) or np.dtype(a.dtype) != np.dtype(dtype):
        raise ValueError(f"{name} must be {np.dtype(dtype).name} of shape {tuple(shape)}, got "
                         f"{np.dtype(a.dtype).name} of shape {tuple(a.shape)}")


def _check_arguments(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                     uniforms, env_kind, env_all) -> None:
    """The shapes and dtypes :func:`run_chain` relies on (device code does not bound-check)."""
    if len(s_all.shape) != 2:
        raise ValueError(f"s_all must be (B, N), got shape {tuple(s_all.shape)}")
    b, n = s_all.shape
    slots = n + 1 if env_kind >= 0 else n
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
    if env_kind >= 0:
        _check("env_all", env_all, (b, ek.STATE_DIMS[env_kind]), np.float64)


def _scratch(like, shape: tuple, dtype, stream):
    """An uninitialised work array where ``like`` lives (device array or numpy)."""
    if not SIMULATOR and hasattr(like, "__cuda_array_interface__"):
        return cuda.device_array(shape, dtype=dtype, stream=stream)
    return np.empty(shape, dtype=dtype)


def run_cuda_kernel(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                    uniforms, incremental, env_kind, env_all, env_p, sensor_units, motor_units,
                    n_bits, v_max, height_offset, height_scale, do_stats, do_corr, sum_s,
                    sum_ss, e_shift, sum_e, sum_e2, do_behaviour, sum_height, max_height,
                    do_hist, hist_units, hist_sizes, hist_offsets, counts, do_codes,
                    code_units, codes, stream=0) -> None:
    """``run_kernel`` on the GPU: same arguments, shapes and effect (in place), one launch.

    Arrays are numba device arrays (or anything with ``__cuda_array_interface__``, zero-copy),
    or numpy arrays (numba copies them over and back; the simulator runs on them directly).
    ``given`` draws order / uniforms must have exactly (n_sweeps, B, slots). ``stream``: the
    CUDA stream to launch on (0: the default stream).
    """
    _check_arguments(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order,
                     uniforms, env_kind, env_all)
    b, n = s_all.shape
    if b == 0 or n_sweeps == 0:
        return
    slots = n + 1 if env_kind >= 0 else n
    work = (_scratch(s_all, (b, n), np.float64, stream),
            _scratch(s_all, (b, n), np.float64, stream),
            _scratch(s_all, (b, slots), np.int32, stream),
            _scratch(s_all, (b, n), np.uint64, stream))
    threads = min(THREADS_PER_BLOCK, b)
    blocks = -(-b // threads)
    sweep_kernel[blocks, threads, stream](
        s_all, J, h, I_all, two_beta, clamped, int(n_sweeps), rng, bool(given), order,
        uniforms, bool(incremental), int(env_kind), env_all, env_p, sensor_units, motor_units,
        int(n_bits), float(v_max), float(height_offset), float(height_scale), bool(do_stats),
        bool(do_corr), sum_s, sum_ss, e_shift, sum_e, sum_e2, bool(do_behaviour), sum_height,
        max_height, bool(do_hist), hist_units, hist_sizes, hist_offsets, counts,
        bool(do_codes), code_units, codes, *work)
