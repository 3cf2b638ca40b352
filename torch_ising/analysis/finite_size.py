"""Finite-size scaling of the heat-capacity peaks: beta*(N), C*(N), beta_inf and the growth of C*.

For each series (isolated networks; the hidden and the sensor heat capacity of each body's
agents; ours and the authors') the peaks per size come from the stage summaries
([`torch_ising.analysis.intervals.peak_summary`][]: beta*, C* and their 95% bootstrap intervals
over agents). Two fits, by ``scipy.optimize.curve_fit``:

- ``beta*(N) = beta_inf + a N^(-1/nu)`` (weighted by the intervals' widths), giving beta_inf
  with a 95% interval (1.96 standard errors from the fit's covariance, scaled by its residual
  when it has degrees of freedom). It needs 4 sizes with an interior peak; the verdict says
  whether the interval contains 1, or "undetermined" when a parameter ends at its bound or
  the interval is wider than [`MAX_CI_WIDTH`][] (such a fit says nothing about beta_inf).
- the growth of C*(N): ``C* = a + b log N`` against ``C* = c N^d``, compared by their
  residual sums of squares (both have two parameters), so "log" or "power" and by how much.

N is the number of units for isolated networks and N_h, the number of hidden units, for the
agents' series (the sizes the paper varies). An agent's network also has its sensor and motor
units, so the same beta*(N) fit is repeated in the whole network's size N_h + sensors + motors
(``beta_inf_all_units``): with 4-7 sizes and three parameters, how much beta_inf moves between
the two says how far the extrapolation can be trusted.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import curve_fit
from torch_ising.envs.registry import get_env
from torch_ising.analysis.intervals import fmt, fmt_ci
from pathlib import Path
from torch_ising._utils.io import atomic_write

__all__ = ["scaling_series", "fit_beta_inf", "fit_growth", "growth_text", "scaling_rows",
           "scaling_lines", "scaling_figure", "draw_scaling", "MIN_SIZES", "MAX_CI_WIDTH",
           "BOUNDS"]

MIN_SIZES = 4  # a three-parameter fit of beta*(N) needs at least one degree of freedom
# (beta_inf, a, 1/nu): lower and upper bounds of the fit
BOUNDS = ([0.0, -50.0, 0.05], [20.0, 50.0, 5.0])
# A fit with a parameter at its bound, or a beta_inf interval wider than this, determines
# nothing: "consistent with 1" is then "undetermined", never "yes" by a huge interval.
MAX_CI_WIDTH = 1.0


def scaling_series(s: dict, envs: tuple[str, ...]) -> dict[str, dict[str, dict]]:
    """label -> {size: peak summary} for every series present in the stage summaries ``s``."""
    out: dict[str, dict[str, dict]] = {}
    iso = s.get("isolated", {})
    for who in ("ours", "authors"):
        if iso.get(who):
            out[f"isolated ({who})"] = iso[who]
        for env in envs:
            d = s.get(f"sweeps-{who}-{env}") or {}
            for key, group in (("C_hidden", "hidden"), ("C_sensors", "sensors")):
                rows = {nh: v[key] for nh, v in d.items() if isinstance(v, dict) and key in v}
                if rows:
                    out[f"{env} {group} C ({who})"] = rows
    return out


def fit_beta_inf(sizes: np.ndarray, beta: np.ndarray, widths: np.ndarray | None = None
                 ) -> dict[str, Any] | None:
    """beta*(N) = beta_inf + a N^(-1/nu): beta_inf, its 95% interval, nu, a; None when fewer
    than [`MIN_SIZES`][] points or the fit fails."""

    sizes, beta = np.asarray(sizes, float), np.asarray(beta, float)
    if sizes.size < MIN_SIZES:
        return None
    sigma = None
    if widths is not None:
        w = np.asarray(widths, float) / 3.92  # a 95% interval is ~3.92 standard errors wide
        if np.all(np.isfinite(w)):
            sigma = np.maximum(w, 0.02 * np.abs(beta) + 1e-3)  # a zero width (one grid point)

    def model(n, b_inf, a, inv_nu):
        return b_inf + a * n ** (-inv_nu)
    try:
        popt, pcov = curve_fit(model, sizes, beta, p0=(1.0, beta[0] - 1.0, 1.0), sigma=sigma,
                               absolute_sigma=False, bounds=BOUNDS, maxfev=20000)
    except (RuntimeError, ValueError):
        return None
    err = float(np.sqrt(pcov[0, 0])) if np.isfinite(pcov[0, 0]) else math.nan
    ci = [float(popt[0] - 1.96 * err), float(popt[0] + 1.96 * err)]
    names = ("beta_inf", "a", "1/nu")
    at_bound = [name for name, x, lo, hi in zip(names, popt, *BOUNDS, strict=True)
                if np.isclose(x, lo, rtol=1e-6, atol=1e-6) or
                np.isclose(x, hi, rtol=1e-6, atol=1e-6)]
    why = []
    if at_bound:
        why.append(f"{', '.join(at_bound)} at the fit's bound")
    if not np.isfinite(err) or ci[1] - ci[0] > MAX_CI_WIDTH:
        why.append(f"interval wider than {MAX_CI_WIDTH:g}")
    return {"beta_inf": float(popt[0]), "beta_inf_ci": ci,
            "nu": float(1 / popt[2]), "a": float(popt[1]), "dof": int(sizes.size - 3),
            "determined": not why, "undetermined_because": "; ".join(why) or None}


def fit_growth(sizes: np.ndarray, peaks: np.ndarray) -> dict[str, Any] | None:
    """C* = a + b log N against C* = c N^d: residual sums of squares and which fits better."""
    sizes, peaks = np.asarray(sizes, float), np.asarray(peaks, float)
    if sizes.size < 3 or np.any(peaks <= 0):
        return None
    x = np.log(sizes)
    b, a = np.polyfit(x, peaks, 1)
    rss_log = float(np.sum((a + b * x - peaks) ** 2))
    d, logc = np.polyfit(x, np.log(peaks), 1)
    rss_pow = float(np.sum((np.exp(logc) * sizes ** d - peaks) ** 2))
    better = "log" if rss_log <= rss_pow else "power"
    ratio = max(rss_log, rss_pow) / max(min(rss_log, rss_pow), 1e-300)
    return {"log": {"a": float(a), "b": float(b), "rss": rss_log},
            "power": {"c": float(np.exp(logc)), "d": float(d), "rss": rss_pow},
            "better": better, "rss_ratio": float(ratio)}


def scaling_rows(s: dict, envs: tuple[str, ...]) -> list[dict[str, Any]]:
    """One row per series: sizes, beta*, C* (with intervals), the two fits and whether
    beta_inf is consistent with 1."""
    rows = []
    for label, per_size in scaling_series(s, envs).items():
        pts = sorted((int(n), v) for n, v in per_size.items()
                     if isinstance(v, dict) and v.get("interior", True))
        if not pts:
            continue
        sizes = np.array([n for n, _ in pts], float)
        beta = np.array([v["beta_peak"] for _, v in pts])
        peaks = np.array([v["peak"] for _, v in pts])
        widths = np.array([(v["beta_peak_ci"][1] - v["beta_peak_ci"][0])
                           if v.get("beta_peak_ci") else np.nan for _, v in pts])
        fit = fit_beta_inf(sizes, beta, widths)
        io = _io_units(label, envs)
        row = {"series": label, "sizes": [int(n) for n in sizes],
               "beta_peak": beta.tolist(), "peak": peaks.tolist(),
               "beta_peak_ci": [v.get("beta_peak_ci") for _, v in pts],
               "peak_ci": [v.get("peak_ci") for _, v in pts],
               "excluded_no_interior_peak": sorted(int(n) for n, v in per_size.items()
                                                   if isinstance(v, dict)
                                                   and not v.get("interior", True)),
               "beta_inf": fit, "growth": fit_growth(sizes, peaks)}
        if fit is not None:
            row["beta_inf_consistent_with_1"] = _contains_one(fit)
        if io:
            whole = fit_beta_inf(sizes + io, beta, widths)
            row["io_units"] = io
            row["beta_inf_all_units"] = whole
            if whole is not None:
                whole["consistent_with_1"] = _contains_one(whole)
        rows.append(row)
    return rows


def _contains_one(fit: dict[str, Any]) -> bool | None:
    """Whether a determined fit's beta_inf interval contains 1 (None: undetermined)."""
    lo, hi = fit["beta_inf_ci"]
    return bool(lo <= 1.0 <= hi) if fit["determined"] else None


