"""Spin-bath agents on the compiled backends: trained and swept through their joint network.

The spin bath ([`torch_ising.envs.spin_bath`][]) makes agent + environment one Ising model, so
instead of stepping the body from the sampler (the eager backend, a thousand times slower),
every trial samples the joint network ([`torch_ising.envs.spin_bath.joint_network`][]) with
the ``glauber`` rule on any backend, which has the same stationary distribution
exp(-beta E_total) / Z. The learning step is the paper's: the critical rule on the agent's
own means and correlations (the first N units of the joint statistics), updating only the
controller's learnable entries, clipped to [-2, 2]; the network and environment restart
from random states every ``reset_every`` trials. [`train_spin_bath_agents`][] checkpoints every
``checkpoint_every`` trials (atomically; the generator's state included, so a resumed run
draws what an uninterrupted one would) and writes the usual agent files.

[`spin_bath_heat_capacity`][] then gives the whole system's C(beta) = beta^2 Var(E_total) at
any size from the joint chains' energy moments (an unbiased estimator, exact in expectation;
[`torch_ising.envs.spin_bath.exact_heat_capacity`][] checks it by enumeration at small sizes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from torch_ising._utils.io import load_npz, save_npz_atomic, settings_of
from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.envs.spin_bath import (SPEC, SpinBathParams, joint_network,
                                        spin_bath_topology)
from torch_ising.learning.learner import size_seed
from torch_ising.learning.rules import CriticalRule, boltzmann_update
from torch_ising.model.params import IsingParams
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.recorders import EnergyMoments, Moments, Recording

__all__ = ["train_spin_bath_agents", "load_spin_bath_agents", "spin_bath_heat_capacity",
           "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "torch-ising spin-bath checkpoint v1"


def _random_spins(b: int, n: int, gen: torch.Generator, dtype: torch.dtype) -> torch.Tensor:
    return 2.0 * torch.randint(0, 2, (b, n), generator=gen, device=gen.device).to(dtype) - 1.0


def _settings(n_hidden: int, n_agents: int, trials: int, sweeps: int, reset_every: int,
              learning_rate: float, clip: float, bath: SpinBathParams, seed: int) -> dict:
    return {"n_hidden": int(n_hidden), "n_agents": int(n_agents), "trials": int(trials),
            "sweeps": int(sweeps), "reset_every": int(reset_every),
            "learning_rate": float(learning_rate), "clip": float(clip),
            "bath": {k: getattr(bath, k) for k in ("n_env", "env_coupling", "env_field",
                                                    "sensor_coupling", "motor_coupling")},
            "seed": int(seed)}


def load_spin_bath_agents(folder: str | Path, n_hidden: int) -> IsingParams:
    """The controllers (B agents, N = N_h + 6 units, the spin-bath topology) of the agent
    files ``FOLDER/nhNN-agentK.npz`` that [`train_spin_bath_agents`][] wrote."""
    files = sorted(Path(folder).glob(f"nh{int(n_hidden):02d}-agent*.npz"),
                   key=lambda p: int(p.stem.split("agent")[-1]))
    if not files:
        raise FileNotFoundError(f"{folder}: no nh{int(n_hidden):02d}-agent*.npz files")
    data = [load_npz(f) for f in files]
    h = torch.as_tensor(np.stack([d["h"] for d in data]))
    J = torch.as_tensor(np.stack([d["J"] for d in data]))
    return IsingParams.from_upper_triangular(h, J, spin_bath_topology(n_hidden))


def train_spin_bath_agents(n_hidden: int, out: str | Path, *, n_agents: int = 10,
                           trials: int = 1000, sweeps: int = 5000, reset_every: int = 10,
                           learning_rate: float = 0.01, clip: float = 2.0,
                           bath: SpinBathParams | None = None, seed: int = 0,
                           backend: str = "auto", checkpoint_every: int = 10,
                           progress: bool = False) -> IsingParams:
    """Train ``n_agents`` spin-bath controllers of ``n_hidden`` hidden units into ``out``.

    Args:
        n_hidden: N_h.
        out: the folder of the agent files ``nhNN-agentK.npz`` and of the checkpoint
            ``checkpoint.npz`` (resumed when its settings match, the number of trials
            aside, so a finished run can be extended; an error if not).
        n_agents: agents trained together (paper 10).
        trials: learning steps (paper 1000).
        sweeps: sweeps of the joint network per trial (paper 5000).
        reset_every: trials between restarts of agent and environment from random states.
        learning_rate: mu (paper 0.01).
        clip: bound on |h| and |J| after each update (paper 2).
        bath: the environment (default
            [`SpinBathParams`][torch_ising.envs.spin_bath.SpinBathParams]).
        seed: the generator of size N uses ``size_seed(seed, N)``, as the embodied trainer.
        backend: the ``glauber`` backend ("auto": numba on CPU).
        checkpoint_every: trials between checkpoints.
        progress: show a progress bar per trial.

    Returns the trained controllers (B agents); the agent files in ``out`` also hold each
    agent's ``fit_error`` per trial. Files already complete in ``out`` are loaded, not
    retrained.
    """
    bath = SpinBathParams() if bath is None else bath
    out = Path(out)
    topo = spin_bath_topology(n_hidden)
    n = topo.n_units
    settings = _settings(n_hidden, n_agents, trials, sweeps, reset_every, learning_rate, clip,
                         bath, seed)
    files = sorted(out.glob(f"nh{int(n_hidden):02d}-agent*.npz"))
    if len(files) >= n_agents:
        return load_spin_bath_agents(out, n_hidden)
    gen = torch.Generator().manual_seed(size_seed(seed, n))
    agents = EmbodiedAgents.new(SPEC, n_hidden, n_agents, gen, topology=spin_bath_topology)
    rule = CriticalRule(agents.references, agents.m_target)
    m = bath.n_env
    state = _random_spins(n_agents, n + m, gen, agents.params.dtype)
    trial, errors = 0, []
    ckpt = out / "checkpoint.npz"
    if ckpt.is_file():
        data = load_npz(ckpt)
        found = settings_of(data)
        same = {k: v for k, v in settings.items() if k != "trials"}
        theirs = {k: v for k, v in (found.get("settings") or {}).items() if k != "trials"}
        if found.get("format") != CHECKPOINT_FORMAT or theirs != same:
            raise ValueError(f"{ckpt}: a checkpoint of other settings ({found.get('settings')});"
                             f" use another folder")
        agents.params = IsingParams(torch.as_tensor(data["h"]), torch.as_tensor(data["J"]),
                                    agents.params.topology)
        state = torch.as_tensor(data["state"])
        gen.set_state(torch.as_tensor(data["generator"]))
        errors = [torch.as_tensor(row) for row in data["fit_error"]]
        trial = int(data["trial"])
    while trial < trials:
        if trial % reset_every == 0:
            state = _random_spins(n_agents, n + m, gen, agents.params.dtype)
        joint = joint_network(agents.params, bath)
        recording = Recording.of([Moments()], n_agents, n + m, state.device)
        state = run(Chains(state, gen), joint, 1.0, sweeps, recording=recording,
                    backend=backend, progress=progress).spins
        stats = recording.statistics
        means, corr = stats.means[:, :n], stats.correlations[:, :n, :n]
        errors.append(rule.fit_error(means, corr).cpu().to(torch.float64))
        agents.params = boltzmann_update(agents.params, means, corr, rule, learning_rate,
                                         clip)
        trial += 1
        if trial % checkpoint_every == 0 or trial == trials:
            save_npz_atomic(ckpt, {"h": agents.params.h, "J": agents.params.J,
                                   "state": state, "generator": gen.get_state(),
                                   "fit_error": torch.stack(errors), "trial": np.int64(trial)},
                            settings={"format": CHECKPOINT_FORMAT, "settings": settings})
    log = torch.stack(errors) if errors else torch.zeros(0, n_agents, dtype=torch.float64)
    agents.logs = {"fit_error": log}
    agents.settings = {"training": dict(settings, env="spin-bath", path="joint network")}
    agents.save(out)
    return agents.params


def spin_bath_heat_capacity(params: IsingParams, betas: np.ndarray, *, sweeps: int,
                            warmup: int, generator: torch.Generator,
                            bath: SpinBathParams | None = None, backend: str = "auto",
                            progress: bool = False) -> dict[str, Any]:
    """C(beta) = beta^2 Var(E_total) of agent + environment for A agents at K betas.

    Chain a * K + k runs agent a's joint network at ``betas[k]`` from a random state,
    ``warmup`` unrecorded sweeps, then ``sweeps`` recorded ones. Returns ``heat_capacity``
    (A, K) (whole system), ``per_unit`` (A, K) (divided by N + M) and ``mean_energy``
    (A, K).
    """
    bath = SpinBathParams() if bath is None else bath
    joint = joint_network(params, bath)
    a, k = params.batch_size, len(betas)
    rep = joint.repeat(k)
    beta = torch.as_tensor(np.asarray(betas, dtype=np.float64), dtype=joint.dtype).repeat(a)
    recording = Recording.of([EnergyMoments()], a * k, joint.n_units, joint.device)
    run(Chains(_random_spins(a * k, joint.n_units, generator, joint.dtype), generator), rep,
        beta, sweeps, warmup=warmup, recording=recording, backend=backend, progress=progress)
    stats = recording.statistics
    c = stats.heat_capacity(beta).reshape(a, k).cpu().numpy()
    return {"heat_capacity": c, "per_unit": c / joint.n_units,
            "mean_energy": stats.energy_mean.reshape(a, k).cpu().numpy()}
