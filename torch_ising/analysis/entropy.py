"""Entropy of sampled joint states: plug-in and Miller-Madow estimators with error bars.

The paper (Figs. 4-5) histograms the joint state of a group of units over a long run and plots
the plug-in entropy per unit, H/N, in nats. This module does that in torch, batched over chains
(agents x betas), on whatever device the samples live. The states are packed into codes and
counted by [`torch_ising.sampler.histograms`][] (the sampler's state counts); the estimators
here take those (B, K) zero-padded counts.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from torch_ising.sampler.histograms import check_codes, n_words_for, state_counts

__all__ = ["plugin_entropy", "miller_madow_entropy", "EntropyEstimate", "entropy_with_error",
           "entropy_per_unit", "METHODS"]

METHODS = ("plugin", "miller-madow")


def _check_counts(counts: object) -> tuple[torch.Tensor, torch.Tensor]:
    if not isinstance(counts, torch.Tensor):
        raise TypeError(f"counts must be a torch.Tensor (e.g. state_counts(codes).counts), got "
                        f"{type(counts).__name__}")
    if counts.dtype == torch.bool or counts.is_complex() or counts.ndim < 1:
        raise TypeError(f"counts must be a real (..., K) tensor, got {counts.dtype} with shape "
                        f"{tuple(counts.shape)}")
    c = counts.to(torch.float64)
    if bool((c < 0).any()) or (counts.is_floating_point() and not bool(torch.isfinite(c).all())):
        raise ValueError("counts must be finite and non-negative")
    total = c.sum(-1)
    if bool((total <= 0).any()):
        raise ValueError("every row of counts needs at least one sample (a positive total)")
    return c, total


def plugin_entropy(counts: torch.Tensor) -> torch.Tensor:
    """Plug-in (maximum-likelihood) entropy -sum p log p with p = n / T, in nats.

    Args:
        counts: (..., K) non-negative counts (zeros allowed, e.g. padding).

    Returns:
        (...,) float64. Biased low by about (K_obs - 1) / (2T) for T samples.
    """
    c, total = _check_counts(counts)
    # H = log T - sum n log n / T; xlogy(0, 0) = 0 handles empty bins and padding
    h = torch.log(total) - torch.xlogy(c, c).sum(-1) / total
    return h.clamp_min(0.0)  # round-off can leave -1e-16 for a single state


def miller_madow_entropy(counts: torch.Tensor) -> torch.Tensor:
    """Plug-in entropy plus the Miller-Madow correction (K_obs - 1) / (2T), in nats.

    Args:
        counts: (..., K) non-negative counts; K_obs is the number of nonzero entries per row.

    Returns:
        (...,) float64.
    """
    c, total = _check_counts(counts)
    k_obs = (c > 0).sum(-1).to(torch.float64)
    return plugin_entropy(counts) + (k_obs - 1) / (2 * total)


_ESTIMATORS = {"plugin": plugin_entropy, "miller-madow": miller_madow_entropy}


def _check_method(method: str) -> str:
    if method not in _ESTIMATORS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    return method


class EntropyEstimate(NamedTuple):
    """Entropy with a batch-means error bar (all float64, nats).

    Attributes:
        entropy: (B,) the estimator applied to all T samples of each chain.
        stderr: (B,) standard error: std(block estimates, ddof=1) / sqrt(n_batches).
        block_entropies: (B, n_batches) the estimator on each contiguous block.
    """

    entropy: torch.Tensor
    stderr: torch.Tensor
    block_entropies: torch.Tensor


def entropy_with_error(codes: torch.Tensor, method: str = "plugin",
                       n_batches: int = 10) -> EntropyEstimate:
    """Entropy per chain with a standard error by batch means.

    T is split into ``n_batches`` contiguous blocks of floor(T / n_batches) samples (the
    remainder joins only the full estimate). The point estimate uses all T samples, not the
    mean of the blocks, because each block has n_batches times fewer samples and so a larger
    bias. The estimator's variance scales as 1/T, so the sd of one block estimate is about
    sqrt(n_batches) times that of the full one: stderr = sd(blocks) / sqrt(n_batches).
    Contiguous blocks keep the error bar honest for autocorrelated (Glauber) samples as long
    as a block is much longer than the autocorrelation time. The stderr covers fluctuations
    only, not the bias.

    Args:
        codes: (B, T, n_words) int64 codes from
            [`pack_states`][torch_ising.sampler.histograms.pack_states].
        method: "plugin" or "miller-madow".
        n_batches: number of blocks, >= 2 and <= T.

    Returns:
        [`EntropyEstimate`][] of (B,), (B,), (B, n_batches) float64 tensors.
    """
    estimator = _ESTIMATORS[_check_method(method)]
    check_codes(codes, "codes", ndim=3)
    b, t, w = codes.shape
    if isinstance(n_batches, bool) or not isinstance(n_batches, int) or n_batches < 2:
        raise ValueError(f"n_batches must be an int >= 2, got {n_batches!r}")
    if t < n_batches:
        raise ValueError(f"codes has T={t} samples, fewer than n_batches={n_batches}")
    full = estimator(state_counts(codes).counts)
    length = t // n_batches
    blocks = codes[:, :length * n_batches].reshape(b * n_batches, length, w)
    per_block = estimator(state_counts(blocks).counts).reshape(b, n_batches)
    stderr = per_block.std(1, correction=1) / math.sqrt(n_batches)
    return EntropyEstimate(full, stderr, per_block)


def entropy_per_unit(entropy: torch.Tensor, n_units: int) -> torch.Tensor:
    """H / N, as the paper plots: (...,) entropy of N units -> (...,) entropy per unit."""
    n_words_for(n_units)  # same checks: a positive int
    return entropy / n_units
