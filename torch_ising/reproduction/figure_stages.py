"""The figure stages of ``torch-ising reproduce``: Figs. 1, 2A, 2B, S2 (each a stage of its
own, with the numbers they show) and Figs. 4-8 (the ``figures`` stage), drawn from what the
experiment stages wrote under ``out``; PNG and PDF in ``out/figures``.

Each stage first gathers what its figures show into one archive,
``out/arrays/<stage>.npz`` ([`torch_ising.reproduction.arrays`][]), then draws the figures
from that archive alone ([`DRAW`][]: stage name -> drawing function), so that
[`torch_ising.reproduction.rebuild.rebuild_report`][] redraws the same figures from a run's
arrays without its other files. Fig. S2 samples while gathering (Glauber chains at beta = 1
of the authors' isolated networks, embodied sweeps of the agents); everything else reads
files.
"""

from __future__ import annotations

import json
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
from torch_ising.analysis.zipf import rank_frequency, zipf_deviation
from torch_ising.envs.registry import get_env
from torch_ising.reproduction.arrays import load_arrays, save_arrays, stage_arrays_path

#: the one-line caption inside each figure, by stem
CAPTIONS = {
    "fig1_correlations": "Distribution P(c) of the correlations of the critical 20x20 lattice "
                         "(ours filled; the authors' runs as outlines)",
    "fig2a_heat_capacity": "Isolated networks: heat capacity per unit C/N against beta "
                           "(ours solid, the authors' networks dashed)",
    "fig2b_couplings": "Clustered coupling matrices (dendrograms above, one colour scale)",
    "figS2_correlations": "Learned raw correlations c_ij at beta = 1 against P(c) (grey)",
    "fig4_hidden_entropy": "Hidden units: entropy per unit H/N and heat capacity C/N against "
                           "beta (mean, 95% band, range)",
    "fig5_sensor_entropy": "Sensors: entropy per unit H/N and heat capacity C/N against beta "
                           "(mean, 95% band, range)",
    "fig6_zipf": "Rank-ordered probabilities of the full network states at beta = 1, with "
                 "fitted slopes",
    "fig7_behaviour": "One agent's trajectories at beta = 0.75, 1, 1.2 (goal dashed green) and "
                      "the goal rates of 20 runs per agent",
    "fig8_height_susceptibility": "Mean height <y> and its susceptibility chi_y against beta",
}

#: points per agent of the rank-frequency curves a run keeps (log-spaced ranks)
ZIPF_POINTS = 200

__all__ = ["stage_fig_lattice", "stage_fig_isolated", "stage_fig_correlations",
           "stage_figures", "reference_values", "draw_fig_lattice", "draw_fig_isolated",
           "draw_fig_correlations", "draw_figures", "DRAW", "CAPTIONS", "compact_rank_frequency",
           "ZIPF_POINTS"]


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
    arrays = {"ours": ours, **{f"authors/{k}": v for k, v in runs.items()}}
    meta = {"label": f"torch-ising ({sweeps:,} sweeps)", "nearest_neighbour": exact,
            "title": f"P(c): {size}x{size} periodic lattice at $\\beta_c$",
            "runs": list(runs)}
    save_arrays(stage_arrays_path(out, "fig-lattice"), arrays, meta)
    summary = {"figures": draw_fig_lattice(*load_arrays(stage_arrays_path(out, "fig-lattice")),
                                           out),
               "nearest_neighbour_exact": exact,
               "ours": _distribution_summary(ours)}
    for k, v in runs.items():
        summary[k] = {**_distribution_summary(v),
                      "ks_vs_ours": float(ks_2samp(ours, v).statistic)}
    if len(runs) == 2:
        summary["ks_run_a_vs_run_b"] = float(ks_2samp(runs["run-a"], runs["run-b"]).statistic)
    return summary


def _save(fig: Any, out: Path, stem: str) -> list[str]:
    return [str(x.relative_to(out)) for x in F.save_figure(fig, out / "figures", stem)]


