"""The lane kernel (torch_ising.backends.numba_lanes): trajectory for trajectory against the
eager shared-order reference on the same draws, its own draws as documented, exact-enumeration
chi-square on every lane, reproducibility, and the fused sums against the trajectory.

Sizes avoid multiples of the lane count: N = 7 units, B = 3 L + 5 chains (the last group has
3 padding lanes), T = 11 sweeps; the sums run T = 150 sweeps to cross the 64-sweep bit words.
"""

from __future__ import annotations

import pytest
import torch

pytest.importorskip("numba")
scipy_stats = pytest.importorskip("scipy.stats")

from torch_ising.agents import make_embodiment  # noqa: E402
from torch_ising.backends.lanes_reference import (shared_order_embodied_sweeps,  # noqa: E402
                                                  shared_order_sweeps)
from torch_ising.backends.numba_lanes import (LANES, lane_draws, lane_embodied_sweeps,  # noqa: E402
                                              lane_sweeps, lane_sweeps_with_randomness)
from torch_ising.energy import energy  # noqa: E402
from torch_ising.exact import exact_statistics  # noqa: E402
from torch_ising.glauber import random_state  # noqa: E402
from torch_ising.params import IsingParams  # noqa: E402
from torch_ising.statistics import SweepStatistics  # noqa: E402
from torch_ising.topology import embodied, fully_connected  # noqa: E402

B, N, T = 3 * LANES + 5, 7, 11


def _setup(shared: bool, seed: int = 0, b: int = B, n: int = N):
    g = torch.Generator().manual_seed(seed)
    p = IsingParams.random(1 if shared else b, fully_connected(n), g, field_scale=0.4,
                           coupling_scale=0.8)
    if shared:
        p = p.repeat(b)
    h = torch.randn(b, n, generator=g, dtype=torch.float64) * 0.4  # per-chain h either way
    p = IsingParams(h=h, J=p.J.contiguous(), topology=p.topology)
    beta = 0.5 + torch.rand(b, generator=g, dtype=torch.float64)
    return p, random_state(b, n, g), beta, g


def _J(p: IsingParams, shared: bool) -> torch.Tensor:
    return p.J[0] if shared else p.J


@pytest.mark.parametrize("shared", [False, True])
@pytest.mark.parametrize("case", ["plain", "field", "clamped"])
def test_given_draws_match_the_shared_order_reference(shared: bool, case: str) -> None:
    p, s0, beta, g = _setup(shared)
    field = (torch.randn(B, N, generator=g, dtype=torch.float64) if case == "field" else None)
    clamped = (torch.tensor([True, False, False, True, False, False, True])
               if case == "clamped" else None)
    order, u = lane_draws(7, B, N, T)
    ref = shared_order_sweeps(s0, p, beta, order, u, LANES, field, clamped)
    run = lane_sweeps_with_randomness(s0, _J(p, shared), p.h, beta, order, u, field=field,
                                      clamped=clamped, trajectory=True)
    assert torch.equal(run.trajectory, ref)
    assert torch.equal(run.state, ref[-1])
    assert (ref[1:] != ref[:-1]).any()  # the chains did move
    if clamped is not None:
        assert torch.equal(ref[:, :, clamped], s0[:, clamped].expand(T, B, 3))


@pytest.mark.parametrize("shared", [False, True])
def test_own_draws_are_the_documented_ones(shared: bool) -> None:
    p, s0, beta, _ = _setup(shared, seed=1)
    order, u = lane_draws(123, B, N, T)
    ref = shared_order_sweeps(s0, p, beta, order, u, LANES)
    run = lane_sweeps(s0, _J(p, shared), p.h, beta, T, 123, trajectory=True)
    assert torch.equal(run.trajectory, ref)
    # every group's orders are permutations, and groups do not share them
    assert torch.equal(order.sort(-1).values, torch.arange(N).expand_as(order))
    assert not torch.equal(order[:, 0], order[:, 1])


