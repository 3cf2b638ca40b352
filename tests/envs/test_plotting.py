"""Trajectory plots and rgb frames (Agg, no window)."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import torch_ising.envs as envs  # noqa: E402
from torch_ising.envs.plotting import plot_trajectory, render_rgb  # noqa: E402


def _rollout(name, steps=37):
    module, params = envs.resolve(name)
    s = module.reset(params, 1, torch.Generator().manual_seed(0))
    out = [s[0]]
    for t in range(steps):
        s = module.step(s, torch.tensor([1 if (t // 7) % 2 else -1]), params)
        out.append(s[0])
    return torch.stack(out)


@pytest.mark.parametrize("name,kind", [("mountain_car_paper", "phase"),
                                       ("mountain_car_paper", "landscape"),
                                       ("acrobot_paper", "tip")])
def test_plot_trajectory_draws_the_path(name, kind):
    states = _rollout(name)
    ax = Figure().add_subplot()
    assert plot_trajectory(name, states, ax, kind=kind) is ax
    module, params = envs.resolve(name)
    path = ax.lines[-1] if kind != "tip" else ax.lines[1]
    x, y = path.get_data()
    assert len(x) == states.shape[0]
    if kind == "phase":
        np.testing.assert_allclose(y, states[:, 1].numpy())
    elif kind == "landscape":
        np.testing.assert_allclose(y, np.sin(3 * states[:, 0].numpy()))
    else:
        np.testing.assert_allclose(np.stack((x, y), 1),
                                   module.tip_position(states, params).numpy(), atol=1e-12)


def test_plot_trajectory_bad_input():
    ax = Figure().add_subplot()
    with pytest.raises(ValueError, match=r"states must have shape \(T, 4\)"):
        plot_trajectory("acrobot", np.zeros((5, 2)), ax)
    with pytest.raises(ValueError, match="kind for Mountain Car"):
        plot_trajectory("mountain_car", np.zeros((5, 2)), ax, kind="tip")


@pytest.mark.parametrize("name,dim", [("mountain_car_classic", 2), ("acrobot_classic", 4)])
def test_render_rgb_shape(name, dim):
    frame = render_rgb(name, np.zeros(dim), width=211, height=157)
    assert frame.shape == (157, 211, 3) and frame.dtype == np.uint8
    assert frame.min() < 128 < frame.max()