def draw_fig_lattice(arrays: dict[str, np.ndarray], meta: dict[str, Any], out: Path
                     ) -> dict[str, list[str]]:
    """Fig. 1 from the arrays of stage ``fig-lattice``, into ``out/figures``."""
    fig = F.fig_lattice_correlations(
        arrays["ours"], {f"authors, {k}": arrays[f"authors/{k}"] for k in meta["runs"]},
        label=meta["label"], nearest_neighbour=meta["nearest_neighbour"], title=meta["title"],
        caption=CAPTIONS["fig1_correlations"])
    return {"fig1_correlations": _save(fig, out, "fig1_correlations")}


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
    arrays: dict[str, np.ndarray] = {}
    peaks = {}
    for who in ("ours", "authors"):
        f = iso / f"heat-capacity-{who}.npz"
        if f.is_file():
            hc = load_heat_capacity(f)
            arrays.update({f"hc/{who}/betas": hc.betas, f"hc/{who}/heat_capacity":
                           hc.heat_capacity, f"hc/{who}/sizes": hc.sizes})
            peaks[who] = peak_table(hc.betas, hc.heat_capacity, hc.sizes)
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
    for i, J in enumerate(matrices.values()):
        arrays[f"J/{i}"] = J
    path = save_arrays(stage_arrays_path(out, "fig-isolated"), arrays,
                       {"matrices": list(matrices)})
    return {"figures": draw_fig_isolated(*load_arrays(path), out), "heat_capacity_peaks": peaks,
            "couplings": couplings}


def draw_fig_isolated(arrays: dict[str, np.ndarray], meta: dict[str, Any], out: Path
                      ) -> dict[str, list[str]]:
    """Figs. 2A and 2B from the arrays of stage ``fig-isolated``, into ``out/figures``."""
    figs: dict[str, list[str]] = {}
    names = {"ours": "ours", "authors": "authors' networks"}
    curves = {names[w]: (arrays[f"hc/{w}/betas"], arrays[f"hc/{w}/heat_capacity"],
                         arrays[f"hc/{w}/sizes"]) for w in ("ours", "authors")
              if f"hc/{w}/betas" in arrays}
    if curves:
        figs["fig2a_heat_capacity"] = _save(F.fig_isolated_heat_capacity(
            curves, caption=CAPTIONS["fig2a_heat_capacity"]), out, "fig2a_heat_capacity")
    matrices = {name: arrays[f"J/{i}"] for i, name in enumerate(meta["matrices"])}
    if matrices:
        figs["fig2b_couplings"] = _save(F.fig_coupling_matrices(
            matrices, caption=CAPTIONS["fig2b_couplings"]), out, "fig2b_couplings")
    return figs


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
    arrays = {"reference": reference}
    layout = []
    for i, (title, sets) in enumerate(panels.items()):
        layout.append([title, list(sets)])
        for j, v in enumerate(sets.values()):
            arrays[f"panel/{i}/{j}"] = v
    path = save_arrays(stage_arrays_path(out, "fig-correlations"), arrays, {"panels": layout})
    return {"figures": draw_fig_correlations(*load_arrays(path), out), "correlations": numbers,
            "reference": _distribution_summary(reference)}


def draw_fig_correlations(arrays: dict[str, np.ndarray], meta: dict[str, Any], out: Path
                          ) -> dict[str, list[str]]:
    """Fig. S2 from the arrays of stage ``fig-correlations``, into ``out/figures``."""
    panels = {title: {label: arrays[f"panel/{i}/{j}"] for j, label in enumerate(labels)}
              for i, (title, labels) in enumerate(meta["panels"])}
    if not panels:
        return {}
    return {"figS2_correlations": _save(F.fig_learned_correlations(
        panels, arrays["reference"], caption=CAPTIONS["figS2_correlations"]), out,
        "figS2_correlations")}


