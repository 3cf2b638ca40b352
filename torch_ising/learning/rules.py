"""Learning rules as data: what a Boltzmann-learning step moves the statistics towards.

Every rule here is Boltzmann learning, h_i += mu (m*_i - m_i) and J_ij += mu (c*_ij - c_ij) on
the topology's learnable entries (optionally clipped); rules differ only in the targets m*, c*
they derive from the measured means m and raw correlations c = <s_i s_j>, and in the fit error
they log. A rule is a small frozen object holding its data (the references, or the target
moments); [`boltzmann_update`][] applies any of them.

- [`CriticalRule`][] (the paper's, [protocol: critical learning][critical-learning]; the default):
  each unit's k-th most correlated partner gets the k-th largest of its sorted references
  (``references`` (B, N, N-1)); m* = ``m_target`` or 0.
- [`MomentMatching`][]: plain Boltzmann-machine learning to given means (B, N) and raw
  correlations (B, N, N) (e.g. a data set's moments).

A new rule is any object with ``targets(means, correlations) -> (m*, c*)`` and
``fit_error(means, correlations) -> (B,)``; [`register_learning_rule`][] names it for
configurations and the command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any
from collections.abc import Callable

import torch

import numpy as np

from torch_ising.model.params import IsingParams
from torch_ising._utils.bounds import MAX_PARAMETER
from torch_ising._utils.validation import InputError, check_float_tensor, check_shape

__all__ = ["CriticalRule", "MomentMatching", "boltzmann_update", "LEARNING_RULES",
           "register_learning_rule", "LearningDivergedError", "rank_matched_targets",
           "sorted_partner_correlations", "check_references", "fit_error", "check_positive"]


class LearningDivergedError(InputError):
    """Learning drove the parameters to NaN or inf, or past |h|, |J| = ``MAX_PARAMETER``
    (10^3; a learning rate far too large). Raised before the parameters are kept, so
    nothing diverged is written and the last checkpoint stays the last good state."""


def check_positive(name: str, value: object) -> float:
    """``value`` as a float, refused (naming ``name``) unless a finite real number > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value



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


def _batched(name: str, x: object, shape: tuple[int, ...]) -> torch.Tensor:
    """A float tensor of ``shape`` (B, ...) or of shape[1:] (shared by all B models)."""
    t = check_float_tensor(name, x)
    if t.ndim == len(shape) - 1:
        t = t.expand(shape)
    check_shape(name, t, shape)
    return t


@dataclass(frozen=True)
class CriticalRule:
    """The paper's critical rule: rank-matched targets from sorted references.

    Attributes:
        references: (B, N, N-1), row (b, i) sorted decreasing: unit i's reference values.
        m_target: (B, N) or (N,) target means; None means 0.
    """

    references: torch.Tensor
    m_target: torch.Tensor | None = None
    name = "critical"

    def targets(self, means: torch.Tensor, correlations: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(m* (B, N), c* (B, N, N)) for measured means (B, N) and correlations (B, N, N)."""
        b, n = means.shape
        refs = check_references(self.references, b, n).to(correlations.device)
        c_star = rank_matched_targets(correlations, refs)
        if self.m_target is None:
            m_star = torch.zeros_like(means)
        else:
            m_star = _batched("m_target", self.m_target, (b, n)).to(means.device, means.dtype)
        return m_star, c_star

    def fit_error(self, means: torch.Tensor, correlations: torch.Tensor) -> torch.Tensor:
        """(B,) the distance of the ranked correlations from the references
        ([`torch_ising.learning.learner.fit_error`][fit_error])."""
        return fit_error(correlations, self.references)


@dataclass(frozen=True)
class MomentMatching:
    """Plain Boltzmann-machine learning: match given means and raw correlations.

    Attributes:
        means: (B, N) or (N,) target <s_i>.
        correlations: (B, N, N) or (N, N) target raw <s_i s_j> (diagonal ignored).
    """

    means: torch.Tensor
    correlations: torch.Tensor
    name = "moment-matching"

    def __post_init__(self) -> None:
        m = check_float_tensor("means", self.means)
        c = check_float_tensor("correlations", self.correlations)
        if m.ndim not in (1, 2) or c.ndim != m.ndim + 1 or c.shape[-1] != m.shape[-1] \
                or c.shape[-2] != m.shape[-1]:
            raise ValueError(f"means (B, N) or (N,) and correlations (B, N, N) or (N, N) "
                             f"must match, got {tuple(m.shape)} and {tuple(c.shape)}")
        # exact moments may exceed 1 by round-off (a diagonal of 1 + 2e-16)
        if bool((m.abs() > 1 + 1e-9).any()) or bool((c.abs() > 1 + 1e-9).any()):
            raise ValueError("target means and correlations of +-1 spins lie in [-1, 1]")

    def targets(self, means: torch.Tensor, correlations: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """The given targets, broadcast to (B, N) and (B, N, N)."""
        b, n = means.shape
        m = _batched("means", self.means, (b, n)).to(means.device, means.dtype)
        c = _batched("correlations", self.correlations, (b, n, n)).to(means.device,
                                                                       means.dtype)
        return m, c

    def fit_error(self, means: torch.Tensor, correlations: torch.Tensor) -> torch.Tensor:
        """(B,) root mean square of c - c* over the off-diagonal pairs."""
        _, c_star = self.targets(means, correlations)
        n = means.shape[1]
        off = ~torch.eye(n, dtype=torch.bool, device=means.device)
        d = (correlations.to(c_star.dtype) - c_star)[:, off]
        return d.pow(2).mean(-1).sqrt().to(torch.float64)


#: name -> rule class, for configurations and the command line
LEARNING_RULES: dict[str, Callable[..., Any]] = {}


def register_learning_rule(name: str, rule: Callable[..., Any], *,
                           replace: bool = False) -> None:
    """Name a rule class (or factory) so configurations can refer to it."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a learning rule needs a name, got {name!r}")
    if name in LEARNING_RULES and not replace:
        raise ValueError(f"a learning rule {name!r} is registered already; pass replace=True")
    LEARNING_RULES[name] = rule