def _io_units(label: str, envs: tuple[str, ...]) -> int:
    """Sensor plus motor units of an agents' series ("<env> <group> C (<who>)"); 0 for the
    isolated networks."""

    for env in sorted(envs, key=len, reverse=True):
        if label.startswith(f"{env} "):
            return get_env(env).n_io_units
    return 0


def growth_text(growth: dict[str, Any] | None) -> str:
    """How C*(N) grows, in words: falls, or log vs power and by how much."""
    if not growth:
        return "-"
    if growth["log"]["b"] <= 0:
        return "falls with N"
    r = growth["rss_ratio"]
    if r < 1.5:
        return f"log and power alike (RSS ratio {r:.2f})"
    return f"{growth['better']} (RSS {r:.3g}x smaller)"


def scaling_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The report's finite-size-scaling table (markdown lines)."""

    lines = ["N is the number of units of an isolated network and N_h, the hidden units, for "
             "the agents (the sizes the paper varies); the last column repeats the beta*(N) "
             "fit in the agents' whole network (hidden, sensor and motor units). beta_inf's "
             "interval is 1.96 standard errors of the fit; a fit with a parameter at its bound "
             f"or an interval wider than {MAX_CI_WIDTH:g} is 'undetermined'.", "",
             "| Series | N | beta*(N) (95%) | C*(N) (95%) | beta_inf (95%) | nu | C* growth | "
             "beta_inf consistent with 1 | same fit in all units (N_h + sensors + motors) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fit, growth = r["beta_inf"], r["growth"]
        bi = (f"{fmt(fit['beta_inf'])}{fmt_ci(fit['beta_inf_ci'])}" if fit else
              f"- (needs {MIN_SIZES} sizes with an interior peak)")
        gr = growth_text(growth)
        cons = _consistency_text(fit)
        whole = r.get("beta_inf_all_units")
        if not r.get("io_units"):
            alt = "-"
        elif not whole:
            alt = f"- (needs {MIN_SIZES} sizes with an interior peak)"
        else:
            alt = (f"N = N_h + {r['io_units']}: {fmt(whole['beta_inf'])}"
                   f"{fmt_ci(whole['beta_inf_ci'])}, nu {fmt(whole['nu'])}; consistent with 1: "
                   f"{_consistency_text(whole)}")
        excluded = (f" (no interior peak: {r['excluded_no_interior_peak']})"
                    if r["excluded_no_interior_peak"] else "")
        # each size's value with its 95% interval over agents (networks), when it has one
        none = [None] * len(r["sizes"])
        betas = "; ".join(f"{fmt(b)}{fmt_ci(ci)}" for b, ci in
                          zip(r["beta_peak"], r.get("beta_peak_ci") or none, strict=True))
        peaks = "; ".join(f"{fmt(c)}{fmt_ci(ci)}" for c, ci in
                          zip(r["peak"], r.get("peak_ci") or none, strict=True))
        lines.append(f"| {r['series']} | {r['sizes']}{excluded} | {betas} | {peaks} | {bi} | "
                     + (fmt(fit["nu"]) if fit else "-") + f" | {gr} | {cons} | {alt} |")
    return lines


def _consistency_text(fit: dict[str, Any] | None) -> str:
    if not fit:
        return "-"
    if not fit.get("determined", True):
        return f"undetermined ({fit['undetermined_because']})"
    return "yes" if _contains_one(fit) else "no"


def _panel(series: str) -> str:
    """Which column of the figure a series goes to: isolated, hidden C or sensor C."""
    if series.startswith("isolated"):
        return "isolated networks"
    return "hidden-unit C (agents)" if " hidden C " in series else "sensor C (agents)"


def scaling_figure(rows: list[dict[str, Any]]):
    """The finite-size figure of ``rows`` ([`scaling_rows`][]): beta*(N) (top) and C*(N)
    (bottom) with their 95% intervals, one column per kind of series (isolated networks,
    hidden-unit and sensor heat capacity of the agents), ours solid and the authors' dashed;
    dotted, the fits: beta_inf + a N^(-1/nu) where it is determined (beta_inf and nu written
    in the panel), and the better of the log and power growth of C*. The sizes are plain
    ticks 1, 2, 4, ..., 64 on a log axis; panels lettered; an Agg figure."""

    import matplotlib.ticker
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = list(dict.fromkeys(_panel(r["series"]) for r in rows))
    fig = Figure(figsize=(4.4 * max(1, len(panels)), 6.8))
    FigureCanvasAgg(fig)
    axes = np.asarray(fig.subplots(2, max(1, len(panels)), squeeze=False))
    fit_texts: dict[int, list[str]] = {}
    colours: dict[str, Any] = {}
    for r in rows:
        c = panels.index(_panel(r["series"]))
        base = r["series"].rsplit(" (", 1)[0]
        colour = colours.setdefault(base, f"C{len(colours) % 10}")
        style = "--" if r["series"].endswith("(authors)") else "-"
        n = np.array(r["sizes"], float)
        for row, key, ci in ((0, "beta_peak", "beta_peak_ci"), (1, "peak", "peak_ci")):
            ax = axes[row, c]
            y = np.array(r[key])
            lo = np.array([v[0] if v else x for v, x in zip(r[ci], y, strict=True)])
            hi = np.array([v[1] if v else x for v, x in zip(r[ci], y, strict=True)])
            ax.errorbar(n, y, yerr=[np.maximum(y - lo, 0), np.maximum(hi - y, 0)], marker="o",
                        ms=4, capsize=3, color=colour, ls=style, lw=1.2, label=r["series"])
        grid = np.geomspace(n.min(), n.max(), 50) if n.size else n
        fit = r.get("beta_inf")
        if fit and fit.get("determined", True):
            axes[0, c].plot(grid, fit["beta_inf"] + fit["a"] * grid ** (-1 / fit["nu"]),
                            color=colour, ls=":", lw=1)
            fit_texts.setdefault(c, []).append(
                f"{r['series']}: $\\beta_\\infty$ = {fit['beta_inf']:.3g}, "
                f"$\\nu$ = {fit['nu']:.3g}")
        g = r.get("growth")
        if g:
            curve = (g["log"]["a"] + g["log"]["b"] * np.log(grid) if g["better"] == "log"
                     else g["power"]["c"] * grid ** g["power"]["d"])
            axes[1, c].plot(grid, curve, color=colour, ls=":", lw=1)
    for c, title in enumerate(panels):
        axes[0, c].set_title(title, fontsize=10)
        axes[0, c].axhline(1.0, color="grey", lw=0.8, ls="--")
        axes[0, c].set_yscale("log")
        # plain numbers on the log axis (1.2, not 1.2 x 10^0); minor labels only within a
        # decade, where there are no major ones
        low, high = axes[0, c].get_ylim()
        plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")
        axes[0, c].yaxis.set_major_formatter(plain)
        axes[0, c].yaxis.set_minor_formatter(plain if high / low < 10
                                             else matplotlib.ticker.NullFormatter())
        axes[0, c].set_ylabel("beta* (peak of C)")
        axes[1, c].set_ylabel("C* (peak height)")
        sizes = sorted({int(n) for r in rows if _panel(r["series"]) == title
                        for n in r["sizes"]})
        ticks = [2 ** k for k in range(0, 7)
                 if sizes and min(sizes) / 1.5 <= 2 ** k <= max(sizes) * 1.5] or sizes
        for ax in axes[:, c]:
            ax.set_xscale("log", base=2)
            # the sizes as plain numbers 1, 2, 4, ..., 64
            ax.xaxis.set_major_locator(matplotlib.ticker.FixedLocator(ticks))
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(
                lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            if len(ticks) == 1:
                ax.set_xlim(ticks[0] / 1.5, ticks[0] * 1.5)
            ax.set_xlabel("N" if title.startswith("isolated") else "$N_h$")
        text = fit_texts.get(c) or ["fit of beta*(N): needs 4 sizes with an interior peak"]
        axes[0, c].text(0.02, 0.02, "\n".join(text), transform=axes[0, c].transAxes,
                        fontsize=6.5, va="bottom")
        axes[1, c].legend(fontsize=7, frameon=False)
    letters = iter("ABCDEFGHIJKLMNOP")
    for ax in axes.ravel():
        ax.text(-0.02, 1.02, next(letters), transform=ax.transAxes, ha="right", va="bottom",
                fontsize=11, fontweight="bold")
    fig.suptitle("Finite-size scaling of the heat-capacity peaks: beta*(N) and C*(N) with "
                 "95% intervals; fits dotted", fontsize=9)
    fig.tight_layout()
    return fig


def draw_scaling(rows: list[dict[str, Any]], out_dir) -> list[str]:
    """[`scaling_figure`][] written as ``out_dir/figures/finite_size_scaling.png`` and
    ``.pdf`` (no creation date in the PDF); returns the paths relative to ``out_dir`` (PNG
    first)."""
    fig = scaling_figure(rows)
    paths = []
    for ext in ("png", "pdf"):
        rel = Path("figures") / f"finite_size_scaling.{ext}"
        path = Path(out_dir) / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path) as fh:
            fig.savefig(fh, format=ext, dpi=110,
                        metadata={"CreationDate": None} if ext == "pdf" else {})
        paths.append(str(rel))
    return paths
