"""The beyond-the-paper report: compact arrays from a run, then report and figures from them.

Two steps, so that anyone can rebuild the report from what is committed:

1. [`collect`][] reads a run folder of [`torch_ising.reproduction.beyond_run`][] (sweep files,
   agent files' fit errors, the learning-rate check, the stage times) and writes the compact
   arrays: ``ARRAYS/<body>.npz`` per body (per size ``nhN_<name>``: the merged beta grid,
   the sensors' and hidden units' entropies, the hidden units' NSB estimates and
   coincidences, the mean height, the agent-mean fit error per trial), ``spin-bath.npz``,
   ``lr-check.npz`` and ``run.json``. It also computes, by exact enumeration, the spin
   bath's C(beta) of the smallest agents (the check of the sampled one). A few MB.
2. [`build`][] reads only those arrays (no sampling) and writes ``report.md``,
   ``results.json`` and the figures (PNG and PDF) into a folder.

``torch-ising beyond report --run RUN --out DIR`` does both (the arrays go to
``DIR/arrays``); ``--from-arrays DIR/arrays`` only the second.
"""

from __future__ import annotations

import json
import math
import platform
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_ising._utils.io import atomic_write, load_npz, save_npz_atomic, settings_of
from torch_ising._utils.version import __version__
from torch_ising.analysis.curve_peaks import curve_peak_summary, fine_betas, heat_capacity_curves
from torch_ising.analysis.figures import save_figure
from torch_ising.analysis.growth_models import MODELS
from torch_ising.analysis.intervals import fmt, fmt_ci
from torch_ising.analysis.splines import spline_fit
from torch_ising.envs.spin_bath import SpinBathParams, joint_network
from torch_ising.model.exact import all_states
from torch_ising.experiments.spin_bath_agents import load_spin_bath_agents
from torch_ising.reproduction import beyond_verdicts as verdicts
from torch_ising.reproduction.beyond_run import (agents_folder, spin_bath_file, spin_bath_folder,
                                                 sweep_file)

__all__ = ["collect", "build", "SCHEMA_VERSION", "EXACT_MAX_HIDDEN"]

SCHEMA_VERSION = 1
#: the spin bath's C(beta) is enumerated exactly for agents up to this N_h (N + M <= 22)
EXACT_MAX_HIDDEN = 8
#: splrep s of the heights compared across sizes: the paper's (see the report's sweep check)
PAPER_SMOOTHING = 1.0
TITLES = {"mountain-car": "Mountain Car", "acrobot": "Acrobot", "cartpole": "CartPole",
          "spin-bath": "Spin bath"}


def _write_text(path: Path, text: str) -> None:
    with atomic_write(path, "w") as f:
        f.write(text)


# ----- step 1: the compact arrays ------------------------------------------------------------
def _merged(out: Path, body: str, nh: int, file_of) -> dict[str, np.ndarray] | None:
    parts = [file_of(out, body, nh, g) if body != "spin-bath" else file_of(out, nh, g)
             for g in ("log", "refined")]
    parts = [load_npz(p) for p in parts if p.is_file()]
    if not parts:
        return None
    betas = np.concatenate([p["betas"] for p in parts])
    from_log = np.concatenate([np.full(p["betas"].size, i == 0) for i, p in enumerate(parts)])
    order = np.argsort(betas, kind="stable")
    keep = order[np.concatenate([[True], np.diff(betas[order]) > 1e-12])]
    merged = {"betas": betas[keep], "from_log_grid": from_log[keep]}
    for key, value in parts[0].items():
        if key in ("betas", "n_hidden", "settings_json") or np.ndim(value) != 2:
            continue
        merged[key] = np.concatenate([p[key] for p in parts], axis=1)[:, keep]
    return merged


def _fit_errors(folder: Path, nh: int) -> np.ndarray | None:
    files = sorted(folder.glob(f"nh{nh:02d}-agent*.npz"))
    if not files:
        return None
    return np.stack([load_npz(f)["fit_error"] for f in files], axis=1).astype(np.float32)


def _git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def _exact_per_unit(params, betas: np.ndarray) -> np.ndarray:
    """(A, K) C/N of agent + environment by enumerating the joint network's 2^(N+M) states
    (one agent and a few betas at a time, so N + M = 22 fits in about 2 GB)."""
    joint = joint_network(params, SpinBathParams())
    states = all_states(joint.n_units, dtype=torch.float64)
    out = np.zeros((params.batch_size, len(betas)))
    for a in range(params.batch_size):
        e = -(states @ joint.h[a]) - 0.5 * ((states @ joint.J[a]) * states).sum(1)
        e = e - e.min()
        for k0 in range(0, len(betas), 4):
            b = torch.as_tensor(np.asarray(betas[k0:k0 + 4]), dtype=torch.float64)
            w = torch.softmax(-b[:, None] * e[None, :], dim=1)
            mean = w @ e
            var = w @ (e * e) - mean ** 2
            out[a, k0:k0 + 4] = (b ** 2 * var).numpy()
    return out / joint.n_units


