"""Critical learning (SPEC 3): fit each unit's ranked correlations to reference values.

Each of B networks has, per unit i, N-1 reference values sorted in decreasing order (drawn
once from the lattice distribution P(c)). One learning step measures the means m_i and raw
correlations c_ij = <s_i s_j> of the current parameters, gives unit i's k-th most correlated
partner the k-th largest reference value (target c*_ij, then symmetrised), and moves
h_i += mu (m*_i - m_i), J_ij += mu (c*_ij - c_ij) on the learnable entries only.

The pieces are batched over B networks and take the topology's masks, so the same rule serves
the isolated networks (fully connected) and the embodied agents (sensor fields fixed, some
pairs forbidden). :class:`CriticalLearner` runs the steps on a persistent Glauber chain (the
paper's estimator) or, for small N, on exact enumeration (a noise-free variant of the rule
that the paper does not use; it is for tests and quick checks).
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from .exact import MAX_EXACT_UNITS, exact_statistics
from .glauber import random_state
from .recorders import Moments, Recording
from .sampler import Chains, run
from .params import IsingParams
from .topology import fully_connected
from .validation import check_float_tensor, check_shape, check_spins

__all__ = ["rank_matched_targets", "critical_learning_update", "fit_error", "check_references",
           "sorted_partner_correlations", "CriticalLearner", "learn_critical", "size_seed",
           "LearningDivergedError"]


def _off_diagonal(n: int, device: torch.device) -> torch.Tensor:
    return ~torch.eye(n, dtype=torch.bool, device=device)


def check_references(references: object, batch_size: int, n_units: int) -> torch.Tensor:
    """References must be a finite (B, N, N-1) float tensor with every value in [-1, 1]."""
    ref = check_float_tensor("references", references, ndim=3)
    if n_units < 2:
        raise ValueError(f"critical learning needs N >= 2 units, got N = {n_units}")
    if tuple(ref.shape) != (batch_size, n_units, n_units - 1):
        raise ValueError(f"references must have shape (B, N, N-1) = "
                         f"{(batch_size, n_units, n_units - 1)} (one value per partner of each "
                         f"unit), got {tuple(ref.shape)}")
    if bool((ref.abs() > 1).any()):
        raise ValueError(f"references must lie in [-1, 1] (they are correlations of +-1 spins); "
                         f"got min {float(ref.min()):.4g}, max {float(ref.max()):.4g}")
    return ref


def _check_correlations(correlations: object) -> torch.Tensor:
    c = check_float_tensor("correlations", correlations, ndim=3)
    if c.shape[1] != c.shape[2]:
        raise ValueError(f"correlations must have shape (B, N, N), got {tuple(c.shape)}")
    return c


def sorted_partner_correlations(correlations: torch.Tensor) -> torch.Tensor:
    """Each unit's correlations with its N-1 partners, sorted decreasing.

    Shapes: (B, N, N) -> (B, N, N-1); the diagonal is left out.
    """
    c = _check_correlations(correlations)
    b, n, _ = c.shape
    off = c[:, _off_diagonal(n, c.device)].reshape(b, n, n - 1)
    return off.sort(dim=-1, descending=True).values


def rank_matched_targets(correlations: torch.Tensor, references: torch.Tensor) -> torch.Tensor:
    """Target correlations c* (B, N, N) from measured ones and sorted references.

    Args:
        correlations: (B, N, N) measured raw correlations <s_i s_j> (diagonal ignored).
        references: (B, N, N-1), row (b, i) sorted decreasing: unit i's reference values.
    Returns:
        (B, N, N) symmetric targets, zero diagonal: for each unit i, the partner j with the
        k-th largest c_ij (over all j != i, whatever the topology allows) gets the k-th
        largest reference of unit i; then c* <- (c* + c*^T) / 2. Ties in c are broken by
        partner index (stable sort), so the result is deterministic.
    """
    c = _check_correlations(correlations)
    b, n, _ = c.shape
    ref = check_references(references, b, n).to(device=c.device, dtype=c.dtype)
    off = _off_diagonal(n, c.device)
    c_off = c[:, off].reshape(b, n, n - 1)          # row i: partners j != i in increasing j
    rank = c_off.argsort(dim=-1, descending=True, stable=True)
    target_off = torch.empty_like(c_off).scatter_(-1, rank, ref)
    target = torch.zeros_like(c)
    target[:, off] = target_off.reshape(b, n * (n - 1))
    return 0.5 * (target + target.transpose(1, 2))


class LearningDivergedError(ValueError):
    """Learning drove the parameters to NaN or inf (a learning rate far too large)."""


def critical_learning_update(params: IsingParams, means: torch.Tensor,
                             correlations: torch.Tensor, references: torch.Tensor,
                             m_target: torch.Tensor | None = None, learning_rate: float = 0.01,
                             clip: float | None = None) -> IsingParams:
    """One step of the rule: new parameters from measured statistics.

    Args:
        params: current B models of N units.
        means: (B, N) measured <s_i>.
        correlations: (B, N, N) measured raw <s_i s_j>.
        references: (B, N, N-1) sorted reference values per unit.
        m_target: (B, N) or (N,) target means m*; None means 0.
        learning_rate: mu > 0.
        clip: if given (> 0), h and J are clipped to [-clip, clip] after the update.
    Returns:
        New validated :class:`IsingParams`: h += mu (m* - m) where ``field_mask``,
        J += mu (c* - c) where ``coupling_mask``; every other entry stays 0.
    """
    b, n = params.batch_size, params.n_units
    lr = _check_positive("learning_rate", learning_rate)
    if clip is not None:
        clip = _check_positive("clip", clip)
    m = check_float_tensor("means", means, ndim=2)
    check_shape("means", m, (b, n))
    c = _check_correlations(correlations)
    check_shape("correlations", c, (b, n, n))
    dev, work = params.device, torch.float64
    m, c = m.to(dev, work), c.to(dev, work)
    if m_target is None:
        m_star = torch.zeros(b, n, dtype=work, device=dev)
    else:
        m_star = check_float_tensor("m_target", m_target).to(dev, work)
        if m_star.ndim == 1:
            m_star = m_star.expand(b, n)
        check_shape("m_target", m_star, (b, n))
    c_star = rank_matched_targets(c, check_references(references, b, n).to(dev))
    fmask = params.topology.field_mask.to(dev)
    cmask = params.topology.coupling_mask.to(dev)
    h = params.h.to(work) + lr * (m_star - m) * fmask
    J = params.J.to(work) + lr * (c_star - c) * cmask
    if clip is not None:
        h, J = h.clamp(-clip, clip), J.clamp(-clip, clip)
    h, J = h.to(params.dtype), J.to(params.dtype)
    if not (bool(torch.isfinite(h).all()) and bool(torch.isfinite(J).all())):
        # Checked here, where the cause is known, rather than left to IsingParams, whose
        # "J contains NaN or inf" would not say what went wrong or what to do.
        raise LearningDivergedError(
            f"the learning update made h or J non-finite (NaN or inf) with learning rate "
            f"{lr:g}{'' if clip is None else f' and clip {clip:g}'} in {params.dtype}: "
            f"learning diverged; use a smaller learning rate (the paper's is 0.01)"
            + ("" if params.dtype == torch.float64 else " or float64"))
    return IsingParams(h, J, params.topology)


def fit_error(correlations: torch.Tensor, references: torch.Tensor,
              mask: torch.Tensor | None = None) -> torch.Tensor:
    """How far each network's ranked correlations are from its references, (B,).

    For unit i, sort c_ij over its N-1 partners in decreasing order and compare entry by entry
    with the sorted references of unit i: error_i = mean_k |sorted(c_i)_k - ref_ik|. The
    result is the mean of error_i over the units (those where ``mask``, an (N,) bool, is True;
    all units when None). It is 0 exactly when every unit's correlation profile matches its
    references, which is what the rule's fixed point asks for (before symmetrisation).
    """
    c = _check_correlations(correlations)
    b, n, _ = c.shape
    ref = check_references(references, b, n).to(device=c.device, dtype=torch.float64)
    per_unit = (sorted_partner_correlations(c).to(torch.float64) - ref).abs().mean(-1)  # (B, N)
    if mask is None:
        return per_unit.mean(-1)
    mask = torch.as_tensor(mask, device=c.device)
    if mask.dtype != torch.bool or mask.shape != (n,):
        raise ValueError(f"mask must be a bool tensor of shape ({n},), got {mask.dtype} "
                         f"{tuple(mask.shape)}")
    if not bool(mask.any()):
        raise ValueError("mask selects no unit")
    return per_unit[:, mask].mean(-1)


def _check_positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value


def _check_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


class CriticalLearner:
    """B networks learning by the critical rule, one :meth:`step` at a time.

    Args:
        params: starting models (B, N) (the paper starts from h = J = 0).
        references: (B, N, N-1) sorted reference values per unit.
        m_target: (B, N) or (N,) target means; None means 0.
        learning_rate: mu (paper: 0.01).
        clip: optional bound on |h|, |J| after each update (isolated networks: None).
        sweeps_per_step: sweeps of the persistent chain per step (paper: 1000 * N); ignored
            when ``exact``.
        exact: use exact enumeration (N <= 20) instead of sampling: a noise-free variant.
        beta: inverse temperature of the chains (1 in the paper).
        generator: torch.Generator on the params' device (drives the chain).
        state: (B, N) chain state to carry on from; random when None.
        backend: sweep backend for :func:`~torch_ising.sampler.run` (``"auto"``).

    The chain is never reset: each step's samples start where the previous step ended, as in
    the paper. ``step_count`` counts the steps done; :attr:`last_means` and
    :attr:`last_correlations` hold the most recent measurement.
    """

    def __init__(self, params: IsingParams, references: torch.Tensor, *,
                 m_target: torch.Tensor | None = None, learning_rate: float = 0.01,
                 clip: float | None = None, sweeps_per_step: int | None = None,
                 exact: bool = False, beta: float = 1.0,
                 generator: torch.Generator | None = None, state: torch.Tensor | None = None,
                 backend: str = "auto") -> None:
        b, n = params.batch_size, params.n_units
        self.references = check_references(references, b, n).to(params.device, params.dtype)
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
        return recording.statistics.means, recording.statistics.correlations

    def step(self) -> torch.Tensor:
        """Measure, update the parameters; returns the fit error (B,) of this measurement."""
        means, corr = self.measure()
        err = fit_error(corr, self.references)
        try:
            self.params = critical_learning_update(self.params, means, corr, self.references,
                                                   self.m_target, self.learning_rate, self.clip)
        except LearningDivergedError as exc:
            raise LearningDivergedError(f"step {self.step_count + 1}: {exc}") from None
        self.last_means, self.last_correlations = means, corr
        self.step_count += 1
        return err

    def run(self, n_steps: int, progress: bool = False,
            callback: Callable[["CriticalLearner", torch.Tensor], None] | None = None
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
        out[n] = (learner.params, learner.references, errors)
    return out


def size_seed(seed: int, n_units: int) -> int:
    """The generator seed of size N in a run with ``seed`` (distinct per size)."""
    return (int(seed) * 1_000_003 + int(n_units)) % (2 ** 63)
