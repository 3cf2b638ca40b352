"""Task difficulty (paper Methods, SPEC 5): how often random controllers reach the top.

``n_controllers`` controllers with h, J uniform in [-2, 2] on the allowed entries (sensor
fields 0; :meth:`IsingParams.random`) run as one batch at beta = 1 from the environment's
start: Mountain Car for 1000 sweeps from the valley, success = reaching the right end
x = pi/6 at least once; Acrobot for 5000 sweeps from the bottom, success = tip height
y > 1.8 at least once (``envs.<env>.goal_reached`` of the paper preset). Paper: 6.1% and 3.1%.

The paper does not say how many hidden units the random controllers had, and the rate depends
on it strongly (our runs, 1000 controllers, seed 0: Mountain Car 6.4% / 3.3% / 0.8% and Acrobot
4.6% / 2.4% / 0.3% at N_h = 4 / 16 / 64; larger random networks are more often frozen by their
strong couplings). We default to N_h = 4, the size whose rates are nearest the paper's; this is
a choice read off the result, not a documented fact. ``n_hidden`` changes it.

The check after every sweep is exact: the environment advances once per sweep, so every
position it visits is seen. Sweeps run through :class:`torch_ising.analysis.beta_sweep.SweepRecorder`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tqdm.auto import tqdm

from torch_ising.analysis.beta_sweep import SweepRecorder
from torch_ising.agents import ENVIRONMENTS, _env_name, env_params, make_embodiment
from torch_ising.params import IsingParams
from torch_ising.topology import embodied

__all__ = ["PROTOCOL", "DEFAULT_HIDDEN", "PAPER_RATES", "TaskDifficulty", "random_controllers",
           "success_of", "task_difficulty"]

#: env -> sweeps of the paper's protocol
PROTOCOL = {"mountain-car": 1000, "acrobot": 5000}
PAPER_RATES = {"mountain-car": 0.061, "acrobot": 0.031}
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
        """Binomial standard error of :attr:`rate`."""
        p, n = self.rate, self.success.numel()
        return math.sqrt(max(p * (1 - p), 1e-12) / n)


def random_controllers(n_controllers: int, n_hidden: int, generator: torch.Generator,
                       dtype: torch.dtype = torch.float64) -> IsingParams:
    """(B, N) h and (B, N, N) J uniform in [-2, 2] on the allowed entries, sensor fields 0."""
    if isinstance(n_controllers, bool) or not isinstance(n_controllers, int) or n_controllers < 1:
        raise ValueError(f"n_controllers must be an int >= 1, got {n_controllers!r}")
    return IsingParams.random(n_controllers, embodied(n_hidden), generator,
                              field_scale=PARAM_RANGE, coupling_scale=PARAM_RANGE, dtype=dtype)


def success_of(params: IsingParams, env: str, sweeps: int, generator: torch.Generator, *,
               beta: float = 1.0, backend: str = "auto", progress: bool = False
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """Run controllers ``params`` (B, N) from the env's start; (success (B,), first sweep (B,)).

    Success is ``envs.<env>.goal_reached`` of the paper preset after any of ``sweeps`` sweeps.
    """
    key = _env_name(env)
    if isinstance(sweeps, bool) or not isinstance(sweeps, int) or sweeps < 1:
        raise ValueError(f"sweeps must be an int >= 1, got {sweeps!r}")
    n_hidden = params.n_units - 6
    module = ENVIRONMENTS[key][0]
    p_env = env_params(key, "paper")
    emb = make_embodiment(key, n_hidden=n_hidden, preset="paper")
    b = params.batch_size
    beta_t = torch.full((b,), float(beta), dtype=params.dtype, device=params.device)
    rec = SweepRecorder(params, beta_t, emb, generator, backend=backend)
    rec.reset()
    first = torch.full((b,), -1, dtype=torch.int64, device=params.device)
    for t in tqdm(range(sweeps), disable=not progress, desc=f"task difficulty {key}",
                  leave=False, unit="sweep"):
        rec.sweep()
        hit = module.goal_reached(rec.env_state, p_env) & (first < 0)
        first = torch.where(hit, t + 1, first)
    return first >= 0, first


def task_difficulty(env: str, n_controllers: int = 1000, n_hidden: int = DEFAULT_HIDDEN,
                    sweeps: int | None = None, seed: int = 0, backend: str = "auto",
                    progress: bool = False) -> TaskDifficulty:
    """Success rate of ``n_controllers`` random controllers (paper protocol by default).

    Deterministic given ``seed`` (controllers, then start conditions, then the sweeps' draws
    all come from one generator seeded with it).
    """
    key = _env_name(env)
    sweeps = PROTOCOL[key] if sweeps is None else sweeps
    gen = torch.Generator().manual_seed(int(seed))
    params = random_controllers(n_controllers, n_hidden, gen)
    success, first = success_of(params, key, sweeps, gen, backend=backend, progress=progress)
    return TaskDifficulty(key, int(n_hidden), int(sweeps), int(seed), success, first)
