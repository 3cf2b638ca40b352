"""The fused sweep kernel: chains in parallel (prange), each chain's sweeps sequential.

One kernel serves both the isolated network (``embodied`` False: N slots per sweep) and the
embodied one (N + 1 slots; slot N is the environment step). The environment is the body's
per-chain ``body_step`` / ``body_sense`` / ``body_height`` ([`torch_ising.sampler.
kernel_body`][]), imported on one marked line: this module has none ([`_no_body`][], the
isolated network), and a body's kernel is this module's source with that line importing the
body's functions instead ([`body_kernels`][]). Randomness is either the chain's own
xoshiro256** stream (Fisher-Yates order, one uniform per slot) or given draws ``order`` /
``uniforms`` of shape (T, B, slots), laid out exactly as the eager path draws them.

Everything is float64 inside. The coupling part of the local field, sum_j J_ij s_j, is either
recomputed by a dot product at each update or kept incrementally (H += J[:, i] * delta only on a
flip; J is symmetric so the column is row i). The energy is kept incrementally from an exact
value computed at the start of each call.

Per sweep, a chain first draws its order and uniforms (state in registers, ``draw_sweep``) and
turns the uniforms into logit thresholds in one vectorised pass (``_fastmath.logit``); the
updates, which depend on one another through the local fields, then need one compare each.
Measured at N = 70 on one thread (same draws, same trajectory): 26.4 ns per update with an exp
and a division per update and the state stored at every draw, 16.1 ns now.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from torch_ising.sampler.backends._fastmath import logit
from torch_ising.sampler.backends._rng import draw_sweep
from torch_ising.sampler.backends._no_body import body_height, body_sense, body_step  # BODY


@njit(cache=True, fastmath=True)
def _dot(J, b, i, s):
    acc = 0.0
    for j in range(s.shape[0]):
        acc += J[b, i, j] * s[j]
    return acc


@intrinsic
def _popcount(typingctx, x):
    """Number of set bits of a uint64 (one ``popcnt`` instruction)."""
    sig = types.uint64(types.uint64)

    def codegen(context, builder, signature, args):
        return builder.ctpop(args[0])

    return sig, codegen


WORD = 64  # sweeps packed per bit word
# Up to this many units the local fields are updated after every decision, flip or not,
# instead of behind the (mispredicted) flip branch. Measured per update on one thread, 100
# chains, branch-free vs flip branch: isolated N = 22 13.0 vs 15.1 ns, 30 14.5 vs 15.5, 38 15.4
# vs 15.5, 46 16.4 vs 16.0; Mountain Car N = 22 16.2 vs 17.4, 30 16.4 vs 17.2, 38 17.1 vs 17.0,
# 46 17.9 vs 17.2.
BRANCHLESS_MAX_UNITS = 32
CODE_BITS = 63  # units per int64 state-code word, as sampler.histograms.pack_states


@njit(cache=True)
def _fold_words(words, k, n, b, sum_s, sum_ss, do_corr):
    """Add k <= 64 packed sweeps to the sums. words[i] bit t = 1 iff s_i = +1 at sweep t.

    Over those sweeps sum_t s_i = 2 popcount(w_i) - k and sum_t s_i s_j = k - 2 popcount(w_i ^ w_j),
    exact integer counts at one instruction per pair instead of 64 multiply-adds.
    """
    for i in range(n):
        wi = words[i]
        sum_s[b, i] += 2 * np.int64(_popcount(wi)) - k
        if do_corr:
            for j in range(i + 1, n):
                sum_ss[b, i, j] += k - 2 * np.int64(_popcount(wi ^ words[j]))
        words[i] = np.uint64(0)


@njit(cache=True)
def decode_motors(s, motor_units):
    """Action in {-1, 0, +1}: mean of the motor spins rounded, ties to even (envs.coding)."""
    total = 0
    for m in range(motor_units.shape[0]):
        total += 1 if s[motor_units[m]] > 0 else -1
    if 2 * abs(total) > motor_units.shape[0]:
        return 1.0 if total > 0 else -1.0
    return 0.0


@njit(cache=True, inline="always")
def _heat_bath(x, u):
    """The heat-bath decision for one uniform u: +1 iff x > logit(u), i.e. u < sigmoid(x).

    The eager sweep decides u < sigmoid(2 beta H_i); the kernels decide 2 beta H_i > logit(u):
    the same event computed differently, so the two can disagree only where u lies within a few
    ulp of sigmoid(2 beta H_i) (probability ~1e-15 per update). The CPU kernel computes a
    sweep's thresholds logit(u) before the sweep, vectorised; the chain of dependent updates
    then carries one compare instead of an exp and a division.
    """
    return 1.0 if x > logit(u) else -1.0


# error_model='numpy': no zero-divisor checks, which would keep the threshold pass scalar.
# Also compiled as a CUDA device function (_cuda_kernels): no allocation, no array methods.
@njit(cache=True, error_model="numpy")
def run_chain(b, st, s_all, J, h, I_all, base_all, hc_all, perm_all, u_all, words_all,
              sensed_all, two_beta, clamped, n_sweeps, given, order, uniforms, incremental,
              embodied, env_all, env_p, sensor_units, motor_units, do_stats, do_corr, sum_s,
              sum_ss, e_shift, sum_e, sum_e2, do_behaviour, sum_height, max_height, do_hist,
              hist_units, hist_sizes, hist_offsets, counts, do_codes, code_units, codes):
    """All ``n_sweeps`` sweeps of chain b, in place (arguments as [`run_kernel`][]'s).

    st (4,) uint64 is the chain's xoshiro state (advanced in place); base_all / hc_all (B, N)
    float64, perm_all (B, slots) integer, u_all (B, slots) float64, words_all (B, N) uint64
    and sensed_all (B, n_sensors) float64 are scratch rows. The CPU kernel runs it for each
    chain in parallel threads, the CUDA kernel in one thread per chain: one algorithm, one
    random stream, on both.
    """
    N = s_all.shape[1]
    n_slots = N + 1 if embodied else N
    any_clamped = False
    for i in range(N):
        any_clamped = any_clamped or clamped[i]
    branchless = incremental and N <= BRANCHLESS_MAX_UNITS
    s, I = s_all[b], I_all[b]
    base, hc, perm, u, words = base_all[b], hc_all[b], perm_all[b], u_all[b], words_all[b]
    sensed = sensed_all[b]
    for i in range(N):
        base[i] = h[b, i] + I[i]
        hc[i] = _dot(J, b, i, s)
        words[i] = np.uint64(0)
    energy = 0.0
    for i in range(N):
        energy -= base[i] * s[i] + 0.5 * hc[i] * s[i]
    if do_stats:
        e_shift[b] = energy
    tb = two_beta[b]
    for t in range(n_sweeps):
        if given:
            for k in range(n_slots):
                perm[k] = order[t, b, k]
                u[k] = uniforms[t, b, k]
        else:
            # Shuffle the identity (not last sweep's order), so a sweep's order depends on
            # the RNG state alone and a run split over calls gives the same trajectory.
            draw_sweep(st, perm, u)
        # Uniforms to logit thresholds here, off the chain of dependent updates: the
        # decision below is then one compare instead of waiting on exp and a division.
        for k in range(n_slots):
            u[k] = logit(u[k])
        if any_clamped:
            for k in range(n_slots):
                i = perm[k]
                if i < N and clamped[i]:
                    # a threshold the unit's own spin always passes: it keeps its value
                    u[k] = -np.inf if s[i] > 0.0 else np.inf
        for k in range(n_slots):
            i = perm[k]
            if i == N:
                a = decode_motors(s, motor_units)
                body_step(env_all[b], a, env_p)
                body_sense(env_all[b], env_p, sensed)
                for q in range(sensor_units.shape[0]):
                    j = sensor_units[q]
                    new_input = sensed[q]
                    energy -= (new_input - I[j]) * s[j]
                    I[j] = new_input
                    base[j] = h[b, j] + new_input
                continue
            field = base[i] + (hc[i] if incremental else _dot(J, b, i, s))
            new = 1.0 if tb * field > u[k] else -1.0
            if branchless:
                # small N: the update costs less than a mispredicted flip branch; with
                # delta = 0 it changes nothing (x + 0.0 == x)
                delta = new - s[i]
                energy -= delta * field
                s[i] = new
                for j in range(N):
                    hc[j] += delta * J[b, i, j]
            elif new != s[i]:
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
        if do_behaviour:
            y = body_height(env_all[b], env_p)
            sum_height[b] += y
            if y > max_height[b]:
                max_height[b] = y


@njit(cache=True, parallel=True)
def run_kernel(s_all, J, h, I_all, two_beta, clamped, n_sweeps, rng, given, order, uniforms,
               incremental, embodied, env_all, env_p, sensor_units, motor_units, do_stats,
               do_corr, sum_s, sum_ss, e_shift, sum_e, sum_e2, do_behaviour, sum_height,
               max_height, do_hist, hist_units, hist_sizes, hist_offsets, counts, do_codes,
               code_units, codes):
    """Run ``n_sweeps`` sweeps of every chain in place.

    Shapes: s_all (B, N) spins as float64, J (B, N, N), h (B, N), I_all (B, N) external input,
    two_beta (B,) = 2 beta, clamped (N,) bool, rng (B, 4) uint64, order/uniforms (T, B, slots)
    (read only when ``given``), ``embodied``: N + 1 slots, slot N the body's step; env_all
    (B, D), env_p (P,) float64 the body's constants (``KernelForm.constants``), sensor_units
    (n_sensors,) and motor_units (M,) int64. Accumulators: sum_s (B, N) and sum_ss (B, N, N)
    int64 counts (sum_ss on the strict upper triangle i < j only), e_shift/sum_e/sum_e2 (B,) with
    e_shift the
    exact energy at the start of the call (sums relative to it), sum_height/max_height (B,).
    State recording after every sweep (``do_hist``): for G groups of <= 30 units,
    hist_units (G, K_max) int64 unit indices (row g uses its first hist_sizes[g]), code = bits
    of the group's spins, first unit most significant, bit 1 for +1 (``pack_states`` of one
    word); counts (B, sum_g 2^k_g) int64 gets += 1 at column hist_offsets[g] + code.
    ``do_codes``: codes (n_sweeps, B, W) int64 receives the ``pack_states`` words (63 units per
    word) of the units code_units (U,), W = ceil(U / 63), at row t for sweep t of this call.
    Unused accumulators may be empty arrays (their flag is False).
    """
    B, N = s_all.shape
    n_slots = N + 1 if embodied else N
    base_all, hc_all = np.empty((B, N)), np.empty((B, N))
    perm_all, u_all = np.empty((B, n_slots), dtype=np.int64), np.empty((B, n_slots))
    words_all = np.empty((B, N), dtype=np.uint64)
    sensed_all = np.empty((B, sensor_units.shape[0]))
    for b in prange(B):
        run_chain(b, rng[b], s_all, J, h, I_all, base_all, hc_all, perm_all, u_all, words_all,
                  sensed_all, two_beta, clamped, n_sweeps, given, order, uniforms, incremental,
                  embodied, env_all, env_p, sensor_units, motor_units, do_stats, do_corr, sum_s,
                  sum_ss, e_shift, sum_e, sum_e2, do_behaviour, sum_height, max_height, do_hist,
                  hist_units, hist_sizes, hist_offsets, counts, do_codes, code_units, codes)
