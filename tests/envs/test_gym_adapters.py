"""gymnasium adapters: check_env, registered ids, make/make_vec, NEXT_STEP autoreset, rendering."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import torch_ising.envs as envs
from torch_ising.envs import TorchEnv, TorchVectorEnv
from torch_ising.envs.registration import ENV_IDS, register_envs


# the presets of the bodies with a gymnasium front end (those that list gym ids: the paper's two;
# CartPole has none, its adapter refuses it, below)
@pytest.mark.parametrize("preset", sorted(p for p, _ in ENV_IDS.values()))
@pytest.mark.parametrize("obs_dtype", [np.float64, np.float32])
def test_check_env_passes(preset, obs_dtype):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's warnings count as failures too
        env = TorchEnv(preset, obs_dtype=obs_dtype)
        check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=1)
    assert obs.dtype == obs_dtype and env.observation_space.contains(obs)


def test_check_env_with_rgb_render():
    env = gym.make("torch_ising/AcrobotPaper-v0", render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.min() < 128 < frame.max()  # something was drawn on the white background


def test_single_env_action_mapping_and_reward():
    env = TorchEnv("mountain_car_classic")
    start = np.array([-0.5, 0.0])
    for discrete, a in [(0, -1), (1, 0), (2, 1)]:
        env.reset(options={"state": start})
        obs, reward, term, trunc, info = env.step(discrete)
        s = envs.mountain_car.step(torch.tensor(start[None]), torch.tensor([a]),
                                   envs.MountainCarParams.classic())
        np.testing.assert_array_equal(obs, s[0].numpy())
        assert (reward, term, trunc) == (-1.0, False, False)
        assert info["height"] == pytest.approx(math.sin(3 * obs[0]))
    with pytest.raises(ValueError, match=r"action must be 0, 1 or 2"):
        env.step(3)


def test_registered_ids_make_and_make_vec():
    assert set(ENV_IDS) <= set(gym.registry)
    assert register_envs() == []  # registering again is a no-op, not a crash
    for env_id, (preset, max_steps) in ENV_IDS.items():
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, TorchEnv) and env.spec.max_episode_steps == max_steps
        assert env.unwrapped.params == envs.preset(preset)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        venv = gym.make_vec(env_id, num_envs=8)
        assert isinstance(venv.unwrapped, TorchVectorEnv)
        assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        assert venv.unwrapped.max_episode_steps == max_steps
        obs, infos = venv.reset(seed=0)
        assert obs.shape == (8, envs.module_for(envs.preset(preset)).OBS_DIM)
        assert venv.observation_space.contains(obs) and infos["height"].shape == (8,)
        obs, rew, term, trunc, _ = venv.step(venv.action_space.sample())
        assert rew.shape == term.shape == trunc.shape == (8,) and term.dtype == np.bool_


def test_vector_env_matches_batched_step_and_seeds():
    venv = TorchVectorEnv(7, "acrobot_paper")
    obs_a, _ = venv.reset(seed=3)
    state0 = venv.state.clone()
    obs_b, _ = TorchVectorEnv(7, "acrobot_paper").reset(seed=3)
    np.testing.assert_array_equal(obs_a, obs_b)
    acts = np.array([0, 1, 2, 2, 1, 0, 2])
    obs, *_ = venv.step(acts)
    ref = envs.acrobot.step(state0, torch.as_tensor(acts - 1), envs.AcrobotParams.paper())
    np.testing.assert_array_equal(obs, envs.acrobot.observation(ref, venv.params).numpy())


def test_vector_autoreset_next_step_on_truncation():
    venv = TorchVectorEnv(5, "mountain_car_paper", max_episode_steps=3)
    venv.reset(seed=0)
    acts = np.full(5, 2)
    for t in range(3):
        obs, rew, term, trunc, _ = venv.step(acts)
        assert not term.any()
        assert trunc.all() == (t == 2) and (rew == -1.0).all()
    moving = obs[:, 1].copy()
    assert (moving != 0).all()
    obs, rew, term, trunc, _ = venv.step(acts)  # the reset step: actions ignored
    assert (obs[:, 1] == 0).all() and (rew == 0).all() and not (term | trunc).any()
    lo, hi = -math.pi / 6 - 0.1, -math.pi / 6 + 0.1
    assert ((obs[:, 0] >= lo) & (obs[:, 0] <= hi)).all()
    obs, rew, term, trunc, _ = venv.step(acts)  # a new episode has begun: counts from 1
    assert (rew == -1.0).all() and not trunc.any()


def test_vector_autoreset_next_step_on_termination():
    venv = TorchVectorEnv(3, "mountain_car_classic")
    venv.reset(seed=1)
    venv.state[1] = torch.tensor([0.49, 0.06], dtype=torch.float64)
    before = venv.state.clone()
    obs, rew, term, trunc, _ = venv.step(np.array([2, 2, 2]))
    assert term.tolist() == [False, True, False] and not trunc.any()
    assert obs[1, 0] >= 0.5  # the final observation of the ended episode
    obs2, rew2, term2, trunc2, _ = venv.step(np.array([2, 2, 2]))
    assert -0.6 <= obs2[1, 0] <= -0.4 and obs2[1, 1] == 0.0 and rew2[1] == 0.0
    assert not term2[1] and not trunc2[1]
    # the other sub-envs simply took their second step
    ref = envs.mountain_car.step(before, torch.tensor([1, 1, 1]), venv.params)
    ref = envs.mountain_car.step(ref, torch.tensor([1, 1, 1]), venv.params)
    np.testing.assert_array_equal(obs2[[0, 2]], ref[[0, 2]].numpy())
    assert rew2[[0, 2]].tolist() == [-1.0, -1.0]


def test_vector_reset_mask_and_float32_obs():
    venv = TorchVectorEnv(4, "acrobot_classic", obs_dtype=np.float32, dtype=torch.float32)
    obs, _ = venv.reset(seed=2)
    assert obs.dtype == np.float32 and venv.state.dtype == torch.float32
    for _ in range(5):
        venv.step(np.array([2, 0, 2, 0]))
    before = venv.state.clone()
    venv.reset(options={"reset_mask": np.array([True, False, False, True])})
    assert torch.equal(venv.state[1:3], before[1:3])
    assert venv.state[[0, 3]].abs().max().item() <= 0.1


def test_vector_bad_input():
    venv = TorchVectorEnv(3, "acrobot_paper")
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros(3, dtype=int))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(3,\)"):
        venv.step(np.zeros(4, dtype=int))
    with pytest.raises(ValueError, match=r"integers in \{0, 1, 2\}"):
        venv.step(np.array([0, 1, 3]))
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0, 1])})
    with pytest.raises(ValueError, match="num_envs"):
        TorchVectorEnv(0)
    with pytest.raises(ValueError, match="unknown environment preset"):
        TorchEnv("pendulum")
    with pytest.raises(NotImplementedError, match="know Mountain Car and the Acrobot only, not "
                                                  "CartPoleParams"):
        TorchEnv("cartpole")


def test_vector_render():
    venv = TorchVectorEnv(2, "mountain_car_paper", render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].dtype == np.uint8 and frames[0].shape[2] == 3


@pytest.mark.parametrize("preset,zero_bin", [("mountain_car_paper", 7), ("acrobot_paper", 8),
                                             ("mountain_car_classic", 8)])
def test_info_reports_the_speed_sensor_bin_of_the_preset_coding(preset, zero_bin):
    # A car pinned at the left wall (push left) has v = 0 exactly: the paper's Mountain Car
    # coding reads bin 7 there, the uniform coding of the classic preset bin 8.
    env = TorchEnv(preset)
    still = {"mountain_car_paper": [-math.pi / 2, 0.0], "mountain_car_classic": [-1.2, 0.0],
             "acrobot_paper": [0.0, 0.0, 0.0, 0.0]}[preset]
    _, info = env.reset(options={"state": np.array(still)})
    assert info["sensor_bin"] == zero_bin and isinstance(info["sensor_bin"], int)
    if preset.startswith("mountain_car"):
        _, _, _, _, info = env.step(0)
        assert info["sensor_bin"] == zero_bin
    venv = TorchVectorEnv(3, preset)
    _, infos = venv.reset(seed=1)
    speeds = envs.module_for(venv.params).sensor_speed(venv.state, venv.params)
    expected = envs.speed_bin(speeds, envs.module_for(venv.params).sensor_range(venv.params), 4,
                              venv.params.speed_coding)
    np.testing.assert_array_equal(infos["sensor_bin"], expected.numpy())
    assert infos["_sensor_bin"].all() and infos["height"].shape == (3,)
# --- what a hostile caller gets -------------------------------------------------------------

@pytest.mark.parametrize("vector", [False, True])
def test_closed_envs_refuse_to_step_or_reset(vector):
    env = TorchVectorEnv(2, "mountain_car_paper") if vector else TorchEnv("mountain_car_paper")
    env.reset(seed=0)
    env.close()
    env.close()  # closing twice is allowed (gymnasium's check_env asks for it)
    action = np.array([1, 1]) if vector else 1
    with pytest.raises(RuntimeError, match="is closed; make a new one"):
        env.step(action)
    with pytest.raises(RuntimeError, match="is closed"):
        env.reset(seed=1)


def test_closed_env_through_gym_make_refuses_too():
    env = gym.make("torch_ising/MountainCarPaper-v0")
    env.reset(seed=0)
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.unwrapped.step(1)


@pytest.mark.parametrize("preset,state,match", [
    ("mountain_car_paper", [5.0, 0.0], r"options\['state'\]\[0\] = 5.0 is outside"),
    ("mountain_car_paper", [-0.5, 1.0], r"\[1\] = 1.0 is outside the state space of mountain_car"),
    ("mountain_car_classic", [0.0, -0.0701], r"\[1\] = -0.0701 is outside"),
    ("acrobot_paper", [0.0, 0.0, 100.0, 0.0], r"\[2\] = 100.0 is outside"),
    ("acrobot_paper", [10.0, 0.0, 0.0, 0.0], r"\[0\] = 10.0 is outside"),
    ("acrobot_classic", [0.0, 0.0, 0.0, -29.0], r"\[3\] = -29.0 is outside"),
    ("mountain_car_paper", [np.nan, 0.0], "NaN or inf"),
    ("mountain_car_paper", [-0.5, 0.0, 0.0], r"shape \(2,\)"),
    ("mountain_car_paper", [[[-0.5], [0.0]]], r"shape \(2,\)"),
])
def test_reset_state_must_lie_in_the_state_space(preset, state, match):
    env = TorchEnv(preset)
    with pytest.raises(ValueError, match=match):
        env.reset(options={"state": state})
    assert env.state is None  # nothing was half-set


@pytest.mark.parametrize("state", [[-0.5 + 1j, 0.0], [True, False], "ab", [None, 0.0]])
def test_reset_state_of_the_wrong_type_is_refused(state):
    with pytest.raises(TypeError, match="real numbers"):
        TorchEnv("mountain_car_paper").reset(options={"state": state})


def test_reset_state_at_the_bounds_is_accepted():
    env = TorchEnv("mountain_car_paper")
    p = env.params
    for state in ([p.min_position, -p.max_speed], [p.max_position, p.max_speed]):
        obs, _ = env.reset(options={"state": np.array(state)})
        assert env.observation_space.contains(obs)
    env = TorchEnv("acrobot_paper")
    obs, _ = env.reset(options={"state": [math.pi, -math.pi, 4 * math.pi, -9 * math.pi]})
    assert env.observation_space.contains(obs)


def test_unknown_reset_options_are_refused():
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['stat'\]"):
        TorchEnv().reset(options={"stat": [-0.5, 0.0]})
    with pytest.raises(ValueError, match=r"\['state'\].*accepts \['reset_mask'\]"):
        TorchVectorEnv(2).reset(options={"state": [-0.5, 0.0]})
    with pytest.raises(TypeError, match="options must be a dict"):
        TorchEnv().reset(options=[("state", [0, 0])])


@pytest.mark.parametrize("action", [True, False, np.bool_(True), np.array(True)])
def test_bool_actions_are_refused(action):
    env = TorchEnv("mountain_car_paper")
    env.reset(seed=0)
    with pytest.raises((TypeError, ValueError), match="bool|action must be 0, 1 or 2"):
        env.step(action)
    venv = TorchVectorEnv(2, "mountain_car_paper")
    venv.reset(seed=0)
    with pytest.raises(TypeError, match="not bools"):
        venv.step(np.array([True, False]))
