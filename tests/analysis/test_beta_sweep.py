"""Tests of analysis.beta_sweep: recorded entropies against exact ones, heights, resuming."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torch_ising.analysis.agent_runs import zipf_counts
from torch_ising.analysis.beta_sweep import (
    SweepConfig,
    curves,
    load_sweep,
    noise_scaled_smoothing,
    record_beta_sweep,
    run_beta_sweeps,
    sweep_path,
    unit_groups,
)
from torch_ising.sampler.histograms import pack_states
from torch_ising.sampler.backends import sessions
from torch_ising.sampler.recorders import code_weights
from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.model.exact import exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied

N_SENSORS, N_HIDDEN, N_MOTORS = 2, 2, 1          # N = 5 units, 32 joint states
INPUT = torch.tensor([0.7, -1.3], dtype=torch.float64)


def fixed_input_embodiment() -> Embodiment:
    """An environment that feeds a constant input; its state counts env steps (height)."""
    topo = embodied(N_HIDDEN, N_SENSORS, N_MOTORS)
    return Embodiment(
        reset=lambda b, gen, dtype: torch.zeros(b, 1, dtype=dtype, device=gen.device),
        step=lambda env, action: env + 1.0,
        sense=lambda env: INPUT.to(env.dtype).expand(env.shape[0], -1),
        act=lambda motors: motors.mean(-1),
        height=lambda env: env[:, 0],
        sensor_units=topo.group("sensors"), motor_units=topo.group("motors"),
        name="fixed-input")


def test_full_state_entropy_matches_clamped_field_model():
    topo = embodied(N_HIDDEN, N_SENSORS, N_MOTORS)
    gen = torch.Generator().manual_seed(3)
    params = IsingParams.random(2, topo, gen)
    betas = np.array([0.3, 1.0, 2.0])
    sweeps, warmup, reset_every = 3000, 7, 1000
    cfg = SweepConfig(sweeps=sweeps, reset_every=reset_every, warmup=warmup, chunk=97)
    res = record_beta_sweep(params, fixed_input_embodiment(), betas, cfg, gen)
    assert res.path == "loop"  # a user environment has no kernel form
    assert res.entropy["all"].shape == (2, 3)
    rep = params.repeat(3)
    beta = torch.as_tensor(betas).repeat(2)
    field = torch.zeros(6, topo.n_units, dtype=torch.float64)
    field[:, list(topo.group("sensors"))] = INPUT
    ex = exact_statistics(rep, beta, field=field, return_probabilities=True)
    p = ex.probabilities
    exact = ex.entropy.reshape(2, 3).numpy()
    # Tolerance: plug-in bias is at most (K-1)/(2T) with K = 32 states; its sampling sd is
    # sqrt(tau Var(log p) / T). With |h|, |J| <= 1 at beta <= 2 on 5 units the integrated
    # autocorrelation time tau of a random-order Glauber sweep is below ~5 sweeps, so 5 sd
    # with tau = 5 is a bound that a correct sampler exceeds with probability < 1e-5.
    var_log_p = (p * torch.log(p) ** 2).sum(1) - ((p * torch.log(p)).sum(1)) ** 2
    sd = torch.sqrt(5.0 * var_log_p / sweeps).reshape(2, 3).numpy()
    tol = (2 ** topo.n_units - 1) / (2 * sweeps) + 5 * sd + 1e-3
    np.testing.assert_array_less(np.abs(res.entropy["all"] - exact), tol)
    # the same run is far from the entropy at a wrong beta: the test can fail
    assert np.abs(res.entropy["all"][:, 0] - exact[:, 2]).min() > 5 * tol.max()
    # heights: after each reset the env state is 0, then warmup steps, then recorded steps
    # 1..reset_every; the mean over recorded sweeps is warmup + (reset_every + 1) / 2
    np.testing.assert_allclose(res.mean_height, warmup + (reset_every + 1) / 2)


@pytest.mark.parametrize("kernel_histograms", [True, False])
def test_kernel_path_exact_for_independent_units(kernel_histograms):
    """Mountain Car agents with J = 0: hidden and motor units are independent coins with
    P(+1) = sigmoid(2 beta h_i), fresh every sweep, whatever the environment does."""
    gen = torch.Generator().manual_seed(5)
    agents = EmbodiedAgents.new("mountain-car", 3, 2, gen)
    h = (torch.rand(2, agents.n_units, generator=gen, dtype=torch.float64) * 2 - 1)
    h[:, list(agents.topology.group("sensors"))] = 0.0
    params = IsingParams(h, torch.zeros_like(agents.params.J), agents.topology)
    betas = np.array([0.2, 1.0, 4.0])
    sweeps = 4000
    res = record_beta_sweep(params, agents.embodiment, betas,
                            SweepConfig(sweeps=sweeps, reset_every=1500), gen,
                            kernel_histograms=kernel_histograms)
    assert res.path == "kernel"
    assert res.histograms == ("kernel" if kernel_histograms else "torch")
    for group in ("hidden", "motors"):
        units = list(agents.topology.group(group))
        q = torch.sigmoid(2 * torch.as_tensor(betas)[None, :, None] * h[:, None, units])
        hb = -(q * torch.log(q) + (1 - q) * torch.log1p(-q))
        exact = hb.sum(-1).numpy()
        # independent samples: sd of the plug-in entropy = sqrt(Var(log p) / T) <= ~0.03 here;
        # with the bias 2^n / 2T, 0.06 is > 4 sd
        np.testing.assert_allclose(res.entropy[group], exact, atol=0.06)
    assert np.all(res.mean_height >= -1) and np.all(res.mean_height <= 1)
    assert res.n_states["sensors"].max() <= 16


@pytest.mark.parametrize("env,n_hidden,budget", [("mountain-car", 3, None), ("acrobot", 13, None),
                                                 ("acrobot", 13, 0)])
def test_kernel_histograms_equal_torch_packing(env, n_hidden, budget, monkeypatch):
    """Same seed, same chain streams: the kernel's own counts (dense groups, and for N_h = 13
    the 19-unit full state: a dense kernel table within the default memory budget, the kernel's
    code words and a sparse histogram with a zero budget) equal exactly the counts of the
    states copied out after every sweep and packed in torch."""
    if budget is not None:
        monkeypatch.setattr(sessions, "KERNEL_DENSE_BYTES", budget)
    sparse_groups = []
    plan = sessions.KernelHistograms.plan.__func__

    def spy(cls, *args):
        made = plan(cls, *args)
        if made is not None and made.big_name is not None:
            sparse_groups.append(made.big_name)
        return made

    monkeypatch.setattr(sessions.KernelHistograms, "plan", classmethod(spy))
    agents = EmbodiedAgents.new(env, n_hidden, 2, torch.Generator().manual_seed(11))
    cfg = SweepConfig(sweeps=263, reset_every=101, warmup=3, chunk=37, max_group_units=19)
    out = {}
    for kh in (True, False):
        out[kh] = record_beta_sweep(agents.params, agents.embodiment, [0.5, 2.0], cfg,
                                    torch.Generator().manual_seed(7), keep_counts=True,
                                    kernel_histograms=kh)
    new, old = out[True], out[False]
    assert new.histograms == "kernel" and old.histograms == "torch"
    assert set(new.counts) == set(old.counts) == {"hidden", "sensors", "motors", "all"}
    for g in old.counts:
        assert torch.equal(new.counts[g], old.counts[g]), g
        assert int(new.counts[g].sum()) == 4 * cfg.sweeps
        np.testing.assert_array_equal(new.entropy[g], old.entropy[g])
        np.testing.assert_array_equal(new.n_states[g], old.n_states[g])
    # heights: the same trajectory summed in another order
    np.testing.assert_allclose(new.mean_height, old.mean_height, rtol=1e-12, atol=1e-12)
    assert new.n_states["all"].max() > 20  # varied states: the comparison can fail
    assert sparse_groups == (["all"] if budget == 0 else [])


@pytest.mark.parametrize("budget", [None, 0])
def test_zipf_counts_kernel_path(budget, monkeypatch):
    # the 17-unit full state: a dense kernel table, or (zero budget) the kernel's code words
    # with no dense group at all
    if budget is not None:
        monkeypatch.setattr(sessions, "KERNEL_DENSE_BYTES", budget)
    agents = EmbodiedAgents.new("mountain-car", 11, 2, torch.Generator().manual_seed(2))
    counts = zipf_counts(agents, sweeps=300, reset_every=130, beta=1.0, seed=4)
    assert len(counts) == 2 and all(int(c.sum()) == 300 and c.min() > 0 for c in counts)
    gen = torch.Generator().manual_seed((4 * 1_000_003 + 11) % 2 ** 63)
    ref = record_beta_sweep(agents.params, agents.embodiment, [1.0],
                            SweepConfig(n_betas=1, beta_min=1.0, beta_max=1.0, sweeps=300,
                                        reset_every=130), gen,
                            groups={"all": tuple(range(agents.n_units))}, keep_counts=True,
                            kernel_histograms=False).counts["all"].numpy()
    for mine, theirs in zip(counts, ref):
        np.testing.assert_array_equal(np.sort(mine), np.sort(theirs[theirs > 0]))


def test_code_weights_match_pack_states():
    gen = torch.Generator().manual_seed(0)
    s = torch.where(torch.rand(3, 11, 13, generator=gen) < 0.5, -1.0, 1.0).double()
    groups = unit_groups(13, (0, 1, 2, 3), (11, 12))
    codes = ((s > 0).double() @ code_weights(groups, 13, s.device)).long()
    for col, units in enumerate(groups.values()):
        assert torch.equal(codes[..., col], pack_states(s[..., list(units)])[..., 0])


def test_resume_skips_finished_sizes(tmp_path):
    gen = torch.Generator().manual_seed(1)
    made = []

    def agents_for(nh):
        made.append(nh)
        return EmbodiedAgents.new("acrobot", nh, 2, torch.Generator().manual_seed(nh))

    cfg = SweepConfig(n_betas=5, sweeps=40, reset_every=20)
    first = run_beta_sweeps(agents_for, [1, 2], cfg, tmp_path, label="t")
    assert made == [1, 2] and sweep_path(tmp_path, 2).is_file()
    again = run_beta_sweeps(agents_for, [1, 2, 3], cfg, tmp_path, label="t")
    assert made == [1, 2, 3]  # only the new size was computed
    np.testing.assert_array_equal(again[2].entropy["hidden"], first[2].entropy["hidden"])
    loaded = load_sweep(sweep_path(tmp_path, 1))
    assert loaded.entropy["hidden"].shape == (2, 5) and loaded.names == first[1].names
    c = curves(loaded, "hidden", smoothing=1.0)
    assert c["heat_capacity"].shape == (2, 5) and c["susceptibility"].shape == (2, 5)
    with pytest.raises(ValueError, match="other settings"):
        run_beta_sweeps(agents_for, [1], SweepConfig(n_betas=5, sweeps=41, reset_every=20),
                        tmp_path, label="t")
    del gen


def test_bad_input():
    with pytest.raises(ValueError, match="sweeps"):
        SweepConfig(sweeps=0)
    with pytest.raises(ValueError, match="beta_min"):
        SweepConfig(beta_min=-1.0)
    topo = embodied(1)
    params = IsingParams.zeros(1, topo)
    with pytest.raises(ValueError, match="betas"):
        record_beta_sweep(params, fixed_input_embodiment(), [-1.0], SweepConfig(), None)
    assert math.isfinite(SweepConfig().betas[-1])


def test_noise_scaled_smoothing_estimates_the_noise():
    rng = np.random.default_rng(0)
    k, sigma = 101, 0.03
    x = np.linspace(-2.3, 2.3, k)
    y = np.tanh(x)[None, :] + sigma * rng.standard_normal((7, k))
    s = noise_scaled_smoothing(y)
    # E[s] = K sigma^2 (plus a small bend term); 7 x 99 second differences give ~20% scatter
    np.testing.assert_allclose(s, k * sigma ** 2, rtol=0.35)
    with pytest.raises(ValueError, match="smoothing"):
        curves(load_sweep_like(), "hidden", smoothing="sharp")


def load_sweep_like():
    from torch_ising.analysis.beta_sweep import BetaSweepResult
    betas = np.geomspace(0.1, 10, 9)
    return BetaSweepResult(betas, ["a"], 1, np.zeros((1, 9)), {"hidden": np.ones((1, 9))},
                           {"hidden": np.ones((1, 9))}, {"hidden": np.ones((1, 9))},
                           {"hidden": 1})


def test_explicit_kernel_backend_refuses_an_embodiment_it_cannot_run():
    # A user body (no kernel form): "auto" runs it on the loop path and says so; naming the
    # kernel is an error, not a silent change of path (it used to run the loop quietly).
    import dataclasses

    gen = torch.Generator().manual_seed(3)
    agents = EmbodiedAgents.new("mountain-car", 2, 2, gen)
    user = dataclasses.replace(agents.embodiment, kernel=None, name="my-car")
    cfg = SweepConfig(sweeps=30, reset_every=30)
    res = record_beta_sweep(agents.params, user, [1.0], cfg, torch.Generator().manual_seed(1))
    assert res.path == "loop"
    with pytest.raises(ValueError, match="backend 'numba' cannot run embodiment 'my-car'"):
        record_beta_sweep(agents.params, user, [1.0], dataclasses.replace(cfg, backend="numba"),
                          torch.Generator().manual_seed(1))
    kernel = record_beta_sweep(agents.params, agents.embodiment, [1.0],
                               dataclasses.replace(cfg, backend="numba"),
                               torch.Generator().manual_seed(1))
    assert kernel.path == "kernel"


def test_a_foreign_file_is_not_read_as_a_beta_sweep(tmp_path):
    from torch_ising._utils.io import FileFormatError, save_npz_atomic
    path = sweep_path(tmp_path, 2)
    save_npz_atomic(path, {"betas": np.ones(3), "names": np.array(["a"]),
                           "mean_height": np.zeros((1, 3)), "n_hidden": np.int64(2)},
                    settings={"format": "something else"})
    with pytest.raises(FileFormatError, match="not a beta-sweep file"):
        load_sweep(path)
    cfg = SweepConfig(n_betas=2, sweeps=10, reset_every=10)
    with pytest.raises(FileFormatError, match="not a beta-sweep file"):
        run_beta_sweeps({}, [2], cfg, tmp_path)
