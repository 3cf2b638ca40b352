"""Acrobot: parity with gymnasium's AcrobotEnv (book and nips), wrapping, presets, bad input.

Why the long rollouts are compared "state for state" (each of our steps starts from gymnasium's
previous state) and the free-running comparison is shorter: the Acrobot under random torques
is chaotic, and our torch step and gymnasium's numpy step differ by one rounding in a few
elementary functions (torch's cos/sin are SLEEF, numpy's scalar cos/sin and ``x**2`` are libm,
and libm's pow(x, 2) is not always x*x). Each step agrees to ~1e-14 relative; chaos then
doubles a 1e-16 difference every ~15-40 steps, so free runs part at ~1e-9 after 100-800 steps
(earlier from high-energy starts).
"""

import math

import numpy as np
import pytest
import torch
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

from torch_ising.envs import acrobot as ac
from torch_ising.envs.acrobot import AcrobotParams

RTOL, ATOL = 1e-9, 1e-12
N_ENVS = 7


def _gym_env(params: AcrobotParams) -> AcrobotEnv:
    env = AcrobotEnv()
    env.reset(seed=0)
    env.dt = params.dt
    env.LINK_MASS_1, env.LINK_MASS_2 = params.link_mass_1, params.link_mass_2
    env.LINK_LENGTH_1, env.LINK_LENGTH_2 = params.link_length_1, params.link_length_2
    env.LINK_COM_POS_1, env.LINK_COM_POS_2 = params.link_com_pos_1, params.link_com_pos_2
    env.LINK_MOI = params.link_moi
    env.MAX_VEL_1, env.MAX_VEL_2 = params.max_vel_1, params.max_vel_2
    env.book_or_nips = "book" if params.book else "nips"
    return env


def _gym_trajectory(params, steps, seed, spread=True):
    """gymnasium's rollout of N_ENVS envs under random actions: actions (steps, N) in {0,1,2},
    states (steps+1, N, 4), goal flags (steps, N). ``spread=False``: all start near the bottom."""
    rng = np.random.default_rng(seed)
    gym_envs = [_gym_env(params) for _ in range(N_ENVS)]
    # Starts spread over the whole state box: with random torques from the bottom the heavy
    # paper acrobot hardly leaves small angles in 1000 steps, which would test too little.
    high = np.array([math.pi, math.pi, params.max_vel_1 / 2, params.max_vel_2 / 2])
    s0 = rng.uniform(-high, high, size=(N_ENVS, 4))
    s0[0] = rng.uniform(-0.1, 0.1, size=4)  # one from the usual start
    if not spread:
        s0 = rng.uniform(-0.1, 0.1, size=(N_ENVS, 4))
    for env, s in zip(gym_envs, s0):
        env.state = s.copy()
    actions = rng.integers(0, 3, size=(steps, N_ENVS))
    states, flags = [s0], []
    for t in range(steps):
        flags.append([env.step(int(a))[2] for env, a in zip(gym_envs, actions[t])])
        states.append(np.array([env.state for env in gym_envs], dtype=np.float64))
    return actions, np.stack(states), np.array(flags)


@pytest.fixture(scope="module", params=["paper", "classic"])
def trajectory(request):
    params = getattr(AcrobotParams, request.param)()
    return (params, *_gym_trajectory(params, steps=1000, seed=17))


def test_every_step_matches_gymnasium_over_1000_steps(trajectory):
    params, actions, states, flags = trajectory
    for t in range(actions.shape[0]):
        ours = ac.step(torch.from_numpy(states[t]), torch.as_tensor(actions[t] - 1), params)
        np.testing.assert_allclose(ours.numpy(), states[t + 1], rtol=RTOL, atol=ATOL,
                                   err_msg=f"step {t}")
    # The rollout must have left the small-angle regime, or the test would prove little.
    assert np.abs(states[:, :, 0]).max() > 3.0
    assert np.abs(states[:, :, 2]).max() > 5.0


@pytest.mark.parametrize("preset", ["paper", "classic"])
def test_free_run_matches_gymnasium(preset):
    # From the usual start (near the bottom) the runs agree to 1e-9 until step 297 (classic)
    # and 691 (paper) with this seed (measured; see the module docstring); 200 is inside both.
    params = getattr(AcrobotParams, preset)()
    actions, states, _ = _gym_trajectory(params, steps=200, seed=23, spread=False)
    state = torch.from_numpy(states[0])
    for t in range(actions.shape[0]):
        state = ac.step(state, torch.as_tensor(actions[t] - 1), params)
        np.testing.assert_allclose(state.numpy(), states[t + 1], rtol=RTOL, atol=ATOL,
                                   err_msg=f"step {t}")


def test_goal_flags_match_gymnasium(trajectory):
    params, _, states, flags = trajectory
    reached = ac.goal_reached(torch.from_numpy(states[1:].reshape(-1, 4)), AcrobotParams.classic())
    np.testing.assert_array_equal(reached.numpy(), flags.reshape(-1))
    assert flags.any() and not flags.all()
    assert not ac.terminated(torch.from_numpy(states[1:].reshape(-1, 4)),
                             AcrobotParams.paper()).any()


def test_nips_dynamics_match_gymnasium():
    params = AcrobotParams(book=False)
    actions, states, _ = _gym_trajectory(params, steps=100, seed=3)
    for t in range(actions.shape[0]):
        ours = ac.step(torch.from_numpy(states[t]), torch.as_tensor(actions[t] - 1), params)
        np.testing.assert_allclose(ours.numpy(), states[t + 1], rtol=RTOL, atol=ATOL)
    book = ac.step(torch.from_numpy(states[50]), torch.as_tensor(actions[50] - 1),
                   AcrobotParams())
    assert not torch.allclose(book, torch.from_numpy(states[51]))  # the flag matters


