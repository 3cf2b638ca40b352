"""torch_ising.analysis.figures: the bootstrap band of the agent mean and the curve bands."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from torch_ising.analysis.figures import mean_interval, new_figure, plot_band  # noqa: E402


def test_mean_interval_covers_the_mean_with_the_normal_width() -> None:
    """13 rows of N(mu_k, 1) at 7 columns: each interval holds the sample mean and is about
    2 x 1.96 / sqrt(13) = 1.09 wide (percentile bootstrap, 999 resamples: within 30%, since
    the bootstrap's width comes from the sample's own spread, here 0.7-1.3 of sigma)."""
    rng = np.random.default_rng(3)
    mu = np.linspace(-2.0, 4.0, 7)
    v = mu + rng.standard_normal((13, 7))
    low, high = mean_interval(v)
    m = v.mean(0)
    assert low.shape == (7,) and np.all(low < m) and np.all(m < high)
    width = (high - low) / (v.std(0, ddof=1) * 2 * 1.96 / np.sqrt(13))
    assert np.all((width > 0.7) & (width < 1.3)), width
    again = mean_interval(v)
    assert np.array_equal(again[0], low)  # seeded: the same band on every draw
    assert mean_interval(v[:2]) is None  # two agents: no meaningful resampling


def test_plot_band_draws_the_interval_inside_the_range() -> None:
    fig, axes = new_figure(1, 1)
    ax = axes[0, 0]
    betas = np.geomspace(0.1, 10, 5)
    rows = np.arange(15.0).reshape(3, 5)
    plot_band(ax, betas, rows, "C0", "three")
    plot_band(ax, betas, rows[:2], "C1", "two")
    bands = ax.collections
    assert len(bands) == 3  # range + interval for three rows, range only for two
    inner = bands[1].get_paths()[0].vertices[:, 1]
    assert inner.min() >= rows.min(0).min() and inner.max() <= rows.max(0).max()
    assert [line.get_label() for line in ax.lines] == ["three", "two"]


def _curves(rng, agents=3, k=11, scale=1.0):
    betas = np.geomspace(0.1, 10, k)
    h = np.log(2) - scale * np.tanh(np.log(betas) + 1)[None, :] * 0.1 \
        + 0.01 * rng.standard_normal((agents, k))
    c = np.gradient(-h, np.log(betas), axis=1)
    c[:, :2] = -0.05  # a negative stretch, to be shaded
    y = np.tanh(np.log(betas))[None, :] + 0.01 * rng.standard_normal((agents, k))
    return {"betas": betas, "entropy": h, "heat_capacity": c, "height": y,
            "susceptibility": np.gradient(y, np.log(betas), axis=1)}


def _texts(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_curve_figures_share_panels_between_ours_and_the_authors_and_shade_negative_c():
    from torch_ising.analysis.figures import fig_entropy_heat_capacity, size_colour
    rng = np.random.default_rng(0)
    ours = {"mountain-car": {1: _curves(rng), 4: _curves(rng)}}
    theirs = {"mountain-car": {1: _curves(rng), 64: _curves(rng)}}
    fig = fig_entropy_heat_capacity(ours, "sensors", None, authors=theirs, caption="one line")
    top, bottom = fig.axes
    assert fig._suptitle.get_text() == "one line"
    assert [t for t in _texts(fig) if len(t) == 1] == ["A", "B"]  # panel letters
    styles = {line.get_linestyle() for line in bottom.lines if line.get_label()
              and not line.get_label().startswith("_")}
    assert {"-", "--"} <= styles  # ours solid, theirs dashed, in the same panel
    assert "C/N" in bottom.get_ylabel()
    assert "shaded: C < 0" in _texts(fig)
    # N_h = 1, 4, 64: three clearly different colours, the same in every figure
    colours = {size_colour(n) for n in (1, 2, 4, 8, 16, 32, 64)}
    assert len(colours) == 7


def test_zipf_figure_writes_the_fitted_slope_its_range_and_marks_two_to_the_n(tmp_path):
    from torch_ising.analysis.figures import fig_zipf, save_figure
    ranks = np.arange(1, 101, dtype=float)
    p = 1 / ranks / (1 / ranks).sum()
    data = {"acrobot": {2: [(ranks, p), (ranks, p)]}}
    fits = {"ours": {"acrobot": {2: {"slope": -1.0, "intercept": float(np.log10(p[0])),
                                     "n_ranks": 60}}}}
    fig = fig_zipf(data, fits=fits, n_states={"acrobot": {2: 8}}, caption="Zipf")
    texts = _texts(fig)
    assert any("slope -1.00, ranks 1-60" in t for t in texts)
    assert "$2^{8}$" in texts
    ax = fig.axes[0]
    assert any(len(line.get_xdata()) == 2 and np.allclose(line.get_xdata(), [256, 256])
               for line in ax.lines)
    paths = save_figure(fig, tmp_path, "fig6")
    assert [x.suffix for x in paths] == [".png", ".pdf"]
    # the PDF carries no creation date: the same figure, the same bytes
    again = save_figure(fig_zipf(data, fits=fits, n_states={"acrobot": {2: 8}},
                                 caption="Zipf"), tmp_path / "again", "fig6")
    assert again[1].read_bytes() == paths[1].read_bytes()


def test_behaviour_figure_has_goal_lines_thinned_traces_and_the_goal_rates():
    from torch_ising.analysis.figures import MAX_TRAJECTORY_POINTS, fig_behaviour
    rng = np.random.default_rng(1)
    states = rng.uniform(-1, 1, (10 * MAX_TRAJECTORY_POINTS, 4))
    data = {"acrobot": {0.75: states, 1.0: states}}
    rates = {"ours": {"acrobot": {"0.75": {"mean": 0.1, "ci": [0.0, 0.2]},
                                  "1": {"mean": 0.6, "ci": None}}}}
    fig = fig_behaviour(data, authors=data, goal_rates=rates, caption="Fig. 7")
    traj = fig.axes[0]
    lines = [ln for ln in traj.lines if ln.get_label() in ("ours", "authors' agent")]
    assert len(lines) == 2 and all(ln.get_xdata().size <= MAX_TRAJECTORY_POINTS
                                   for ln in lines)
    assert all(ln.get_alpha() < 1 and ln.get_linewidth() < 1 for ln in lines)
    assert any(len(ln.get_ydata()) == 2 and np.allclose(ln.get_ydata(), [1.8, 1.8])
               for ln in traj.lines)  # the goal: tip height y = 1.8
    bars = fig.axes[2]
    assert [round(b.get_height(), 2) for b in bars.patches] == [0.1, 0.6]
    assert "0.10" in [t.get_text() for t in bars.texts]


def test_isolated_and_coupling_figures_tell_populations_apart_and_share_one_scale():
    from torch_ising.analysis.figures import fig_coupling_matrices, fig_isolated_heat_capacity
    betas = np.geomspace(0.1, 10, 21)
    hc = np.exp(-np.log(betas) ** 2)[None, :].repeat(4, 0)
    sizes = np.array([4, 4, 8, 8])
    fig = fig_isolated_heat_capacity({"ours": (betas, hc, sizes),
                                      "authors": (betas, hc, sizes)})
    ax = fig.axes[0]
    drawn = [ln for ln in ax.lines if len(ln.get_xdata()) == betas.size]
    assert {(ln.get_linestyle(), ln.get_marker()) for ln in drawn} == {("-", "o"),
                                                                       ("--", "s")}
    assert ax.get_ylabel() == "$C/N$"
    rng = np.random.default_rng(2)
    a = rng.standard_normal((6, 6))
    b = 3 * rng.standard_normal((9, 9))
    fig = fig_coupling_matrices({"a": a + a.T, "b": b + b.T}, caption="2B")
    images = [im for ax in fig.axes for im in ax.images]
    assert len(images) == 2 and images[0].get_clim() == images[1].get_clim()
    dendrograms = [ax for ax in fig.axes if ax.collections or (ax.lines and not ax.images)]
    assert len(dendrograms) >= 2  # one dendrogram over each matrix
    assert len(fig.axes) == 2 + 2 + 1  # dendrograms, matrices, one colour bar