def collect(run_dir: str | Path, arrays_dir: str | Path) -> list[Path]:
    """Write the compact arrays of the run in ``run_dir`` into ``arrays_dir``; returns the
    files written. Sizes whose sweeps are missing are left out (the report says which)."""
    run_dir, arrays_dir = Path(run_dir), Path(arrays_dir)
    run = json.loads((run_dir / "run.json").read_text())
    sizes = sorted(set(run["paper_sizes"]) | set(run["new_sizes"]))
    written = []
    for body in run["bodies"]:
        arrays: dict[str, Any] = {}
        have = []
        for nh in sizes:
            m = _merged(run_dir, body, nh, sweep_file)
            if m is None:
                continue
            have.append(nh)
            for k, v in m.items():
                arrays[f"nh{nh}_{k}"] = v.astype(np.float32) if k.startswith("n_states") \
                    or k.startswith("coincidences") else v
            fe = _fit_errors(agents_folder(run_dir, body, nh), nh)
            if fe is not None:
                arrays[f"nh{nh}_fit_error"] = fe
        arrays["sizes"] = np.array(have, dtype=np.int64)
        written.append(save_npz_atomic(arrays_dir / f"{body}.npz", arrays,
                                       settings={"body": body, "schema_version": SCHEMA_VERSION}))
    arrays, have = {}, []
    for nh in sizes:
        m = _merged(run_dir, "spin-bath", nh, spin_bath_file)
        if m is None:
            continue
        have.append(nh)
        for k, v in m.items():
            arrays[f"nh{nh}_{k}"] = v
        folder = spin_bath_folder(run_dir, nh)
        fe = _fit_errors(folder, nh)
        if fe is not None:
            arrays[f"nh{nh}_fit_error"] = fe
        if nh <= EXACT_MAX_HIDDEN:
            arrays[f"nh{nh}_exact_per_unit"] = _exact_per_unit(
                load_spin_bath_agents(folder, nh), m["betas"])
    if have:
        arrays["sizes"] = np.array(have, dtype=np.int64)
        written.append(save_npz_atomic(arrays_dir / "spin-bath.npz", arrays,
                                       settings={"body": "spin-bath",
                                                 "schema_version": SCHEMA_VERSION}))
    lr = {}
    for folder in sorted((run_dir / "lr-check").glob("nh*")):
        nh = int(folder.name[2:])
        fe = _fit_errors(folder, nh)
        if fe is not None:
            lr[f"nh{nh}_fit_error"] = fe
    if lr:
        written.append(save_npz_atomic(arrays_dir / "lr-check.npz", lr,
                                       settings={"schema_version": SCHEMA_VERSION}))
    check: dict[str, Any] = {}
    have = []
    for f in sorted((run_dir / "sweep-check" / "mountain-car").glob("nh*.npz")):
        d = load_npz(f)
        nh = int(d["n_hidden"])
        have.append(nh)
        check[f"nh{nh}_betas"] = d["betas"]
        check[f"nh{nh}_entropy_sensors"] = d["entropy_sensors"]
        check["sweeps"] = np.int64(run["sweeps"] * settings_of(d)["factor"])
    if have:
        check["sizes"] = np.array(have, dtype=np.int64)
        written.append(save_npz_atomic(arrays_dir / "sweep-check.npz", check,
                                       settings={"schema_version": SCHEMA_VERSION}))
    times = []
    if (run_dir / "stage-times.jsonl").is_file():
        times = [json.loads(line) for line in
                 (run_dir / "stage-times.jsonl").read_text().splitlines() if line.strip()]
    meta = {"schema_version": SCHEMA_VERSION, "run": run, "stage_times": times,
            "version": __version__, "commit": _git_commit(),
            "machine": {"platform": platform.platform(), "processor": platform.processor(),
                        "torch": torch.__version__}}
    path = arrays_dir / "run.json"
    _write_text(path, json.dumps(meta, indent=1))
    written.append(path)
    return written


# ----- step 2: numbers from the arrays ---------------------------------------------------------
def _sizes(d: dict) -> list[int]:
    return [int(n) for n in d["sizes"]]


