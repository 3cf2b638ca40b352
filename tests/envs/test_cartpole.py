"""CartPole (torch_ising.envs.cartpole): gymnasium's CartPoleEnv step for step, what it does
beyond gymnasium (no termination: the wrap, the walls, the angular speed bound), its sensor
bits, and training it through train_embodied on the eager and compiled paths.

The module registers "cartpole" when imported (``import torch_ising.envs`` does); the fixture
``cp`` registers it again in a copy of the registry that is restored after each test, so a
test that replaces or removes it leaves the other tests the built-in one.
"""

from __future__ import annotations

import importlib
import math

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from torch_ising.envs import registry
from torch_ising.lattice.reference import ReferenceCorrelations

REF = ReferenceCorrelations.from_array(np.linspace(0.44, 0.71, 331))


@pytest.fixture
def cp(monkeypatch):
    """The cartpole module, registered in a registry copy that vanishes after the test."""
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    module = importlib.import_module("torch_ising.envs.cartpole")
    registry.register_env(module.SPEC, replace=True)  # a second import does not re-register
    return module


def test_steps_equal_gymnasium_while_not_terminated(cp):
    params = cp.CartPoleParams.classic()
    rng = np.random.default_rng(13)
    compared = 0
    for episode in range(17):
        env = CartPoleEnv()
        env.reset(seed=episode)
        start = rng.uniform(-0.05, 0.05, 4)
        env.state = start.copy()
        ours = torch.tensor(start[None], dtype=torch.float64)
        for _ in range(500):
            a = int(rng.integers(0, 2))
            terminated = env.step(a)[2]
            ours = cp.step(ours, torch.tensor([2.0 * a - 1.0], dtype=torch.float64), params)
            if terminated:  # beyond gymnasium's limits our body goes on (walls, wrap)
                break
            np.testing.assert_array_equal(ours[0].numpy(), env.state)
            compared += 1
    assert compared > 200  # enough steps were compared, not just the first few


def test_the_pole_swings_round_and_the_walls_stop_the_cart(cp):
    params = cp.CartPoleParams.swing_up()
    g = torch.Generator().manual_seed(3)
    state = cp.reset(params, 29, g)
    assert state.shape == (29, 4)
    assert bool((state[:, 2].abs() > math.pi - 0.051).all())  # hanging
    # Push one way for a long time: the cart hits the wall and the pole goes over the top.
    push = torch.ones(29, dtype=torch.float64)
    thetas, at_wall = [], 0
    for t in range(700):
        state = cp.step(state, push if (t // 40) % 2 == 0 else -push, params)
        low, high = cp.state_bounds(params)
        assert bool(((state >= torch.from_numpy(low)) & (state <= torch.from_numpy(high))).all())
        assert bool((state[:, 2] < math.pi).all())
        wall = state[:, 0].abs() == params.x_limit
        at_wall += int(wall.sum())
        assert bool((state[wall, 1] * state[wall, 0] <= 0).all())  # never moving into a wall
        thetas.append(state[:, 2].clone())
    assert at_wall > 0
    theta = torch.stack(thetas)
    assert bool((theta.diff(dim=0).abs() > math.pi).any())  # wrapped past +-pi at least once
    assert not bool(cp.terminated(state, params).any())
    torch.testing.assert_close(cp.height(state, params), torch.cos(state[:, 2]))


def test_sensor_bits_side_up_and_angular_speed_bins(cp):
    params = cp.CartPoleParams()
    w = params.sense_angular_speed
    state = torch.tensor([[0.0, 0.0, 0.3, -0.9 * w],     # right, up, fast negative: bin 0
                          [0.0, 0.0, -2.0, -0.2 * w],    # left, down, bin 1
                          [0.0, 0.0, 3.0, 0.2 * w],      # right, down, bin 2
                          [0.0, 0.0, -0.1, 5.0 * w]],    # left, up, beyond the range: bin 3
                         dtype=torch.float64)
    expected = torch.tensor([[1, 1, -1, -1], [-1, -1, -1, 1], [1, -1, 1, -1], [-1, 1, 1, 1]],
                            dtype=torch.float64)
    assert torch.equal(cp.sense(state, params), expected)
    # The compiled sensor reads the same bits on many random states.
    rng = np.random.default_rng(5)
    states = np.column_stack([rng.uniform(-2.4, 2.4, 311), rng.normal(0, 2, 311),
                              rng.uniform(-math.pi, math.pi, 311), rng.normal(0, 8, 311)])
    theirs = cp.sense(torch.from_numpy(states), params).numpy()
    out, p = np.empty(4), cp.pack(params)
    for row, want in zip(states, theirs):
        cp.kernel_sense(row, p, out)  # the plain-Python form of the compiled function
        np.testing.assert_array_equal(out, want)


def test_registered_with_presets_and_its_own_sensors(cp):
    from torch_ising.agents.embodied import make_embodiment
    from torch_ising.envs.registry import get_env, split_preset_name

    spec = get_env("CartPole")
    assert spec is cp.SPEC and get_env("cart_pole") is spec
    assert spec.default_preset == "swing_up" and spec.n_io_units == 6
    assert split_preset_name("cartpole_classic") == (spec, "classic")
    emb = make_embodiment("cartpole", n_hidden=3)
    assert emb.sensor_units == (0, 1, 2, 3) and emb.motor_units == (7, 8)
    assert emb.kernel.body is cp.KERNEL
    state = emb.reset(5, torch.Generator().manual_seed(0), torch.float64)
    assert torch.equal(emb.sense(state), cp.sense(state, cp.CartPoleParams()))


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_cartpole_trains_through_train_embodied_and_reloads(cp, backend, tmp_path):
    from torch_ising.agents.embodied import EmbodiedAgents
    from torch_ising.agents.training import TrainingConfig, train_embodied

    config = TrainingConfig(env="cartpole", sizes=(3,), n_agents=5, trials=4, sweeps=31,
                            reset_every=2, seed=2, backend=backend)
    assert config.preset == "swing_up"
    agents = train_embodied(config, reference=REF)[3]
    assert agents.env == "cartpole" and agents.n_units == 9
    assert agents.logs["mean_height"].shape == (4, 5)
    assert float(agents.params.J.abs().sum()) > 0
    assert bool((agents.logs["max_height"] <= 1).all() and (agents.logs["max_height"] >= -1).all())
    back = EmbodiedAgents.load(agents.save(tmp_path))
    assert back.env == "cartpole" and back.preset == "swing_up"
    assert torch.equal(back.params.J, agents.params.J)
    assert back.embodiment.kernel.body is cp.KERNEL