def compact_rank_frequency(counts: np.ndarray, points: int = ZIPF_POINTS
                           ) -> tuple[np.ndarray, np.ndarray]:
    """(ranks, P) of one histogram at about ``points`` log-spaced ranks (the first and the
    last included): what Fig. 6 draws, a few hundred numbers instead of every state's
    count."""
    r, p = rank_frequency(counts)
    if r.size == 0:
        return r, p
    keep = np.unique(np.geomspace(1, r.size, points).round().astype(np.int64)) - 1
    return r[keep], p[keep]


def _stage_summary(out: Path, name: str) -> dict:
    """The cached summary of stage ``name`` ({} when it has none)."""
    f = out / "stages" / f"{name}.json"
    if not f.is_file():
        return {}
    return json.loads(f.read_text()).get("summary") or {}


def stage_figures(p: Preset, out: Path, whos: tuple[str, ...] | list[str]) -> dict:
    """Stage ``figures``: Figs. 4-8 from the cached stage outputs (PNG and PDF), ours and the
    authors' agents in the same figures; their arrays in ``out/arrays/figures.npz``."""

    arrays: dict[str, np.ndarray] = {}
    meta: dict[str, Any] = {"whos": list(whos), "envs": list(p.envs),
                            "hidden_max": p.hidden_max, "curves": {}, "zipf": {},
                            "behaviour": {}}
    for who in whos:
        for env in p.envs:
            folder = out / "beta-sweeps" / who / env
            for f in sorted(folder.glob("nh*.npz")):
                res = load_sweep(f)
                nh = res.n_hidden
                key = f"curves/{who}/{env}/{nh}"
                groups = []
                for group in ("hidden", "sensors"):
                    c = curves(res, group, p.smoothing)
                    arrays[f"{key}/betas"] = c["betas"]
                    arrays[f"{key}/height"] = c["height"]
                    arrays[f"{key}/susceptibility"] = c["susceptibility"]
                    if "heat_capacity" in c:
                        arrays[f"{key}/{group}/entropy"] = c["entropy"]
                        arrays[f"{key}/{group}/heat_capacity"] = c["heat_capacity"]
                        groups.append(group)
                meta["curves"].setdefault(who, {}).setdefault(env, {})[str(nh)] = groups
            io = get_env(env).n_io_units
            for f in sorted((out / "zipf" / who).glob(f"{env}-nh*.npz")):
                nh = int(f.stem.split("-nh")[-1])
                rows = [row[row > 0] for row in load_npz(f)["counts"]]
                fits = []
                for a, row in enumerate(rows):
                    r, pr = compact_rank_frequency(row)
                    arrays[f"zipf/{who}/{env}/{nh}/{a}/rank"] = r
                    arrays[f"zipf/{who}/{env}/{nh}/{a}/p"] = pr
                    try:
                        z = zipf_deviation(row)
                        fits.append((z.slope, z.intercept, z.n_ranks))
                    except ValueError:
                        pass
                fit = ({"slope": float(np.mean([x[0] for x in fits])),
                        "intercept": float(np.mean([x[1] for x in fits])),
                        "n_ranks": int(round(float(np.mean([x[2] for x in fits]))))}
                       if fits else None)
                meta["zipf"].setdefault(who, {}).setdefault(env, {})[str(nh)] = {
                    "agents": len(rows), "fit": fit, "n_units": nh + io}
            f = out / "behaviour" / who / f"{env}.npz"
            if f.is_file():
                d = load_npz(f)
                betas = []
                for k, v in d.items():
                    if k.startswith("beta_"):
                        arrays[f"behaviour/{who}/{env}/{k[5:]}"] = v
                        betas.append(k[5:])
                rate = _stage_summary(out, f"behaviour-{who}-{env}").get("goal_rate", {})
                meta["behaviour"].setdefault(who, {})[env] = {
                    "betas": betas, "goal_rate": {b: {"mean": rate[b]["mean"],
                                                      "ci": rate[b].get("ci")}
                                                  for b in betas if b in rate}}
    path = save_arrays(stage_arrays_path(out, "figures"), arrays, meta)
    return draw_figures(*load_arrays(path), out)