def _sensor_rows(d: dict, samples: int) -> dict[int, dict[str, Any]]:
    rows = {}
    for nh in _sizes(d):
        betas = d[f"nh{nh}_betas"]
        log = d[f"nh{nh}_from_log_grid"].astype(bool)
        h = d[f"nh{nh}_entropy_sensors"] / 4.0
        fine, c = heat_capacity_curves(betas, h)
        f1, c1 = heat_capacity_curves(betas[log], h[:, log], smoothing=PAPER_SMOOTHING)
        f0, c0 = heat_capacity_curves(betas[log], h[:, log])
        row = {"sensors": curve_peak_summary(fine, c), "fine": fine, "C_sensors": c,
               "sensors_s1": curve_peak_summary(f1, c1), "fine_s1": f1, "C_sensors_s1": c1,
               "sensors_log": curve_peak_summary(f0, c0)}
        if f"nh{nh}_entropy_hidden" in d:
            peak_mm = None
            for est, key in (("plugin", "entropy_hidden"), ("miller_madow", "miller_madow_hidden"),
                             ("nsb", "nsb_hidden")):
                f2, ch = heat_capacity_curves(betas[log], d[f"nh{nh}_{key}"][:, log] / nh,
                                              smoothing=PAPER_SMOOTHING)
                s = curve_peak_summary(f2, ch)
                b_star = s["beta_peak"] if peak_mm is None else peak_mm
                window = (betas[log] >= b_star / 2) & (betas[log] <= b_star * 2)
                s["trusted"] = verdicts.entropy_trusted(
                    est, samples, d[f"nh{nh}_n_states_hidden"][:, log],
                    None if f"nh{nh}_coincidences_hidden" not in d
                    else d[f"nh{nh}_coincidences_hidden"][:, log], window)
                if est == "miller_madow":
                    peak_mm = s["beta_peak"]
                row[f"hidden_{est}"] = s
                row[f"C_hidden_{est}"] = ch
            row["fine_hidden"] = f2
        row.update(_convergence(d, nh))
        rows[nh] = row
    return rows


def _convergence(d: dict, nh: int) -> dict[str, Any]:
    """The agent-mean fit error per trial of size ``nh`` and its convergence verdict (empty
    when the arrays hold no fit errors)."""
    if f"nh{nh}_fit_error" not in d:
        return {}
    e = d[f"nh{nh}_fit_error"].astype(np.float64).mean(1)
    return {"fit_error": e, "converged": verdicts.converged(e)}


def _spin_rows(d: dict) -> dict[int, dict[str, Any]]:
    rows = {}
    for nh in _sizes(d):
        betas, c = d[f"nh{nh}_betas"], d[f"nh{nh}_per_unit"]
        exact = d.get(f"nh{nh}_exact_per_unit")
        fine = fine_betas(betas)
        # C is measured directly (no derivative): an interpolating spline between the betas;
        # where the enumeration exists it replaces the sampled curve
        curves = spline_fit(betas, c if exact is None else exact, None).evaluate(fine)
        row = {"system": curve_peak_summary(fine, curves), "fine": fine, "curves": curves,
               "source": "sampled" if exact is None else "exact"}
        if exact is not None:
            low = betas <= 2.5
            # deviation of the sampled agent-mean curve from the exact one, relative to the
            # exact peak: at beta <= 2.5, and over the whole grid (where the rare tunnelling
            # of the smallest systems between their two ground states shows)
            row["exact_dev_low"] = float(np.max(np.abs(c.mean(0) - exact.mean(0))[low])
                                         / exact.mean(0).max())
            row["exact_dev_all"] = float(np.max(np.abs(c.mean(0) - exact.mean(0)))
                                         / exact.mean(0).max())
        row.update(_convergence(d, nh))
        rows[nh] = row
    return rows


def _series(rows: dict[int, dict], key: str, only=None) -> tuple[np.ndarray, ...]:
    """(sizes, peaks, peak interval widths, beta*, beta* interval widths) of the sizes whose
    ``key`` peak is interior (and that pass ``only``)."""
    ns, peaks, pw, betas, bw = [], [], [], [], []
    for nh, row in rows.items():
        s = row.get(key)
        if s is None or not s["interior"] or (only is not None and not only(row)):
            continue
        ns.append(nh)
        peaks.append(s["peak"])
        betas.append(s["beta_peak"])
        pw.append(np.diff(s["peak_ci"])[0] if s["peak_ci"] else np.nan)
        bw.append(np.diff(s["beta_peak_ci"])[0] if s["beta_peak_ci"] else np.nan)
    return tuple(np.asarray(x, dtype=np.float64) for x in (ns, peaks, pw, betas, bw))


def _scaling(rows: dict[int, dict], peak_key: str, beta_key: str | None = None,
             only=None) -> dict[str, Any]:
    """The growth of the ``peak_key`` heights and the limit of the ``beta_key`` locations
    (default the same peaks) over the sizes."""
    ns, peaks, pw, _, _ = _series(rows, peak_key, only)
    bn, _, _, betas, bw = _series(rows, beta_key or peak_key, only)
    g_verdict, g_why, g_fit = verdicts.unbounded_growth(ns, peaks, pw) if ns.size else \
        ("undetermined", "no sizes", None)
    b_verdict, b_why, b_fit = verdicts.beta_limit(bn, betas, bw) if bn.size else \
        ("undetermined", "no sizes", None)
    return {"sizes": ns.astype(int).tolist(), "peaks": peaks.tolist(),
            "peak_widths": pw.tolist(), "beta_widths": bw.tolist(),
            "beta_sizes": bn.astype(int).tolist(), "beta_peaks": betas.tolist(),
            "growth": {"verdict": g_verdict, "reason": g_why, "fit": g_fit},
            "beta_inf": {"verdict": b_verdict, "reason": b_why, "fit": b_fit}}