register_learning_rule(CriticalRule.name, CriticalRule)
register_learning_rule(MomentMatching.name, MomentMatching)


def boltzmann_update(params: IsingParams, means: torch.Tensor, correlations: torch.Tensor,
                     rule: Any, learning_rate: float = 0.01,
                     clip: float | None = None) -> IsingParams:
    """One Boltzmann-learning step towards ``rule``'s targets.

    Args:
        params: current B models of N units.
        means: (B, N) measured <s_i>; correlations: (B, N, N) measured raw <s_i s_j>.
        rule: a rule object (``targets(means, correlations) -> (m*, c*)``).
        learning_rate: mu > 0. clip: if given (> 0), h and J are clipped to [-clip, clip].
    Returns:
        New validated [`IsingParams`][]: h += mu (m* - m) where ``field_mask``,
        J += mu (c* - c) where ``coupling_mask``; every other entry stays 0.
    """
    b, n = params.batch_size, params.n_units
    lr = check_positive("learning_rate", learning_rate)
    if clip is not None:
        clip = check_positive("clip", clip)
    m = check_float_tensor("means", means, ndim=2)
    check_shape("means", m, (b, n))
    c = check_float_tensor("correlations", correlations, ndim=3)
    check_shape("correlations", c, (b, n, n))
    dev, work = params.device, torch.float64
    m, c = m.to(dev, work), c.to(dev, work)
    m_star, c_star = rule.targets(m, c)
    fmask = params.topology.field_mask.to(dev)
    cmask = params.topology.coupling_mask.to(dev)
    h = params.h.detach().to(work) + lr * (m_star.to(dev, work) - m) * fmask
    J = params.J.detach().to(work) + lr * (c_star.to(dev, work) - c) * cmask
    if clip is not None:
        h, J = h.clamp(-clip, clip), J.clamp(-clip, clip)
    h, J = h.to(params.dtype), J.to(params.dtype)
    finite = bool(torch.isfinite(h).all()) and bool(torch.isfinite(J).all())
    peak = max((float(t.abs().max()) for t in (h, J) if t.numel()), default=0.0)
    if finite and peak > MAX_PARAMETER:
        # Learned critical networks stay below |J| ~ 10: a parameter past the documented bound
        # is a diverging run, stopped before it is kept or written.
        raise LearningDivergedError(
            f"the learning update made |h| or |J| exceed {MAX_PARAMETER:g} (largest "
            f"{peak:.3g}) with learning rate (--learning-rate) {lr:g}: learning diverged; use "
            f"a smaller --learning-rate (the paper's is 0.01)")
    if not finite:
        # Checked here, where the cause is known, rather than left to IsingParams, whose
        # "J contains NaN or inf" would not say what went wrong or what to do.
        raise LearningDivergedError(
            f"the learning update made h or J non-finite (NaN or inf) with learning rate "
            f"(--learning-rate) "
            f"{lr:g}{'' if clip is None else f' and clip {clip:g}'} in {params.dtype}: "
            f"learning diverged; use a smaller learning rate (the paper's is 0.01)"
            + ("" if params.dtype == torch.float64 else " or float64"))
    return IsingParams(h, J, params.topology)
