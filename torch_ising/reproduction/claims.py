"""The text of the reproduction report: the paper's claims beside our numbers, the protocol,
the figure captions and the closing notes (``torch-ising reproduce``, ``DIR/report.md``).

Everything here formats stage summaries (the dicts in ``results.json["stages"]``) and a
[`Preset`][torch_ising.reproduction.presets.Preset]; nothing is computed. The table layout is
[`torch_ising.reproduction.report.write_report`][]'s.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from torch_ising.analysis.intervals import fmt, fmt_ci
from torch_ising.envs.registry import get_env
from torch_ising.reproduction import verdicts as V
from torch_ising.reproduction.report import Claim

if TYPE_CHECKING:  # only for annotations: analysis does not import the pipeline
    from torch_ising.reproduction.presets import Preset

__all__ = ["FIGURES", "FIGURE_STAGE_STEMS", "figure_order", "figure_links", "claims",
           "protocol", "notes", "peak_text", "peak_cell"]


# stem -> (paper figure id of its claims, caption, drawn by the ``figures`` stage)
FIGURES: dict[str, tuple[str, str, bool]] = {
    "fig1_correlations": ("1", "Fig. 1: distribution P(c) of the lattice correlations "
                          "(grey: ours; outlines: the authors' two runs)", False),
    "fig2a_heat_capacity": ("2A", "Fig. 2A: heat capacity C/N of isolated networks against "
                            "beta (solid, circles, with the min-max band: ours; dashed, "
                            "squares: the authors' networks)", False),
    "fig2b_couplings": ("2B", "Fig. 2B: coupling matrices of the largest isolated networks, "
                        "ordered by hierarchical clustering (dendrograms above; one colour "
                        "scale)", False),
    "fig4_hidden_entropy": ("4", "Fig. 4: hidden-unit entropy and heat capacity per unit "
                            "(ours solid, the authors' agents dashed; C < 0 shaded)", True),
    "fig5_sensor_entropy": ("5", "Fig. 5: sensor entropy and heat capacity per unit (ours "
                            "solid, the authors' agents dashed; C < 0 shaded)", True),
    "fig6_zipf": ("6", "Fig. 6: Zipf plot of full network states at beta = 1, with the "
                  "fitted slopes, their fit ranges and rank 2^N marked", True),
    "fig7_behaviour": ("7", "Fig. 7: trajectories at beta = 0.75, 1, 1.2 with the goal, and "
                       "the goal rates of 20 runs per agent that the verdict reads", True),
    "fig8_height_susceptibility": ("8", "Fig. 8: mean height and susceptibility (ours "
                                   "solid, the authors' agents dashed)", True),
    "finite_size_scaling": ("FSS", "Finite-size scaling: beta*(N) and C*(N) of the heat-"
                            "capacity peaks with 95% intervals over agents, and their fits",
                            False),
    "figS2_correlations": ("S2", "Fig. S2: learned raw correlations c_ij at beta = 1 against "
                           "P(c): isolated networks and embodied agents", False),
}


# what the ``figures`` stage draws (Figs. 4-8, ours and the authors' agents in each); the
# others have stages of their own
FIGURE_STAGE_STEMS = tuple(stem for stem, (_, _, staged) in FIGURES.items() if staged)


def figure_order(stem: str) -> tuple[int, str]:
    """Sort key of a figure stem: the order of [`FIGURES`][], unknown stems last."""
    keys = list(FIGURES)
    return (keys.index(stem) if stem in keys else len(keys), stem)


def peak_text(v: dict, signed: bool = False) -> str:
    """One size's peak in full (for the notes under the table): beta* and peak with their 95%
    intervals over agents; "no interior peak" when the extremum sits at the edge of the grid;
    negative values of a heat capacity (the spline's derivative of the entropy going below
    zero) flagged."""
    if v.get("interior", True):
        text = (f"beta*={fmt(v['beta_peak'])}{fmt_ci(v.get('beta_peak_ci'))} "
                f"({fmt(v['peak'])}{fmt_ci(v.get('peak_ci'))})")
    else:
        text = (f"no interior peak (extreme {fmt(v['peak'])} at the grid's edge, "
                f"beta={fmt(v['beta_peak'])})")
    if not signed and v.get("min") is not None and v["min"] < 0:
        text += f"; C < 0 (min {fmt(v['min'])} at beta={fmt(v['beta_min'])}"
        why = v.get("negative")
        if why:
            t = "" if why["t"] is None else f", t = {why['t']:.1f}"
            if why["cause"] == "entropy rises":
                over = (f" over {why['agents']} agents, {why['agents_rising']} rising"
                        if why["basis"] == "agents" else " against the curve's noise")
                text += (f"; the measured H/N rises there: {fmt(why['entropy_from'])} -> "
                         f"{fmt(why['entropy_to'])} over beta={fmt(why['beta_from'])}-"
                         f"{fmt(why['beta_to'])}{t}{over}")
            else:  # the details are in results.json
                text += f"; spline ripple: no significant rise of H/N{t}"
        text += ")"
    return text


def peak_cell(v: dict) -> str:
    """One size's peak for a table cell: beta* with its 95% interval over agents, or "no
    interior peak" (the extremum at the edge of the grid); the rest goes to a note
    ([`peak_text`][])."""
    if v.get("interior", True):
        return f"{fmt(v['beta_peak'])}{fmt_ci(v.get('beta_peak_ci'))}"
    return "no interior peak"


def _prefix(who: str) -> str:
    return "Ours" if who == "ours" else "Authors' agents" if who == "authors" else who


def claims(s: dict, p: Preset) -> list:
    """The rows of the report's claims table, from the stage summaries ``s``: short cells
    (numbers with their intervals); what explains them in each row's ``notes``."""

    has_authors = bool(getattr(p, "authors_agents", True))

    def judged(fig: str, claim: str, paper: str, ours: str, authors: str, key: str,
               v_ours: str, v_authors: str | None, notes: list[str] | None = None) -> Claim:
        return Claim(fig, claim, paper, ours, authors,
                     V.verdict(p, key, v_ours, v_authors, has_authors), V.CRITERIA[key],
                     tuple(n for n in (notes or []) if n))

    def per_size(d: dict | None, key: str | None, who: str, label: str = "N_h"
                 ) -> tuple[str, str]:
        """(cell: beta* per size, note: peak values, edges and negative stretches)."""
        if not d:
            return "-", ""
        parts, details = [], []
        for nh in sorted(d, key=int):
            v = d[nh].get(key) if key is not None and isinstance(d[nh], dict) else d[nh]
            if v:
                parts.append(f"{label}={nh}: {peak_cell(v)}")
                details.append(f"{label}={nh}: {peak_text(v, signed=key == 'chi_y')}")
        what = "chi_y" if key == "chi_y" else "C"
        note = (f"{_prefix(who)}, {what} peaks (beta* [95% interval], peak value [95% "
                f"interval]): " + "; ".join(details)) if details else ""
        return "; ".join(parts) or "-", note

    lat = s["lattice"]
    f1 = s.get("fig-lattice", {})
    runs = [k for k in ("run-a", "run-b") if k in f1]
    authors_1 = ", ".join(f"{k} median {fmt(f1[k]['median'])}" for k in runs)
    ks_1 = "; ".join(f"{k}: KS vs ours {fmt(f1[k]['ks_vs_ours'], 2)}" for k in runs)
    if "ks_run_a_vs_run_b" in f1:
        ks_1 += f"; KS run-a vs run-b {fmt(f1['ks_run_a_vs_run_b'], 2)}"
    rows = [judged("1", "P(c) of the critical 20x20 lattice: median about 0.50, top 1% "
                    "(nearest neighbours) about 0.72", "median 0.50, range 0.48-0.73",
                    f"median {fmt(lat['median'])}, top 1% {fmt(lat['top1pct_mean'])}",
                    authors_1 or "run-a 0.503, run-b 0.499", "1", V.judge_lattice(lat), None,
                    [f"Ours: range {fmt(lat['min'])}-{fmt(lat['max'])}"
                     + (f"; exact nearest-neighbour c {fmt(f1['nearest_neighbour_exact'])}"
                        if "nearest_neighbour_exact" in f1 else ""),
                     f"Authors' runs: {ks_1}" if ks_1 else
                     "Authors' runs: their published medians (see the protocol: reference "
                     "correlations)"])]
    iso = s.get("isolated", {})
    ours_2a, note_o = per_size(iso.get("ours"), None, "ours", "N")
    theirs_2a, note_t = per_size(iso.get("authors"), None, "authors' networks", "N")
    rows.append(judged("2A", "heat capacity C/N of isolated networks peaks near beta = 1 "
                         "and grows with N", "divergence near beta = 1", ours_2a, theirs_2a,
                       "2A", V.judge_peaks(iso.get("ours"), None, min_size=16),
                       V.judge_peaks(iso.get("authors"), None, min_size=16),
                       [note_o, note_t]))
    cp = s.get("fig-isolated", {}).get("couplings", {})

    def coup(d):
        if not d:
            return "-", ""
        cell = (f"N={d['n']}: mean abs(J) {fmt(d['mean_abs'])}, "
                f"{100 * d['fraction_positive']:.0f}% positive")
        note = f"{d.get('file', 'network 0')}: max abs(J) {fmt(d['max_abs'])}"
        every = d.get("fraction_positive_all")
        if every and every["networks"] > 1:
            note += (f"; all {every['networks']} networks of N={d['n']}: "
                     f"{100 * every['min']:.0f}-{100 * every['max']:.0f}% positive (mean "
                     f"{100 * every['mean']:.0f}%)")
        return cell, note
    (c_o, n_o), (c_a, n_a) = coup(cp.get("ours")), coup(cp.get("authors"))
    rows.append(judged("2B", "couplings of a learned isolated network (N = 64) take both "
                         "signs and show block structure under hierarchical clustering",
                         "mixed-sign J, clustered blocks (figure)", c_o, c_a, "2B",
                         V.judge_signs(cp.get("ours")), V.judge_signs(cp.get("authors")),
                         [n_o and f"Ours, {n_o}", n_a and f"Authors' networks, {n_a}"]))
    s2 = s.get("fig-correlations", {}).get("correlations", {})

    def dist(d):
        return (f"median {fmt(d['median'])}, KS {fmt(d['ks_vs_reference'], 2)}"
                if d else "-")

    def dist_note(d, who):
        if not d:
            return ""
        return (f"{_prefix(who)}: {d.get('networks', d.get('agents'))} x N"
                f"{'_h' if 'n_hidden' in d else ''}={d.get('n_hidden', d.get('n'))}, "
                f"{d.get('count')} correlations ({d.get('source', '')}); KS: the two-sample "
                f"Kolmogorov-Smirnov distance to P(c)")
    iso_s2 = s2.get("isolated", {})
    rows.append(judged("S2", "isolated networks: learned raw correlations c_ij follow P(c) "
                         "at beta = 1", "learned distribution matches P(c)",
                         dist(iso_s2.get("ours")), dist(iso_s2.get("authors")), "S2",
                         V.judge_ks(iso_s2.get("ours"), lat.get("median")),
                         V.judge_ks(iso_s2.get("authors"), lat.get("median")),
                         [dist_note(iso_s2.get("ours"), "ours"),
                          dist_note(iso_s2.get("authors"), "authors' networks")]))
    for env in p.envs:
        e = s2.get(env, {})
        rows.append(judged("S2", f"{env}: agents' correlations at beta = 1 follow P(c) "
                             "(learnable pairs)", "consistent with P(c) (S2.C-D)",
                             dist(e.get("ours")), dist(e.get("authors")), "S2-agents",
                             V.judge_ks(e.get("ours"), lat.get("median")),
                             V.judge_ks(e.get("authors"), lat.get("median")),
                             [dist_note(e.get("ours"), "ours"),
                              dist_note(e.get("authors"), "authors")]))
    for env in p.envs:
        tr = s.get(f"train-{env}", {}).get("fit_error", {})
        rows.append(judged("S2", f"{env}: training fits the reference correlations "
                             "(fit error first -> last reset period)", "small error",
                             "; ".join(f"N_h={nh}: {fmt(v['first'])} -> {fmt(v['final'])}"
                                       for nh, v in tr.items()) or "-", "-", "S2-fit",
                             V.judge_fit(tr), None))
    for fig, key, what in (("4", "C_hidden", "hidden-unit heat capacity peaks near beta = 1, "
                            "sharper with N_h (N_h <= 16)"),
                           ("5", "C_sensors", "sensor heat capacity peaks near beta = 1, "
                            "sharper with N_h (N_h <= 64)"),
                           ("8", "chi_y", "height susceptibility chi_y is extreme near "
                            "beta = 1 (largest abs(chi_y), signed)")):
        for env in p.envs:
            ours_d, theirs_d = s.get(f"sweeps-ours-{env}"), s.get(f"sweeps-authors-{env}")
            (c_o, n_o), (c_a, n_a) = (per_size(ours_d, key, "ours"),
                                      per_size(theirs_d, key, "authors"))
            rows.append(judged(fig, f"{env}: {what}", "peak near beta = 1", c_o, c_a, "peaks",
                               V.judge_peaks(ours_d, key, grow=key != "chi_y"),
                               V.judge_peaks(theirs_d, key, grow=key != "chi_y"),
                               [n_o, n_a]))
    for env in p.envs:
        io = get_env(env).n_io_units

        def z(d, io=io):
            if not d:
                return "-"
            return "; ".join(f"N_h={nh}: {fmt(v['slope_mean'])}"
                             + (fmt_ci(v["slope_ci"]) if v.get("slope_ci") else
                                f" ({fmt(v['slope_min'])} to {fmt(v['slope_max'])})")
                             for nh, v in sorted(d.items(), key=lambda kv: int(kv[0])))

        def z_note(d, who, io=io):
            # a run that sees every state of a small network ends its rank-frequency curve
            # at rank 2^N, where it bends down: a fit over all ranks is steeper
            if not d:
                return ""
            seen = [f"N_h={nh}: {v['distinct_states_mean']:.0f} of 2^{int(nh) + io} states "
                    f"seen" for nh, v in sorted(d.items(), key=lambda kv: int(kv[0]))
                    if v.get("distinct_states_mean") is not None]
            return (f"{_prefix(who)}: mean slope over agents [95% interval, or the agents' "
                    f"range below 3 agents]; " + "; ".join(seen)) if seen else ""
        zo, za = s.get(f"zipf-ours-{env}"), s.get(f"zipf-authors-{env}")
        rows.append(judged("6", f"{env}: rank-ordered state probabilities follow Zipf "
                             "(log-log slope -1) at beta = 1", "slope about -1", z(zo), z(za),
                             "6", V.judge_zipf(zo), V.judge_zipf(za),
                             [z_note(zo, "ours"), z_note(za, "authors")]))
    for env in p.envs:
        spec = get_env(env)
        label = spec.progress[0] if spec.progress else "y"
        key = f"max_{label}" if spec.progress else "max_height"

        def b(d):
            if not d:
                return "-"
            g = d.get("goal_rate")
            if g:
                return "goal rate " + ", ".join(
                    f"beta={bt} {g[bt]['mean']:.2f}{fmt_ci(g[bt].get('ci'), 2)}"
                    for bt in ("0.75", "1", "1.2") if bt in g)
            return ", ".join(f"beta={bt}: {'top' if d[bt]['goal_reached'] else 'not top'}"
                             for bt in ("0.75", "1", "1.2") if bt in d)

        def b_note(d, who, label=label, key=key):
            if not d:
                return ""
            text = (f"{_prefix(who)}, agent 0 of N_h={d['n_hidden']} (the figure): "
                    + "; ".join(f"beta={bt}: max {label} {fmt(d[bt][key])}"
                                f"{' (top)' if d[bt]['goal_reached'] else ''}"
                                for bt in ("0.75", "1", "1.2") if bt in d))
            if d.get("agents_reaching_goal"):
                text += "; agents reaching the top in that run: " + ", ".join(
                    f"beta={bt} {k}/{d['agents']}"
                    for bt, k in d["agents_reaching_goal"].items())
            g = d.get("goal_rate")
            if g:
                # one run's outcome is partly chance: the probability it estimates
                text += (f"; goal rate: fraction of {g['runs']} runs per agent reaching the "
                         f"top, mean over agents [95% interval]")
            return text
        top = spec.goal or "its goal"
        bo, ba = s.get(f"behaviour-ours-{env}"), s.get(f"behaviour-authors-{env}")
        rows.append(judged("7", f"{env}: at beta = 1 the agent reaches the top ({top}); "
                             "other betas give less diverse behaviour", "top reached at beta = 1",
                             b(bo), b(ba), "7", V.judge_behaviour(bo), V.judge_behaviour(ba),
                             [b_note(bo, "ours"), b_note(ba, "authors")]))
    td = s.get("task-difficulty", {})
    for env in p.envs:
        if env in td:
            t = td[env]
            rows.append(judged("Methods", f"{env}: random controllers (h, J ~ U[-2, 2]) "
                                 f"succeed rarely ({t['sweeps']} sweeps)",
                                 f"{100 * t['paper']:.1f}%",
                                 f"{100 * t['rate']:.1f}% +- {100 * t['stderr']:.1f}%",
                                 "-", "Methods", V.judge_difficulty(t), None,
                                 [f"Ours: N_h={t['n_hidden']}, {t['n_controllers']} "
                                  f"controllers; +- one standard error"]))
    return rows


