"""The figure stages of ``torch-ising reproduce``: Figs. 1, 2A, 2B, S2 (each a stage of its
own, with the numbers they show) and Figs. 4-8 (the ``figures`` stage), drawn from what the
experiment stages wrote under ``out``; PNG and PDF in ``out/figures``.

Fig. S2 samples (Glauber chains at beta = 1 of the authors' isolated networks, embodied
sweeps of the agents); everything else reads files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from torch_ising.reproduction.stages import agents_source
from torch_ising.reproduction.presets import Preset
from scipy.stats import ks_2samp
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.analysis import figures as F
from torch_ising.authors.networks import authors_lattice_runs
from torch_ising.lattice.exact import nearest_neighbour_correlation_exact
from torch_ising.analysis.couplings import symmetric_couplings
from torch_ising.analysis.couplings import network_files
from torch_ising.analysis.heat_capacity import load_heat_capacity, peak_table
from torch_ising.authors.networks import load_authors_npz
import torch
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import Moments, Recording
from torch_ising.sampler.core import Chains, run
from torch_ising.analysis.agent_runs import load_agents
from torch_ising.analysis.couplings import learned_correlations
from torch_ising.analysis.beta_sweep import curves, load_sweep
from torch_ising._utils.io import load_npz

__all__ = ["stage_fig_lattice", "stage_fig_isolated", "stage_fig_correlations",
           "stage_figures", "reference_values"]


def _distribution_summary(values: np.ndarray, reference: np.ndarray | None = None) -> dict:
    """count, median, mean, and (given a reference (M,)) the two-sample KS statistic."""

    v = np.asarray(values, dtype=np.float64)
    row = {"count": int(v.size), "median": float(np.median(v)), "mean": float(v.mean())}
    if reference is not None:
        row["ks_vs_reference"] = float(ks_2samp(v, reference).statistic)
    return row


def reference_values(out: Path, p: Preset):
    """The run's P(c): the shipped distribution, or the preset's own lattice run in ``out``."""

    return (ReferenceCorrelations.default() if p.lattice is None
            else ReferenceCorrelations.from_file(out / "lattice" / "correlations.npz"))


def stage_fig_lattice(p: Preset, out: Path, ref_dir: Path | None) -> dict:
    """Fig. 1: P(c), with the authors' two runs as outlines when present."""

    ref = reference_values(out, p)
    ours = np.asarray(ref.values, dtype=np.float64)
    runs = authors_lattice_runs(ref_dir) if ref_dir is not None else {}
    size = int(ref.settings.get("size", 20))
    exact = float(nearest_neighbour_correlation_exact(size, float(ref.settings.get("beta", 1.0))))
    sweeps = int(ref.settings.get("sweeps", 0) or 0)
    fig = F.fig_lattice_correlations(
        ours, {f"authors, {k}": v for k, v in runs.items()},
        label=f"torch-ising ({sweeps:,} sweeps)", nearest_neighbour=exact,
        title=f"P(c): {size}x{size} periodic lattice at $\\beta_c$")
    paths = [str(x.relative_to(out)) for x in F.save_figure(fig, out / "figures",
                                                            "fig1_correlations")]
    summary = {"figures": {"fig1_correlations": paths}, "nearest_neighbour_exact": exact,
               "ours": _distribution_summary(ours)}
    for k, v in runs.items():
        summary[k] = {**_distribution_summary(v),
                      "ks_vs_ours": float(ks_2samp(ours, v).statistic)}
    if len(runs) == 2:
        summary["ks_run_a_vs_run_b"] = float(ks_2samp(runs["run-a"], runs["run-b"]).statistic)
    return summary


def _coupling_summary(J: np.ndarray) -> dict:
    i, j = np.triu_indices(J.shape[0], k=1)
    v = J[i, j]
    return {"n": int(J.shape[0]), "mean_abs": float(np.abs(v).mean()),
            "max_abs": float(np.abs(v).max()), "fraction_positive": float((v > 0).mean()),
            "std": float(v.std())}


def _sign_spread(files: list[Path]) -> dict:
    """Fraction of positive couplings over every network of one size (the figure shows one)."""

    f = [_coupling_summary(symmetric_couplings(x))["fraction_positive"] for x in files]
    return {"networks": len(f), "mean": float(np.mean(f)), "min": float(np.min(f)),
            "max": float(np.max(f))}


