"""Matplotlib drawings of the environments: trajectories (paper Fig. 7) and single frames.

[`plot_trajectory`][], [`draw_state`][] and [`render_rgb`][] take any registered body (a
name or a params object): each body's [`EnvSpec`][torch_ising.envs.registry.EnvSpec] names its own
drawing hooks; the built-in bodies' hooks are the ``mountain_car_*`` and ``acrobot_*`` functions
here. matplotlib is imported inside the functions, so ``import torch_ising.envs`` stays light.
Frames are drawn on an Agg canvas (no window, no pyplot state).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
import torch

from torch_ising.envs.registry import EnvSpec, resolve_params

__all__ = ["plot_trajectory", "draw_state", "render_rgb", "mountain_car_trajectory",
           "mountain_car_frame", "acrobot_trajectory", "acrobot_frame"]


def _as_states(states: Any, state_dim: int) -> np.ndarray:
    arr = states.detach().cpu().numpy() if isinstance(states, torch.Tensor) else np.asarray(states)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != state_dim:
        raise ValueError(f"states must have shape (T, {state_dim}), got {arr.shape}")
    return arr.astype(np.float64)


def _hook(spec: EnvSpec, name: str) -> Any:
    fn = getattr(spec, name)
    if fn is None:
        raise NotImplementedError(f"env {spec.name!r} registers no {name} hook")
    return fn


def plot_trajectory(env: Any, states: Any, ax: Any = None, *,
                    kind: str | None = None, height_form: Literal["code", "paper"] = "code",
                    **line_kwargs: Any) -> Any:
    """Draw a trajectory ``states`` (T, state_dim) (array or tensor) and return the Axes.

    ``env``: a (preset-qualified) name or a params object. Mountain Car: ``kind="phase"``
    (default) draws the path in the (x, v) plane; ``kind="landscape"`` draws the hill y(x)
    (``height_form``: "code" y = sin 3x, "paper" y = 0.55 + 0.45 sin 3x) with the car's path on
    it. Acrobot: ``kind="tip"`` (default) draws the path of the tip (x, y), with the reach
    circle and the start pose. ``line_kwargs`` go to ``ax.plot``.
    """
    spec, params = resolve_params(env)
    hook = _hook(spec, "plot_trajectory")
    arr = _as_states(states, spec.state_dim)
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    line_kwargs.setdefault("lw", 0.8)
    hook(params, arr, ax, kind=kind, height_form=height_form, **line_kwargs)
    return ax


def draw_state(env: Any, state: Any, ax: Any) -> Any:
    """Draw one state (state_dim,) on ``ax`` with the body's ``draw_state`` hook."""
    spec, params = resolve_params(env)
    hook = _hook(spec, "draw_state")
    hook(params, _as_states(state, spec.state_dim)[0], ax)
    ax.set_axis_off()
    return ax


def render_rgb(env: Any, state: Any, width: int = 400, height: int = 400) -> np.ndarray:
    """One frame of ``state`` (state_dim,) as an (height, width, 3) uint8 array (Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dpi = 100
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    draw_state(env, state, ax)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[:, :, :3], dtype=np.uint8)


# ----- Mountain Car ----------------------------------------------------------------------------
def _landscape(x: np.ndarray, form: str) -> np.ndarray:
    s = np.sin(3 * x)
    if form == "code":
        return s
    if form == "paper":
        return 0.55 + 0.45 * s
    raise ValueError(f"height_form must be 'code' or 'paper', got {form!r}")


def mountain_car_trajectory(params: Any, states: np.ndarray, ax: Any, *, kind: str | None = None,
                            height_form: str = "code", **line_kwargs: Any) -> None:
    """Mountain Car's trajectory hook: states (T, 2) ``[x, v]`` on the phase plane or the hill."""
    kind = kind or "phase"
    x, v = states[:, 0], states[:, 1]
    if kind == "phase":
        ax.plot(x, v, **line_kwargs)
        ax.set_xlim(params.min_position, params.max_position)
        ax.set_ylim(-params.max_speed * 1.05, params.max_speed * 1.05)
        ax.set_xlabel("position x")
        ax.set_ylabel("velocity v")
    elif kind == "landscape":
        xs = np.linspace(params.min_position, params.max_position, 200)
        ax.plot(xs, _landscape(xs, height_form), color="0.6", lw=1.5)
        ax.plot(x, _landscape(x, height_form), **line_kwargs)
        ax.set_xlabel("position x")
        ax.set_ylabel("height y = sin 3x" if height_form == "code"
                      else "height y = 0.55 + 0.45 sin 3x")
    else:
        raise ValueError(f"kind for Mountain Car must be 'phase' or 'landscape', got {kind!r}")


def mountain_car_frame(params: Any, state: np.ndarray, ax: Any) -> None:
    """Mountain Car's frame hook: the car (state (2,)) on its hill, the goal flag if any."""
    xs = np.linspace(params.min_position, params.max_position, 200)
    ax.plot(xs, _landscape(xs, "code"), color="k", lw=1.5)
    ax.plot([state[0]], [_landscape(state[:1], "code")[0]], "o", color="tab:red", ms=10)
    if params.terminate_at_goal:
        gx = params.goal_position
        gy = _landscape(np.array([gx]), "code")[0]
        ax.plot([gx, gx], [gy, gy + 0.3], color="tab:olive", lw=2)
    ax.set_xlim(params.min_position, params.max_position)
    ax.set_ylim(-1.1, 1.4)


# ----- Acrobot ---------------------------------------------------------------------------------
def _tip(states: np.ndarray, p: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    th1, th2 = states[:, 0], states[:, 1]
    elbow = np.stack((p.link_length_1 * np.sin(th1), -p.link_length_1 * np.cos(th1)), axis=1)
    tip = elbow + np.stack((p.link_length_2 * np.sin(th1 + th2),
                            -p.link_length_2 * np.cos(th1 + th2)), axis=1)
    return elbow, tip[:, 0], tip[:, 1]


def acrobot_trajectory(params: Any, states: np.ndarray, ax: Any, *, kind: str | None = None,
                       height_form: str = "code", **line_kwargs: Any) -> None:
    """Acrobot's trajectory hook: the tip's path (states (T, 4)), reach circle, start pose.
    ``height_form`` is Mountain Car's and ignored here."""
    kind = kind or "tip"
    if kind != "tip":
        raise ValueError(f"kind for Acrobot must be 'tip', got {kind!r}")
    elbow, tx, ty = _tip(states, params)
    reach = params.link_length_1 + params.link_length_2
    circle = np.linspace(0, 2 * math.pi, 200)
    ax.plot(reach * np.cos(circle), reach * np.sin(circle), color="0.8", lw=0.8)
    ax.plot(tx, ty, **line_kwargs)
    ax.plot([0, elbow[0, 0], tx[0]], [0, elbow[0, 1], ty[0]], color="k", lw=1.5)
    ax.set_aspect("equal")
    ax.set_xlabel("tip x")
    ax.set_ylabel("tip y")


def acrobot_frame(params: Any, state: np.ndarray, ax: Any) -> None:
    """Acrobot's frame hook: the two links (state (4,)), the goal line if it terminates."""
    elbow, tx, ty = _tip(state[None, :], params)
    ax.plot([0, elbow[0, 0], tx[0]], [0, elbow[0, 1], ty[0]], "-o", color="tab:cyan", lw=4,
            mfc="tab:olive", ms=8)
    reach = params.link_length_1 + params.link_length_2 + 0.2
    if params.terminate_at_goal:
        ax.axhline(params.goal_height, color="k", lw=1)
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
