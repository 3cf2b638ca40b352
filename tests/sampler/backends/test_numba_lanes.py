"""The lane kernel (torch_ising.sampler.backends.numba_lanes): trajectory for trajectory against the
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

from torch_ising.agents.embodied import make_embodiment  # noqa: E402
from torch_ising.sampler.backends.lanes_reference import (
    shared_order_embodied_sweeps,
    shared_order_sweeps,
)
from torch_ising.sampler.backends.numba_lanes import (
    LANES,
    LaneLayout,
    lane_draws,
    lane_embodied_sweeps,
    lane_sweeps,
    lane_sweeps_with_randomness,
)
from torch_ising.model.energy import energy  # noqa: E402
from torch_ising.model.exact import exact_statistics  # noqa: E402
from torch_ising.sampler.rules.glauber import random_state  # noqa: E402
from torch_ising.model.params import IsingParams  # noqa: E402
from torch_ising.sampler.statistics import SweepStatistics  # noqa: E402
from torch_ising.model.topology import embodied, fully_connected  # noqa: E402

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
        out.append(_chi2_p(counts, exact.probabilities[0] * EXACT_GROUPS))
    return out


def _chi2_p(counts: torch.Tensor, expected: torch.Tensor) -> float:
    """Pearson's chi-square p-value, bins expecting fewer than 5 pooled into one."""
    big = expected >= 5
    obs = torch.cat([counts[big], counts[~big].sum(0, keepdim=True)])
    exp = torch.cat([expected[big], expected[~big].sum(0, keepdim=True)])
    if exp[-1] == 0:
        obs, exp = obs[:-1], exp[:-1]
    chi2 = float(((obs - exp) ** 2 / exp).sum())
    return float(scipy_stats.chi2.sf(chi2, df=len(exp) - 1))


@pytest.mark.parametrize("shared", [True, False])
def test_every_lane_samples_its_exact_distribution(shared: bool) -> None:
    p = _lane_p_values(1.0, shared)
    assert min(p) > 1e-3, p
    wrong = _lane_p_values(1.1, shared)
    assert all(q < 1e-3 for q, beta in zip(wrong, LANE_BETAS) if beta >= 1.25), wrong


# ----- embodied ---------------------------------------------------------------------------
@pytest.mark.parametrize("env,sweeps", [("mountain-car", 31), ("acrobot", 13),
                                        ("cartpole", 17)])
def test_embodied_given_draws_match_the_reference(env: str, sweeps: int, monkeypatch) -> None:
    # CartPole, a user-style body, runs on the lane kernel through the same generated path
    from torch_ising.envs import registry
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    import torch_ising.envs.cartpole as cp
    emb = make_embodiment(cp.SPEC if env == "cartpole" else env, n_hidden=3)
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


# ----- the "numba-lanes" backend in the sampler core ----------------------------------------
def test_layout_groups_runs_of_equal_couplings() -> None:
    """Runs of equal J (IsingParams.repeat's layout) get groups of their own when they average
    >= L chains; otherwise chains sit contiguously with their own J. Round trips are exact."""
    g = torch.Generator().manual_seed(2)
    p = IsingParams.random(3, fully_connected(N), g)
    runs = p.repeat(11)  # 3 models x 11 chains: 2 groups each, 5 padding lanes per model
    lay = LaneLayout.of(runs.J)
    assert lay.shared and lay.groups == 6
    assert lay.js_index.tolist() == [0, 0, 1, 1, 2, 2]
    assert lay.js_chain.tolist() == [0, 11, 22]
    assert lay.slot[:12].tolist() == list(range(11)) + [16]
    assert (lay.lane_row >= 0).sum() == 33 and lay.lane_row[1, 3:].tolist() == [-1] * 5
    x = torch.randn(33, 4, generator=g, dtype=torch.float64).numpy()
    assert (lay.from_lanes(lay.to_lanes(x)) == x).all()
    Jl, Js = lay.couplings(runs.J.numpy())
    assert Js.shape == (3, N, N) and (Js[1] == p.J[1].numpy()).all()
    few = LaneLayout.of(p.repeat(2).J)  # runs of 2 < L: per-chain J, contiguous
    assert not few.shared and few.groups == 1 and few.slot.tolist() == list(range(6))


