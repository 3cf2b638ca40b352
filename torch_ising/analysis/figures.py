"""The paper's figures (Figs. 1, 2A, 2B, 4-8, S2), drawn on Agg figures (no pyplot state).

Each ``fig*`` function takes plain data keyed by environment and returns a
`matplotlib.figure.Figure` laid out like the paper (columns: the registered bodies in
registration order, Mountain Car then Acrobot, then any other keys; titles from each body's
``EnvSpec.title``);
[`save_figure`][] writes PNG and PDF. Curves over beta show the mean over agents as a line and
the min-max range as a light band (the paper's grey areas) with the 95% bootstrap interval of
the mean over agents as a darker one inside it, one colour per size N_h, on a log beta axis
with beta = 1 marked.

Inputs:
- Figs. 4, 5, 8: ``{env: {n_hidden: curves}}`` where ``curves`` is the dict of
  [`torch_ising.analysis.beta_sweep.curves`][] (``betas`` (K,),
  ``entropy``/``heat_capacity``/``height``/ ``susceptibility`` (A, K)).
- Fig. 6: ``{env: {n_hidden: [counts (M,) per agent]}}``.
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

import numpy as np

from torch_ising.analysis.intervals import mean_interval
from torch_ising.envs.registry import RegistryView, get_env, registered_specs
from torch_ising._utils.io import atomic_write
from torch_ising.analysis.zipf import plot_zipf
from torch_ising.envs.plotting import plot_trajectory
from torch_ising.analysis.correlations import plot_correlation_distribution
from torch_ising.analysis.heat_capacity import plot_heat_capacity
from torch_ising.analysis.couplings import plot_coupling_matrix
from torch_ising.analysis.couplings import plot_learned_against_reference

__all__ = ["new_figure", "save_figure", "plot_band", "fig_entropy_heat_capacity",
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


def save_figure(fig: Any, out_dir: str | os.PathLike, stem: str, dpi: int = 150) -> list[Path]:
    """Write ``out_dir/stem.png`` and ``.pdf``; returns the paths (PNG first)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    paths = []
    for ext in ("png", "pdf"):
        path = out / f"{stem}.{ext}"
        with atomic_write(path) as fh:  # a half-written figure never has the final name
            fig.savefig(fh, dpi=dpi, format=ext)
        paths.append(path)
    return paths


def _colours(n: int) -> list:
    from matplotlib import colormaps
    cmap = colormaps["viridis"]
    return [cmap(x) for x in np.linspace(0.0, 0.85, max(n, 1))]


def plot_band(ax: Any, betas: np.ndarray, values: np.ndarray, colour: Any, label: str) -> None:
    """Mean over rows of ``values`` (A, K) as a line, the 95% bootstrap interval of that mean
    ([`mean_interval`][], with >= 3 rows) as a darker band and the min-max range as a light
    one, against ``betas``."""
    v = np.atleast_2d(np.asarray(values, dtype=np.float64))
    ax.fill_between(betas, v.min(0), v.max(0), color=colour, alpha=0.15, lw=0)
    ci = mean_interval(v)
    if ci is not None:
        ax.fill_between(betas, ci[0], ci[1], color=colour, alpha=0.35, lw=0)
    ax.plot(betas, v.mean(0), color=colour, lw=1.3, label=label)


def _beta_axes(ax: Any, ylabel: str) -> None:
    ax.set_xscale("log")
    ax.axvline(1.0, color="0.5", lw=0.7, ls=":")
    ax.set_xlabel(r"$\beta$")
    ax.set_ylabel(ylabel)


def _curve_figure(data: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]],
                  keys: Sequence[tuple[str, str]], max_hidden: int | None, title: str):
    envs = _ordered_envs(data)
    fig, axes = new_figure(len(keys), len(envs))
    for c, env in enumerate(envs):
        sizes = sorted(nh for nh in data[env] if max_hidden is None or nh <= max_hidden)
        sizes = [nh for nh in sizes if all(k in data[env][nh] for k, _ in keys)]
        colours = _colours(len(sizes))
        for r, (key, ylabel) in enumerate(keys):
            ax = axes[r, c]
            for nh, col in zip(sizes, colours, strict=True):
                cur = data[env][nh]
                plot_band(ax, cur["betas"], cur[key], col, f"$N_h$={nh}")
            _beta_axes(ax, ylabel)
            if r == 0:
                ax.set_title(f"{_title(env)}{title}", fontsize=10)
            if sizes and r == 0 and c == len(envs) - 1:
                ax.legend(fontsize=7, frameon=False)
            if not sizes:
                ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center")
    return fig


def fig_entropy_heat_capacity(data: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]],
                              group_label: str = "hidden", max_hidden: int | None = 16,
                              title: str = ""):
    """Figs. 4 (hidden units, N_h <= 16) and 5 (sensors, N_h <= 64): H/N and C against beta."""
    return _curve_figure(data, [("entropy", f"$H/N$ ({group_label}, nats)"),
                                ("heat_capacity", r"$C = -\beta\, dH/d\beta$")],
                         max_hidden, title)


def fig_height_susceptibility(data: Mapping[str, Mapping[int, Mapping[str, np.ndarray]]],
                              max_hidden: int | None = None, title: str = ""):
    """Fig. 8: mean height <y> and chi_y = beta d<y>/dbeta against beta."""
    return _curve_figure(data, [("height", r"$\langle y \rangle$"),
                                ("susceptibility", r"$\chi_y = \beta\, d\langle y\rangle/d\beta$")],
                         max_hidden, title)


