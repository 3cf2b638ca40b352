"""Fully visible Boltzmann machines (Ising models) fitted to binary data.

Data come as {0, 1} states x (S, N) (as for the RBM) and are modelled in the library's +-1
form, s = 2 x - 1, by a
[`BoltzmannMachine`][torch_ising.machines.boltzmann_machine.BoltzmannMachine]
over ``fully_connected(N)`` (or any topology): P(s) = exp(-E(s)) / Z,
E(s) = -sum_i h_i s_i - sum_{i<j} J_ij s_i s_j.

- [`fit_exact_likelihood`][]: maximum likelihood with the exact log Z (enumeration of 2^N
  states, N <= 20) and autograd. The data enter only through their moments <s_i> and
  <s_i s_j>, computed once: -log L / S = <E>_data + log Z.
- [`fit_pseudo_likelihood`][]: maximises the pseudo-likelihood
  sum_i log P(s_i | s_-i) = sum_i log sigmoid(2 s_i H_i), H_i = h_i + sum_j J_ij s_j, for any N
  (consistent: it recovers the true parameters as S grows, Besag 1975).

Both take any ``torch.optim`` optimizer (default Adam) and an L2 penalty on the couplings.
Moment matching by sampling (the negative phase from chains) is
[`torch_ising.learning.learner`][] territory and the Boltzmann machine's ``sample``.
"""

from __future__ import annotations

from typing import NamedTuple
from collections.abc import Callable

import numpy as np
import torch

from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.model.exact import MAX_EXACT_UNITS
from torch_ising.model.topology import Topology, fully_connected

__all__ = ["FullyVisibleFit", "fit_exact_likelihood", "fit_pseudo_likelihood",
           "ising_pseudo_log_likelihood", "spins_of"]

OptimizerFactory = Callable[[list], torch.optim.Optimizer]


class FullyVisibleFit(NamedTuple):
    """model: the fitted BoltzmannMachine (B = 1); losses: (steps,) the objective per step
    (negative mean log-likelihood or pseudo-log-likelihood per sample, with the penalty)."""

    model: BoltzmannMachine
    losses: np.ndarray


def spins_of(data: object, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """{0, 1} data (S, N) (tensor or numpy) -> +-1 spins (S, N) of ``dtype``."""
    if isinstance(data, np.ndarray):
        data = torch.from_numpy(data)
    if not isinstance(data, torch.Tensor) or data.ndim != 2 or data.shape[0] < 1:
        raise ValueError(f"data must be a (S, N) tensor or array of {{0, 1}} states, got "
                         f"{tuple(getattr(data, 'shape', ()))}")
    x = data.to(dtype)
    if not bool(((x == 0) | (x == 1)).all()):
        raise ValueError("data entries must be 0 or 1 (convert +-1 spins with (s + 1) / 2)")
    return 2 * x - 1


def ising_pseudo_log_likelihood(fields: torch.Tensor, couplings: torch.Tensor,
                                spins: torch.Tensor) -> torch.Tensor:
    """sum_i log P(s_i | s_-i) (S,) of spins (S, N) under fields (N,), couplings (N, N)
    (symmetric, zero diagonal); differentiable in the parameters."""
    H = fields + spins @ couplings
    return torch.nn.functional.logsigmoid(2 * spins * H).sum(1)


def _setup(data, topology, dtype, optimizer, learning_rate):
    s = spins_of(data, dtype)
    n = s.shape[1]
    topology = fully_connected(n) if topology is None else topology
    if not isinstance(topology, Topology) or topology.n_units != n:
        raise ValueError(f"topology must be a Topology of {n} units (the data's width)")
    model = BoltzmannMachine(topology, 1, dtype=dtype, device=s.device)
    params = list(model.parameters())
    opt = torch.optim.Adam(params, lr=learning_rate) if optimizer is None else optimizer(params)
    if not isinstance(opt, torch.optim.Optimizer):
        raise TypeError("optimizer must be a callable params -> torch.optim.Optimizer")
    return s, model, opt


def _check_common(steps: int, l2: float) -> None:
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"steps must be an int >= 1, got {steps!r}")
    if isinstance(l2, bool) or not isinstance(l2, (int, float)) or not l2 >= 0:
        raise ValueError(f"l2 must be a number >= 0, got {l2!r}")


def _run(opt: torch.optim.Optimizer, closure: Callable[[], torch.Tensor],
         steps: int) -> np.ndarray:
    losses = []
    for _ in range(steps):
        def step_closure():
            opt.zero_grad()
            loss = closure()
            loss.backward()
            return loss
        loss = opt.step(step_closure)  # closures serve L-BFGS as well as Adam
        losses.append(float(torch.as_tensor(loss).detach()))
    return np.asarray(losses)


def fit_exact_likelihood(data: object, *, steps: int = 300, learning_rate: float = 0.05,
                         l2: float = 0.0, optimizer: OptimizerFactory | None = None,
                         topology: Topology | None = None,
                         dtype: torch.dtype = torch.float64) -> FullyVisibleFit:
    """Maximum likelihood, exact: minimise <E>_data + log Z + l2 * sum_{i<j} J_ij^2.

    Args:
        data: (S, N) {0, 1} states, N <= 20.
        steps: optimizer steps (full batch).
        learning_rate: Adam's rate (the default optimizer).
        l2: penalty on the couplings (0: plain maximum likelihood).
        optimizer: callable params -> optimizer (e.g. ``lambda p: torch.optim.LBFGS(p)``).
        topology: which couplings exist (default fully connected).
    """
    _check_common(steps, l2)
    s, model, opt = _setup(data, topology, dtype, optimizer, learning_rate)
    if s.shape[1] > MAX_EXACT_UNITS:
        raise ValueError(f"exact likelihood enumerates 2^N states; N = {s.shape[1]} exceeds "
                         f"{MAX_EXACT_UNITS} (use fit_pseudo_likelihood)")
    m = s.mean(0)
    c = (s.t() @ s) / s.shape[0]

    def objective() -> torch.Tensor:
        J = model.couplings()[0]
        mean_energy = -(model.fields()[0] @ m) - 0.5 * (J * c).sum()
        return mean_energy + model.log_partition()[0] + l2 * 0.5 * (J ** 2).sum()

    return FullyVisibleFit(model, _run(opt, objective, steps))


def fit_pseudo_likelihood(data: object, *, steps: int = 300, learning_rate: float = 0.05,
                          l2: float = 0.0, optimizer: OptimizerFactory | None = None,
                          topology: Topology | None = None,
                          dtype: torch.dtype = torch.float64) -> FullyVisibleFit:
    """Maximum pseudo-likelihood: minimise -mean_s sum_i log P(s_i | s_-i) +
    l2 * sum_{i<j} J_ij^2, full batch, any N (cost S N^2 per step)."""
    _check_common(steps, l2)
    s, model, opt = _setup(data, topology, dtype, optimizer, learning_rate)

    def objective() -> torch.Tensor:
        J = model.couplings()[0]
        pll = ising_pseudo_log_likelihood(model.fields()[0], J, s).mean()
        return -pll + l2 * 0.5 * (J ** 2).sum()

    return FullyVisibleFit(model, _run(opt, objective, steps))
