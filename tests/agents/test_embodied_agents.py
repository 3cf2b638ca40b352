"""Embodiments, agent batches and agent files (torch_ising.agents.embodied), and the eager embodied sweep
against exact enumeration."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from torch_ising.envs.coding import decode_motors, speed_bin_edges
from torch_ising.envs.registry import get_env
from torch_ising.agents.embodied import EmbodiedAgents, make_embodiment
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.model.exact import exact_statistics
from torch_ising.sampler.rules.glauber import random_state
from torch_ising._utils.io import load_npz
from torch_ising.model.params import IsingParams
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import embodied
from tests._support.sampling import embodied_sweeps

REF = ReferenceCorrelations.from_array(np.linspace(0.45, 0.73, 997))


@pytest.mark.parametrize("env, dim, v_max", [("mountain-car", 2, 0.045),
                                             ("acrobot", 4, 4 * math.pi)])
def test_embodiment_wires_sensors_and_motors(env, dim, v_max):
    emb = make_embodiment(env, n_hidden=3)
    assert emb.sensor_units == (0, 1, 2, 3)
    assert emb.motor_units == (7, 8)
    form = emb.kernel
    assert form.body is get_env(env).kernel and form.n_sensors == 4 and form.state_dim == dim
    # the speed sensor's 15 bin edges end the constants
    params = get_env(env).params()
    assert np.array_equal(form.constants[-15:],
                          speed_bin_edges(v_max, 4, params.speed_coding))
    gen = torch.Generator().manual_seed(5)
    state = emb.reset(5, gen, torch.float64)
    assert state.shape == (5, dim) and state.dtype == torch.float64
    # A speed in the middle of bin k must read as k in binary, MSB first, bits -> 2b - 1.
    speed_col = 1 if env == "mountain-car" else 2
    for k in (0, 5, 10, 15):
        s = torch.zeros(1, dim, dtype=torch.float64)
        s[0, speed_col] = v_max * (-1 + 2 * (k + 0.5) / 16)
        bits = [(k >> (3 - b)) & 1 for b in range(4)]
        assert emb.sense(s).tolist() == [[2.0 * b - 1 for b in bits]]
    field = emb.input_field(state, 9)
    assert field.shape == (5, 9) and bool((field[:, 4:] == 0).all())
    motors = torch.tensor([[-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
    assert emb.act(motors).tolist() == [-1.0, 0.0, 1.0]


def test_mountain_car_step_uses_the_paper_constants():
    emb = make_embodiment("mountain-car", n_hidden=1)
    x0 = -math.pi / 6
    s = torch.tensor([[x0, 0.0]], dtype=torch.float64)
    out = emb.step(s, torch.tensor([1.0], dtype=torch.float64))
    v = 0.001 - 0.0025 * math.cos(3 * x0)
    assert out[0].tolist() == pytest.approx([x0 + v, v], abs=1e-15)
    assert emb.height(out).item() == pytest.approx(math.sin(3 * (x0 + v)))


def test_unknown_env_and_bad_sizes_are_refused():
    with pytest.raises(ValueError, match="known environments.*acrobot.*mountain-car"):
        make_embodiment("pendulum")
    with pytest.raises(ValueError, match="n_hidden"):
        make_embodiment("acrobot", n_hidden=0)
    gen = torch.Generator().manual_seed(0)
    with pytest.raises(ValueError, match="n_hidden"):
        EmbodiedAgents.new("acrobot", 0, 3, gen, reference=REF)
    with pytest.raises(ValueError, match="n_agents"):
        EmbodiedAgents.new("acrobot", 2, 0, gen, reference=REF)
    with pytest.raises(ValueError, match="preset"):
        make_embodiment("acrobot", preset="fast")


def test_new_agents_start_at_zero_with_sorted_references():
    gen = torch.Generator().manual_seed(11)
    agents = EmbodiedAgents.new("acrobot", 3, 5, gen, reference=REF)
    assert agents.n_units == 9 and agents.n_hidden == 3 and agents.n_agents == 5
    assert bool((agents.params.h == 0).all()) and bool((agents.params.J == 0).all())
    refs = agents.references
    assert refs.shape == (5, 9, 8)
    assert bool((refs[..., :-1] >= refs[..., 1:]).all())
    pool = torch.tensor(np.array(REF.values))
    assert bool(torch.isin(refs, pool).all())
    again = EmbodiedAgents.new("acrobot", 3, 5, torch.Generator().manual_seed(11), reference=REF)
    assert torch.equal(refs, again.references)
    assert agents.names == [f"nh03-agent{k}" for k in range(5)]
    assert bool((agents.m_target == 0).all())


def test_save_and_load_round_trip(tmp_path):
    gen = torch.Generator().manual_seed(3)
    agents = EmbodiedAgents.new("mountain-car", 2, 3, gen, reference=REF)
    agents.params = IsingParams.random(3, agents.topology, gen)
    agents.logs = {k: torch.rand(7, 3, generator=gen, dtype=torch.float64)
                   for k in ("fit_error", "mean_height", "max_height")}
    paths = agents.save(tmp_path)
    assert [p.name for p in paths] == [f"nh02-agent{k}.npz" for k in range(3)]
    raw = load_npz(paths[1])
    assert raw["J"].shape == (8, 8) and np.all(np.tril(raw["J"]) == 0)
    back = EmbodiedAgents.load(paths)
    assert back.env == "mountain-car" and back.n_hidden == 2
    assert torch.equal(back.params.J, agents.params.J)
    assert torch.equal(back.params.h, agents.params.h)
    assert torch.equal(back.references, agents.references)
    for k, v in agents.logs.items():
        assert torch.equal(back.logs[k], v)
    single = EmbodiedAgents.load(paths[2])
    assert single.n_agents == 1 and torch.equal(single.params.J[0], agents.params.J[2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the files' own body, given: no warning
        EmbodiedAgents.load(paths, env="mountain-car")
    # a file that states its body is loaded only as that body
    with pytest.raises(ValueError, match="trained in 'mountain-car' cannot be loaded as "
                                         "'acrobot'"):
        EmbodiedAgents.load(paths, env="acrobot")


@pytest.mark.parametrize("env", ["mountain-car", "acrobot"])
def test_authors_agents_load_with_sensors_hidden_motors_order(reference_data, env):
    for nh in (1, 2, 16, 64):
        agents = EmbodiedAgents.from_authors(reference_data, env, n_hidden=nh)
        n = nh + 6
        assert agents.n_agents == 10 and agents.n_units == n
        # Raw files: the sensor-sensor, sensor-motor and motor-motor blocks are zero and the
        # sensor fields are zero; sensors do couple to the hidden units.
        raw = load_npz(reference_data / env / f"nh{nh:02d}-agent0.npz")
        J, h = raw["J"], raw["h"]
        assert np.all(J[:4, :4] == 0) and np.all(h[:4] == 0)
        assert np.all(J[:4, 4 + nh:] == 0) and np.all(J[4 + nh:, 4 + nh:] == 0)
        assert np.abs(J[:4, 4:4 + nh]).max() > 0.05
        assert np.abs(J[4:4 + nh, 4 + nh:]).max() > 0.05
        assert torch.equal(agents.params.to_upper_triangular()[0],
                           torch.as_tensor(J, dtype=torch.float64))
        refs = agents.references
        assert refs.shape == (10, n, n - 1) and bool((refs[..., :-1] >= refs[..., 1:]).all())
    folder_only = EmbodiedAgents.from_authors(reference_data / env, env, n_hidden=2)
    assert folder_only.names[0] == "nh02-agent0"
    with pytest.raises(ValueError, match="several sizes"):
        EmbodiedAgents.from_authors(reference_data, env)


# --- the eager embodied sweep against exact enumeration ----------------------------------

def _fixed_input_embodiment(inputs: torch.Tensor, sensors, motors) -> Embodiment:
    """An environment that never changes and always senses ``inputs`` (n_sensors,)."""
    return Embodiment(
        reset=lambda b, gen, dtype: torch.zeros(b, 1, dtype=dtype),
        step=lambda env, action: env,
        sense=lambda env: inputs.to(env.dtype).expand(env.shape[0], -1),
        act=decode_motors, height=lambda env: env[:, 0],
        sensor_units=tuple(sensors), motor_units=tuple(motors), name="fixed-input")


def test_embodied_sweep_with_fixed_input_matches_exact_enumeration():
    topo = embodied(3)                              # N = 9: 4 sensors, 3 hidden, 2 motors
    n, chains = topo.n_units, 24                    # 24 independent chains per beta
    gen = torch.Generator().manual_seed(2024)
    model = IsingParams.random(1, topo, gen, field_scale=0.6, coupling_scale=0.6)
    betas = (1.0, 0.6)
    params = model.repeat(chains * len(betas))
    beta = torch.tensor([b for b in betas for _ in range(chains)], dtype=torch.float64)
    inputs = torch.tensor([0.8, -0.5, 0.3, -1.0], dtype=torch.float64)
    emb = _fixed_input_embodiment(inputs, topo.group("sensors"), topo.group("motors"))
    b = params.batch_size
    state = random_state(b, n, gen)
    env = emb.reset(b, gen, torch.float64)
    field = emb.input_field(env, n)
    state, env, field = embodied_sweeps(state, env, field, params, beta, gen, 100, emb)
    stats = SweepStatistics(b, n)
    embodied_sweeps(state, env, field, params, beta, gen, 1200, emb, statistics=stats)
    iu = torch.triu_indices(n, n, 1)
    per_chain = torch.cat([stats.means, stats.correlations[:, iu[0], iu[1]]], dim=1)
    for g, bt in enumerate(betas):
        rows = per_chain[g * chains:(g + 1) * chains]
        est, se = rows.mean(0), rows.std(0) / math.sqrt(chains)
        ex = exact_statistics(model, bt, field=emb.input_field(env[:1], n))
        exact = torch.cat([ex.means[0], ex.correlations[0, iu[0], iu[1]]])
        # Chains are independent, so their spread gives each estimate's standard error
        # (autocorrelation included). 5 SE (t with 23 dof: two-sided p ~ 4e-5 per entry, 45
        # entries) keeps false failures rare; the floor covers entries with ~zero spread.
        assert bool(((est - exact).abs() <= 5 * se + 2e-3).all()), (bt, (est - exact).abs().max())
        # Power: the same estimates are far from the model without the sensor input.
        ex0 = exact_statistics(model, bt)
        exact0 = torch.cat([ex0.means[0], ex0.correlations[0, iu[0], iu[1]]])
        assert float(((est - exact0).abs() / (se + 1e-3)).max()) > 10