def test_angles_wrapped_and_speeds_clipped():
    # Small speed limits so that the clip is surely reached within a few steps.
    params = AcrobotParams(link_mass_1=1.75, link_mass_2=1.75, max_vel_1=1.0, max_vel_2=2.0)
    g = torch.Generator().manual_seed(4)
    s = (torch.rand(31, 4, generator=g, dtype=torch.float64) * 2 - 1) * torch.tensor(
        [math.pi, math.pi, 1.0, 2.0], dtype=torch.float64)
    hit1 = hit2 = False
    for _ in range(20):
        s = ac.step(s, torch.ones(31), params)
        assert s[:, :2].abs().max().item() <= math.pi
        assert s[:, 2].abs().max().item() <= 1.0 and s[:, 3].abs().max().item() <= 2.0
        hit1 |= bool((s[:, 2].abs() == 1.0).any())
        hit2 |= bool((s[:, 3].abs() == 2.0).any())
    assert hit1 and hit2  # both clips were really reached


def test_wrap_equals_gymnasium_wrap_far_outside():
    from gymnasium.envs.classic_control.acrobot import wrap

    x = torch.tensor([-20.0, -7.0, -math.pi, 0.3, math.pi, 9.5, 31.0], dtype=torch.float64)
    ours = ac._wrap(x, -math.pi, math.pi)
    ref = [wrap(float(v), -math.pi, math.pi) for v in x]
    assert ours.tolist() == ref


def test_observation_height_tip_and_sensor():
    params = AcrobotParams.paper()
    s = torch.tensor([[0.0, 0.0, 1.0, -2.0], [math.pi, 0.0, 0.5, 0.0],
                      [math.pi / 2, -math.pi / 2, 0.0, 3.0]], dtype=torch.float64)
    assert ac.height(s, params).tolist() == pytest.approx([-2.0, 2.0, -1.0], abs=1e-12)
    torch.testing.assert_close(ac.tip_position(s, params),
                               torch.tensor([[0.0, -2.0], [0.0, 2.0], [1.0, -1.0]],
                                            dtype=torch.float64), atol=1e-12, rtol=0)
    env = _gym_env(params)
    for row in s:
        env.state = row.numpy().copy()
        np.testing.assert_allclose(ac.observation(row[None], params)[0].numpy(), env._get_ob(),
                                   rtol=1e-6, atol=1e-7)  # gymnasium returns float32
    assert torch.equal(ac.sensor_speed(s, params), s[:, 2])
    assert ac.sensor_range(params) == 4 * math.pi


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_reset_range_dtype_and_reproducibility(dtype):
    params = AcrobotParams.paper()
    s = ac.reset(params, 11, torch.Generator().manual_seed(9), dtype=dtype)
    assert s.shape == (11, 4) and s.dtype == dtype
    assert s.abs().max().item() <= 0.1 and s.std().item() > 0.02
    assert torch.equal(s, ac.reset(params, 11, torch.Generator().manual_seed(9), dtype=dtype))
    out = ac.step(s, torch.zeros(11, dtype=torch.int64), params)
    assert out.dtype == dtype


def test_presets():
    paper, classic = AcrobotParams.paper(), AcrobotParams.classic()
    assert (paper.link_mass_1, paper.link_mass_2) == (1.75, 1.75)
    assert (classic.link_mass_1, classic.link_mass_2) == (1.0, 1.0)
    assert not paper.terminate_at_goal and classic.terminate_at_goal
    assert paper.dt == classic.dt == 0.2
    assert (paper.max_vel_1, paper.max_vel_2) == (4 * math.pi, 9 * math.pi)


def test_torque_noise_needs_positive_value_and_is_reproducible():
    params = AcrobotParams(torque_noise_max=0.2)
    s = ac.reset(params, 5, torch.Generator().manual_seed(0))
    a = torch.zeros(5)
    n1 = ac.step(s, a, params, generator=torch.Generator().manual_seed(1))
    n2 = ac.step(s, a, params, generator=torch.Generator().manual_seed(1))
    quiet = ac.step(s, a, AcrobotParams())
    assert torch.equal(n1, n2) and not torch.equal(n1, quiet)
    with pytest.raises(ValueError, match="torque_noise_max"):
        AcrobotParams(torque_noise_max=-1.0)


def test_bad_input_is_refused():
    params = AcrobotParams.paper()
    s = ac.reset(params, 3, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match=r"action values must be in \{-1, 0, \+1\}"):
        ac.step(s, torch.tensor([0, -2, 1]), params)
    with pytest.raises(ValueError, match=r"action must have shape \(3,\)"):
        ac.step(s, torch.zeros(3, 1), params)
    with pytest.raises(ValueError, match=r"state must have shape \(B, 4\)"):
        ac.step(s[:, :3], torch.zeros(3), params)
    bad = s.clone()
    bad[0, 0] = float("inf")
    with pytest.raises(ValueError, match="non-finite"):
        ac.step(bad, torch.zeros(3), params)
    with pytest.raises(TypeError, match="floating point"):
        ac.step(s.long(), torch.zeros(3), params)
    with pytest.raises(TypeError, match="batch_size must be an int"):
        ac.reset(params, 2.0)
