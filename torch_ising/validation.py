"""Input checks shared by the engine: each raises an error that names the problem."""

from __future__ import annotations

import torch

FLOAT_DTYPES = (torch.float32, torch.float64)


def check_float_tensor(name: str, x: object, ndim: int | None = None) -> torch.Tensor:
    """``x`` must be a finite float32/float64 tensor with ``ndim`` dimensions."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dtype not in FLOAT_DTYPES:
        raise TypeError(f"{name} must be float32 or float64, got {x.dtype}")
    if ndim is not None and x.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {tuple(x.shape)}")
    if not bool(torch.isfinite(x).all()):
        raise ValueError(f"{name} contains NaN or inf")
    return x


def check_shape(name: str, x: torch.Tensor, shape: tuple[int, ...]) -> None:
    """``x`` must have exactly ``shape``."""
    if tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(x.shape)}")


def check_beta(beta: object, batch: int, like: torch.Tensor) -> torch.Tensor:
    """Inverse temperatures: a positive finite scalar or a (B,) tensor; returns (B,) like ``like``."""
    b = torch.as_tensor(beta, dtype=like.dtype, device=like.device)
    if b.ndim == 0:
        b = b.expand(batch)
    if b.shape != (batch,):
        raise ValueError(f"beta must be a scalar or have shape ({batch},), got {tuple(b.shape)}")
    if not bool(torch.isfinite(b).all()):
        raise ValueError("beta contains NaN or inf")
    if bool((b <= 0).any()):
        raise ValueError(f"beta must be > 0, got min {float(b.min())}")
    return b


def check_spins(name: str, state: torch.Tensor, batch: int, n_units: int,
                like: torch.Tensor) -> None:
    """A state is (B, N), the dtype and device of the parameters, entries exactly +-1."""
    if not isinstance(state, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(state).__name__}")
    check_shape(name, state, (batch, n_units))
    if state.dtype != like.dtype:
        raise TypeError(f"{name} has dtype {state.dtype}; the parameters are {like.dtype}")
    if state.device != like.device:
        raise ValueError(f"{name} is on {state.device}; the parameters are on {like.device}")
    if not bool(((state == 1) | (state == -1)).all()):
        raise ValueError(f"{name} entries must be exactly -1 or +1")


def check_generator(generator: object, device: torch.device) -> torch.Generator:
    """A torch.Generator on the same device type as the tensors it will drive."""
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
    if torch.device(generator.device).type != torch.device(device).type:
        raise ValueError(f"generator is on {generator.device} but the tensors are on {device}")
    return generator
