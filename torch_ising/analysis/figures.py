"""The paper's figures (Figs. 1, 2A, 2B, 4-8, S2), drawn on Agg figures (no pyplot state).

Each ``fig*`` function takes plain data keyed by environment and returns a
`matplotlib.figure.Figure` laid out like the paper (columns: the registered bodies in
registration order, Mountain Car then Acrobot, then any other keys; titles from each body's
``EnvSpec.title``);
[`save_figure`][] writes PNG and PDF. Curves over beta show the mean over agents as a line and
the min-max range as a light band (the paper's grey areas) with the 95% bootstrap interval of
the mean over agents as a darker one inside it, one colour per size N_h (a qualitative map
indexed by log2 N_h, [`size_colour`][], so a size has the same colour in every figure), on a
log beta axis with beta = 1 marked. Where both are given, ours (solid) and the authors'
agents (dashed, ``authors=``) share each panel. Every figure carries panel letters and a
one-line caption ([`finish_figure`][]).

Inputs:
- Figs. 4, 5, 8: ``{env: {n_hidden: curves}}`` where ``curves`` is the dict of
  [`torch_ising.analysis.beta_sweep.curves`][] (``betas`` (K,),
  ``entropy``/``heat_capacity``/``height``/ ``susceptibility`` (A, K)).
- Fig. 6: ``{env: {n_hidden: [counts (M,) per agent]}}``, or per agent ``(ranks, P)``
  rank-frequency points (the compact form a run keeps).
- Fig. 7: ``{env: {beta: env_states (T, D)}}`` of one agent (Mountain Car ``[x, v]``, Acrobot
  angles and speeds).
- Fig. 1: P(c) values (M,) and optional overlays ``{label: (M',)}``.
- Fig. 2A: ``{label: (betas (K,), heat_capacity (R, K) = C/N, sizes (R,))}``.
- Fig. 2B: ``{label: J (N, N) symmetric}``.
- Fig. S2: ``{panel title: {label: learned correlations (M',)}}`` and P(c) values (M,).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from collections.abc import Mapping, Sequence

import math
import textwrap

import numpy as np
from scipy.cluster.hierarchy import dendrogram, linkage
from scipy.spatial.distance import pdist

from torch_ising.analysis.intervals import mean_interval
from torch_ising.envs.registry import RegistryView, get_env, registered_specs
from torch_ising._utils.io import atomic_write
from torch_ising.analysis.zipf import rank_frequency
from torch_ising.envs.plotting import plot_trajectory
from torch_ising.analysis.correlations import plot_correlation_distribution
from torch_ising.analysis.couplings import cluster_order
from torch_ising.analysis.couplings import plot_learned_against_reference

__all__ = ["new_figure", "save_figure", "plot_band", "finish_figure", "size_colour",
           "WHO_STYLE", "shade_negative", "MAX_TRAJECTORY_POINTS", "fig_entropy_heat_capacity",
           "fig_zipf", "fig_behaviour", "fig_height_susceptibility", "fig_lattice_correlations",
           "fig_isolated_heat_capacity", "fig_coupling_matrices", "fig_learned_correlations",
           "ENV_TITLES"]

#: env name -> its title in figures (a view of the env registry)
ENV_TITLES = RegistryView(lambda: {s.name: s.title for s in registered_specs()}, "ENV_TITLES")


def _ordered_envs(data: Mapping[str, Any]) -> list[str]:
    """The keys of ``data``: registered bodies first, in registration order, then the rest."""
    titles = dict(ENV_TITLES)
    envs = [e for e in titles if e in data] + [e for e in data if e not in titles]
    if not envs:
        raise ValueError("no environment has data to draw")
    return envs


def _title(env: str) -> str:
    """The figure title of ``env`` (a registered body's, in any spelling), else ``env``."""
    try:
        return get_env(env).title
    except (TypeError, ValueError):
        return env


def new_figure(rows: int, cols: int, size: tuple[float, float] | None = None):
    """(Figure, axes array (rows, cols)) on an Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size or (4.2 * cols, 3.0 * rows))
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


#: line style of each population in the panels that show both
WHO_STYLE = {"ours": "-", "authors": "--"}


def finish_figure(fig: Any, axes: Any, caption: str) -> Any:
    """Letter the visible panels of ``axes`` A, B, ... (row by row) and put the one-line
    ``caption`` at the top of ``fig``; returns ``fig``."""
    letters = iter("ABCDEFGHIJKLMNOPQRSTUVWXYZ")
    for ax in np.asarray(axes, dtype=object).ravel():
        if ax is None or not ax.axison:
            continue
        ax.text(-0.02, 1.02, next(letters), transform=ax.transAxes, ha="right", va="bottom",
                fontsize=11, fontweight="bold")
    if caption:
        fig.suptitle(_wrap(fig, caption), fontsize=9)
    return fig


def _wrap(fig: Any, caption: str) -> str:
    """``caption`` broken into lines that fit the figure's width (one line where it fits)."""
    return "\n".join(textwrap.wrap(caption, max(30, int(fig.get_figwidth() * 15))))


def save_figure(fig: Any, out_dir: str | os.PathLike, stem: str, dpi: int = 150) -> list[Path]:
    """Write ``out_dir/stem.png`` and ``.pdf``; returns the paths (PNG first). The PDF carries
    no creation date, so the same figure gives the same bytes."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()  # (it leaves room for the caption of finish_figure)
    paths = []
    for ext in ("png", "pdf"):
        path = out / f"{stem}.{ext}"
        meta = {"CreationDate": None} if ext == "pdf" else {}
        with atomic_write(path) as fh:  # a half-written figure never has the final name
            fig.savefig(fh, dpi=dpi, format=ext, metadata=meta)
        paths.append(path)
    return paths


def size_colour(n: int) -> Any:
    """The colour of size ``n`` (N or N_h): ``tab10`` indexed by round(log2 n), so the
    paper's sizes 1, 2, 4, ..., 64 get seven clearly different colours in every figure."""
    from matplotlib import colormaps
    k = int(round(math.log2(max(int(n), 1))))
    return colormaps["tab10"](k % 10)


def plot_band(ax: Any, betas: np.ndarray, values: np.ndarray, colour: Any, label: str,
              linestyle: str = "-", bands: bool = True) -> None:
    """Mean over rows of ``values`` (A, K) as a line, the 95% bootstrap interval of that mean
    ([`mean_interval`][], with >= 3 rows) as a darker band and the min-max range as a light
    one, against ``betas`` (``bands=False``: the line only)."""
    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    if bands:
        ax.fill_between(betas, v.min(0), v.max(0), color=colour, alpha=0.15, lw=0)
        ci = mean_interval(v)
        if ci is not None:
            ax.fill_between(betas, ci[0], ci[1], color=colour, alpha=0.35, lw=0)
    ax.plot(betas, v.mean(0), color=colour, lw=1.3, label=label, ls=linestyle)


def shade_negative(ax: Any, betas: np.ndarray, mean: np.ndarray) -> bool:
    """Shade (light red, full height) the stretches of beta where ``mean`` < 0; returns
    whether there were any."""
    m = np.asarray(mean, dtype=np.float64)
    neg = m < 0
    if not neg.any():
        return False
    ax.fill_between(betas, 0, 1, where=neg, color="tab:red", alpha=0.12, lw=0,
                    transform=ax.get_xaxis_transform())
    return True


def _beta_axes(ax: Any, ylabel: str) -> None:
    ax.set_xscale("log")
    ax.axvline(1.0, color="0.5", lw=0.7, ls=":")
    ax.set_xlabel(r"$\beta$")
    ax.set_ylabel(ylabel)


def _legend_handles(sizes: Sequence[int], whos: Sequence[str], label: str = "N_h") -> list:
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=size_colour(n), lw=2, label=f"${label}$={n}")
               for n in sizes]
    if len(whos) > 1:
        handles += [Line2D([], [], color="k", lw=1.2, ls=WHO_STYLE.get(w, ":"),
                           label="ours" if w == "ours" else "authors' agents") for w in whos]
    return handles