def protocol(p: Preset, whos: tuple[str, ...] | list[str]) -> list[str]:
    """The report's protocol lines: what this preset ran."""
    lines = [f"preset `{p.name}`",
             "lattice P(c): " + ("shipped default (20x20, 10^6 sweeps)" if p.lattice is None
                                 else f"L={p.lattice['size']}, {p.lattice['sweeps']} sweeps"),
             f"isolated networks: N in {list(p.iso_sizes)}, {p.iso_networks} networks, "
             f"{p.iso_steps} steps of {p.iso_sweeps_per_unit}*N sweeps; heat capacity "
             f"{p.hc_betas} betas, " + ("exact enumeration" if p.hc_exact else
                                        f"{p.hc_warmup} + {p.hc_sweeps} sweeps")
             + f"; authors' networks N in {list(p.authors_iso_sizes)}, "
             f"{p.hc_warmup} + {p.hc_sweeps} sweeps",
             f"embodied training: N_h in {list(p.train_sizes)}, {p.train_agents} agents, "
             f"{p.train_trials} trials of {p.train_sweeps} sweeps, reset every "
             f"{p.train_reset_every} trials",
             f"beta sweeps: {p.sweep_betas} betas in [0.1, 10], {p.sweep_sweeps} sweeps per "
             f"chain, reset every {p.sweep_reset_every}; authors' agents N_h in "
             f"{list(p.authors_sweep_sizes)}; spline smoothing s = {p.smoothing}",
             f"Zipf: {p.zipf_sweeps} sweeps at beta = 1, ours N_h in "
             f"{[n for n in p.zipf_sizes if n in p.train_sizes]}, authors' N_h in "
             f"{list(p.authors_zipf_sizes)}",
             f"behaviour: {p.behaviour_sweeps} sweeps at beta = 0.75, 1, 1.2 (agent 0 of the "
             f"largest size in the figure and the verdict, every agent of that size counted "
             f"for 'agents reaching the top'; authors' N_h = {p.authors_behaviour_size})",
             f"task difficulty: {p.td_controllers} random controllers, N_h = {p.td_hidden}",
             f"Fig. S2: correlations at beta = 1 from {p.s2_sweeps} sweeps (+ 10% warm-up) of "
             f"all agents of N_h = {max(p.train_sizes)} (ours) and N_h = 64 (authors'), and of "
             f"the authors' 10 N = 64 isolated networks; ours isolated (N = {max(p.iso_sizes)}) "
             "from their last learning step",
             "heights: code form y = sin(3x) for Mountain Car; tip height for the Acrobot",
             "authors' agents: " + ("included" if "authors" in whos else
                                    "not run (their columns are empty)")]
    return lines + list(p.notes)