def stage_fig_isolated(p: Preset, out: Path, ref_dir: Path | None) -> dict:
    """Fig. 2A (C/N against beta per N, ours and the authors') and Fig. 2B (clustered coupling
    matrices of our largest isolated network and the authors' N = 64 one)."""

    iso = out / "isolated"
    figs: dict[str, list[str]] = {}
    curves, peaks = {}, {}
    for who, name in (("ours", "ours"), ("authors", "authors")):
        f = iso / f"heat-capacity-{who}.npz"
        if f.is_file():
            hc = load_heat_capacity(f)
            curves[name] = (hc.betas, hc.heat_capacity, hc.sizes)
            peaks[who] = peak_table(hc.betas, hc.heat_capacity, hc.sizes)
    if curves:
        figs["fig2a_heat_capacity"] = [str(x.relative_to(out)) for x in F.save_figure(
            F.fig_isolated_heat_capacity(curves), out / "figures", "fig2a_heat_capacity")]
    n_ours = max(p.iso_sizes)
    matrices, couplings = {}, {}
    ours = network_files(iso / "networks", n_ours)
    if ours:
        J = symmetric_couplings(ours[0])
        matrices[f"ours: N = {n_ours}, {ours[0].stem}"] = J
        couplings["ours"] = {**_coupling_summary(J), "file": ours[0].name,
                             "fraction_positive_all": _sign_spread(ours)}
    theirs = network_files(ref_dir / "isolated-networks", 64) if ref_dir else []
    if theirs:
        J = symmetric_couplings(theirs[0])
        matrices[f"authors: N = 64, {theirs[0].stem}"] = J
        couplings["authors"] = {**_coupling_summary(J), "file": theirs[0].name,
                                "fraction_positive_all": _sign_spread(theirs)}
    if matrices:
        figs["fig2b_couplings"] = [str(x.relative_to(out)) for x in F.save_figure(
            F.fig_coupling_matrices(matrices), out / "figures", "fig2b_couplings")]
    return {"figures": figs, "heat_capacity_peaks": peaks, "couplings": couplings}


def _sampled_correlations(files: list[Path], sweeps: int) -> np.ndarray:
    """Raw <s_i s_j> (i < j) at beta = 1 of isolated networks given by (h, J) files, pooled:
    (F N (N - 1) / 2,), from ``sweeps`` Glauber sweeps after ``sweeps // 10`` of warm-up."""

    params = IsingParams.concatenate([load_authors_npz(f, embodied_agent=False).params
                                      for f in files])
    gen = torch.Generator(device=params.device).manual_seed(0)
    recording = Recording.of([Moments()], params.batch_size, params.n_units, params.device)
    run(Chains.start(params, gen), params, 1.0, sweeps, warmup=sweeps // 10,
        recording=recording, backend="auto")
    c = recording.statistics.correlations.cpu().numpy()
    i, j = np.triu_indices(c.shape[-1], k=1)
    return c[:, i, j].reshape(-1)


def _embodied_correlations(agents: Any, sweeps: int, backend: str) -> np.ndarray:
    """Raw <s_i s_j> at beta = 1 of embodied agents over their learnable pairs (i < j),
    pooled over agents, from ``sweeps`` sweeps after ``sweeps // 10`` of warm-up."""

    par, emb = agents.params, agents.embodiment
    gen = torch.Generator(device=par.device).manual_seed(0)
    recording = Recording.of([Moments()], par.batch_size, par.n_units, par.device)
    run(Chains.start(par, gen, emb), par, 1.0, sweeps, warmup=sweeps // 10, embodiment=emb,
        recording=recording, backend=backend)
    stats = recording.statistics
    # only the pairs the rule learns (sensor-sensor, sensor-motor, motor-motor stay at J = 0)
    mask = agents.topology.coupling_mask.triu(1).cpu().numpy()
    return stats.correlations.cpu().numpy()[:, mask].reshape(-1)