def _by_who(data: Mapping[str, Any], authors: Mapping[str, Any] | None
            ) -> dict[str, Mapping[str, Any]]:
    return {"ours": data, **({"authors": authors} if authors else {})}


def _curve_figure(data: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]],
                  keys: Sequence[tuple[str, str]], max_hidden: int | None, title: str,
                  authors: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]] | None = None,
                  caption: str = ""):
    pops = _by_who(data, authors)
    pops = {w: d for w, d in pops.items() if d}
    envs = _ordered_envs({e: 1 for d in pops.values() for e in d})
    fig, axes = new_figure(len(keys), len(envs), (4.4 * len(envs), 3.1 * len(keys)))
    for c, env in enumerate(envs):
        all_sizes: set[int] = set()
        for r, (key, ylabel) in enumerate(keys):
            ax = axes[r, c]
            negative = False
            for who, d in pops.items():
                sizes = sorted(nh for nh in d.get(env, {})
                               if max_hidden is None or nh <= max_hidden)
                sizes = [nh for nh in sizes if key in d[env][nh]]
                all_sizes.update(sizes)
                for nh in sizes:
                    cur = d[env][nh]
                    plot_band(ax, cur["betas"], cur[key], size_colour(nh),
                              f"$N_h$={nh} ({who})", WHO_STYLE.get(who, ":"),
                              bands=who == "ours")
                    if key == "heat_capacity":
                        negative |= shade_negative(ax, cur["betas"],
                                                   np.atleast_2d(cur[key]).mean(0))
            _beta_axes(ax, ylabel)
            if key == "heat_capacity":
                ax.axhline(0.0, color="0.6", lw=0.6)
                if negative:
                    ax.text(0.98, 0.97, "shaded: C < 0", transform=ax.transAxes, ha="right",
                            va="top", fontsize=7, color="tab:red")
            if r == 0:
                ax.set_title(f"{_title(env)}{title}", fontsize=10)
            if not all_sizes:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
        if all_sizes:
            axes[0, c].legend(handles=_legend_handles(sorted(all_sizes), list(pops)),
                              fontsize=7, frameon=False)
    return finish_figure(fig, axes, caption)