def fig_zipf(data: Mapping[str, Mapping[int, Sequence[Any]]], title: str = ""):
    """Fig. 6: rank-ordered probability of full network states at beta = 1, with 1/rank."""

    envs = _ordered_envs(data)
    fig, axes = new_figure(1, len(envs))
    for c, env in enumerate(envs):
        ax = axes[0, c]
        sizes = sorted(data[env])
        colours = _colours(len(sizes))
        counts, labels = [], []
        for nh in sizes:
            for i, cnt in enumerate(data[env][nh]):
                counts.append(np.asarray(cnt))
                labels.append(f"$N_h$={nh}" if i == 0 else None)
        if counts:
            plot_zipf(counts, labels=None, ax=ax, reference=True)
            # recolour per size (plot_zipf draws one line per histogram, then the reference)
            lines = ax.get_lines()
            k = 0
            for nh, col in zip(sizes, colours, strict=True):
                for i in range(len(data[env][nh])):
                    lines[k].set_color(col)
                    lines[k].set_linewidth(0.8)
                    if i == 0:
                        lines[k].set_label(f"$N_h$={nh}")
                    else:
                        lines[k].set_label("_nolegend_")
                    k += 1
            ax.legend(fontsize=7, frameon=False)
        ax.set_title(f"{_title(env)}{title}", fontsize=10)
    return fig


def fig_behaviour(data: Mapping[str, Mapping[float, Any]], title: str = ""):
    """Fig. 7: one agent's trajectory at each beta (rows: environments, columns: betas).

    Each body's ``plot_trajectory`` hook under its default preset (envs.plotting): Mountain
    Car the (x, v) phase plane, Acrobot the path of the tip.
    """

    envs = _ordered_envs(data)
    n_cols = max(len(data[e]) for e in envs)
    fig, axes = new_figure(len(envs), n_cols, (3.3 * n_cols, 3.0 * len(envs)))
    for r, env in enumerate(envs):
        for c, beta in enumerate(sorted(data[env])):
            ax = axes[r, c]
            plot_trajectory(get_env(env).params(), data[env][beta], ax=ax, lw=0.5,
                            alpha=0.8)
            ax.set_title(f"{_title(env)}{title}, $\\beta$ = {beta:g}", fontsize=9)
        for c in range(len(data[env]), n_cols):
            axes[r, c].set_axis_off()
    return fig


def fig_lattice_correlations(values: Any, others: Mapping[str, Any] | None = None,
                             label: str = "this work", nearest_neighbour: float | None = None,
                             title: str = "", bins: int = 120):
    """Fig. 1: the density of the lattice correlations P(c) (M,), others as outlines."""

    fig, axes = new_figure(1, 1, (5.6, 3.7))
    ax = axes[0, 0]
    plot_correlation_distribution(values, ax=ax, others=others, bins=bins, label=label,
                                  nearest_neighbour=nearest_neighbour)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def fig_isolated_heat_capacity(data: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
                               ymax: float | None = None):
    """Fig. 2A: C/N against beta (log axis) per size N; the first entry of ``data`` solid with
    its min-max band, the others dashed (e.g. the authors' networks)."""

    if not data:
        raise ValueError("no heat-capacity curves to draw")
    fig, axes = new_figure(1, 1, (6.0, 4.0))
    ax = axes[0, 0]
    for i, (name, (betas, hc, sizes)) in enumerate(data.items()):
        plot_heat_capacity(ax, np.asarray(betas), np.asarray(hc), np.asarray(sizes),
                           label=f"N = {{n}} ({name})", band=i == 0,
                           linestyle="-" if i == 0 else "--")
    if ymax is not None:
        ax.set_ylim(0, ymax)
    ax.legend(frameon=False, fontsize=7, ncol=len(data))
    ax.set_title("isolated networks: heat capacity per unit", fontsize=10)
    return fig


def fig_coupling_matrices(data: Mapping[str, np.ndarray]):
    """Fig. 2B: each coupling matrix J (N, N), ordered by hierarchical clustering, one panel
    per entry (title: its key), diverging colours centred at 0, one colour bar each."""

    if not data:
        raise ValueError("no coupling matrix to draw")
    fig, axes = new_figure(1, len(data), (4.4 * len(data), 3.9))
    for ax, (name, J) in zip(axes[0], data.items(), strict=True):
        im = plot_coupling_matrix(ax, np.asarray(J))
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04, label=r"$J_{ij}$")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("unit $j$ (clustered order)")
        ax.set_ylabel("unit $i$ (clustered order)")
    return fig


def fig_learned_correlations(panels: Mapping[str, Mapping[str, np.ndarray]],
                             reference: np.ndarray, bins: int = 60):
    """Fig. S2: per panel, densities of learned correlations (outlines, one per label) over the
    reference P(c) (grey), on common bins spanning all values of the panel."""

    if not panels:
        raise ValueError("no learned correlations to draw")
    fig, axes = new_figure(1, len(panels), (4.2 * len(panels), 3.4))
    for ax, (title, sets) in zip(axes[0], panels.items(), strict=True):
        plot_learned_against_reference(ax, sets, reference, bins=bins)
        ax.set_title(title, fontsize=9)
    return fig
