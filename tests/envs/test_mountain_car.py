"""Mountain Car: parity with gymnasium's MountainCarEnv, the paper's walls, resets, bad input."""

import math

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.mountain_car import MountainCarEnv

from torch_ising.envs import mountain_car as mc
from torch_ising.envs.mountain_car import MountainCarParams

RTOL, ATOL = 1e-9, 1e-12


def _gym_env(params: MountainCarParams, cls=MountainCarEnv) -> MountainCarEnv:
    env = cls()
    env.reset(seed=0)
    env.force, env.gravity = params.force, params.gravity
    env.min_position, env.max_position = params.min_position, params.max_position
    env.max_speed = params.max_speed
    env.goal_position, env.goal_velocity = params.goal_position, params.goal_velocity
    return env


class _PaperReference(MountainCarEnv):
    """gymnasium's MountainCarEnv plus the paper's one difference: the right wall stops the car."""

    def step(self, action):
        out = super().step(action)
        position, velocity = self.state
        if position == self.max_position and velocity > 0:
            self.state = (position, 0.0)
        return out


def _start_states(params, rng, n):
    # Spread over the whole box (not just the valley) so both walls and the goal are visited.
    x = rng.uniform(params.min_position, params.max_position, n)
    v = rng.uniform(-params.max_speed, params.max_speed, n)
    return np.stack((x, v), axis=1)


def _rollout_compare(params, gym_envs, steps, seed):
    rng = np.random.default_rng(seed)
    n = len(gym_envs)
    s0 = _start_states(params, rng, n)
    for env, s in zip(gym_envs, s0):
        env.state = (float(s[0]), float(s[1]))
    actions = rng.integers(0, 3, size=(steps, n))
    state = torch.tensor(s0, dtype=torch.float64)
    walls = 0
    for t in range(steps):
        flags = [env.step(int(a))[2] for env, a in zip(gym_envs, actions[t])]
        state = mc.step(state, torch.as_tensor(actions[t] - 1), params)
        ref = np.array([env.state for env in gym_envs], dtype=np.float64)
        np.testing.assert_allclose(state.numpy(), ref, rtol=RTOL, atol=ATOL,
                                   err_msg=f"step {t}")
        np.testing.assert_array_equal(mc.goal_reached(state, params).numpy(), flags)
        walls += int(np.isin(ref[:, 0], [params.min_position, params.max_position]).sum())
    return walls


def test_classic_matches_gymnasium_state_for_state():
    params = MountainCarParams.classic()
    gym_envs = [_gym_env(params) for _ in range(11)]
    walls = _rollout_compare(params, gym_envs, steps=1500, seed=11)
    assert walls > 0  # the rollout really exercised the clipping at the walls


def test_paper_matches_gymnasium_with_right_wall():
    params = MountainCarParams.paper()
    gym_envs = [_gym_env(params, _PaperReference) for _ in range(7)]
    walls = _rollout_compare(params, gym_envs, steps=1500, seed=7)
    assert walls > 0


def test_paper_right_wall_stops_the_car_and_classic_does_not():
    paper, classic = MountainCarParams.paper(), MountainCarParams.classic()
    s = torch.tensor([[paper.max_position - 0.01, 0.04]], dtype=torch.float64)
    out = mc.step(s, torch.tensor([1]), paper)
    assert out[0, 0].item() == paper.max_position and out[0, 1].item() == 0.0
    s = torch.tensor([[classic.max_position - 0.01, 0.06]], dtype=torch.float64)
    out = mc.step(s, torch.tensor([1]), classic)
    assert out[0, 0].item() == classic.max_position and out[0, 1].item() > 0


@pytest.mark.parametrize("params", [MountainCarParams.paper(), MountainCarParams.classic()])
def test_left_wall_stops_the_car(params):
    s = torch.tensor([[params.min_position + 0.001, -0.03]], dtype=torch.float64)
    out = mc.step(s, torch.tensor([-1]), params)
    assert out[0, 0].item() == params.min_position and out[0, 1].item() == 0.0


def test_speed_is_clipped_to_paper_max():
    params = MountainCarParams.paper()
    s = torch.tensor([[-math.pi / 6, 0.0449], [-math.pi / 6, -0.0449]], dtype=torch.float64)
    out = mc.step(s, torch.tensor([1, -1]), params)
    assert out[:, 1].abs().tolist() == [0.045, 0.045]