_C_LABEL = r"$C/N = -\beta\, d(H/N)/d\beta$"


def fig_entropy_heat_capacity(data: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]],
                              group_label: str = "hidden", max_hidden: int | None = 16,
                              title: str = "", authors: Mapping[str, Any] | None = None,
                              caption: str = ""):
    """Figs. 4 (hidden units, N_h <= 16) and 5 (sensors, N_h <= 64): H/N and C/N against
    beta; ``authors``: the same data of the authors' agents, dashed in the same panels;
    stretches where the mean C/N < 0 shaded."""
    return _curve_figure(data, [("entropy", f"$H/N$ ({group_label}, nats)"),
                                ("heat_capacity", _C_LABEL)],
                         max_hidden, title, authors, caption)


def fig_height_susceptibility(data: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]],
                              max_hidden: int | None = None, title: str = "",
                              authors: Mapping[str, Any] | None = None, caption: str = ""):
    """Fig. 8: mean height <y> and chi_y = beta d<y>/dbeta against beta (``authors`` dashed)."""
    return _curve_figure(data, [("height", r"$\langle y \rangle$"),
                                ("susceptibility", r"$\chi_y = \beta\, d\langle y\rangle/d\beta$")],
                         max_hidden, title, authors, caption)


def _rank_curve(item: Any) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(item, tuple) and len(item) == 2:
        return np.asarray(item[0], dtype=np.float64), np.asarray(item[1], dtype=np.float64)
    r, p = rank_frequency(item)
    return r.astype(np.float64), p