def stage_fig_correlations(p: Preset, out: Path, ref_dir: Path | None,
                           whos: tuple[str, ...] | list[str],
                           backend: str) -> dict:
    """Fig. S2: learned correlations against P(c), isolated networks and embodied agents."""

    reference = np.asarray(reference_values(out, p).values, dtype=np.float64)
    panels: dict[str, dict[str, np.ndarray]] = {}
    numbers: dict[str, dict[str, Any]] = {}
    n_ours = max(p.iso_sizes)
    ours = network_files(out / "isolated" / "networks", n_ours)
    iso: dict[str, np.ndarray] = {}
    if ours:
        iso[f"ours, N = {n_ours} ({len(ours)} nets, last step)"] = learned_correlations(ours)
        numbers.setdefault("isolated", {})["ours"] = {
            **_distribution_summary(iso[next(iter(iso))], reference), "n": n_ours,
            "networks": len(ours), "source": "last learning step (raw <s_i s_j>)"}
    theirs = network_files(ref_dir / "isolated-networks", 64) if ref_dir else []
    if theirs:
        c = _sampled_correlations(theirs, p.s2_sweeps)
        iso[f"authors, N = 64 ({len(theirs)} nets)"] = c
        numbers.setdefault("isolated", {})["authors"] = {
            **_distribution_summary(c, reference), "n": 64, "networks": len(theirs),
            "source": f"{p.s2_sweeps} Glauber sweeps at beta = 1"}
    if iso:
        panels["isolated networks"] = iso
    for env in p.envs:
        sets: dict[str, np.ndarray] = {}
        for who in whos:
            nh = max(p.train_sizes) if who == "ours" else 64
            src, authors = agents_source(out, who, env, ref_dir)
            try:
                agents = load_agents(src, env, nh, authors)
            except FileNotFoundError:
                continue
            c = _embodied_correlations(agents, p.s2_sweeps, backend)
            sets[f"{who}, $N_h$ = {nh} ({agents.n_agents} agents)"] = c
            numbers.setdefault(env, {})[who] = {
                **_distribution_summary(c, reference), "n_hidden": nh,
                "agents": agents.n_agents, "source": f"{p.s2_sweeps} sweeps at beta = 1"}
        if sets:
            panels[F.ENV_TITLES.get(env, env)] = sets
    figs = {}
    if panels:
        figs["figS2_correlations"] = [str(x.relative_to(out)) for x in F.save_figure(
            F.fig_learned_correlations(panels, reference), out / "figures",
            "figS2_correlations")]
    return {"figures": figs, "correlations": numbers,
            "reference": _distribution_summary(reference)}


def _load_curves(out: Path, envs: tuple[str, ...], who: str, group: str,
                 smoothing: float) -> dict:

    data: dict[str, dict[int, Any]] = {}
    for env in envs:
        folder = out / "beta-sweeps" / who / env
        for f in sorted(folder.glob("nh*.npz")):
            res = load_sweep(f)
            data.setdefault(env, {})[res.n_hidden] = curves(res, group, smoothing)
    return data


def stage_figures(p: Preset, out: Path, whos: tuple[str, ...] | list[str]) -> dict:
    """Stage ``figures``: Figs. 4-8 from the cached stage outputs (PNG and PDF)."""

    fig_dir = out / "figures"
    made: dict[str, list[str]] = {}

    def save(fig, stem):
        made[stem] = [str(x.relative_to(out)) for x in F.save_figure(fig, fig_dir, stem)]

    for who in whos:
        sfx, title = ("", " (ours)") if who == "ours" else ("_authors", " (authors' agents)")
        hidden = _load_curves(out, p.envs, who, "hidden", p.smoothing)
        sensors = _load_curves(out, p.envs, who, "sensors", p.smoothing)
        if hidden:
            save(F.fig_entropy_heat_capacity(hidden, "hidden", p.hidden_max, title),
                 f"fig4_hidden_entropy{sfx}")
            save(F.fig_entropy_heat_capacity(sensors, "sensors", None, title),
                 f"fig5_sensor_entropy{sfx}")
            save(F.fig_height_susceptibility(sensors, None, title),
                 f"fig8_height_susceptibility{sfx}")
        zipf = {}
        for env in p.envs:
            for f in sorted((out / "zipf" / who).glob(f"{env}-nh*.npz")):
                nh = int(f.stem.split("-nh")[-1])
                zipf.setdefault(env, {})[nh] = [row[row > 0] for row in load_npz(f)["counts"]]
        if zipf:
            save(F.fig_zipf(zipf, title), f"fig6_zipf{sfx}")
        beh = {}
        for env in p.envs:
            f = out / "behaviour" / who / f"{env}.npz"
            if f.is_file():
                d = load_npz(f)
                beh[env] = {float(k[5:]): v for k, v in d.items() if k.startswith("beta_")}
        if beh:
            save(F.fig_behaviour(beh, title), f"fig7_behaviour{sfx}")
    return made
