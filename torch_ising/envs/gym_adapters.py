"""gymnasium front ends over the batched torch environments.

* [`TorchEnv`][]: one environment as a ``gymnasium.Env``.
* [`TorchVectorEnv`][]: ``num_envs`` environments stepped as one torch batch, as a
  ``gymnasium.vector.VectorEnv`` returning numpy arrays.

Actions are gymnasium's ``Discrete(3)``: 0, 1, 2 -> torque/push -1, 0, +1 (``a = discrete - 1``).
Observations are float64 by default (the torch state's precision; pass ``obs_dtype=np.float32``
for gymnasium's classic dtype): Mountain Car ``[x, v]``, Acrobot ``[cos th1, sin th1, cos th2,
sin th2, dth1, dth2]``. Rewards follow gymnasium for every preset: -1 per step (Acrobot: 0 on the
step that terminates); the paper has no reward, its presets never terminate, and the height is
in ``info["height"]``. ``info["sensor_bin"]`` is the bin (0..15) the agents' 4-bit speed sensor
reads in that state, by the preset's own coding (``torch_ising.envs.coding``; the paper presets use
the published experiments' bin edges).

Autoreset of the vector env: ``AutoresetMode.NEXT_STEP`` (gymnasium 1.x's default). When a sub-env
terminates or truncates at step t, step t returns its final observation with the flag set; at
step t+1 that sub-env's action is ignored and it is reset: it returns the first observation of
the new episode, reward 0, terminated = truncated = False.

Both refuse what a gymnasium env would silently misread: stepping or resetting after
``close()``, actions of type bool (``True`` is not action 1), unknown ``reset`` options, and a
``reset(options={"state": ...})`` that is not a real (state_dim,) array inside the state
space ([`torch_ising.envs.presets.state_bounds`][]: positions and speeds within the env's limits).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from torch_ising.envs._checks import check_state
from torch_ising.envs.registry import speed_encoder
from torch_ising.envs.acrobot import AcrobotParams
from torch_ising.envs.mountain_car import MountainCarParams
from torch_ising.envs.presets import DEFAULT_PRESET, EnvParams, resolve, state_bounds
from torch_ising.envs.plotting import render_rgb

__all__ = ["TorchEnv", "TorchVectorEnv", "observation_space_for"]

_RENDER_FPS = 30


def observation_space_for(params: EnvParams, dtype: Any = np.float64) -> spaces.Box:
    """The single-env observation Box (bounds from the params) in ``dtype``."""
    # Bounds built in the target dtype: a float32 observation at a bound rounds exactly as
    # the bound does, so it stays inside the box.
    if isinstance(params, AcrobotParams):
        high = np.array([1.0, 1.0, 1.0, 1.0, params.max_vel_1, params.max_vel_2], dtype=dtype)
        return spaces.Box(low=-high, high=high, dtype=dtype)
    if not isinstance(params, MountainCarParams):
        # Observation boxes and rewards are written per built-in body; a registered body of
        # its own runs in the library (make_embodiment) but has no gymnasium front end yet.
        raise NotImplementedError(f"the gymnasium adapters know Mountain Car and the Acrobot "
                                  f"only, not {type(params).__name__}")
    low = np.array([params.min_position, -params.max_speed], dtype=dtype)
    high = np.array([params.max_position, params.max_speed], dtype=dtype)
    return spaces.Box(low=low, high=high, dtype=dtype)


def _check_obs_dtype(obs_dtype: Any) -> np.dtype:
    dt = np.dtype(obs_dtype)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"obs_dtype must be float32 or float64, got {dt}")
    return dt


def _seeded_generator(np_random: np.random.Generator, device: torch.device) -> torch.Generator:
    # The torch stream is derived from gymnasium's np_random, so reset(seed=s) is reproducible.
    gen = torch.Generator(device=device)
    gen.manual_seed(int(np_random.integers(0, 2**63 - 1)))
    return gen


def _check_open(env: Any) -> None:
    if env.closed:
        raise RuntimeError(f"this {type(env).__name__} is closed; make a new one to go on")


def _check_options(options: dict | None, allowed: tuple[str, ...]) -> dict:
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; this env accepts {list(allowed)}")
    return options


def _check_start_state(state: Any, module: Any, params: EnvParams) -> torch.Tensor:
    """A start state given to ``reset``: real, finite, (state_dim,) and inside the state space."""
    arr = np.asarray(state)
    if arr.dtype.kind not in "iuf":  # bool, complex, strings, objects: refused, not cast
        raise TypeError(f"options['state'] must be an array of real numbers, got dtype "
                        f"{arr.dtype}")
    dim = module.STATE_DIM
    if arr.shape not in ((dim,), (1, dim)):
        raise ValueError(f"options['state'] must have shape ({dim},) for {module.NAME}, got "
                         f"{arr.shape}")
    arr = arr.astype(np.float64).reshape(dim)
    if not np.isfinite(arr).all():
        raise ValueError(f"options['state'] contains NaN or inf: {arr}")
    low, high = state_bounds(params)
    outside = (arr < low) | (arr > high)
    if outside.any():
        i = int(np.flatnonzero(outside)[0])
        raise ValueError(f"options['state'][{i}] = {arr[i]} is outside the state space of "
                         f"{module.NAME}: [{low[i]}, {high[i]}] (all bounds: low {low.tolist()}, "
                         f"high {high.tolist()})")
    return torch.as_tensor(arr).reshape(1, dim)


def _rewards(params: EnvParams, term: np.ndarray) -> np.ndarray:
    if isinstance(params, AcrobotParams):
        return np.where(term, 0.0, -1.0)
    return np.full(term.shape, -1.0)


def _info(module: Any, params: EnvParams, state: torch.Tensor) -> dict[str, np.ndarray]:
    """Per sub-env (B,): the height and the speed sensor's bin (the preset's coding)."""
    height = module.height(state, params).cpu().numpy().astype(np.float64)
    sensor = speed_encoder(params)
    bins = sensor.bin(module.sensor_speed(state, params)).cpu().numpy()
    return {"height": height, "sensor_bin": bins}


class TorchEnv(gym.Env):
    """One batched torch environment (batch of 1) as a ``gymnasium.Env``.

    ``env``: a preset name (see ``torch_ising.envs.presets.PRESETS``) or a params object. ``reset``
    accepts ``options={"state": array (state_dim,)}`` to start from a given state.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": _RENDER_FPS}

    def __init__(self, env: str | EnvParams = DEFAULT_PRESET,
                 render_mode: str | None = None, obs_dtype: Any = np.float64) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.module, self.params = resolve(env)
        self.render_mode = render_mode
        self.obs_dtype = _check_obs_dtype(obs_dtype)
        self.observation_space = observation_space_for(self.params, self.obs_dtype)
        self.action_space = spaces.Discrete(3)
        self.state: torch.Tensor | None = None
        self.closed = False

    def close(self) -> None:
        """Release the env; later ``step``/``reset`` raise (closing twice is allowed)."""
        self.closed = True
        self.state = None

    def _obs(self) -> np.ndarray:
        assert self.state is not None
        return self.module.observation(self.state, self.params)[0].numpy().astype(self.obs_dtype)

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        """Start a new episode; returns (observation, info)."""
        _check_open(self)
        options = _check_options(options, ("state",))
        super().reset(seed=seed)
        if "state" in options:
            s = _check_start_state(options["state"], self.module, self.params)
            check_state(s, self.module.STATE_DIM, self.module.NAME)
            self.state = s
        else:
            gen = _seeded_generator(self.np_random, torch.device("cpu"))
            self.state = self.module.reset(self.params, 1, gen)
        return self._obs(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        """Apply a discrete action in {0, 1, 2}; returns (obs, reward, terminated, False, info)."""
        _check_open(self)
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if isinstance(action, (bool, np.bool_)) or (isinstance(action, np.ndarray)
                                                    and action.dtype == np.bool_):
            # Discrete.contains(True) holds (bool is an int), so True would act as 1.
            raise TypeError(f"action must be an integer 0, 1 or 2, not a bool ({action!r})")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be 0, 1 or 2 (Discrete(3)), got {action!r}")
        a = torch.tensor([int(action) - 1], dtype=self.state.dtype)
        self.state = self.module.step(self.state, a, self.params)
        term = bool(self.module.terminated(self.state, self.params)[0])
        reward = float(_rewards(self.params, np.array([term]))[0])
        return self._obs(), reward, term, False, self._info()

    def _info(self) -> dict[str, Any]:
        return {key: value.item() for key, value in _info(self.module, self.params,
                                                          self.state).items()}

    def render(self) -> np.ndarray | None:
        """An (H, W, 3) uint8 frame when ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array" or self.state is None:
            return None

        return render_rgb(self.params, self.state[0])


class TorchVectorEnv(VectorEnv):
    """``num_envs`` environments stepped as one torch batch (autoreset: NEXT_STEP, see module).

    ``max_episode_steps``: truncate each sub-episode after that many steps (None: never);
    ``device``/``dtype``: where and in which precision the torch state lives. Returns numpy.
    ``reset`` accepts ``options={"reset_mask": bool array (num_envs,)}`` to reset only some
    sub-envs.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": _RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, env: str | EnvParams = DEFAULT_PRESET, *,
                 max_episode_steps: int | None = None, device: torch.device | str | None = None,
                 dtype: torch.dtype = torch.float64, obs_dtype: Any = np.float64,
                 render_mode: str | None = None) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        if max_episode_steps is not None and max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be None or >= 1, got {max_episode_steps}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.module, self.params = resolve(env)
        self.num_envs = num_envs
        self.max_episode_steps = max_episode_steps
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.dtype = dtype
        self.render_mode = render_mode
        self.obs_dtype = _check_obs_dtype(obs_dtype)
        self.single_observation_space = observation_space_for(self.params, self.obs_dtype)
        self.single_action_space = spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = spaces.MultiDiscrete(np.full(num_envs, 3))
        self.state: torch.Tensor | None = None
        self._generator: torch.Generator | None = None
        self._elapsed = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    def _obs(self) -> np.ndarray:
        assert self.state is not None
        obs = self.module.observation(self.state, self.params)
        return obs.cpu().numpy().astype(self.obs_dtype)

    def _infos(self) -> dict[str, np.ndarray]:
        assert self.state is not None
        info = _info(self.module, self.params, self.state)
        present = np.ones(self.num_envs, dtype=bool)
        return {**info, **{"_" + key: present for key in info}}

    def _reset_rows(self, mask: np.ndarray) -> None:
        assert self.state is not None and self._generator is not None
        idx = torch.as_tensor(np.flatnonzero(mask), device=self.device)
        fresh = self.module.reset(self.params, int(mask.sum()), self._generator,
                                  dtype=self.dtype, device=self.device)
        self.state[idx] = fresh
        self._elapsed[mask] = 0
        self._autoreset[mask] = False

    def reset(self, *, seed: int | None = None, options: dict | None = None
              ) -> tuple[np.ndarray, dict]:
        """Reset all sub-envs (or those in ``options["reset_mask"]``); returns (obs, infos)."""
        _check_open(self)
        options = _check_options(options, ("reset_mask",))
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed must be an int or None (one seed for the whole batch), got "
                            f"{type(seed).__name__}")
        super().reset(seed=None if seed is None else int(seed))
        if seed is not None or self._generator is None:
            self._generator = _seeded_generator(self.np_random, self.device)
        mask = options.get("reset_mask")
        if mask is None or self.state is None:
            self.state = self.module.reset(self.params, self.num_envs, self._generator,
                                           dtype=self.dtype, device=self.device)
            self._elapsed[:] = 0
            self._autoreset[:] = False
        else:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},), "
                                 f"got dtype {mask.dtype}, shape {mask.shape}")
            if mask.any():
                self._reset_rows(mask)
        return self._obs(), self._infos()

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """Step every sub-env with discrete actions (num_envs,) in {0, 1, 2}.

        Returns (obs (num_envs, obs_dim), rewards, terminations, truncations, infos).
        """
        _check_open(self)
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        acts = np.asarray(actions)
        if acts.dtype == np.bool_:
            raise TypeError("actions must be integers 0, 1 or 2, not bools")
        if acts.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {acts.shape}")
        if not np.issubdtype(acts.dtype, np.integer) or ((acts < 0) | (acts > 2)).any():
            raise ValueError(f"actions must be integers in {{0, 1, 2}}, got {acts[:5]!r}...")
        a = torch.as_tensor(acts - 1, device=self.device).to(self.dtype)
        resetting = self._autoreset.copy()
        self.state = self.module.step(self.state, a, self.params)
        self._elapsed += 1
        term = self.module.terminated(self.state, self.params).cpu().numpy()
        if self.max_episode_steps is None:
            trunc = np.zeros(self.num_envs, dtype=bool)
        else:
            trunc = self._elapsed >= self.max_episode_steps
        rewards = _rewards(self.params, term)
        if resetting.any():
            # NEXT_STEP: the sub-envs that ended last step ignore this action and restart.
            self._reset_rows(resetting)
            term[resetting] = False
            trunc[resetting] = False
            rewards[resetting] = 0.0
        self._autoreset = term | trunc
        return self._obs(), rewards, term, trunc, self._infos()

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One (H, W, 3) uint8 frame per sub-env when ``render_mode="rgb_array"``, else None."""
        if self.render_mode != "rgb_array" or self.state is None:
            return None

        states = self.state.cpu()
        return tuple(render_rgb(self.params, states[i]) for i in range(self.num_envs))