def fig_zipf(data: Mapping[str, Mapping[int, Sequence[Any]]], title: str = "",
             authors: Mapping[str, Mapping[int, Sequence[Any]]] | None = None,
             fits: Mapping[str, Mapping[str, Mapping[int, Mapping[str, float]]]] | None = None,
             n_states: Mapping[str, Mapping[int, int]] | None = None, caption: str = ""):
    """Fig. 6: rank-ordered probability of full network states at beta = 1, with 1/rank.

    ``authors``: theirs, dashed in the same panels. ``fits``: ``{who: {env: {n_hidden:
    {"slope", "intercept", "n_ranks"}}}}``, the mean fitted line drawn over its fit range
    and its slope written; ``n_states``: ``{env: {n_hidden: N}}``, rank 2^N marked (every
    state seen: the curve bends down there).
    """
    pops = {w: d for w, d in _by_who(data, authors).items() if d}
    envs = _ordered_envs({e: 1 for d in pops.values() for e in d})
    fig, axes = new_figure(1, len(envs), (4.6 * len(envs), 3.6))
    for c, env in enumerate(envs):
        ax = axes[0, c]
        sizes: set[int] = set()
        p1s, r_max = [], 2.0
        texts = []
        for who, d in pops.items():
            for nh in sorted(d.get(env, {})):
                sizes.add(nh)
                col = size_colour(nh)
                for item in d[env][nh]:
                    r, p = _rank_curve(item)
                    if r.size == 0:
                        continue
                    ax.loglog(r, p, color=col, lw=0.8, alpha=0.7, ls=WHO_STYLE.get(who, ":"))
                    p1s.append(p[0])
                    r_max = max(r_max, float(r[-1]))
                fit = ((fits or {}).get(who, {}).get(env, {}) or {}).get(nh)
                if fit and fit.get("n_ranks"):
                    rr = np.geomspace(1, max(float(fit["n_ranks"]), 2.0), 50)
                    ax.loglog(rr, 10 ** (fit["intercept"] + fit["slope"] * np.log10(rr)),
                              color="k", lw=1.0, ls=":" if who == "ours" else "-.")
                    texts.append(f"$N_h$={nh}{'' if who == 'ours' else ' (authors)'}: slope "
                                 f"{fit['slope']:.2f}, ranks 1-{int(fit['n_ranks'])}")
                n = (n_states or {}).get(env, {}).get(nh)
                if n:
                    ax.axvline(2.0 ** n, color=col, lw=0.8, ls=(0, (1, 3)))
                    ax.text(2.0 ** n, 0.02, f"$2^{{{n}}}$", color=col, fontsize=7,
                            rotation=90, transform=ax.get_xaxis_transform(), ha="right")
        if p1s:
            p1 = float(np.exp(np.mean(np.log(p1s))))
            r = np.geomspace(1, r_max, 100)
            ax.loglog(r, p1 / r, color="0.4", lw=1.0, ls="-.", label="1 / rank")
        if texts:
            ax.text(0.03, 0.03, "\n".join(texts), transform=ax.transAxes, fontsize=6.5,
                    va="bottom")
        handles = _legend_handles(sorted(sizes), list(pops))
        from matplotlib.lines import Line2D
        handles.append(Line2D([], [], color="0.4", ls="-.", label="1 / rank"))
        handles.append(Line2D([], [], color="k", ls=":", label="fit (mean over agents)"))
        ax.legend(handles=handles, fontsize=7, frameon=False, loc="upper right")
        ax.set_xlabel("rank")
        ax.set_ylabel("P(s)")
        ax.set_title(f"{_title(env)}{title}", fontsize=10)
    return finish_figure(fig, axes, caption)


def _goal_line(ax: Any, params: Any) -> None:
    """The goal of the body in its trajectory panel: x = goal position (Mountain Car's phase
    plane) or tip height y = goal height (Acrobot)."""
    x = getattr(params, "goal_position", None)
    y = getattr(params, "goal_height", None)
    if x is not None and math.isfinite(x):
        ax.axvline(x, color="tab:green", lw=1.0, ls="--")
        ax.text(x, 0.02, f" goal x = {x:.3g}", color="tab:green", fontsize=7, ha="right",
                rotation=90, transform=ax.get_xaxis_transform(), va="bottom")
    elif y is not None and math.isfinite(y):
        ax.axhline(y, color="tab:green", lw=1.0, ls="--")
        ax.text(0.02, y, f"goal y = {y:.3g}", color="tab:green", fontsize=7, va="bottom",
                transform=ax.get_yaxis_transform())


#: at most this many points of a trajectory are drawn (evenly thinned), so that long
#: Acrobot runs do not fill their panel
MAX_TRAJECTORY_POINTS = 1500

_WHO_COLOUR = {"ours": "tab:blue", "authors": "tab:orange"}