def test_padding_and_extra_groups_change_no_chain() -> None:
    p, s0, beta, _ = _setup(False, seed=2)
    full = lane_sweeps(s0, p.J, p.h, beta, T, 9, trajectory=True).trajectory
    k = 2 * LANES + 3  # a partial last group, one group fewer
    part = lane_sweeps(s0[:k], p.J[:k], p.h[:k], beta[:k], T, 9, trajectory=True).trajectory
    assert torch.equal(part, full[:, :k])


def test_same_seed_same_result_other_seed_other_result() -> None:
    p, s0, beta, _ = _setup(True, seed=3)
    a, b, c = (lane_sweeps(s0, p.J[0], p.h, beta, T, seed, trajectory=True).trajectory
               for seed in (5, 5, 6))
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    gen = torch.Generator().manual_seed(4)
    d = lane_sweeps(s0, p.J[0], p.h, beta, T, gen).state
    e = lane_sweeps(s0, p.J[0], p.h, beta, T, torch.Generator().manual_seed(4)).state
    assert torch.equal(d, e)


def _codes(states: torch.Tensor) -> torch.Tensor:
    n = states.shape[-1]
    return ((states > 0).long() * 2 ** torch.arange(n - 1, -1, -1)).sum(-1)


@pytest.mark.parametrize("shared", [False, True])
def test_fused_sums_equal_the_trajectory(shared: bool) -> None:
    sweeps = 150
    p, s0, beta, g = _setup(shared, seed=5)
    field = torch.randn(B, N, generator=g, dtype=torch.float64)
    groups = [(0, 3, 5), (6,), tuple(range(N))]
    run = lane_sweeps(s0, _J(p, shared), p.h, beta, sweeps, 11, field=field, moments=True,
                      hist_groups=groups, trajectory=True)
    traj = run.trajectory
    assert run.count == sweeps
    assert torch.equal(run.sum_s, traj.sum(0))
    assert torch.equal(run.sum_ss, torch.einsum("tbi,tbj->bij", traj, traj))
    e = torch.stack([energy(traj[t], p, field) for t in range(sweeps)])
    e0 = energy(s0, p, field)
    torch.testing.assert_close(run.e_shift, e0, rtol=0, atol=1e-10)
    torch.testing.assert_close(run.sum_e, (e - e0).sum(0), rtol=0, atol=1e-8)
    torch.testing.assert_close(run.sum_e2, ((e - e0) ** 2).sum(0), rtol=1e-12, atol=1e-7)
    stats = SweepStatistics(B, N)
    run.fold_into(stats)
    ref = SweepStatistics(B, N)
    for t in range(sweeps):
        ref.update(traj[t], e[t])
    torch.testing.assert_close(stats.energy_var, ref.energy_var, rtol=1e-9, atol=1e-9)
    offset = 0
    for grp in groups:
        want = torch.stack([torch.bincount(_codes(traj[:, b][:, list(grp)]),
                                           minlength=2 ** len(grp)) for b in range(B)])
        assert torch.equal(run.hist[:, offset:offset + 2 ** len(grp)], want)
        offset += 2 ** len(grp)


# ----- exact enumeration ------------------------------------------------------------------
# One lane = one beta (the shared-J beta-sweep layout); G groups give G independent samples
# per lane (chains of different groups share nothing; lanes of one group share orders), so
# Pearson's chi-square (bins below 5 expected pooled) applies lane by lane. Tolerance: no lane
# may reject at p < 1e-3; a correct sampler passes all 8 with probability > 0.99 for a fresh
# seed, and the seed is fixed, so the outcome is fixed. At this seed the lowest lanes are
# p = 0.005 and 0.018 (beta 1.5, 1.75); a 40000-group run at another seed gave p in
# 0.05..0.8 on every lane, so no bias shows at 5x the sample. Warm-up 100 sweeps (twice
# test_glauber's 50: the lanes go up to beta 2.5). Per-chain J runs the same draws through the
# interleaved-J code path, so it must give the same p-values.
# Mutation: the run at 1.1 beta must be rejected (p < 1e-3) on the lanes with beta >= 1.25
# (measured p < 3e-6 there; at beta 0.5..1 the 10% error is too weak to see at this size).
EXACT_GROUPS, EXACT_N, WARMUP = 8000, 5, 100
LANE_BETAS = torch.tensor([0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.5], dtype=torch.float64)


