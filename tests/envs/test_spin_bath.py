"""The spin-bath body: its embodied sweep samples exp(-beta E_total) of agent + environment."""

import math

import pytest
import torch
from scipy import stats

import torch_ising.envs.spin_bath as sb
from torch_ising.envs import registry
from torch_ising.envs.registry import get_env
from torch_ising.model.params import IsingParams
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.histograms import pack_states

N_HIDDEN = 1
BATH = sb.SpinBathParams(n_env=2, env_coupling=0.4, env_field=0.2, sensor_coupling=0.8,
                         motor_coupling=-0.9)


def _controller(seed: int) -> IsingParams:
    topo = sb.spin_bath_topology(N_HIDDEN)
    return IsingParams.random(1, topo, torch.Generator().manual_seed(seed))


def _sample(params: IsingParams, env_beta: float, beta: float, n_chains: int, sweeps: int,
            seed: int) -> torch.Tensor:
    """Joint codes (agent spins then environment spins) of the final state of n_chains
    independent chains after ``sweeps`` embodied sweeps."""
    emb = sb.spin_bath_embodiment(N_HIDDEN, BATH)
    many = params.repeat(n_chains)
    chains = Chains.start(many, torch.Generator().manual_seed(seed), emb)
    chains.env_state = sb.set_beta(chains.env_state, env_beta)
    out = run(chains, many, beta, sweeps, embodiment=emb)
    joint = torch.cat([out.spins, out.env_state[:, :BATH.n_env]], 1)
    return pack_states(joint)[:, 0], out


def _chi_square_p(codes: torch.Tensor, probs: torch.Tensor) -> float:
    # bins expected below 5 are merged into one (the chi-square approximation needs >= 5)
    n = codes.numel()
    observed = torch.bincount(codes, minlength=probs.numel()).to(torch.float64)
    expected = probs.to(torch.float64) * n
    big = expected >= 5
    obs = torch.cat([observed[big], observed[~big].sum().reshape(1)])
    exp = torch.cat([expected[big], expected[~big].sum().reshape(1)])
    if float(exp[-1]) < 5:
        obs, exp = obs[:-1], exp[:-1]
        obs[-1] += observed[~big].sum()  # keep the totals equal
        exp[-1] += expected[~big].sum()
    return float(stats.chisquare(obs.numpy(), exp.numpy()).pvalue)


@pytest.mark.parametrize("beta", [1.0, 0.7])
def test_joint_histogram_is_the_boltzmann_distribution(beta):
    # 7 agent + 2 environment spins (512 states); 20000 independent chains, 60 sweeps each (the
    # exact chain mixes in a few sweeps at these couplings). A correct sampler gives a uniform
    # p-value: the 1e-3 threshold fails by chance once in a thousand seeds (the seed is fixed).
    params = _controller(5)
    codes, _ = _sample(params, beta, beta, 20_000, 60, seed=11)
    probs = sb.exact_joint_distribution(params, BATH, beta)[0]
    assert _chi_square_p(codes, probs) > 1e-3


def test_a_mismatched_environment_beta_is_detected():
    # the same test can fail: the environment at beta 0.4 while the agent is at 1
    params = _controller(5)
    codes, _ = _sample(params, 0.4, 1.0, 20_000, 60, seed=12)
    probs = sb.exact_joint_distribution(params, BATH, 1.0)[0]
    assert _chi_square_p(codes, probs) < 1e-6


def test_sampled_heat_capacity_matches_the_exact_one():
    # C = beta^2 Var(E_total) from 20000 independent samples: its sd is ~ C sqrt(2 / n)
    # (Gaussian-like energy, kurtosis ignored, hence 5 sd)
    params, beta = _controller(6), 1.0
    _, out = _sample(params, beta, beta, 20_000, 60, seed=13)
    e = sb.total_energy(out.spins, out.env_state[:, :BATH.n_env], params.repeat(20_000), BATH)
    sampled = beta ** 2 * float(e.var())
    exact = float(sb.exact_heat_capacity(params, BATH, torch.tensor([beta]))[0, 0])
    assert sampled == pytest.approx(exact, abs=5 * exact * math.sqrt(2 / 20_000))


def test_exact_heat_capacity_is_the_curvature_of_log_z():
    params = _controller(7)
    states = sb.all_states(params.n_units + BATH.n_env)
    n = params.n_units
    e = sb.total_energy(states[:, :n], states[:, n:], params.repeat(states.shape[0]), BATH)
    log_z = lambda b: float(torch.logsumexp(-b * e, 0))  # noqa: E731
    beta, d = 0.9, 1e-3
    curvature = (log_z(beta + d) - 2 * log_z(beta) + log_z(beta - d)) / d ** 2
    c = float(sb.exact_heat_capacity(params, BATH, torch.tensor([beta]))[0, 0])
    assert c == pytest.approx(beta ** 2 * curvature, rel=1e-5)


def test_act_codes_every_interface_pattern_exactly():
    patterns = sb.all_states(sb.N_INTERFACE)
    codes = sb.SpinBathModule.act(patterns)
    assert codes.tolist() == list(range(64))
    assert torch.equal(sb._decode(codes).to(patterns.dtype), patterns)
    with pytest.raises(ValueError, match="spin_bath_topology"):
        sb.SpinBathModule.act(torch.ones(3, 2))


