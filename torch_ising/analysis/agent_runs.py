"""Runs of trained agents at fixed betas: Zipf counts (paper Fig. 6), trajectories and goal
rates (Fig. 7).

All go through the one sampler core: [`zipf_counts`][] is a one-beta
[`record_beta_sweep`][torch_ising.analysis.beta_sweep.record_beta_sweep] counting the full network
state, [`trajectories`][] a [`rollout`][torch_ising.agents.rollout.rollout] per beta, and
[`goal_rate`][] one [`Sampler`][torch_ising.sampler.core.Sampler] batch over betas x runs x agents.
[`load_agents`][] reads the agents of one size, ours or the authors'.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np
import torch

from torch_ising.analysis.beta_sweep import SweepConfig, record_beta_sweep
from torch_ising.agents.rollout import rollout
from torch_ising.analysis.task_difficulty import first_goal_sweep
from torch_ising._utils.validation import check_seed
from torch_ising.agents.embodied import EmbodiedAgents

__all__ = ["zipf_counts", "trajectories", "goal_rate", "load_agents",
           "single_numba_thread"]


# Unit updates per kernel call of a Zipf run: few chains (2 per shard) at 2048 sweeps per call
# stay under the kernel's one-thread threshold (numba_cpu.SMALL_CALL_UPDATES) and so ran on
# one core; ~2e6 updates per call use both (same counts: streams do not depend on the calls).
ZIPF_CALL_UPDATES = 2_000_000


def zipf_chunk(n_chains: int, n_units: int) -> int:
    """Sweeps per kernel call of a Zipf run of ``n_chains`` chains of ``n_units`` units."""
    return max(2048, ZIPF_CALL_UPDATES // max(1, n_chains * n_units))


def zipf_counts(agents: Any, sweeps: int, reset_every: int = 5 * 10 ** 4, beta: float = 1.0,
                seed: int = 0, warmup: int = 0, progress: bool = False) -> list[np.ndarray]:
    """Counts of every full network state visited by each agent at ``beta`` (paper Fig. 6).

    ``agents``: [`EmbodiedAgents`][torch_ising.agents.embodied.EmbodiedAgents] (A agents). Network
    and environment reset every ``reset_every`` sweeps (as in training). Returns A arrays of
    positive counts (M_a,), unordered.
    """
    cfg = SweepConfig(n_betas=1, beta_min=beta, beta_max=beta, sweeps=sweeps,
                      reset_every=reset_every, warmup=warmup, seed=seed,
                      chunk=zipf_chunk(agents.n_agents, agents.n_units))
    gen = torch.Generator(device=agents.params.device).manual_seed(
        (seed * 1_000_003 + agents.n_hidden) % 2 ** 63)
    res = record_beta_sweep(agents.params, agents.embodiment, [beta], cfg, gen,
                            groups={"all": tuple(range(agents.n_units))}, keep_counts=True,
                            progress=progress, desc=f"zipf {agents.env} N_h={agents.n_hidden}")
    counts = res.counts["all"].cpu().numpy()
    return [row[row > 0] for row in counts]


class single_numba_thread:
    """Context manager: numba's parallel regions on one thread (restored on exit).

    The public sweep API launches a parallel region per call; on a loaded machine waking the
    other threads can cost more than a one-sweep call itself (rollouts record every sweep), so
    such calls run on one thread (timings: benchmarks/README.md).
    """

    def __enter__(self) -> single_numba_thread:
        try:
            import numba
            self._numba, self._threads = numba, numba.get_num_threads()
            numba.set_num_threads(1)
        except ImportError:
            self._numba = None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._numba is not None:
            self._numba.set_num_threads(self._threads)


def trajectories(agents: Any, betas: Sequence[float], n_sweeps: int, agent_index: int = 0,
                 seed: int = 0, record_every: int = 1, backend: str = "auto"
                 ) -> dict[float, np.ndarray]:
    """One agent's environment states (T, D) at each beta, via
    [`torch_ising.agents.rollout.rollout`][].

    Each beta starts from the same seed (random spins, the environment's random start).
    """

    one = agents.to()  # shallow copy
    one.params = agents.params.select([agent_index])
    one.references = agents.references[agent_index:agent_index + 1]
    one.m_target = agents.m_target[agent_index:agent_index + 1]
    one.names = [agents.names[agent_index]]
    out = {}
    with single_numba_thread():
        for beta in betas:
            gen = torch.Generator(device=agents.params.device).manual_seed(int(seed))
            r = rollout(one, n_sweeps, beta=float(beta), generator=gen,
                        record_every=record_every, backend=backend)
            out[float(beta)] = r.env_states[:, 0].detach().cpu().numpy()
    return out


def goal_rate(agents: Any, betas: Sequence[float], n_sweeps: int, runs: int = 20,
              seed: int = 0, backend: str = "auto", progress: bool = False) -> np.ndarray:
    """Fraction of ``runs`` independent runs in which each agent reaches its body's goal.

    Fig. 7 shows one run of ``n_sweeps`` per beta, and whether that run reaches the top is a
    matter of chance: this estimates its probability. Every (beta, run, agent) is one chain of
    one batch, started from random spins and the environment's random start, then run for
    ``n_sweeps`` sweeps at its beta; a run succeeds if the embodiment's ``goal_reached`` holds
    after any sweep (the behaviour stage's criterion). ``agents``:
    [`EmbodiedAgents`][torch_ising.agents.embodied.EmbodiedAgents] (A agents). Returns (A,
    len(betas)), each a multiple of 1 / runs. Deterministic given ``seed``.
    """

    for name, value in (("n_sweeps", n_sweeps), ("runs", runs)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    betas = [float(b) for b in betas]
    if not betas:
        raise ValueError("betas is empty")
    params, n_agents = agents.params, agents.n_agents
    # chain order (beta, run, agent): the agent index varies fastest
    many = params.select(torch.arange(n_agents, device=params.device).repeat(len(betas) * runs))
    beta_t = torch.tensor(betas, dtype=params.dtype, device=params.device)
    beta_t = beta_t.repeat_interleave(runs * n_agents)
    gen = torch.Generator(device=params.device).manual_seed(check_seed(seed))
    with single_numba_thread():
        reached = first_goal_sweep(many, agents.embodiment, beta_t, n_sweeps, gen,
                                   backend=backend, progress=progress,
                                   desc=f"goal rate {agents.env}") >= 0
    rate = reached.reshape(len(betas), runs, n_agents).double().mean(1)
    return rate.T.cpu().numpy()


def load_agents(source: str | os.PathLike, env: str, n_hidden: int, authors: bool = False
                ) -> Any:
    """Agents of one size: ours from ``source/nhNN-agent*.npz`` (``torch-ising train``
    output), or the authors' from their data folder (``EmbodiedAgents.from_authors``)."""

    if authors:
        return EmbodiedAgents.from_authors(source, env, n_hidden=n_hidden)
    files = sorted(Path(source).glob(f"nh{int(n_hidden):02d}-agent*.npz"),
                   key=lambda p: int(p.stem.split("agent")[-1]))
    if not files:
        raise FileNotFoundError(f"{source}: no nh{int(n_hidden):02d}-agent*.npz files")
    return EmbodiedAgents.load(files, env=env)