def _lane_p_values(run_scale: float, shared: bool) -> list[float]:
    g = torch.Generator().manual_seed(EXACT_N)
    model = IsingParams.random(1, fully_connected(EXACT_N), g, field_scale=0.4,
                               coupling_scale=0.4)
    b = EXACT_GROUPS * LANES
    beta = LANE_BETAS.repeat(EXACT_GROUPS)
    J = model.J[0] if shared else model.J.expand(b, -1, -1).contiguous()
    s0 = random_state(b, EXACT_N, g)
    state = lane_sweeps(s0, J, model.h.expand(b, -1), beta * run_scale, WARMUP, 17).state
    out = []
    for lane in range(LANES):
        exact = exact_statistics(model, float(LANE_BETAS[lane]), return_probabilities=True)
        counts = torch.bincount(_codes(state[lane::LANES]), minlength=2 ** EXACT_N).double()
        expected = exact.probabilities[0] * EXACT_GROUPS
        big = expected >= 5
        obs = torch.cat([counts[big], counts[~big].sum(0, keepdim=True)])
        exp = torch.cat([expected[big], expected[~big].sum(0, keepdim=True)])
        if exp[-1] == 0:
            obs, exp = obs[:-1], exp[:-1]
        chi2 = float(((obs - exp) ** 2 / exp).sum())
        out.append(float(scipy_stats.chi2.sf(chi2, df=len(exp) - 1)))
    return out


@pytest.mark.parametrize("shared", [True, False])
def test_every_lane_samples_its_exact_distribution(shared: bool) -> None:
    p = _lane_p_values(1.0, shared)
    assert min(p) > 1e-3, p
    wrong = _lane_p_values(1.1, shared)
    assert all(q < 1e-3 for q, beta in zip(wrong, LANE_BETAS) if beta >= 1.25), wrong


# ----- embodied ---------------------------------------------------------------------------
@pytest.mark.parametrize("env,sweeps", [("mountain-car", 31), ("acrobot", 13)])
def test_embodied_given_draws_match_the_reference(env: str, sweeps: int) -> None:
    emb = make_embodiment(env, n_hidden=3)
    top = embodied(3)
    b, n = 2 * LANES + 3, top.n_units
    g = torch.Generator().manual_seed(13)
    p = IsingParams.random(b, top, g, coupling_scale=2.0)
    beta = 0.5 + torch.rand(b, generator=g, dtype=torch.float64)
    s0 = random_state(b, n, g)
    e0 = emb.reset(b, g, torch.float64)
    f0 = emb.input_field(e0, n)
    order, u = lane_draws(21, b, n + 1, sweeps)
    s_ref, e_ref, f_ref = shared_order_embodied_sweeps(s0, e0, f0, p, beta, order, u, LANES,
                                                       emb)
    run = lane_embodied_sweeps(s0, e0, f0, p.J, p.h, beta, sweeps, 0, emb, order=order,
                               uniforms=u, trajectory=True, moments=True, behaviour=True)
    assert torch.equal(run.trajectory, s_ref)
    torch.testing.assert_close(run.env_state, e_ref[-1], rtol=0, atol=1e-12)
    assert torch.equal(run.field, f_ref[-1])
    assert not torch.equal(e_ref[-1], e0)
    mine = lane_embodied_sweeps(s0, e0, f0, p.J, p.h, beta, sweeps, 21, emb, trajectory=True)
    assert torch.equal(mine.trajectory, s_ref)  # its own draws are lane_draws'
    heights = torch.stack([emb.height(e_ref[t]) for t in range(sweeps)])
    torch.testing.assert_close(run.sum_height, heights.sum(0), rtol=0, atol=1e-9)
    en = torch.stack([energy(s_ref[t], p, f_ref[t]) for t in range(sweeps)])
    torch.testing.assert_close(run.sum_e, (en - energy(s0, p, f0)).sum(0), rtol=0, atol=1e-8)
