"""The compiled kernel of a user's body (torch_ising.sampler.backends.body_kernels,
sampler.kernel_body): given the eager path's draws it reproduces the eager trajectory and
statistics exactly; a compiled form that disagrees with the body is caught by the parity
check (and not at run time); beta sweeps take the kernel session path; the generated kernel
is cached on disk, and functions that cannot be imported back are compiled in memory.

The toy body has distinct prime sizes so a swapped axis cannot pass: state D = 3, 5 sensor
units, 7 hidden, 3 motors (N = 15), B = 11 chains, 43 sweeps.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from torch_ising.agents.embodied import make_embodiment
from torch_ising.sampler.backends import numba_cpu as nb
from torch_ising.sampler.rules.embodied import embodied_sweep_with_randomness
from torch_ising.model.energy import energy
from torch_ising.envs.kernel_check import check_kernel_body
from torch_ising.sampler.kernel_body import KernelBody, pack_params
from torch_ising.envs.registry import EnvSpec
from torch_ising.sampler.rules.glauber import draw_sweep_randomness, random_state
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import BehaviourStatistics, SweepStatistics
from torch_ising.model.topology import embodied
from tests._support.sampling import embodied_sweeps

B, D, N_SENSORS, N_HIDDEN, N_MOTORS, SWEEPS = 11, 3, 5, 7, 3, 43


@dataclass(frozen=True)
class SpringParams:
    push: float = 0.05
    stiffness: float = 0.1
    limit: float = 1.5
    speed_coding: str = "uniform"  # a string field: skipped by pack_params


def _spring_module() -> types.ModuleType:
    """A damped spring with a phase: torch functions (B, 3) and their per-chain twins."""
    m = types.ModuleType("spring_body")
    m.STATE_DIM = D

    def step(state, action, params, *, check=True):
        pos, vel, phase = state.unbind(1)
        vel = vel + (params.push * action.to(state.dtype) - params.stiffness * pos)
        pos = torch.clamp(pos + vel, -params.limit, params.limit)
        phase = torch.fmod(phase + 0.1 * vel, 1.0)
        return torch.stack((pos, vel, phase), dim=1)

    def sense(state, params):
        edges = torch.tensor([-1.0, -0.3, 0.0, 0.3, 1.0], dtype=state.dtype)
        return torch.where(state[:, :1] > edges, 1.0, -1.0).to(state.dtype)

    m.reset = lambda params, batch_size, generator=None, dtype=torch.float64, device=None: \
        torch.rand(batch_size, D, dtype=dtype, generator=generator) - 0.5
    m.step, m.sense = step, sense
    m.observation = lambda state, params: state.clone()
    m.height = lambda state, params: torch.sin(state[:, 0]) + state[:, 2]
    m.sensor_speed = lambda state, params: state[:, 1]
    m.sensor_range = lambda params: 1.0
    m.goal_reached = lambda state, params: state[:, 0] > 1.0
    return m


def k_step(s, a, p):
    vel = s[1] + (p[0] * a - p[1] * s[0])
    s[0] = min(max(s[0] + vel, -p[2]), p[2])
    s[1] = vel
    s[2] = np.fmod(s[2] + 0.1 * vel, 1.0)


def k_sense(s, p, out):
    edges = (-1.0, -0.3, 0.0, 0.3, 1.0)
    for q in range(5):
        out[q] = 1.0 if s[0] > edges[q] else -1.0


def k_height(s, p):
    return math.sin(s[0]) + s[2]


def k_height_wrong(s, p):
    return math.sin(s[0])


SPRING = _spring_module()
KERNEL = KernelBody(k_step, k_sense, k_height)


def _spec(kernel=KERNEL) -> EnvSpec:
    return EnvSpec(name="spring", module=SPRING, params_type=SpringParams,
                   presets={"paper": SpringParams}, n_sensors=N_SENSORS, n_motors=N_MOTORS,
                   kernel=kernel)


def _eager_and_compiled(emb, n_units: int, seed: int):
    top = embodied(N_HIDDEN, N_SENSORS, N_MOTORS) if n_units == 15 else None
    g = torch.Generator().manual_seed(seed)
    topo = top or embodied(n_units - 6)
    params = IsingParams.random(B, topo, g, coupling_scale=2.0)
    beta = 0.5 + torch.rand(B, generator=g, dtype=torch.float64)
    state = random_state(B, n_units, g)
    env_state = emb.reset(B, g, torch.float64)
    field = emb.input_field(env_state, n_units)
    s, e, f = state, env_state, field
    orders, uniforms = [], []
    stats, beh = SweepStatistics(B, n_units), BehaviourStatistics(B)
    for _ in range(SWEEPS):
        order, u = draw_sweep_randomness(B, n_units + 1, g, torch.float64)
        orders.append(order)
        uniforms.append(u)
        s, e, f = embodied_sweep_with_randomness(s, e, f, params, beta, order, u, emb)
        stats.update(s, energy(s, params, f))
        beh.update(emb.height(e))
    stats2, beh2 = SweepStatistics(B, n_units), BehaviourStatistics(B)
    out = nb.numba_embodied_sweeps_with_randomness(
        state, env_state, field, params, beta, torch.stack(orders), torch.stack(uniforms), emb,
        statistics=stats2, behaviour=beh2)
    return (s, e, f, stats, beh), (*out, stats2, beh2), env_state


def _assert_same(eager, compiled, env_start):
    s, e, f, stats, beh = eager
    s2, e2, f2, stats2, beh2 = compiled
    assert torch.equal(s2, s) and torch.equal(f2, f)
    torch.testing.assert_close(e2, e, rtol=0, atol=1e-12)
    assert not torch.equal(e, env_start)  # the body did move
    assert torch.equal(stats2.sum_s, stats.sum_s) and torch.equal(stats2.sum_ss, stats.sum_ss)
    torch.testing.assert_close(stats2.energy_mean, stats.energy_mean, rtol=0, atol=1e-10)
    torch.testing.assert_close(beh2.mean_height, beh.mean_height, rtol=0, atol=1e-10)
    torch.testing.assert_close(beh2.max_height, beh.max_height, rtol=0, atol=1e-12)


def test_pack_params_takes_the_numeric_fields_in_order():
    np.testing.assert_array_equal(pack_params(SpringParams()), [0.05, 0.1, 1.5])
    with pytest.raises(TypeError, match="dataclass"):
        pack_params(object())


def test_a_user_body_compiled_reproduces_the_eager_trajectory():
    emb = make_embodiment(_spec(), n_hidden=N_HIDDEN)
    assert emb.sensor_units == (0, 1, 2, 3, 4) and emb.motor_units == (12, 13, 14)
    eager, compiled, start = _eager_and_compiled(emb, N_SENSORS + N_HIDDEN + N_MOTORS, seed=17)
    _assert_same(eager, compiled, start)


def test_cartpole_compiled_reproduces_the_eager_trajectory(monkeypatch):
    from torch_ising.envs import registry
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    import torch_ising.envs.cartpole as cp

    # N = 4 + 37 + 2 = 43 > 32: the flip-branch form of the kernel's field update
    for n_hidden, seed in ((5, 3), (37, 4)):
        emb = make_embodiment(cp.SPEC, n_hidden=n_hidden)
        eager, compiled, start = _eager_and_compiled(emb, n_hidden + 6, seed=seed)
        _assert_same(eager, compiled, start)


def k_step_wrong(s, a, p):
    vel = s[1] + (-p[0] * a - p[1] * s[0])  # pushes the wrong way
    s[0] = min(max(s[0] + vel, -p[2]), p[2])
    s[1] = vel
    s[2] = np.fmod(s[2] + 0.1 * vel, 1.0)


def test_the_parity_check_passes_a_right_form_and_names_what_disagrees():
    assert check_kernel_body(_spec()) > 64
    with pytest.raises(ValueError, match="compiled height disagrees"):
        check_kernel_body(_spec(KernelBody(k_step, k_sense, k_height_wrong)))
    with pytest.raises(ValueError, match=r"compiled step \(action -1\) disagrees"):
        check_kernel_body(_spec(KernelBody(k_step_wrong, k_sense, k_height)))


def test_a_wrong_compiled_form_is_not_checked_at_run_time():
    # documented: the compiled backends run what the form says (the parity check is the
    # guard), so a wrong height gives other heights than the eager path, with no error
    emb = make_embodiment(_spec(KernelBody(k_step, k_sense, k_height_wrong)), n_hidden=N_HIDDEN)
    top = embodied(N_HIDDEN, N_SENSORS, N_MOTORS)
    g = torch.Generator().manual_seed(1)
    params = IsingParams.random(B, top, g)
    state = random_state(B, top.n_units, g)
    env = emb.reset(B, g, torch.float64)
    field = emb.input_field(env, top.n_units)
    heights = {}
    for backend in ("numba", "torch"):
        beh = BehaviourStatistics(B)
        embodied_sweeps(state, env, field, params, 1.0, torch.Generator().manual_seed(5), 3,
                        emb, behaviour=beh, backend=backend)
        heights[backend] = beh.mean_height
    assert not torch.allclose(heights["numba"], heights["torch"])


def test_a_beta_sweep_of_a_user_body_takes_the_kernel_session():
    from torch_ising.analysis.beta_sweep import SweepConfig, record_beta_sweep

    emb = make_embodiment(_spec(), n_hidden=N_HIDDEN)
    top = embodied(N_HIDDEN, N_SENSORS, N_MOTORS)
    params = IsingParams.random(2, top, torch.Generator().manual_seed(8))
    config = SweepConfig(n_betas=3, sweeps=29, reset_every=29, warmup=2, seed=1)
    results = [record_beta_sweep(params, emb, config.betas, config,
                                 torch.Generator().manual_seed(6)) for _ in range(2)]
    assert results[0].path == "kernel"
    assert np.array_equal(results[0].mean_height, results[1].mean_height)  # deterministic


def test_the_generated_kernel_is_cached_on_disk(tmp_path, monkeypatch):
    from torch_ising.sampler.backends import body_kernels as bk
    monkeypatch.setenv(bk.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(bk, "_BUILT", {})
    body = KernelBody(k_step, k_sense, k_height)
    kernels = bk.body_kernels(body)
    assert kernels.path is not None and kernels.path.parent == tmp_path / "kernels"
    text = kernels.path.read_text()
    assert bk.BODY_LINE not in text and "'k_step'" in text and __name__ in text
    assert bk.body_kernels(body) is kernels  # once per body per process
    # the same functions in another KernelBody: the same file (the key is the source text)
    assert bk.body_kernels(KernelBody(k_step, k_sense, k_height)).path == kernels.path
    assert bk.body_kernels(KernelBody(k_step, k_sense, k_height_wrong)).path != kernels.path


def test_functions_that_cannot_be_imported_back_compile_in_memory(tmp_path, monkeypatch):
    from torch_ising.sampler.backends import body_kernels as bk
    monkeypatch.setenv(bk.CACHE_ENV, str(tmp_path))

    def local_height(s, p):  # defined in a function: no module-level name
        return math.sin(s[0]) + s[2]

    body = KernelBody(k_step, k_sense, local_height)
    kernels = bk.body_kernels(body)
    assert kernels.path is None and not (tmp_path / "kernels").exists()
    # and runs as the disk-cached kernel does: the eager trajectory, exactly
    emb = make_embodiment(_spec(body), n_hidden=N_HIDDEN)
    eager, compiled, start = _eager_and_compiled(emb, N_SENSORS + N_HIDDEN + N_MOTORS, seed=23)
    _assert_same(eager, compiled, start)