def figure_links(figs: dict[str, list[str]]) -> tuple[dict[str, list[str]], dict[str, str]]:
    """(caption -> paths, caption -> paper figure id) of the figures drawn, in paper order
    (the captions of [`FIGURES`][])."""
    fig_links, fig_ids = {}, {}
    for stem, paths in sorted(figs.items(), key=lambda kv: figure_order(kv[0])):
        fig_id, caption, _ = FIGURES.get(stem, (stem, stem, False))
        fig_links[caption], fig_ids[caption] = paths, fig_id
    return fig_links, fig_ids


def notes(p: Preset, total_stage_seconds: float) -> list[str]:
    """The report's closing notes (caveats), with the compute the stages took."""
    return ["Numbers marked beta* are the beta where the agent-mean curve peaks, with the "
            "peak value in brackets; [low, high] after a number is its 95% percentile-"
            "bootstrap interval over agents (networks), 999 resamples, none below 3 agents. "
            f"beta* is read on the smoothing spline between the grid points (the sweeps' "
            f"{p.sweep_betas} betas, log-spaced over [0.1, 10], "
            f"{100 * (100 ** (1 / max(p.sweep_betas - 1, 1)) - 1):.1f}% apart; the spline "
            "evaluated at 2001 log-spaced betas: torch_ising.analysis.curve_peaks), and its "
            "interval is the bootstrap over agents of the peak of the resampled mean curve; "
            "the isolated networks' C/N is interpolated by a cubic spline in log beta. "
            "Heat capacities are per unit (of the group). In the figures the line is the "
            "agent (network) mean, the dark band its 95% bootstrap interval (same resamples, "
            "3 or more agents) and the light band the min-max range over agents.",
            "Verdicts apply the criterion beside them, fixed in code "
            "(torch_ising.reproduction.verdicts) before the runs: 'not testable at this preset' "
            "where the run is too small for it (agents trained for fewer than the paper's "
            "1000 trials, sweeps far shorter than the paper's). A maximum at the first or last "
            "beta of the grid is reported as 'no interior peak', never as a peak.",
            "'C < 0' marks a heat capacity curve of the agents that goes below zero, with "
            "what produced it (torch_ising.analysis.negative_heat_capacity, on the stage's "
            "measured entropies over the betas where the agent-mean C < 0): 'the measured "
            "entropy rises' when the agents' H/N rises over that stretch (t > 3 over agents): "
            "the entropy of a group of an embodied agent's units is not that of a Gibbs "
            "distribution, and it does rise with beta where the body's motion changes (the "
            "sensors follow the body; the hidden units follow the sensors); 'spline ripple' "
            "when it does not: the smoothing spline's derivative dips below zero where H is "
            "flat or noisy. The isolated networks' C = beta^2 var(E) is never negative.",
            f"Spline smoothing: figures and the table use s = {p.smoothing!r} "
            "('auto': s = K sigma^2 per curve, sigma^2 from second differences). With the "
            "paper's s = 1 on per-unit entropies the fit is far smoother (C comes out as a "
            "broad hump); those peaks are in results.json as C_hidden_s1, C_sensors_s1, "
            "chi_y_s1.",
            "Plug-in entropies are biased low when the sweeps per chain are not much more "
            "than the states visited: 2^16 hidden states of N_h = 16 need far more than the "
            "quick preset's sweeps (its H/N at small beta is below log 2 for that reason).",
            f"total compute over all stages (cached ones as first run): "
            f"{total_stage_seconds} s"]
