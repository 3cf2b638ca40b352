"""Task difficulty (paper Methods, [protocol: measurements][measurements]): how often random
controllers reach the top.

``n_controllers`` controllers with h, J uniform in [-2, 2] on the allowed entries (sensor
fields 0; [`IsingParams.random`][]) run as one batch at beta = 1 from the environment's
start, for the sweeps of the body's protocol (its registered
[`DifficultyProtocol`][torch_ising.envs.registry.DifficultyProtocol]); success = the embodiment's
``goal_reached`` (the body's, under the protocol's preset) at least once. The built-ins:
Mountain Car for 1000 sweeps from the valley, success = reaching the right end x = pi/6;
Acrobot for 5000 sweeps from the bottom, success = tip height y > 1.8. Paper: 6.1% and 3.1%.

The paper does not say how many hidden units the random controllers had, and the rate depends
on it strongly (our runs, 1000 controllers, seed 0: Mountain Car 6.4% / 3.3% / 0.8% and Acrobot
4.6% / 2.4% / 0.3% at N_h = 4 / 16 / 64; larger random networks are more often frozen by their
strong couplings). We default to N_h = 4, the size whose rates are nearest the paper's; this is
a choice read off the result, not a documented fact. ``n_hidden`` changes it.

The check after every sweep is exact: the environment advances once per sweep, so every
position it visits is seen. Sweeps run through [`torch_ising.sampler.core.Sampler`][].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from tqdm.auto import tqdm

from torch_ising.sampler.core import Chains, Sampler
from torch_ising.agents.embodied import make_embodiment
from torch_ising.envs.registry import (
    DifficultyProtocol,
    EnvSpec,
    RegistryView,
    get_env,
    registered_specs,
)
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied

__all__ = ["PROTOCOL", "DEFAULT_HIDDEN", "PAPER_RATES", "TaskDifficulty", "protocol",
           "random_controllers", "first_goal_sweep", "success_of", "task_difficulty"]

#: env -> sweeps of its protocol; env -> the paper's success rate (views of the registry)
PROTOCOL = RegistryView(lambda: {s.name: s.difficulty.sweeps for s in registered_specs()
                                 if s.difficulty is not None}, "PROTOCOL")
PAPER_RATES = RegistryView(lambda: {s.name: s.difficulty.paper_rate for s in registered_specs()
                                    if s.difficulty is not None
                                    and s.difficulty.paper_rate is not None}, "PAPER_RATES")
DEFAULT_HIDDEN = 4
PARAM_RANGE = 2.0


@dataclass(frozen=True)
class TaskDifficulty:
    """Outcome of one task-difficulty run.

    Attributes:
        env, n_hidden, sweeps, seed: the run.
        success: (n_controllers,) bool, reached the goal at least once.
        first_success: (n_controllers,) int64 sweep of the first success (-1 if never).
    """

    env: str
    n_hidden: int
    sweeps: int
    seed: int
    success: torch.Tensor
    first_success: torch.Tensor

    @property
    def rate(self) -> float:
        """Fraction of controllers that succeeded."""
        return float(self.success.double().mean())

    @property
    def stderr(self) -> float:
        """Binomial standard error of [`rate`][]."""
        p, n = self.rate, self.success.numel()
        return math.sqrt(max(p * (1 - p), 1e-12) / n)


def protocol(env: str | EnvSpec) -> DifficultyProtocol:
    """The task-difficulty protocol the body ``env`` registered (refused if it has none)."""
    spec = get_env(env)
    if spec.difficulty is None:
        raise ValueError(f"env {spec.name!r} registers no task-difficulty protocol "
                         f"(EnvSpec.difficulty)")
    return spec.difficulty


def random_controllers(n_controllers: int, n_hidden: int, generator: torch.Generator,
                       dtype: torch.dtype = torch.float64, n_sensors: int = 4,
                       n_motors: int = 2) -> IsingParams:
    """(B, N) h and (B, N, N) J uniform in [-2, 2] on the allowed entries, sensor fields 0;
    N = n_sensors + n_hidden + n_motors (a body's counts; the built-ins' 4 and 2 by default)."""
    if isinstance(n_controllers, bool) or not isinstance(n_controllers, int) or n_controllers < 1:
        raise ValueError(f"n_controllers must be an int >= 1, got {n_controllers!r}")
    return IsingParams.random(n_controllers, embodied(n_hidden, n_sensors, n_motors), generator,
                              field_scale=PARAM_RANGE, coupling_scale=PARAM_RANGE, dtype=dtype)


def first_goal_sweep(params: IsingParams, embodiment: Any, beta: float | torch.Tensor,
                     sweeps: int, generator: torch.Generator, *, backend: str = "auto",
                     progress: bool = False, desc: str = "goal") -> torch.Tensor:
    """(B,) int64: the first of ``sweeps`` sweeps after which each chain's body is at its goal
    (the embodiment's ``goal_reached``), -1 where it never is.

    ``params`` (B, N) start from random spins and the environment's random start
    ([`Chains.start`][], drawn from ``generator``); ``beta``: a float or (B,) per chain.
    Shared by the task difficulty and the agents' goal rate (``agent_runs.goal_rate``).
    """
    if isinstance(sweeps, bool) or not isinstance(sweeps, int) or sweeps < 1:
        raise ValueError(f"sweeps must be an int >= 1, got {sweeps!r}")
    if embodiment.goal_reached is None:
        raise ValueError("this body has no goal (its embodiment's goal_reached is None)")
    b = params.batch_size
    if not isinstance(beta, torch.Tensor):
        beta = torch.full((b,), float(beta), dtype=params.dtype, device=params.device)
    rec = Sampler(params, beta, embodiment=embodiment, backend=backend)
    rec.start(Chains.start(params, generator, embodiment))
    first = torch.full((b,), -1, dtype=torch.int64, device=params.device)
    for t in tqdm(range(sweeps), disable=not progress, desc=desc, leave=False, unit="sweep"):
        rec.sweep()
        hit = embodiment.goal_reached(rec.env_state) & (first < 0)
        first = torch.where(hit, t + 1, first)
    return first


def success_of(params: IsingParams, env: str, sweeps: int, generator: torch.Generator, *,
               beta: float = 1.0, backend: str = "auto", progress: bool = False
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Run controllers ``params`` (B, N) from the env's start; (success (B,), first sweep (B,)).

    Success is the embodiment's ``goal_reached`` (the body's, under its protocol's preset)
    after any of ``sweeps`` sweeps. The controllers' sensor and motor units are those of
    ``params.topology``.
    """
    spec = get_env(env)
    topo = params.topology
    emb = make_embodiment(spec, n_sensors=len(topo.group("sensors")),
                          n_hidden=len(topo.group("hidden")), preset=protocol(spec).preset,
                          n_motors=len(topo.group("motors")))
    first = first_goal_sweep(params, emb, beta, sweeps, generator, backend=backend,
                             progress=progress, desc=f"task difficulty {spec.name}")
    return first >= 0, first


def task_difficulty(env: str, n_controllers: int = 1000, n_hidden: int = DEFAULT_HIDDEN,
                    sweeps: int | None = None, seed: int = 0, backend: str = "auto",
                    progress: bool = False) -> TaskDifficulty:
    """Success rate of ``n_controllers`` random controllers (paper protocol by default).

    Deterministic given ``seed`` (controllers, then start conditions, then the sweeps' draws
    all come from one generator seeded with it).
    """
    spec = get_env(env)
    sweeps = protocol(spec).sweeps if sweeps is None else sweeps
    gen = torch.Generator().manual_seed(int(seed))
    params = random_controllers(n_controllers, n_hidden, gen, n_sensors=spec.n_sensors,
                                n_motors=spec.n_motors)
    success, first = success_of(params, spec, sweeps, gen, backend=backend, progress=progress)
    return TaskDifficulty(spec.name, int(n_hidden), int(sweeps), int(seed), success, first)
