"""Critical learning ([protocol: critical learning][critical-learning]): fit each unit's ranked
correlations to reference values.

Each of B networks has, per unit i, N-1 reference values sorted in decreasing order (drawn
once from the lattice distribution P(c)). One learning step measures the means m_i and raw
correlations c_ij = <s_i s_j> of the current parameters, gives unit i's k-th most correlated
partner the k-th largest reference value (target c*_ij, then symmetrised), and moves
h_i += mu (m*_i - m_i), J_ij += mu (c*_ij - c_ij) on the learnable entries only.

The pieces are batched over B networks and take the topology's masks, so the same rule serves
the isolated networks (fully connected) and the embodied agents (sensor fields fixed, some
pairs forbidden). [`CriticalLearner`][] runs the steps on a persistent Glauber chain (the
paper's estimator) or, for small N, on exact enumeration (a noise-free variant of the rule
that the paper does not use; it is for tests and quick checks).
"""

from __future__ import annotations

from typing import Any
from collections.abc import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising.model.exact import MAX_EXACT_UNITS, exact_statistics
from torch_ising.learning.rules import (
    CriticalRule,
    LearningDivergedError,
    boltzmann_update,
    check_positive as _check_positive,
    check_references,
    fit_error,
    rank_matched_targets,
    sorted_partner_correlations,
)
from torch_ising.sampler.rules.glauber import random_state
from torch_ising.sampler.recorders import Moments, Recording
from torch_ising.sampler.core import Chains, run
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected
from torch_ising._utils.validation import check_spins

__all__ = ["rank_matched_targets", "fit_error", "check_references",
           "sorted_partner_correlations", "CriticalLearner", "learn_critical", "size_seed",
           "LearningDivergedError"]


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


