"""Watching agents behave: record trajectories of the embodied sweep, draw and animate them.

[`rollout`][] runs B agents from random initial conditions (or given ones) and records,
every ``record_every`` sweeps, the environment state (positions and speeds), the height of
the body and the network state. [`render_frames`][] turns one agent's trajectory into RGB
frames with the body's registered ``draw_state`` hook ([`torch_ising.envs.plotting.render_rgb`][],
the renderer of the gymnasium adapters' ``rgb_array`` mode) and [`save_animation`][] writes
them as a GIF (matplotlib's Pillow writer).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.envs.registry import get_env

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.sampler.core import Chains, Sampler
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.envs.plotting import render_rgb

__all__ = ["Rollout", "rollout", "render_frames", "save_animation"]


@dataclass(frozen=True)
class Rollout:
    """A recorded run of B agents, T records.

    Attributes:
        env_states: (T, B, D) environment state after each recorded sweep (Mountain Car
            ``[x, v]``, Acrobot ``[theta1, theta2, dtheta1, dtheta2]``).
        heights: (T, B) the body's height (Mountain Car sin(3x), Acrobot tip height).
        unit_states: (T, B, N) network spins.
        sweeps: (T,) int64 sweep count at each record.
        env, preset: the registered body and its preset (for rendering).
        beta: inverse temperature of the run.
    """

    env_states: torch.Tensor
    heights: torch.Tensor
    unit_states: torch.Tensor
    sweeps: torch.Tensor
    env: str
    preset: str
    beta: float

    @property
    def positions(self) -> torch.Tensor:
        """(T, B, D) the environment states (positions and speeds)."""
        return self.env_states


def rollout(agents: EmbodiedAgents, n_sweeps: int, beta: float = 1.0,
            generator: torch.Generator | None = None, record_every: int = 1,
            backend: str = "auto", state: torch.Tensor | None = None,
            env_state: torch.Tensor | None = None, progress: bool = False) -> Rollout:
    """Run ``agents`` for ``n_sweeps`` embodied sweeps and record every ``record_every``.

    Starts from ``state`` (B, N) and ``env_state`` (B, D) when given, else from random spins
    and the environment's random start (drawn from ``generator`` in that order; default
    seed 0 on the agents' device). Records T = n_sweeps // record_every snapshots, each after
    a block of ``record_every`` sweeps of one [`torch_ising.sampler.core.Sampler`][]
    (``backend``; on a compiled backend one kernel session keeps the chains' random streams,
    so the trajectory does not depend on ``record_every``).
    """
    for name, value, low in (("n_sweeps", n_sweeps, 1), ("record_every", record_every, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    if not isinstance(agents, EmbodiedAgents):
        raise TypeError(f"agents must be EmbodiedAgents, got {type(agents).__name__}")
    params, emb = agents.params, agents.embodiment
    b, n = params.batch_size, params.n_units
    if generator is None:
        generator = torch.Generator(device=params.device).manual_seed(0)
    if state is None:
        state = random_state(b, n, generator, params.dtype)
    if env_state is None:
        env_state = emb.reset(b, generator, params.dtype)
    sampler = Sampler(params, beta, embodiment=emb, backend=backend)
    sampler.start(Chains(state, generator, env_state, emb.input_field(env_state, n)))
    n_records = n_sweeps // record_every
    envs, heights, spins = [], [], []
    for _ in tqdm(range(n_records), disable=not progress, desc="rollout", unit="record"):
        sampler.sweep(record_every)
        now = sampler.chains  # copies, in the agents' dtype
        envs.append(now.env_state)
        heights.append(emb.height(now.env_state))
        spins.append(now.spins)
    sweeps = torch.arange(1, n_records + 1, dtype=torch.int64) * record_every
    return Rollout(torch.stack(envs), torch.stack(heights), torch.stack(spins), sweeps,
                   agents.env, agents.preset, float(beta))


def render_frames(rollout: Rollout, agent_index: int = 0, preset: str | None = None,
                  every: int = 1, width: int = 400, height: int = 400) -> list[np.ndarray]:
    """Frames (H, W, 3) uint8 of agent ``agent_index``, one per ``every`` records.

    Drawn by the body's ``draw_state`` hook on an Agg canvas (what the gymnasium adapters'
    ``rgb_array`` mode draws, at 400 x 400 by default) with the environment constants of
    ``preset`` (default: the rollout's).
    """

    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be an int >= 1, got {every!r}")
    b = rollout.env_states.shape[1]
    if not 0 <= agent_index < b:
        raise ValueError(f"agent_index must be in 0..{b - 1}, got {agent_index}")
    params = get_env(rollout.env).params(preset or rollout.preset)
    frames = []
    for t in range(0, rollout.env_states.shape[0], every):
        s = rollout.env_states[t, agent_index].detach().cpu().to(torch.float64).numpy()
        frames.append(render_rgb(params, s, width=width, height=height))
    return frames


def save_animation(frames: Sequence[np.ndarray], path: str | os.PathLike, fps: int = 30
                   ) -> Path:
    """Write frames (each (H, W, 3) uint8) as an animated GIF with matplotlib's Pillow writer."""
    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not frames:
        raise ValueError("frames is empty")
    first = np.asarray(frames[0])
    if first.ndim != 3 or first.shape[2] != 3 or first.dtype != np.uint8:
        raise ValueError(f"frames must be (H, W, 3) uint8 arrays, got {first.dtype} "
                         f"{first.shape}")
    h, w = first.shape[:2]
    dpi = 100
    fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
    FigureCanvasAgg(fig)  # no pyplot: the Agg canvas works without a display
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    image = ax.imshow(first)

    def update(k: int) -> Any:
        image.set_data(np.asarray(frames[k]))
        return (image,)

    anim = animation.FuncAnimation(fig, update, frames=len(frames), blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(str(path), writer=animation.PillowWriter(fps=fps))
    return path