def test_paper_has_no_goal_or_termination():
    params = MountainCarParams.paper()
    s = torch.tensor([[math.pi / 6, 0.0], [-0.5, 0.01]], dtype=torch.float64)
    assert mc.terminated(s, params).tolist() == [False, False]
    assert mc.goal_reached(s, params).tolist() == [True, False]
    classic = MountainCarParams.classic()
    s = torch.tensor([[0.55, 0.01], [0.55, -0.01], [0.3, 0.05]], dtype=torch.float64)
    assert mc.terminated(s, classic).tolist() == [True, False, False]


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_reset_ranges_and_reproducibility(dtype):
    params = MountainCarParams.paper()
    s = mc.reset(params, 13, torch.Generator().manual_seed(5), dtype=dtype)
    assert s.shape == (13, 2) and s.dtype == dtype
    assert torch.all(s[:, 1] == 0)
    lo, hi = -math.pi / 6 - 0.1, -math.pi / 6 + 0.1
    assert torch.all((s[:, 0] >= lo - 1e-6) & (s[:, 0] <= hi + 1e-6))
    assert s[:, 0].std().item() > 0.02  # really random, not a constant start
    again = mc.reset(params, 13, torch.Generator().manual_seed(5), dtype=dtype)
    assert torch.equal(s, again)
    classic = mc.reset(MountainCarParams.classic(), 17, torch.Generator().manual_seed(1))
    assert torch.all((classic[:, 0] >= -0.6) & (classic[:, 0] <= -0.4))


def test_float32_follows_float64():
    params = MountainCarParams.paper()
    s64 = mc.reset(params, 13, torch.Generator().manual_seed(2))
    s32 = s64.float()
    actions = torch.randint(-1, 2, (50, 13), generator=torch.Generator().manual_seed(3))
    for a in actions:
        s64, s32 = mc.step(s64, a, params), mc.step(s32, a, params)
    assert s32.dtype == torch.float32
    # 50 steps of a smooth map: float32 rounding (1e-7 relative) grows to well under 1e-4.
    torch.testing.assert_close(s32.double(), s64, rtol=0, atol=1e-4)


def test_height_sensor_and_observation():
    params = MountainCarParams.paper()
    s = torch.tensor([[-math.pi / 6, 0.01], [math.pi / 6, -0.02], [0.1, 0.0]],
                     dtype=torch.float64)
    torch.testing.assert_close(mc.height(s, params), torch.sin(3 * s[:, 0]))
    torch.testing.assert_close(mc.height(s, params, form="paper"),
                               0.55 + 0.45 * torch.sin(3 * s[:, 0]))
    assert mc.height(s, params)[:2].tolist() == pytest.approx([-1.0, 1.0])
    assert torch.equal(mc.sensor_speed(s, params), s[:, 1])
    assert mc.sensor_range(params) == 0.045
    assert mc.sensor_range(MountainCarParams.classic()) == 0.07
    assert torch.equal(mc.observation(s, params), s)
    with pytest.raises(ValueError, match="form must be"):
        mc.height(s, params, form="other")


def test_bad_input_is_refused():
    params = MountainCarParams.paper()
    s = mc.reset(params, 5, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match=r"action values must be in \{-1, 0, \+1\}"):
        mc.step(s, torch.tensor([0, 1, 2, 0, 0]), params)
    with pytest.raises(ValueError, match=r"action values must be in"):
        mc.step(s, torch.tensor([0.5, 0, 0, 0, 0], dtype=torch.float64), params)
    with pytest.raises(ValueError, match=r"action must have shape \(5,\)"):
        mc.step(s, torch.zeros(3), params)
    with pytest.raises(ValueError, match=r"state must have shape \(B, 2\)"):
        mc.step(s[:, :1], torch.zeros(5), params)
    with pytest.raises(ValueError, match=r"state must have shape \(B, 2\)"):
        mc.step(s[0], torch.zeros(5), params)
    bad = s.clone()
    bad[2, 1] = float("nan")
    with pytest.raises(ValueError, match="non-finite"):
        mc.step(bad, torch.zeros(5), params)
    with pytest.raises(TypeError, match="torch.Tensor"):
        mc.step(s.numpy(), torch.zeros(5), params)
    with pytest.raises(ValueError, match="batch_size must be >= 1"):
        mc.reset(params, 0)
    with pytest.raises(ValueError, match="min_position"):
        MountainCarParams(min_position=1.0, max_position=0.0)
