"""Checks every guarded protocol makes before it touches its output folder."""

from __future__ import annotations

import torch

from torch_ising._utils.validation import InputError
from torch_ising.sampler.registry import select_backend

__all__ = ["check_backend"]


def check_backend(name: str, rule: str, device: torch.device | str) -> None:
    """``--backend`` names a backend that implements ``rule`` (a Markov rule of
    [`torch_ising.sampler.registry`][], e.g. "glauber" or "embodied") on ``device``: refused
    now, naming the flag, rather than when the first sweep starts (after earlier work was
    done and written)."""
    try:
        select_backend(name, rule, device)
    except (ValueError, TypeError) as exc:
        raise InputError(f"--backend: {exc}") from None
