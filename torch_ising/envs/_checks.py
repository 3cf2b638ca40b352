"""Input checks shared by the batched environments (clear ValueError/TypeError messages)."""

from __future__ import annotations

import torch

__all__ = ["check_state", "check_action", "check_batch_size"]


def check_batch_size(batch_size: int) -> int:
    """Return ``batch_size`` as an int, refusing non-integers and values below 1."""
    if isinstance(batch_size, bool) or not isinstance(batch_size, int):
        raise TypeError(f"batch_size must be an int, got {type(batch_size).__name__}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    return batch_size


def check_state(state: torch.Tensor, state_dim: int, env_name: str) -> None:
    """Refuse anything but a finite floating tensor of shape (B, state_dim)."""
    if not isinstance(state, torch.Tensor):
        raise TypeError(f"{env_name} state must be a torch.Tensor, got {type(state).__name__}")
    if not state.is_floating_point():
        raise TypeError(f"{env_name} state must be floating point, got dtype {state.dtype}")
    if state.ndim != 2 or state.shape[1] != state_dim:
        raise ValueError(
            f"{env_name} state must have shape (B, {state_dim}), got {tuple(state.shape)}")
    if not bool(torch.isfinite(state).all()):
        raise ValueError(f"{env_name} state contains non-finite values (nan or inf)")


def check_action(action: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """Check an action tensor (B,) with values in {-1, 0, +1}; return it in the state's dtype."""
    if not isinstance(action, torch.Tensor):
        raise TypeError(f"action must be a torch.Tensor of shape (B,), got {type(action).__name__}")
    if action.shape != state.shape[:1]:
        raise ValueError(
            f"action must have shape ({state.shape[0]},) to match the state batch, "
            f"got {tuple(action.shape)}")
    if action.device != state.device:
        raise ValueError(f"action is on {action.device} but state is on {state.device}")
    if action.dtype == torch.bool or action.is_complex():
        raise TypeError(f"action must be an integer or float tensor, got dtype {action.dtype}")
    valid = (action == -1) | (action == 0) | (action == 1)
    if not bool(valid.all()):
        bad = action[~valid][:5].tolist()
        raise ValueError(f"action values must be in {{-1, 0, +1}}, got e.g. {bad}")
    return action.to(state.dtype)