def fig_behaviour(data: Mapping[str, Mapping[float, Any]], title: str = "",
                  authors: Mapping[str, Mapping[float, Any]] | None = None,
                  goal_rates: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
                  caption: str = ""):
    """Fig. 7: one agent's trajectory at each beta (rows: environments, columns: betas),
    ours and the authors' agent (``authors``) in the same panel, with the goal line; the
    trajectories thinned to [`MAX_TRAJECTORY_POINTS`][] points, drawn thin and translucent.
    ``goal_rates``: ``{who: {env: {beta: {"mean", "ci"}}}}``, the fraction of independent
    runs reaching the goal (what the verdict reads), as a last column of bars.

    Each body's ``plot_trajectory`` hook under its default preset (envs.plotting): Mountain
    Car the (x, v) phase plane, Acrobot the path of the tip.
    """

    pops = {w: d for w, d in _by_who(data, authors).items() if d}
    envs = _ordered_envs({e: 1 for d in pops.values() for e in d})
    betas_of = {e: sorted({b for d in pops.values() for b in d.get(e, {})}) for e in envs}
    n_cols = max(len(v) for v in betas_of.values()) + (1 if goal_rates else 0)
    fig, axes = new_figure(len(envs), n_cols, (3.3 * n_cols, 3.1 * len(envs)))
    for r, env in enumerate(envs):
        params = get_env(env).params()
        for c, beta in enumerate(betas_of[env]):
            ax = axes[r, c]
            for who, d in pops.items():
                states = d.get(env, {}).get(beta)
                if states is None:
                    continue
                st = np.asarray(states)
                step = max(1, -(-st.shape[0] // MAX_TRAJECTORY_POINTS))
                plot_trajectory(params, st[::step], ax=ax, lw=0.4, alpha=0.6,
                                color=_WHO_COLOUR.get(who, "0.3"),
                                label="ours" if who == "ours" else "authors' agent")
            _goal_line(ax, params)
            ax.set_title(f"{_title(env)}{title}, $\\beta$ = {beta:g}", fontsize=9)
            if len(pops) > 1 and c == 0:
                ax.legend(fontsize=7, frameon=False)
        used = len(betas_of[env])
        if goal_rates:
            ax = axes[r, used]
            width = 0.8 / max(len(goal_rates), 1)
            bs = betas_of[env] or sorted({float(b) for g in goal_rates.values()
                                          for b in g.get(env, {})})
            for i, (who, g) in enumerate(goal_rates.items()):
                rates = g.get(env, {})
                xs, ys, lo, hi = [], [], [], []
                for k, b in enumerate(bs):
                    v = rates.get(f"{b:g}")
                    if not v:
                        continue
                    xs.append(k + (i - (len(goal_rates) - 1) / 2) * width)
                    ys.append(v["mean"])
                    ci = v.get("ci") or [v["mean"], v["mean"]]
                    lo.append(max(v["mean"] - ci[0], 0))
                    hi.append(max(ci[1] - v["mean"], 0))
                if xs:
                    ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3,
                           color=_WHO_COLOUR.get(who, "0.5"),
                           label="ours" if who == "ours" else "authors' agents")
                    for x, y in zip(xs, ys, strict=True):  # a zero rate stays readable
                        ax.text(x, y + 0.02, f"{y:.2f}", ha="center", va="bottom",
                                fontsize=7)
            ax.set_xticks(range(len(bs)), [f"{b:g}" for b in bs])
            ax.set_ylim(0, 1.05)
            ax.set_xlabel(r"$\beta$")
            ax.set_ylabel("fraction of runs reaching the goal")
            ax.set_title(f"{_title(env)}: goal rate", fontsize=9)
            ax.legend(fontsize=7, frameon=False)
            used += 1
        for c in range(used, n_cols):
            axes[r, c].set_axis_off()
    return finish_figure(fig, axes, caption)


def fig_lattice_correlations(values: Any, others: Mapping[str, Any] | None = None,
                             label: str = "this work", nearest_neighbour: float | None = None,
                             title: str = "", bins: int = 120, caption: str = ""):
    """Fig. 1: the density of the lattice correlations P(c) (M,), others as outlines."""

    fig, axes = new_figure(1, 1, (5.6, 3.9))
    ax = axes[0, 0]
    plot_correlation_distribution(values, ax=ax, others=others, bins=bins, label=label,
                                  nearest_neighbour=nearest_neighbour)
    if title:
        ax.set_title(title, fontsize=10)
    return finish_figure(fig, axes, caption)


_MARKERS = ("o", "s", "^", "D", "v")


def fig_isolated_heat_capacity(data: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                               ymax: float | None = None, caption: str = ""):
    """Fig. 2A: C/N against beta (log axis) per size N, one colour per N
    ([`size_colour`][]); the first entry of ``data`` solid with circles and its min-max band
    and mean interval, the others dashed with other markers (e.g. the authors' networks), so
    that coinciding curves stay visible."""

    if not data:
        raise ValueError("no heat-capacity curves to draw")
    fig, axes = new_figure(1, 1, (6.2, 4.3))
    ax = axes[0, 0]
    from matplotlib.lines import Line2D
    all_sizes: set[int] = set()
    for i, (betas, hc, sizes) in enumerate(data.values()):
        b, v, sz = np.asarray(betas), np.asarray(hc), np.asarray(sizes)
        every = max(1, b.size // 12)
        for n in sorted(set(sz.tolist())):
            all_sizes.add(int(n))
            rows = np.atleast_2d(v[sz == n])
            col = size_colour(n)
            if i == 0:
                ax.fill_between(b, rows.min(0), rows.max(0), color=col, alpha=0.12, lw=0)
                ci = mean_interval(rows)
                if ci is not None:
                    ax.fill_between(b, ci[0], ci[1], color=col, alpha=0.3, lw=0)
            ax.plot(b, rows.mean(0), color=col, ls="-" if i == 0 else "--", lw=1.2,
                    marker=_MARKERS[i % len(_MARKERS)], ms=3.5 if i == 0 else 4,
                    mfc=col if i == 0 else "none", markevery=(i * every // 2, every))
    _beta_axes(ax, r"$C/N$")
    if ymax is not None:
        ax.set_ylim(0, ymax)
    handles = [Line2D([], [], color=size_colour(n), lw=2, label=f"N = {n}")
               for n in sorted(all_sizes)]
    handles += [Line2D([], [], color="k", ls="-" if i == 0 else "--",
                       marker=_MARKERS[i % len(_MARKERS)], mfc="k" if i == 0 else "none",
                       label=name) for i, name in enumerate(data)]
    ax.legend(handles=handles, frameon=False, fontsize=7, ncol=2)
    ax.set_title("isolated networks: heat capacity per unit", fontsize=10)
    return finish_figure(fig, axes, caption)


def fig_coupling_matrices(data: Mapping[str, np.ndarray], caption: str = ""):
    """Fig. 2B: each coupling matrix J (N, N), ordered by hierarchical clustering
    ([`torch_ising.analysis.couplings.cluster_order`][]) with its dendrogram above it, one
    panel per entry (title: its key), diverging colours centred at 0 on one colour scale
    shared by all panels (one colour bar)."""

    if not data:
        raise ValueError("no coupling matrix to draw")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    k = len(data)
    fig = Figure(figsize=(4.3 * k + 0.8, 5.0))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, k + 1, height_ratios=(1, 4), width_ratios=(1,) * k + (0.06,))
    vmax = max(float(np.abs(np.asarray(J)).max()) for J in data.values()) or 1.0
    mats, dens = [], []
    im = None
    for c, (name, J) in enumerate(data.items()):
        J = np.asarray(J, dtype=np.float64)
        top = fig.add_subplot(grid[0, c])
        ax = fig.add_subplot(grid[1, c])
        if J.shape[0] >= 3:
            tree = linkage(pdist(J), method="average", optimal_ordering=True)
            dendrogram(tree, ax=top, no_labels=True, color_threshold=0,
                       above_threshold_color="0.3", link_color_func=lambda _: "0.3")
            top.set_xlim(0, 10 * J.shape[0])
        order = cluster_order(J)
        top.set_axis_off()
        top.set_title(name, fontsize=9)
        im = ax.imshow(J[np.ix_(order, order)], cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                       interpolation="nearest", aspect="auto")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlabel("unit $j$ (clustered order)")
        ax.set_ylabel("unit $i$ (clustered order)")
        mats.append(ax)
        dens.append(top)
    cax = fig.add_subplot(grid[1, k])
    assert im is not None  # data is not empty
    fig.colorbar(im, cax=cax, label=r"$J_{ij}$ (one scale for all panels)")
    letters = iter("ABCDEFGH")
    for ax in mats:
        ax.text(-0.02, 1.02, next(letters), transform=ax.transAxes, ha="right",
                va="bottom", fontsize=11, fontweight="bold")
    if caption:
        fig.suptitle(_wrap(fig, caption), fontsize=9)
    return fig


def fig_learned_correlations(panels: Mapping[str, Mapping[str, np.ndarray]],
                             reference: np.ndarray, bins: int = 60, caption: str = ""):
    """Fig. S2: per panel, densities of learned correlations (outlines, one per label) over the
    reference P(c) (grey), on common bins spanning all values of the panel."""

    if not panels:
        raise ValueError("no learned correlations to draw")
    fig, axes = new_figure(1, len(panels), (4.2 * len(panels), 3.6))
    for ax, (title, sets) in zip(axes[0], panels.items(), strict=True):
        plot_learned_against_reference(ax, sets, reference, bins=bins)
        ax.set_title(title, fontsize=9)
    return finish_figure(fig, axes, caption)
