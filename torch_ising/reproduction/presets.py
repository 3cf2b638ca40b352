"""The sizes and sweeps of one reproduction: [`Preset`][] and the shipped [`PRESETS`][]."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Preset", "PRESETS", "BEHAVIOUR_BETAS", "BEHAVIOUR_GOAL_RUNS"]

BEHAVIOUR_BETAS = (0.75, 1.0, 1.2)
# Independent runs per agent and beta behind the behaviour stage's goal rate: one run (what
# Fig. 7 shows) reaches the top or not partly by chance. Not a preset field: the cache key of
# only the behaviour stages carries it (pipeline.KEY_SETTINGS), so changing it reruns those.
BEHAVIOUR_GOAL_RUNS = 20


@dataclass(frozen=True, kw_only=True)
class Preset:
    """Sizes and sweeps of one reproduction (paper: the published protocol).

    Built with keyword arguments only. Every field is part of every stage's cache key
    ([`torch_ising.runs.stage_cache.Stages`][]), so changing one reruns the stages.
    """

    name: str
    lattice: dict | None                     # None: reuse the shipped P(c)
    iso_sizes: tuple[int, ...]
    iso_networks: int
    iso_steps: int
    iso_sweeps_per_unit: int
    hc_betas: int
    hc_sweeps: int
    hc_warmup: int
    hc_exact: bool                           # our isolated networks by enumeration
    authors_iso_sizes: tuple[int, ...]
    train_sizes: tuple[int, ...]
    train_agents: int
    train_trials: int
    train_sweeps: int
    train_reset_every: int
    sweep_betas: int
    sweep_sweeps: int
    sweep_reset_every: int
    sweep_warmup: int
    authors_sweep_sizes: tuple[int, ...]
    zipf_sweeps: int
    zipf_sizes: tuple[int, ...]              # ours: those of train_sizes also listed here
    authors_zipf_sizes: tuple[int, ...]
    behaviour_sweeps: int
    authors_behaviour_size: int
    td_controllers: int
    td_hidden: int
    hidden_max: int = 16                     # Fig. 4: hidden units up to N_h = 16
    authors_agents: bool = True              # run the stages on the authors' agents too
    # splrep s for C and chi_y: "auto" = noise-scaled per curve (analysis.beta_sweep.
    # noise_scaled_smoothing); the paper's s = 1 is reported beside it (results "..._s1")
    smoothing: float | str = "auto"
    s2_sweeps: int = 10 ** 4                 # Fig. S2: sweeps at beta = 1 per correlation set
    notes: tuple[str, ...] = field(default_factory=tuple)
    # the environments of the embodied stages (train, sweeps, Zipf, behaviour, task
    # difficulty, Fig. S2), in the order they run and are reported
    envs: tuple[str, ...] = ("mountain-car", "acrobot")
    # agents (or networks) per shard of the sharded stages (torch_ising.runs.shards): the
    # partition, and so every shard's seed, is fixed here, never by the number of workers
    per_shard: int = 2
    seed: int = 0                            # the run's seed, from which every shard's derives


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke", lattice=None,
        iso_sizes=(4, 8), iso_networks=2, iso_steps=20, iso_sweeps_per_unit=20,
        hc_betas=11, hc_sweeps=200, hc_warmup=100, hc_exact=True, authors_iso_sizes=(4, 8),
        train_sizes=(1, 2), train_agents=2, train_trials=20, train_sweeps=200,
        train_reset_every=10,
        sweep_betas=11, sweep_sweeps=600, sweep_reset_every=300, sweep_warmup=0,
        authors_sweep_sizes=(1, 2),
        zipf_sweeps=2000, zipf_sizes=(2,), authors_zipf_sizes=(2,),
        behaviour_sweeps=200, authors_behaviour_size=2,
        td_controllers=50, td_hidden=4,
        authors_agents=False, s2_sweeps=300,
        notes=("smoke: a pipeline check only; the numbers mean nothing; the authors' agents "
               "are skipped (their isolated networks are included)",)),
    "quick": Preset(
        name="quick", lattice=None,
        iso_sizes=(4, 8, 16), iso_networks=4, iso_steps=200, iso_sweeps_per_unit=200,
        hc_betas=41, hc_sweeps=5000, hc_warmup=1000, hc_exact=True,
        authors_iso_sizes=(4, 8, 16, 32, 64),
        train_sizes=(1, 2, 4, 8), train_agents=4, train_trials=200, train_sweeps=1000,
        train_reset_every=10,
        sweep_betas=31, sweep_sweeps=10000, sweep_reset_every=5000, sweep_warmup=0,
        authors_sweep_sizes=(1, 2, 4, 8, 16, 64),
        zipf_sweeps=40000, zipf_sizes=(4, 8), authors_zipf_sizes=(4, 8),
        behaviour_sweeps=1000, authors_behaviour_size=64,
        td_controllers=1000, td_hidden=4,
        s2_sweeps=10 ** 4,
        notes=("quick: reduced sizes, agents, trials and sweeps (see the protocol); curves "
               "are noisier and agents less trained than the paper's",)),
    "paper": Preset(
        name="paper", lattice={"size": 20, "sweeps": 10 ** 6, "warmup": 10 ** 5},
        iso_sizes=(4, 8, 16, 32, 64), iso_networks=10, iso_steps=1000,
        iso_sweeps_per_unit=1000,
        hc_betas=101, hc_sweeps=10 ** 5, hc_warmup=10 ** 4, hc_exact=False,
        authors_iso_sizes=(4, 8, 16, 32, 64),
        train_sizes=(1, 2, 4, 8, 16, 32, 64), train_agents=10, train_trials=1000,
        train_sweeps=5000, train_reset_every=10,
        sweep_betas=101, sweep_sweeps=10 ** 6, sweep_reset_every=5 * 10 ** 4, sweep_warmup=0,
        authors_sweep_sizes=(1, 2, 4, 8, 16, 32, 64),
        zipf_sweeps=10 ** 8, zipf_sizes=(4, 8, 16), authors_zipf_sizes=(4, 8, 16),
        behaviour_sweeps=5000, authors_behaviour_size=64,
        td_controllers=1000, td_hidden=4,
        s2_sweeps=10 ** 5),
}