def test_uniforms_are_uniform_and_reproducible():
    key = torch.arange(2000, dtype=torch.int64)
    counter = torch.full((2000,), 3, dtype=torch.int64)
    u = sb._uniforms(key, counter, 8, torch.float64)
    assert torch.equal(u, sb._uniforms(key, counter, 8, torch.float64))
    assert bool(((u > 0) & (u < 1)).all())
    # 16 equal bins of 16000 draws: chi-square with 15 dof, p > 1e-3 (fixed keys)
    hist = torch.histc(u, bins=16, min=0.0, max=1.0)
    assert stats.chisquare(hist.numpy()).pvalue > 1e-3
    assert not torch.equal(u, sb._uniforms(key, counter + 1, 8, torch.float64))


def test_step_checks_and_counter():
    module = sb.SpinBathModule(BATH.n_env)
    state = module.reset(BATH, 4, torch.Generator().manual_seed(0))
    assert state.shape == (4, BATH.n_env + 3)
    stepped = module.step(state, torch.zeros(4), BATH)
    assert stepped[:, -1].tolist() == [1.0] * 4
    assert set(stepped[:, :BATH.n_env].flatten().tolist()) <= {-1.0, 1.0}
    with pytest.raises(ValueError, match="interface code"):
        module.step(state, torch.full((4,), 64.0), BATH)
    with pytest.raises(ValueError, match="float64"):
        module.reset(BATH, 4, torch.Generator(), dtype=torch.float32)
    with pytest.raises(ValueError, match="n_env"):
        sb.SpinBathParams(n_env=0)


@pytest.fixture
def spin_bath_registered(monkeypatch):
    """"spin-bath" registered by ``register()``, for one test only."""
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    sb.register()


def test_registered_and_wired_through_the_agents(spin_bath_registered):
    from torch_ising.agents.embodied import make_embodiment
    spec = get_env("spin-bath")
    assert spec is sb.SPEC and spec.n_sensors == spec.n_motors == sb.N_INTERFACE
    emb = make_embodiment(spec, n_hidden=3, topology=sb.spin_bath_topology(3))
    assert emb.sensor_units == emb.motor_units == (0, 1, 2, 3, 7, 8)
    topo = sb.spin_bath_topology(3)
    assert topo.group("readers") == (0, 1, 2, 3) and topo.group("actors") == (7, 8)
    with pytest.raises(ValueError, match="interface"):
        sb.spin_bath_topology(3, 4, 2)


def test_joint_network_has_the_total_energy():
    params = _controller(8)
    net = sb.joint_network(params, BATH)
    assert net.n_units == params.n_units + BATH.n_env
    assert net.topology.group("environment") == (7, 8)
    g = torch.Generator().manual_seed(0)
    states = 2.0 * (torch.rand(50, net.n_units, generator=g) < 0.5).double() - 1
    from torch_ising.model.energy import energy
    theirs = energy(states, net.repeat(50))
    ours = sb.total_energy(states[:, :7], states[:, 7:], params.repeat(50), BATH)
    torch.testing.assert_close(theirs, ours, rtol=0, atol=1e-12)


def test_joint_network_on_the_numba_glauber_kernel_samples_the_same_distribution():
    # the fast route for large agents: the same Gibbs distribution on a compiled backend
    # (tolerance as in the embodied test above)
    pytest.importorskip("numba")
    params = _controller(5)
    net = sb.joint_network(params, BATH).repeat(20_000)
    chains = Chains.start(net, torch.Generator().manual_seed(21))
    out = run(chains, net, 1.0, 60, backend="numba")
    probs = sb.exact_joint_distribution(params, BATH, 1.0)[0]
    assert _chi_square_p(pack_states(out.spins)[:, 0], probs) > 1e-3


def test_trains_with_the_same_rule_through_the_trainer(spin_bath_registered):
    from torch_ising.agents.training import train_embodied
    from torch_ising.agents.training_config import TrainingConfig
    cfg = TrainingConfig(env="spin-bath", sizes=(2,), n_agents=2, trials=3, sweeps=20,
                         topology=sb.spin_bath_topology)
    agents = train_embodied(cfg)[2]
    assert agents.embodiment.sensor_units == agents.embodiment.motor_units == (0, 1, 2, 3, 6, 7)
    assert agents.logs["fit_error"].shape == (3, 2)
    # the learning rule moved the couplings and kept the sensors' fields at 0
    assert float(agents.params.J.abs().max()) > 0
    assert float(agents.params.h[:, :4].abs().max()) == 0.0


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_step_and_sense_equal_cpu():
    module = sb.SpinBathModule(BATH.n_env)
    state = module.reset(BATH, 64, torch.Generator().manual_seed(0))
    action = sb.SpinBathModule.act(sb.all_states(sb.N_INTERFACE))
    cpu = module.step(state, action, BATH)
    gpu = module.step(state.cuda(), action.cuda(), BATH)
    assert torch.equal(gpu.cpu(), cpu)
    torch.testing.assert_close(module.sense(state.cuda(), BATH).cpu(), module.sense(state, BATH))


def test_importing_the_module_registers_nothing_and_register_names_the_body():
    import os
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).resolve().parents[2]
    code = ("from torch_ising.envs.registry import registered_envs; "
            "before = registered_envs(); import torch_ising.envs.spin_bath as sb; "
            "imported = registered_envs(); sb.register(); "
            "print('spin-bath' in before, 'spin-bath' in imported, registered_envs()[-1])")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(repo)), timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["False", "False", "spin-bath"]
