"""Slot semantics of the eager embodied sweep: one environment step per sweep, at its slot."""

import pytest
import torch

from torch_ising.sampler.rules.embodied import (
    Embodiment,
    embodied_sweep,
    embodied_sweep_with_randomness,
)
from torch_ising.sampler.statistics import BehaviourStatistics
from torch_ising.sampler.rules.glauber import (
    draw_sweep_randomness,
    random_state,
    sweep_with_randomness,
)
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import embodied
from tests._support.sampling import embodied_sweeps


def _counting_embodiment(topo):
    """Env state (B, 3): [steps taken, last action, sensor value]; sense emits +-1 by parity."""
    def step(env, action):
        out = env.clone()
        out[:, 0] += 1
        out[:, 1] = action
        return out

    def sense(env):
        bit = torch.where(env[:, :1] % 2 == 0, -1.0, 1.0).to(env.dtype)
        return bit.expand(-1, len(topo.group("sensors")))

    return Embodiment(
        reset=lambda b, g, dtype: torch.zeros(b, 3, dtype=dtype, device=g.device),
        step=step, sense=sense, act=lambda m: m.mean(1).round(),
        height=lambda env: env[:, 0], sensor_units=topo.group("sensors"),
        motor_units=topo.group("motors"), name="counter")


def test_one_environment_step_per_sweep_with_the_current_motor_action():
    topo = embodied(3)  # N = 9
    g = torch.Generator()
    g.manual_seed(0)
    params = IsingParams.random(5, topo, g)
    emb = _counting_embodiment(topo)
    state = random_state(5, topo.n_units, g)
    env = emb.reset(5, g, torch.float64)
    field = emb.input_field(env, topo.n_units)
    beta = torch.ones(5, dtype=torch.float64)
    for sweep in range(1, 8):
        order, u = draw_sweep_randomness(5, topo.n_units + 1, g, torch.float64)
        # Replay the sweep by hand up to each chain's environment slot to know the motor
        # spins there: the action must be their mean at that moment.
        slot = (order == topo.n_units).nonzero()[:, 1]
        new_state, env, field = embodied_sweep_with_randomness(state, env, field, params, beta,
                                                               order, u, emb)
        assert torch.all(env[:, 0] == sweep)
        for b in range(5):
            s = state[b:b + 1].clone()
            i_order = order[b:b + 1, :slot[b]]
            partial = sweep_with_randomness(
                s, params.select([b]), beta[:1], i_order, u[b:b + 1, :slot[b]],
                field=field.new_zeros(1, topo.n_units).index_copy(
                    1, torch.tensor(topo.group("sensors")),
                    torch.full((1, 4), -1.0 if (sweep - 1) % 2 == 0 else 1.0, dtype=torch.float64)))
            assert float(env[b, 1]) == float(partial[0, list(topo.group("motors"))].mean().round())
        # After the step the sensors read the new env state.
        assert torch.all(field[:, :4] == torch.where(env[:, :1] % 2 == 0, -1.0, 1.0))
        assert torch.all(field[:, 4:] == 0)
        state = new_state


def test_embodied_run_records_statistics_and_behaviour():
    topo = embodied(2)
    g = torch.Generator()
    g.manual_seed(1)
    params = IsingParams.random(3, topo, g)
    emb = _counting_embodiment(topo)
    env = emb.reset(3, g, torch.float64)
    field = emb.input_field(env, topo.n_units)
    stats, beh = SweepStatistics(3, topo.n_units), BehaviourStatistics(3)
    state, env, field = embodied_sweeps(random_state(3, topo.n_units, g), env, field, params,
                                            1.0, g, 10, emb, statistics=stats, behaviour=beh)
    assert stats.count == 10 and beh.count == 10
    assert torch.all(beh.max_height == 10) and torch.all(beh.mean_height == 5.5)
    with pytest.raises(ValueError, match="env_state"):
        embodied_sweep(state, env[:2], field, params, 1.0, g, emb)
    with pytest.raises(ValueError, match="unknown backend 'nope'"):
        embodied_sweeps(state, env, field, params, 1.0, g, 1, emb, backend="nope")
