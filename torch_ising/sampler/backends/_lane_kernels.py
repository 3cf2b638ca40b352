"""The lane kernel: L = `LANES` chains of a group advance together in SIMD lanes.

Layout (lane axis innermost, contiguous): spins s (G, N, L) float64, couplings J (G, N, N, L)
(``J[g, i, j, lane]``, per chain) or one (N, N) J per group, ``Js[js_index[g]]``, shared by
its lanes (beta sweeps: the betas of one agent), h and I (G, N, L), 2 beta (G, L). Which chain
runs in lane l of group g is the caller's choice (``numba_lanes.LaneLayout``); per-chain
outputs (heights, histograms, codes) go to row ``lane_row[g, l]``, and padding lanes (-1)
are run and dropped.

Per sweep a group draws one order (all its lanes visit the slots in it) and every lane its own
uniforms; each uniform becomes a logit threshold in one vectorised pass (as in
`_sweep_kernels`). At slot k (unit i = perm[k]) the decision of every lane is one
select, ``new = +1 if 2 beta H_i > logit(u) else -1``, and the local fields of all lanes take
``H[j, lane] += J[i, j, lane] * (new - old)`` (d = new - old is 0, -2 or 2, so the product is
exact and fusing it into an FMA rounds as mul + add does); a slot where no lane flipped skips
that pass. Clamped units get thresholds their own spin always passes. In an embodied sweep
slot N is the environment step, done lane by lane (scalar code, once per sweep) with the
body's per-chain functions, imported on one marked line as in [`_sweep_kernels`][] (a body's
lane kernel is this module's source importing its functions there, [`body_kernels`][]).

Random streams (xoshiro256**, `_rng`), per call: group g owns ``group_rng[g]`` and
draws, each sweep, one Fisher-Yates order of the S slots exactly as ``_rng.draw_sweep`` does
(for i = S-1 .. 1 swap i with a Lemire-uniform j in [0, i]); chain b owns ``chain_rng[b]``
and draws, each sweep, S uniforms (top 53 bits of one output each) for slots k = 0 .. S-1
(in an embodied sweep the env slot's uniform is drawn and unused). Streams are independent,
so these are the draws whatever the thread count or the number of groups.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from torch_ising.sampler.backends._fastmath import logit
from torch_ising.sampler.backends._rng import _step, shuffle
from torch_ising.sampler.backends._sweep_kernels import CODE_BITS, WORD, _popcount
from torch_ising.sampler.backends._no_body import body_height, body_sense, body_step  # BODY

LANES = 8  # float64 lanes of a group: two AVX2 vectors, one AVX-512 vector
# (the field update below is written out for exactly 8 lanes)
_U = np.uint64
_TWO_M53 = 1.0 / 9007199254740992.0


@njit(cache=True, inline="always")
def shuffle_into(rng, row, perm):
    """Fisher-Yates shuffle of the identity into ``perm`` (S,) from stream ``rng[row]`` (4,),
    exactly as the one-chain kernel draws its orders (``_rng.shuffle``)."""
    rng[row, 0], rng[row, 1], rng[row, 2], rng[row, 3] = shuffle(
        rng[row, 0], rng[row, 1], rng[row, 2], rng[row, 3], perm)


@njit(cache=True, inline="always")
def uniforms_into(rng, row, out, lane):
    """``out[k, lane]`` <- S uniforms in [0, 1) from stream ``rng[row]``; out is (S, L)."""
    s0, s1, s2, s3 = rng[row, 0], rng[row, 1], rng[row, 2], rng[row, 3]
    for k in range(out.shape[0]):
        r, s0, s1, s2, s3 = _step(s0, s1, s2, s3)
        out[k, lane] = np.float64(r >> _U(11)) * _TWO_M53
    rng[row, 0], rng[row, 1], rng[row, 2], rng[row, 3] = s0, s1, s2, s3


@njit(cache=True)
def draws(chain_rng, group_rng, n_slots, n_sweeps):
    """The draws the kernel makes: order (T, G, S) int64, uniforms (T, G * L, S); advances
    the streams (pass copies)."""
    G, B = group_rng.shape[0], chain_rng.shape[0]
    order = np.empty((n_sweeps, G, n_slots), dtype=np.int64)
    u = np.empty((n_sweeps, B, n_slots))
    col = np.empty((n_slots, 1))
    for t in range(n_sweeps):
        for g in range(G):
            shuffle_into(group_rng, g, order[t, g])
        for b in range(B):
            uniforms_into(chain_rng, b, col, 0)
            u[t, b, :] = col[:, 0]
    return order, u


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def run_group(g, s_all, J, Js_all, js_index, shared, h, I_all, tb_all, clamped, n_sweeps,
              chain_rng, group_rng, given, order, uniforms, embodied, env_all, env_p,
              sensor_units, motor_units, do_stats, do_corr, sum_s, sum_ss, e_shift, sum_e,
              sum_e2, lane_row, do_behaviour, sum_height, max_height, do_hist, hist_units,
              hist_sizes, hist_offsets, counts, do_codes, code_units, codes, do_traj, traj):
    """All sweeps of group g in place (arguments as [`run_lanes`][])."""
    L = LANES
    N = s_all.shape[1]
    S = N + 1 if embodied else N
    s, I = s_all[g], I_all[g]
    tb = tb_all[g]
    Js = Js_all[js_index[g]] if shared else Js_all[0]
    rows = lane_row[g]
    base = np.empty((N, L))
    hc = np.zeros((N, L))
    thr = np.empty((S, L))
    perm = np.empty(S, dtype=np.int64)
    dl = np.empty(L)
    en = np.zeros(L)
    words = np.zeros((N, L), dtype=np.uint64)
    sensed = np.empty(sensor_units.shape[0])
    any_clamped = False
    for i in range(N):
        any_clamped = any_clamped or clamped[i]
    for i in range(N):
        for l in range(L):
            base[i, l] = h[g, i, l] + I[i, l]
    for i in range(N):
        for j in range(N):
            if shared:
                for l in range(L):
                    hc[i, l] += Js[i, j] * s[j, l]
            else:
                for l in range(L):
                    hc[i, l] += J[g, i, j, l] * s[j, l]
    for i in range(N):
        for l in range(L):
            en[l] -= base[i, l] * s[i, l] + 0.5 * hc[i, l] * s[i, l]
    if do_stats:
        for l in range(L):
            e_shift[g, l] = en[l]
    for t in range(n_sweeps):
        if given:
            for k in range(S):
                perm[k] = order[t, g, k]
                for l in range(L):
                    thr[k, l] = uniforms[t, g, k, l]
        else:
            shuffle_into(group_rng, g, perm)
            for l in range(L):
                uniforms_into(chain_rng, g * L + l, thr, l)
        for k in range(S):
            for l in range(L):
                thr[k, l] = logit(thr[k, l])
        if any_clamped:
            for k in range(S):
                i = perm[k]
                if i < N and clamped[i]:
                    for l in range(L):
                        thr[k, l] = -np.inf if s[i, l] > 0.0 else np.inf
        for k in range(S):
            i = perm[k]
            if i == N:
                for l in range(L):
                    _env_slot(g * L + l, l, s, I, base, h[g], en, env_all, env_p,
                              sensor_units, motor_units, sensed)
                continue
            moved = 0  # an integer OR: a float sum would keep this loop scalar
            for l in range(L):
                f = base[i, l] + hc[i, l]
                new = 1.0 if tb[l] * f > thr[k, l] else -1.0
                d = new - s[i, l]
                dl[l] = d
                en[l] -= d * f
                s[i, l] = new
                moved |= np.int64(d != 0.0)
            if moved != 0:
                # Written out lane by lane, every load before every store: LLVM's SLP
                # vectoriser then packs a row's 8 lanes into two AVX2 FMAs (it cannot move a
                # load of J past a store to hc, which it cannot prove apart); as a loop over
                # l it vectorised over j with strided gathers instead.
                d0, d1, d2, d3 = dl[0], dl[1], dl[2], dl[3]
                d4, d5, d6, d7 = dl[4], dl[5], dl[6], dl[7]
                if shared:
                    for j in range(N):
                        c = Js[i, j]
                        h0, h1, h2, h3 = hc[j, 0], hc[j, 1], hc[j, 2], hc[j, 3]
                        h4, h5, h6, h7 = hc[j, 4], hc[j, 5], hc[j, 6], hc[j, 7]
                        hc[j, 0], hc[j, 1], hc[j, 2], hc[j, 3] = (h0 + c * d0, h1 + c * d1,
                                                                  h2 + c * d2, h3 + c * d3)
                        hc[j, 4], hc[j, 5], hc[j, 6], hc[j, 7] = (h4 + c * d4, h5 + c * d5,
                                                                  h6 + c * d6, h7 + c * d7)
                else:
                    Ji = J[g, i]
                    for j in range(N):
                        a0, a1, a2, a3 = Ji[j, 0], Ji[j, 1], Ji[j, 2], Ji[j, 3]
                        a4, a5, a6, a7 = Ji[j, 4], Ji[j, 5], Ji[j, 6], Ji[j, 7]
                        h0, h1, h2, h3 = hc[j, 0], hc[j, 1], hc[j, 2], hc[j, 3]
                        h4, h5, h6, h7 = hc[j, 4], hc[j, 5], hc[j, 6], hc[j, 7]
                        hc[j, 0], hc[j, 1], hc[j, 2], hc[j, 3] = (h0 + a0 * d0, h1 + a1 * d1,
                                                                  h2 + a2 * d2, h3 + a3 * d3)
                        hc[j, 4], hc[j, 5], hc[j, 6], hc[j, 7] = (h4 + a4 * d4, h5 + a5 * d5,
                                                                  h6 + a6 * d6, h7 + a7 * d7)
        if do_traj:
            for i in range(N):
                for l in range(L):
                    traj[t, g, i, l] = s[i, l]
        if do_stats:
            bit = _U(1) << _U(t % WORD)
            for i in range(N):
                for l in range(L):
                    words[i, l] |= bit * _U(s[i, l] > 0.0)
            if t % WORD == WORD - 1 or t == n_sweeps - 1:
                _fold_lane_words(words, t % WORD + 1, g, sum_s, sum_ss, do_corr)
            for l in range(L):
                d = en[l] - e_shift[g, l]
                sum_e[g, l] += d
                sum_e2[g, l] += d * d
        # per-chain outputs go to the chain's row (lane_row[g, l]; -1: a padding lane)
        if do_hist or do_codes or do_behaviour:
            for l in range(L):
                r = rows[l]
                if r < 0:
                    continue
                if do_hist:
                    for q in range(hist_sizes.shape[0]):
                        c = 0
                        for p in range(hist_sizes[q]):
                            c = 2 * c + (1 if s[hist_units[q, p], l] > 0.0 else 0)
                        counts[r, hist_offsets[q] + c] += 1
                if do_codes:
                    n_code = code_units.shape[0]
                    for w in range(codes.shape[2]):
                        c = 0
                        for p in range(w * CODE_BITS, min(n_code, (w + 1) * CODE_BITS)):
                            c = 2 * c + (1 if s[code_units[p], l] > 0.0 else 0)
                        codes[t, r, w] = c
                if do_behaviour:
                    y = body_height(env_all[g * L + l], env_p)
                    sum_height[r] += y
                    if y > max_height[r]:
                        max_height[r] = y


@njit(cache=True)
def _fold_lane_words(words, k, g, sum_s, sum_ss, do_corr):
    """Add k <= 64 packed sweeps to the sums (bit t of words[i, l] = 1 iff s_i = +1)."""
    N = words.shape[0]
    for i in range(N):
        for l in range(LANES):
            sum_s[g, i, l] += 2 * np.int64(_popcount(words[i, l])) - k
        if do_corr:
            for j in range(i + 1, N):
                for l in range(LANES):
                    sum_ss[g, i, j, l] += k - 2 * np.int64(_popcount(words[i, l] ^ words[j, l]))
    for i in range(N):
        for l in range(LANES):
            words[i, l] = _U(0)


@njit(cache=True, inline="always")
def _env_slot(b, l, s, I, base, hg, en, env_all, env_p, sensor_units, motor_units, sensed):
    """The environment step of lane l (chain b): act, step, sense, update fields and energy."""
    total = 0
    for m in range(motor_units.shape[0]):
        total += 1 if s[motor_units[m], l] > 0 else -1
    a = 0.0
    if 2 * abs(total) > motor_units.shape[0]:  # _sweep_kernels.decode_motors on the lane
        a = 1.0 if total > 0 else -1.0
    body_step(env_all[b], a, env_p)
    body_sense(env_all[b], env_p, sensed)
    for q in range(sensor_units.shape[0]):
        j = sensor_units[q]
        new_input = sensed[q]
        en[l] -= (new_input - I[j, l]) * s[j, l]
        I[j, l] = new_input
        base[j, l] = hg[j, l] + new_input


@njit(cache=True, parallel=True)
def run_lanes(s_all, J, Js, js_index, shared, h, I_all, tb_all, clamped, n_sweeps, chain_rng,
              group_rng, given, order, uniforms, embodied, env_all, env_p, sensor_units,
              motor_units, do_stats, do_corr,
              sum_s, sum_ss, e_shift, sum_e, sum_e2, lane_row, do_behaviour, sum_height,
              max_height, do_hist, hist_units, hist_sizes, hist_offsets, counts, do_codes,
              code_units, codes, do_traj, traj):
    """``n_sweeps`` sweeps of every group, groups in parallel (prange), all in place.

    Shapes (G groups, L = LANES, S slots = N or N + 1, B chains): s_all (G, N, L), J
    (G, N, N, L) per chain, or with ``shared`` Js (K, N, N) and js_index (G,): every lane of
    group g has couplings Js[js_index[g]] (J may then be empty); h / I_all (G, N, L), tb_all
    (G, L) = 2 beta, clamped (N,) bool, chain_rng (G * L, 4) and group_rng (G, 4) uint64
    streams, given draws order (T, G, S) int64 and uniforms (T, G, S, L), env_all (G * L, D)
    one row per lane (``embodied`` False: isolated), env_p / sensor_units / motor_units as in
    [`_sweep_kernels.run_kernel`][]. Lane-layout sums: sum_s (G, N, L)
    and sum_ss (G, N, N, L) int64 (strict upper triangle), e_shift / sum_e / sum_e2 (G, L).
    Chain-layout outputs, at row lane_row[g, l] (G, L) int64 of lane l of group g (-1:
    padding, skipped): sum_height / max_height (B,), counts (B, width) int64 dense group
    histograms (``numba_cpu.HistogramLayout``), codes (T, B, W) int64 ``pack_states`` words
    of code_units (U,) at row t for sweep t (``do_codes``, as the one-chain kernel).
    traj (T, G, N, L): the state after every sweep. Unused arrays may be empty.
    """
    for g in prange(s_all.shape[0]):
        run_group(g, s_all, J, Js, js_index, shared, h, I_all, tb_all, clamped, n_sweeps,
                  chain_rng, group_rng, given, order, uniforms, embodied, env_all, env_p,
                  sensor_units, motor_units, do_stats, do_corr, sum_s, sum_ss, e_shift, sum_e,
                  sum_e2, lane_row, do_behaviour, sum_height, max_height, do_hist, hist_units,
                  hist_sizes, hist_offsets, counts, do_codes, code_units, codes, do_traj, traj)