# ----- figures -------------------------------------------------------------------------------
def _colours(n: int):
    from matplotlib import colormaps
    cmap = colormaps["turbo"]
    return [cmap(0.08 + 0.84 * i / max(1, n - 1)) for i in range(n)]


STYLES = ("-", "--", "-.", ":")


def _fig_sensor_curves(bodies: dict[str, dict], out: Path) -> list[Path]:
    from matplotlib.figure import Figure
    k = len(bodies)
    fig = Figure(figsize=(4.2 * k, 6.4))
    axes = fig.subplots(2, k, squeeze=False)
    for i, (body, rows) in enumerate(bodies.items()):
        cols = _colours(len(rows))
        for r, (curve, peak, fine, what) in enumerate((
                ("C_sensors", "sensors", "fine", "noise-scaled s, both grids: beta*"),
                ("C_sensors_s1", "sensors_s1", "fine_s1", "s = 1, log grid: C*"))):
            ax = axes[r, i]
            for j, (nh, row) in enumerate(rows.items()):
                ax.plot(row[fine], row[curve].mean(0), color=cols[j], ls=STYLES[j % 4], lw=1.2,
                        label=f"{nh}")
                s = row[peak]
                ax.plot([s["beta_peak"]], [s["peak"]], "o", color=cols[j], ms=3)
            ax.set_xscale("log")
            ax.axvline(1.0, color="0.6", lw=0.8)
            ax.set_xlabel(r"$\beta$")
            ax.set_ylabel("C/N (sensor units)")
            ax.set_title(f"{'ABCDEFGH'[r * k + i]}  {TITLES.get(body, body)} ({what})",
                         loc="left", fontsize=9)
    axes[0, -1].legend(title=r"$N_h$", fontsize=7, ncol=2, loc="upper right")
    fig.suptitle("Sensor-unit heat capacity per unit, agent mean; dots: the peaks read from "
                 "the splines (top: locations, bottom: heights compared across sizes)",
                 fontsize=9)
    return save_figure(fig, out, "sensor-heat-capacity")


def _no_sizes(ax, title: str) -> bool:
    ax.set_title(title, loc="left", fontsize=9)
    ax.text(0.5, 0.5, "no size with an interior peak", ha="center", transform=ax.transAxes)
    return True


def _draw_growth(ax, sc: dict, title: str, ylabel: str) -> None:
    ns, peaks = np.asarray(sc["sizes"]), np.asarray(sc["peaks"])
    if ns.size == 0 and _no_sizes(ax, title):
        return
    ax.errorbar(ns, peaks, yerr=np.nan_to_num(np.asarray(sc["peak_widths"])) / 2, fmt="ko",
                ms=4, lw=0.8, capsize=2)
    fit = sc["growth"]["fit"]
    if fit:
        x = np.geomspace(ns.min(), ns.max(), 200)
        for name, ls in (("log", "-"), ("power", "--"), ("saturation", ":")):
            mdl = fit["models"][name]
            if mdl["ok"]:
                ax.plot(x, MODELS[name][0](x, *mdl["params"].values()), ls=ls, lw=1,
                        label=f"{name} (dAICc {fit['delta'][name]:.1f})")
        ax.legend(fontsize=6, loc="lower right")
    ax.set_xscale("log", base=2)
    ax.set_xticks(ns)
    ax.set_xticklabels([str(int(n)) for n in ns], fontsize=6)
    ax.set_xlabel(r"$N_h$")
    ax.set_ylabel(ylabel)
    ax.set_title(title, loc="left", fontsize=9)
    ax.text(0.02, 0.97, f"grows without bound: {sc['growth']['verdict']}",
            transform=ax.transAxes, fontsize=6.5, va="top")


def _draw_beta(ax, sc: dict, title: str) -> None:
    ns, b = np.asarray(sc["beta_sizes"]), np.asarray(sc["beta_peaks"])
    if ns.size == 0 and _no_sizes(ax, title):
        return
    ax.plot(ns, b, "ko", ms=4)
    ax.axhline(1.0, color="0.6", lw=0.8)
    # the axis shows the data (and 1), not an interval that may span +-20
    ax.set_ylim(min(b.min(), 1.0) - 0.15, max(b.max(), 1.0) + 0.25)
    ax.set_autoscaley_on(False)
    fit = sc["beta_inf"]["fit"]
    if fit:
        x = np.geomspace(ns.min(), ns.max(), 200)
        ax.plot(x, fit["beta_inf"] + fit["a"] * x ** (-1 / fit["nu"]), "-", lw=1)
        lo, hi = fit["beta_inf_ci"]
        ax.axhspan(lo, hi, color="C0", alpha=0.12)
        ax.text(0.02, 0.97, rf"$\beta_\infty$ = {fit['beta_inf']:.2f} [{lo:.2f}, {hi:.2f}], "
                rf"$\nu$ = {fit['nu']:.2f}; $\beta^*\to 1$: {sc['beta_inf']['verdict']}",
                transform=ax.transAxes, fontsize=6.5, va="top")
    ax.set_xscale("log", base=2)
    ax.set_xticks(ns)
    ax.set_xticklabels([str(int(n)) for n in ns], fontsize=6)
    ax.set_xlabel(r"$N_h$")
    ax.set_ylabel(r"$\beta^*$")
    ax.set_title(title, loc="left", fontsize=9)