class CriticalLearner:
    """B networks learning by a Boltzmann-learning rule (the paper's critical rule by
    default), one [`step`][] at a time.

    Args:
        params: starting models (B, N) (the paper starts from h = J = 0).
        references: (B, N, N-1) sorted reference values per unit (for the critical rule).
        m_target: (B, N) or (N,) target means of the critical rule; None means 0.
        rule: a learning rule ([`torch_ising.learning.rules`][], e.g.
            ``MomentMatching(means, correlations)``) instead of the critical rule; then
            ``references`` and ``m_target`` are not used and may be None.
        learning_rate: mu (paper: 0.01).
        clip: optional bound on |h|, |J| after each update (isolated networks: None).
        sweeps_per_step: sweeps of the persistent chain per step (paper: 1000 * N); ignored
            when ``exact``.
        exact: use exact enumeration (N <= 20) instead of sampling: a noise-free variant.
        beta: inverse temperature of the chains (1 in the paper).
        generator: torch.Generator on the params' device (drives the chain).
        state: (B, N) chain state to carry on from; random when None.
        backend: sweep backend for [`run`][torch_ising.sampler.core.run] (``"auto"``).

    The chain is never reset: each step's samples start where the previous step ended, as in
    the paper. ``step_count`` counts the steps done; [`last_means`][] and
    [`last_correlations`][] hold the most recent measurement.
    """

    def __init__(self, params: IsingParams, references: torch.Tensor | None = None, *,
                 m_target: torch.Tensor | None = None, rule: Any = None,
                 learning_rate: float = 0.01,
                 clip: float | None = None, sweeps_per_step: int | None = None,
                 exact: bool = False, beta: float = 1.0,
                 generator: torch.Generator | None = None, state: torch.Tensor | None = None,
                 backend: str = "auto") -> None:
        b, n = params.batch_size, params.n_units
        if rule is None:
            if references is None:
                raise ValueError("the critical rule needs references (B, N, N-1); pass "
                                 "references=... or another rule=...")
            references = check_references(references, b, n).to(params.device, params.dtype)
            rule = CriticalRule(references, m_target)
        elif not (callable(getattr(rule, "targets", None))
                  and callable(getattr(rule, "fit_error", None))):
            raise TypeError(f"rule must have targets() and fit_error() (see "
                            f"torch_ising.learning.rules), got {type(rule).__name__}")
        self.rule = rule
        self.references = getattr(rule, "references", None)
        self.learning_rate = _check_positive("learning_rate", learning_rate)
        self.clip = None if clip is None else _check_positive("clip", clip)
        self.beta = _check_positive("beta", beta)
        self.m_target = m_target
        self.exact = bool(exact)
        if self.exact and n > MAX_EXACT_UNITS:
            raise ValueError(f"exact learning enumerates 2^N states; N = {n} exceeds the limit "
                             f"{MAX_EXACT_UNITS}")
        if not self.exact:
            if sweeps_per_step is None:
                sweeps_per_step = 1000 * n
            self.sweeps_per_step = _check_int("sweeps_per_step", sweeps_per_step, 1)
        else:
            self.sweeps_per_step = 0
        if generator is None:
            generator = torch.Generator(device=params.device).manual_seed(0)
        self.generator, self.backend = generator, backend
        if state is None:
            state = random_state(b, n, generator, params.dtype)
        check_spins("state", state, b, n, params.h)
        self.params, self.state = params, state
        self.step_count = 0
        self.last_means: torch.Tensor | None = None
        self.last_correlations: torch.Tensor | None = None

    def measure(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Means (B, N) and raw correlations (B, N, N) of the current parameters (float64).

        Sampling advances the persistent chain by ``sweeps_per_step`` sweeps.
        """
        if self.exact:
            ex = exact_statistics(self.params, self.beta)
            return ex.means, ex.correlations
        recording = Recording.of([Moments()], self.params.batch_size, self.params.n_units,
                                 self.state.device)
        self.state = run(Chains(self.state, self.generator), self.params, self.beta,
                         self.sweeps_per_step, recording=recording, backend=self.backend).spins
        stats = recording.statistics
        assert stats is not None  # a Moments recorder always has its statistics
        return stats.means, stats.correlations

    def step(self) -> torch.Tensor:
        """Measure, update the parameters; returns the fit error (B,) of this measurement."""
        means, corr = self.measure()
        err = self.rule.fit_error(means, corr)
        try:
            self.params = boltzmann_update(self.params, means, corr, self.rule,
                                           self.learning_rate, self.clip)
        except LearningDivergedError as exc:
            raise LearningDivergedError(f"step {self.step_count + 1}: {exc}") from None
        self.last_means, self.last_correlations = means, corr
        self.step_count += 1
        return err

    def run(self, n_steps: int, progress: bool = False,
            callback: Callable[[CriticalLearner, torch.Tensor], None] | None = None
            ) -> torch.Tensor:
        """Run ``n_steps`` steps; returns the fit errors (n_steps, B).

        ``callback(learner, error)`` is called after every step (e.g. to checkpoint).
        """
        n_steps = _check_int("n_steps", n_steps, 0)
        errors = []
        for _ in tqdm(range(n_steps), disable=not progress, desc=f"learn N={self.params.n_units}",
                      leave=False):
            errors.append(self.step())
            if callback is not None:
                callback(self, errors[-1])
        if not errors:
            return torch.zeros(0, self.params.batch_size, dtype=torch.float64)
        return torch.stack(errors)


def learn_critical(sizes: list[int], n_networks: int, n_steps: int,
                   references: Callable[[int, torch.Generator], torch.Tensor], *,
                   sweeps_per_unit: int = 1000, exact: bool = False, seed: int = 0,
                   learning_rate: float = 0.01, dtype: torch.dtype = torch.float64,
                   device: torch.device | str | None = None, backend: str = "auto",
                   progress: bool = False) -> dict[int, tuple[IsingParams, torch.Tensor,
                                                              torch.Tensor]]:
    """Isolated networks (paper Fig. 2): ``n_networks`` fully connected networks per size.

    Sizes differ in N, so each size is its own batch (a loop over sizes). For size N,
    ``references(N, generator)`` must return the (n_networks, N, N-1) sorted references (e.g.
    ``ReferenceCorrelations.sample_sorted``); the generator is seeded from (seed, N), so
    a size's result does not depend on which other sizes are run.

    Returns: N -> (learned params (n_networks, N), references (n_networks, N, N-1),
    fit errors (n_steps, n_networks)).
    """
    sizes = [_check_int("sizes", n, 2) for n in sizes]
    n_networks = _check_int("n_networks", n_networks, 1)
    out = {}
    for n in sizes:
        gen = torch.Generator(device=device or "cpu").manual_seed(size_seed(seed, n))
        ref = references(n, gen).to(device=device, dtype=dtype)
        params = IsingParams.zeros(n_networks, fully_connected(n), dtype, device)
        learner = CriticalLearner(params, ref, learning_rate=learning_rate,
                                  sweeps_per_step=sweeps_per_unit * n, exact=exact,
                                  generator=gen, backend=backend)
        errors = learner.run(n_steps, progress=progress)
        assert learner.references is not None  # the critical rule keeps its references
        out[n] = (learner.params, learner.references, errors)
    return out


def size_seed(seed: int, n_units: int) -> int:
    """The generator seed of size N in a run with ``seed`` (distinct per size)."""
    return (int(seed) * 1_000_003 + int(n_units)) % (2 ** 63)