# Two models, each repeated over R groups of the 8 LANE_BETAS: chain (model, beta) has R
# independent samples (one per group), run through run() with backend="numba-lanes" (one
# session per call, groups sharing J through js_index). Tolerance and mutation as above:
# no (model, beta) may reject at p < 1e-3 (at this seed p = 0.04..0.99 over the 16); at 1.1
# beta those with beta >= 1.25 must (measured p <= 4e-4 there).
def _core_p_values(run_scale: float) -> list[float]:
    from torch_ising.sampler.recorders import StateCounts, Recording
    from torch_ising.sampler.core import Chains, run
    g = torch.Generator().manual_seed(EXACT_N + 1)
    models = IsingParams.random(2, fully_connected(EXACT_N), g, field_scale=0.4,
                                coupling_scale=0.4)
    r = EXACT_GROUPS // 2
    params = models.repeat(r * LANES)
    beta = LANE_BETAS.repeat(2 * r)
    rec = Recording.of([StateCounts({"all": tuple(range(EXACT_N))})], params.batch_size,
                       EXACT_N)
    run(Chains.start(params, g), params, beta * run_scale, 1, warmup=WARMUP, recording=rec,
        backend="numba-lanes")
    assert rec.backend == "numba-lanes"
    hist = rec.histograms["all"].result()
    first = hist.codes[:, 0, 0]  # one sweep recorded: one state per chain
    out = []
    for m in range(2):
        for lane in range(LANES):
            rows = torch.arange(m * r * LANES + lane, (m + 1) * r * LANES, LANES)
            counts = torch.bincount(first[rows], minlength=2 ** EXACT_N).double()
            exact = exact_statistics(models.select([m]), float(LANE_BETAS[lane]),
                                     return_probabilities=True).probabilities[0] * r
            out.append(_chi2_p(counts, exact))
    return out


def test_backend_samples_every_chain_exactly_with_groups_sharing_couplings() -> None:
    p = _core_p_values(1.0)
    assert min(p) > 1e-3, p
    wrong = _core_p_values(1.1)
    assert all(q < 1e-3 for q, beta in zip(wrong, LANE_BETAS.repeat(2)) if beta >= 1.25), wrong


@pytest.mark.parametrize("env", ["mountain-car", "acrobot"])
def test_session_counts_in_its_kernel_what_its_states_give(env: str) -> None:
    """A beta-sweep layout (2 agents x 11 betas, shared J) on the lane session: counts, codes
    of a group too large for a dense table, and heights recorded in the kernel equal those
    the sampler takes from the same session's states sweep by sweep; same seed, same counts;
    the chains come back in the input dtype."""
    from torch_ising.agents.embodied import EmbodiedAgents
    from torch_ising.sampler.backends import sessions
    from torch_ising.sampler.recorders import Behaviour, Recording, StateCounts
    from torch_ising.sampler.core import Chains, Sampler
    agents = EmbodiedAgents.new(env, 13, 2, torch.Generator().manual_seed(4))
    top = agents.topology
    params = IsingParams.random(2, top, torch.Generator().manual_seed(6), coupling_scale=0.7)
    chains = params.repeat(11)
    betas = torch.linspace(0.3, 2.0, 11, dtype=torch.float64).repeat(2)
    n = top.n_units
    groups = {"hidden": tuple(range(4, 17)), "sensors": (0, 1, 2, 3), "all": tuple(range(n))}
    out = {}
    budget = sessions.KERNEL_DENSE_BYTES
    sessions.KERNEL_DENSE_BYTES = 1 << 16  # "all" (19 units) gets codes, not a table
    try:
        for fuse in (True, False, True):
            rec = Recording.of([StateCounts(groups), Behaviour()], 22, n)
            s = Sampler(chains, betas, embodiment=agents.embodiment, backend="numba-lanes")
            s.start(Chains.start(chains, torch.Generator().manual_seed(9), agents.embodiment))
            assert s.path == "kernel" and s._session.layout.shared
            s.sweep(97, rec, warmup=4, fuse=fuse, chunk=29)
            out.setdefault(fuse, []).append((rec.counts(), rec.counted_by,
                                             rec.behaviour.mean_height, s.chains))
    finally:
        sessions.KERNEL_DENSE_BYTES = budget
    fused, stepped = out[True][0], out[False][0]
    assert fused[1] == "kernel" and stepped[1] == "torch"
    for gname in groups:
        assert torch.equal(fused[0][gname], stepped[0][gname]), gname
        assert torch.equal(fused[0][gname], out[True][1][0][gname])  # same seed, same counts
        assert int(fused[0][gname].sum()) == 22 * 97
    torch.testing.assert_close(fused[2], stepped[2], rtol=1e-12, atol=0)
    assert torch.equal(fused[3].spins, stepped[3].spins)
    assert fused[3].spins.dtype == params.dtype and fused[3].env_state.shape == (22, 4 if env == "acrobot" else 2)


def test_backend_is_registered_opt_in_and_refuses_what_it_cannot_run() -> None:
    from torch_ising.sampler.registry import auto_backend_name, backend_names
    from torch_ising.agents.bodies import EnvSpec  # noqa: F401  (a user body: below)
    from torch_ising.sampler.core import Chains, run
    assert "numba-lanes" in backend_names("embodied")
    assert auto_backend_name("cpu", "embodied") == "numba"
    with pytest.raises(ValueError, match="CPU tensors"):
        lane_sweeps(torch.ones(2, 3, device="meta"), torch.zeros(3, 3), torch.zeros(2, 3),
                    1.0, 1, 0)
    p = IsingParams.random(2, fully_connected(N), torch.Generator().manual_seed(1))
    a = run(Chains.start(p, torch.Generator().manual_seed(3)), p, 0.9, 25,
            backend="numba-lanes")
    b = run(Chains.start(p, torch.Generator().manual_seed(3)), p, 0.9, 25,
            backend="numba-lanes")
    assert torch.equal(a.spins, b.spins)