def _fig_scaling(scalings: dict[str, dict], out: Path) -> list[Path]:
    from matplotlib.figure import Figure
    k = len(scalings)
    fig = Figure(figsize=(3.6 * k, 6.2))
    axes = fig.subplots(2, k, squeeze=False)
    for i, (label, sc) in enumerate(scalings.items()):
        _draw_growth(axes[0, i], sc, f"{'ABCDEFGH'[i]}  {label}", "C*/N")
        _draw_beta(axes[1, i], sc, f"{'ABCDEFGHIJKLMNOP'[k + i]}  {label}")
    fig.suptitle("Finite-size scaling, N_h = 1 .. 1024: peak height (top) and location "
                 "(bottom) with the fitted models", fontsize=9)
    return save_figure(fig, out, "finite-size")


def _fig_training(bodies: dict[str, dict], lr: dict | None, out: Path) -> list[Path]:
    from matplotlib.figure import Figure
    k = len(bodies) + (1 if lr else 0)
    fig = Figure(figsize=(3.6 * k, 3.4))
    axes = fig.subplots(1, k, squeeze=False)[0]
    for i, (body, rows) in enumerate(bodies.items()):
        ax = axes[i]
        cols = _colours(len(rows))
        for j, (nh, row) in enumerate(rows.items()):
            if "fit_error" in row:
                ax.plot(np.arange(1, row["fit_error"].size + 1), row["fit_error"],
                        color=cols[j], ls=STYLES[j % 4], lw=0.9, label=f"{nh}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("trial")
        ax.set_ylabel("fit error (agent mean)")
        ax.set_title(f"{'ABCDE'[i]}  {TITLES.get(body, body)}", loc="left", fontsize=9)
    axes[0].legend(title=r"$N_h$", fontsize=6, ncol=2)
    if lr:
        ax = axes[-1]
        for nh, e in lr.items():
            ax.plot(np.arange(1, e.size + 1), e, lw=1, label=rf"$N_h$={nh}, $\mu$=0.01")
        ax.set_yscale("log")
        ax.set_xlabel("trial")
        ax.set_title(f"{'ABCDE'[k - 1]}  the paper's fixed mu (Mountain Car)", loc="left",
                     fontsize=9)
        ax.legend(fontsize=6)
    fig.suptitle("Convergence of training: fit error against trials, per size", fontsize=9)
    return save_figure(fig, out, "training")


def _fig_hidden(bodies: dict[str, dict], out: Path) -> list[Path]:
    from matplotlib.figure import Figure
    fig = Figure(figsize=(3.8 * len(bodies), 3.4))
    axes = fig.subplots(1, len(bodies), squeeze=False)[0]
    marks = {"plugin": ("s", "plug-in"), "miller_madow": ("^", "Miller-Madow"),
             "nsb": ("o", "NSB")}
    for i, (ax, (body, rows)) in enumerate(zip(axes, bodies.items(), strict=True)):
        for j, (est, (mk, label)) in enumerate(marks.items()):
            ns = [nh for nh, r in rows.items() if f"hidden_{est}" in r]
            for trusted in (True, False):
                pts = [(nh, rows[nh][f"hidden_{est}"]["peak"]) for nh in ns
                       if rows[nh][f"hidden_{est}"]["trusted"] == trusted]
                if pts:
                    x, y = zip(*pts, strict=True)
                    ax.plot(np.array(x) * (1 + 0.06 * (j - 1)), y, mk, color=f"C{j}",
                            mfc=f"C{j}" if trusted else "none", ms=5,
                            label=f"{label}{'' if trusted else ' (not trusted)'}")
        ax.set_xscale("log", base=2)
        ax.set_xlabel(r"$N_h$")
        ax.set_ylabel("C*/N (hidden units)")
        ax.set_title(f"{'ABCD'[i]}  {TITLES.get(body, body)}", loc="left", fontsize=9)
    axes[0].legend(fontsize=6)
    fig.suptitle("Hidden-unit heat-capacity peaks by entropy estimator (open: outside the "
                 "estimator's trusted regime)", fontsize=9)
    return save_figure(fig, out, "hidden-entropy")


def _fig_spin_bath(rows: dict[int, dict], out: Path) -> list[Path]:
    from matplotlib.figure import Figure
    fig = Figure(figsize=(4.4, 3.6))
    ax = fig.subplots()
    cols = _colours(len(rows))
    for j, (nh, row) in enumerate(rows.items()):
        ax.plot(row["fine"], row["curves"].mean(0), color=cols[j], ls=STYLES[j % 4], lw=1.2,
                label=f"{nh}")
    ax.set_xscale("log")
    ax.axvline(1.0, color="0.6", lw=0.8)
    ax.set_xlabel(r"$\beta$")
    ax.set_ylabel(r"C/N = $\beta^2$ Var($E_{total}$) / (N + M)")
    ax.legend(title=r"$N_h$", fontsize=6, ncol=2)
    ax.set_title("A  Spin bath: heat capacity of agent + environment", loc="left", fontsize=9)
    return save_figure(fig, out, "spin-bath")


# ----- the report ------------------------------------------------------------------------------
def _ci(s: dict, key: str) -> str:
    return f"{fmt(s[key])}{fmt_ci(s.get(key + '_ci'))}"


def _cell(s: dict | None) -> str:
    if s is None:
        return "-"
    mark = "" if s["interior"] else " (edge)"
    return f"{_ci(s, 'peak')} at {_ci(s, 'beta_peak')}{mark}"


def build(arrays_dir: str | Path, out_dir: str | Path) -> Path:
    """Write ``report.md``, ``results.json`` and the figures into ``out_dir`` from the
    arrays in ``arrays_dir`` (see the module docstring); returns the report's path."""
    arrays_dir, out_dir = Path(arrays_dir), Path(out_dir)
    meta = json.loads((arrays_dir / "run.json").read_text())
    run = meta["run"]
    samples = int(run["sweeps"])
    bodies = {}
    for body in run["bodies"]:
        path = arrays_dir / f"{body}.npz"
        rows = _sensor_rows(load_npz(path), samples) if path.is_file() else {}
        if rows:
            bodies[body] = rows
    spin = _spin_rows(load_npz(arrays_dir / "spin-bath.npz")) \
        if (arrays_dir / "spin-bath.npz").is_file() else {}
    check = {}
    if (arrays_dir / "sweep-check.npz").is_file():
        d = load_npz(arrays_dir / "sweep-check.npz")
        for nh in (int(n) for n in d["sizes"]):
            h = d[f"nh{nh}_entropy_sensors"] / 4.0
            b = d[f"nh{nh}_betas"]
            check[nh] = (int(d["sweeps"]), {
                "s1": curve_peak_summary(*heat_capacity_curves(b, h, PAPER_SMOOTHING)),
                "auto": curve_peak_summary(*heat_capacity_curves(b, h))})
    lr = {}
    if (arrays_dir / "lr-check.npz").is_file():
        d = load_npz(arrays_dir / "lr-check.npz")
        lr = {int(k[2:].split("_")[0]): v.astype(np.float64).mean(1) for k, v in d.items()
              if k.endswith("_fit_error")}
    scalings = {f"{TITLES.get(b, b)}, sensors": _scaling(rows, "sensors_s1", "sensors")
                for b, rows in bodies.items()}
    if spin:
        scalings["Spin bath, whole system"] = _scaling(spin, "system")
    for b, rows in bodies.items():
        scalings[f"{TITLES.get(b, b)}, sensors, noise-scaled s"] = _scaling(rows, "sensors")
    for b, rows in bodies.items():
        scalings[f"{TITLES.get(b, b)}, hidden (Miller-Madow, trusted)"] = _scaling(
            rows, "hidden_miller_madow", only=lambda r: r["hidden_miller_madow"]["trusted"])
    figs = _fig_sensor_curves(bodies, out_dir / "figures") if bodies else []
    main = {k: v for k, v in scalings.items() if "hidden" not in k and "noise" not in k}
    figs += _fig_scaling(main, out_dir / "figures")
    figs += _fig_training(bodies, lr, out_dir / "figures")
    figs += _fig_hidden(bodies, out_dir / "figures")
    if spin:
        figs += _fig_spin_bath(spin, out_dir / "figures")

    lines = ["# Beyond the paper: embodied agents from N_h = 1 to 1024", "",
             f"torch-ising {meta['version']}, commit {meta['commit'] or 'unknown'}, run seed "
             f"{run['seed']}; rebuilt from `arrays/` by `torch-ising beyond report --from-arrays "
             f"arrays --out .` (no sampling). Machine: {meta['machine']['platform']}.", ""]
    lines += ["## Answer", ""]
    for label, sc in main.items():
        lines.append(f"- **{label}**: C* grows without bound: **{sc['growth']['verdict']}** "
                     f"({sc['growth']['reason']}); beta* -> 1: **{sc['beta_inf']['verdict']}** "
                     f"({sc['beta_inf']['reason']}).")
    lines += ["", "## Protocol and its departures from the paper", "",
              f"- Bodies {', '.join(run['bodies'])} and the spin bath; {run['agents']} agents "
              f"per size; N_h = {', '.join(map(str, run['paper_sizes']))} trained as in the "
              f"paper ({run['trials_paper']} trials of {run['sweeps_per_trial']} sweeps, "
              f"mu = 0.01), N_h = {', '.join(map(str, run['new_sizes']))} with "
              f"{run['trials_new']} trials and mu = 0.01 x 134 / N (N = N_h + 6).",
              "- Why the learning rate is scaled: with the paper's fixed mu = 0.01 the fit "
              "error at N_h = 256 and 512 oscillates between the ordered and the disordered "
              "phase and does not fall (figure `training`, last panel; table below).",
              f"- Sensor sweeps: {run['sweeps']} recorded sweeps per agent and beta (paper "
              f"10^6), reset every {run['reset_every']}; a log grid of {run['log_betas']} betas "
              f"over [0.1, 10] plus {run['refined_betas']} betas within a factor "
              f"{run['refine_factor']} of the log grid's agent-mean peak.",
              "- Peaks: read on a 2001-point log grid from each agent's smoothing spline "
              "(noise-scaled s), 95% bootstrap intervals over agents.",
              f"- Hidden units histogrammed up to N_h = {run['hidden_max']}: plug-in, "
              "Miller-Madow and NSB entropies.", "",
              "Two choices made during the run, before the results at N_h >= 128 were read: "
              "the heights compared across sizes are the s = 1 ones, because the sweep check "
              "at N_h = 16 showed the noise-scaled heights moving with the number of sweeps "
              "(the fits of the noise-scaled heights are listed too); and the trust threshold "
              "of plug-in and Miller-Madow was set at T / K_obs >= 10 (from 1000, which no "
              "histogram of more than 3 hidden units meets at 10^4 sweeps).", "",
              "Verdict criteria (fixed in `torch_ising/reproduction/beyond_verdicts.py` before "
              "the run): growth = log or power law preferred by AICc with its coefficient's "
              "interval above 0 and saturation worse by >= 2; beta* -> 1 = the 95% interval "
              "of beta_inf from beta*(N) = beta_inf + a N^(-1/nu) contains 1; converged = the "
              "fit error fell by less than max(0.005, 10%) over the last 10 trials.", ""]
    if lr:
        lines += ["### The paper's fixed learning rate at large N_h (Mountain Car, 2 agents)",
                  "", "| N_h | fit error, trials 1-10 | trials 31-40 |", "|---|---|---|"]
        for nh, e in sorted(lr.items()):
            lines.append(f"| {nh} | {fmt(e[:10].mean())} | {fmt(e[-10:].mean())} |")
        lines.append("")
    lines += ["## Sensor units: peak height C*/N (s = 1) and location beta* (noise-scaled s)",
              "", "Heights from the paper's smoothing s = 1 on the log grid (stable under 10x "
              "the sweeps, see the sweep check below); locations from the noise-scaled "
              "spline on the log and refined grids; 95% bootstrap intervals over agents; "
              "(edge): the maximum is at the end of the grid.", "",
              "| N_h | " + " | ".join(f"{TITLES.get(b, b)} C*/N | beta*" for b in bodies) + " |",
              "|---|" + "---|---|" * len(bodies)]
    all_sizes = sorted({nh for rows in bodies.values() for nh in rows})
    for nh in all_sizes:
        cells = []
        for rows in bodies.values():
            r = rows.get(nh)
            if r is None:
                cells += ["-", "-"]
                continue
            h, b = r["sensors_s1"], r["sensors"]
            cells += [_ci(h, "peak") + ("" if h["interior"] else " (edge)"),
                      _ci(b, "beta_peak") + ("" if b["interior"] else " (edge)")]
        lines.append(f"| {nh} | " + " | ".join(cells) + " |")
    if check:
        lines += ["", "### Sweep check: the same agents with 10x the sweeps (Mountain Car)", "",
                  "| N_h | sweeps per beta | C*/N, s = 1 | C*/N, noise-scaled s | beta* "
                  "(noise-scaled s) |", "|---|---|---|---|---|"]
        mc = bodies.get("mountain-car", {})
        for nh, (sw, r) in sorted(check.items()):
            if nh in mc:
                base = mc[nh]
                lines.append(f"| {nh} | {samples} | {_ci(base['sensors_s1'], 'peak')} | "
                             f"{_ci(base['sensors_log'], 'peak')} | "
                             f"{_ci(base['sensors_log'], 'beta_peak')} |")
            lines.append(f"| {nh} | {sw} | {_ci(r['s1'], 'peak')} | {_ci(r['auto'], 'peak')} "
                         f"| {_ci(r['auto'], 'beta_peak')} |")
        lines += ["", "The heights read with the noise-scaled smoothing grow with the sampling "
                  "effort (less noise, less smoothing, a sharper peak), so they are not "
                  "compared across sizes; those with the paper's fixed s = 1 barely move, and "
                  "are. Both read the 41-point log grid here."]
    lines += ["", "## Training convergence (agent-mean fit error, last 10 trials)", "",
              "| N_h | " + " | ".join(TITLES.get(b, b) for b in bodies) +
              (" | Spin bath |" if spin else " |"),
              "|---|" + "---|" * (len(bodies) + (1 if spin else 0))]
    for nh in sorted(set(all_sizes) | set(spin)):
        cells = []
        for rows in list(bodies.values()) + ([spin] if spin else []):
            r = rows.get(nh, {})
            if "fit_error" in r:
                cells.append(f"{fmt(r['fit_error'][-10:].mean())} "
                             f"({'converged' if r['converged'][0] == 'yes' else 'NOT converged'})")
            else:
                cells.append("-")
        lines.append(f"| {nh} | " + " | ".join(cells) + " |")
    lines += ["", "## Hidden units: C*/N by estimator (t = trusted by criterion 4)", "",
              "s = 1 on the log grid. Where no estimator is trusted the curves are those of an "
              "undersampled histogram: with every one of the T samples distinct the plug-in "
              "entropy is log T, so its per-unit curve and its peak are set by T / N_h, not by "
              "the agents (they come out nearly equal for the three bodies); NSB, with no "
              "coincidences, returns its prior. Those peaks are listed, never fitted.", "",
              "| body | N_h | plug-in | Miller-Madow | NSB | NSB vs MM within 10% |",
              "|---|---|---|---|---|---|"]
    for body, rows in bodies.items():
        for nh, r in rows.items():
            if "hidden_nsb" not in r:
                continue
            cells = []
            for est in ("plugin", "miller_madow", "nsb"):
                s = r[f"hidden_{est}"]
                cells.append(f"{fmt(s['peak'])} at {fmt(s['beta_peak'])}"
                             f"{' (t)' if s['trusted'] else ''}")
            both = r["hidden_nsb"]["trusted"] and r["hidden_miller_madow"]["trusted"]
            agree = (("yes" if verdicts.estimators_agree(r["hidden_nsb"]["peak"],
                                                          r["hidden_miller_madow"]["peak"])
                      else "no") if both else "-")
            lines.append(f"| {TITLES.get(body, body)} | {nh} | " + " | ".join(cells) +
                         f" | {agree} |")
    if spin:
        lines += ["", "## Spin bath: C/N of agent + environment", "",
                  "| N_h | C*/N at beta* | sampled vs exact: max deviation of the mean curve "
                  "over the exact peak, beta <= 2.5 / all betas |",
                  "|---|---|---|"]
        for nh, r in spin.items():
            lo, al = r.get("exact_dev_low"), r.get("exact_dev_all")
            check = "-" if lo is None else f"{100 * lo:.1f}% / {100 * al:.0f}%"
            lines.append(f"| {nh} | {_cell(r['system'])} ({r['source']}) | {check} |")
    lines += ["", "## Finite-size fits", "",
              "| series | sizes | C* growth (best model, dAICc) | verdict | beta_inf | verdict |",
              "|---|---|---|---|---|---|"]
    for label, sc in scalings.items():
        g = sc["growth"]["fit"]
        best = (f"{g['best']} ({', '.join(f'{m} +{v:.1f}' for m, v in g['delta'].items() if v)})"
                if g else "-")
        b = sc["beta_inf"]["fit"]
        binf = f"{fmt(b['beta_inf'])}{fmt_ci(b['beta_inf_ci'])}" if b else "-"
        lines.append(f"| {label} | {len(sc['sizes'])} | {best} | {sc['growth']['verdict']} | "
                     f"{binf} | {sc['beta_inf']['verdict']} |")
    times = meta.get("stage_times", [])
    if times:
        lines += ["", "## Wall time per stage (2 cores, s)", "",
                  "| stage | body | N_h | s |", "|---|---|---|---|"]
        for t in times:
            lines.append(f"| {t['stage']} | {t['body']} | {t['n_hidden']} | {t['seconds']} |")
    lines += ["", "## Figures", ""]
    for f in figs:
        if f.suffix == ".png":
            lines.append(f"![{f.stem}](figures/{f.name})")
    report = out_dir / "report.md"
    out_dir.mkdir(parents=True, exist_ok=True)
    _write_text(report, "\n".join(lines) + "\n")

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.ndarray):
            return None
        if isinstance(x, (np.floating, float)):
            return None if not math.isfinite(float(x)) else float(x)
        if isinstance(x, np.integer):
            return int(x)
        return x
    results = {"schema_version": SCHEMA_VERSION, "version": meta["version"],
               "commit": meta["commit"], "run": run, "machine": meta["machine"],
               "scaling": clean(scalings),
               "peaks": {b: {str(nh): clean({k: v for k, v in r.items()
                                             if isinstance(v, (dict, tuple))})
                             for nh, r in rows.items()} for b, rows in bodies.items()},
               "spin_bath": {str(nh): clean({k: v for k, v in r.items()
                                             if isinstance(v, (dict, float))})
                             for nh, r in spin.items()},
               "figures": sorted(str(f.relative_to(out_dir)) for f in figs)}
    _write_text(out_dir / "results.json", json.dumps(results, indent=1, sort_keys=True) + "\n")
    return report