def draw_figures(arrays: dict[str, np.ndarray], meta: dict[str, Any], out: Path
                 ) -> dict[str, list[str]]:
    """Figs. 4-8 from the arrays of stage ``figures``, into ``out/figures``."""

    made: dict[str, list[str]] = {}
    by_group: dict[str, dict[str, dict]] = {"hidden": {}, "sensors": {}}
    for who, envs in meta["curves"].items():
        for env, sizes in envs.items():
            for nh, groups in sizes.items():
                key = f"curves/{who}/{env}/{nh}"
                for group in groups:
                    by_group[group].setdefault(who, {}).setdefault(env, {})[int(nh)] = {
                        "betas": arrays[f"{key}/betas"], "height": arrays[f"{key}/height"],
                        "susceptibility": arrays[f"{key}/susceptibility"],
                        "entropy": arrays[f"{key}/{group}/entropy"],
                        "heat_capacity": arrays[f"{key}/{group}/heat_capacity"]}
    hidden, sensors = by_group["hidden"], by_group["sensors"]
    if hidden.get("ours") or sensors.get("ours"):
        made["fig4_hidden_entropy"] = _save(F.fig_entropy_heat_capacity(
            hidden.get("ours", {}), "hidden", meta["hidden_max"],
            authors=hidden.get("authors"), caption=CAPTIONS["fig4_hidden_entropy"]),
            out, "fig4_hidden_entropy")
        made["fig5_sensor_entropy"] = _save(F.fig_entropy_heat_capacity(
            sensors.get("ours", {}), "sensors", None, authors=sensors.get("authors"),
            caption=CAPTIONS["fig5_sensor_entropy"]), out, "fig5_sensor_entropy")
        made["fig8_height_susceptibility"] = _save(F.fig_height_susceptibility(
            sensors.get("ours", {}), None, authors=sensors.get("authors"),
            caption=CAPTIONS["fig8_height_susceptibility"]), out,
            "fig8_height_susceptibility")
    zipf: dict[str, dict] = {}
    fits: dict[str, dict] = {}
    n_states: dict[str, dict] = {}
    for who, envs in meta["zipf"].items():
        for env, sizes in envs.items():
            for nh, z in sizes.items():
                key = f"zipf/{who}/{env}/{nh}"
                zipf.setdefault(who, {}).setdefault(env, {})[int(nh)] = [
                    (arrays[f"{key}/{a}/rank"], arrays[f"{key}/{a}/p"])
                    for a in range(z["agents"])]
                if z["fit"]:
                    fits.setdefault(who, {}).setdefault(env, {})[int(nh)] = z["fit"]
                n_states.setdefault(env, {})[int(nh)] = z["n_units"]
    if zipf.get("ours"):
        made["fig6_zipf"] = _save(F.fig_zipf(zipf["ours"], authors=zipf.get("authors"),
                                             fits=fits, n_states=n_states,
                                             caption=CAPTIONS["fig6_zipf"]), out, "fig6_zipf")
    beh: dict[str, dict] = {}
    rates: dict[str, dict] = {}
    for who, envs in meta["behaviour"].items():
        for env, b in envs.items():
            beh.setdefault(who, {})[env] = {float(bt): arrays[f"behaviour/{who}/{env}/{bt}"]
                                            for bt in b["betas"]}
            if b["goal_rate"]:
                rates.setdefault(who, {})[env] = b["goal_rate"]
    if beh.get("ours"):
        made["fig7_behaviour"] = _save(F.fig_behaviour(
            beh["ours"], authors=beh.get("authors"), goal_rates=rates or None,
            caption=CAPTIONS["fig7_behaviour"]), out, "fig7_behaviour")
    return made


#: stage name -> the function drawing its figures from its arrays (arrays, meta, out)
DRAW = {"fig-lattice": draw_fig_lattice, "fig-isolated": draw_fig_isolated,
        "fig-correlations": draw_fig_correlations, "figures": draw_figures}
