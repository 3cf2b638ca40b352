"""Input checks shared by the engine: each raises an error that names the problem."""

from __future__ import annotations

import numpy as np
import torch

FLOAT_DTYPES = (torch.float32, torch.float64)


class InputError(ValueError):
    """A value given to a command or a library function was checked and refused.

    What the command line reports as bad input (one line, exit status 2), unlike an
    unexpected exception, which is a bug (exit status 1 with its traceback). A ValueError,
    so callers that catch ValueError keep working.
    """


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
    """Inverse temperatures: a positive finite scalar or a (B,) tensor; returns (B,) like
    ``like``."""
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


# --- values that come from the command line or from a user's configuration ----------------

#: Seeds are 0 .. 2^63 - 1: torch.Generator.manual_seed takes -2^63 .. 2^64 - 1 (negatives
#: wrap around), but the per-size seeds ``(seed * 1_000_003 + N) % 2^63`` are distinct for
#: distinct seeds only within [0, 2^63), so larger or negative seeds would silently repeat
#: another seed's random numbers.
MAX_SEED = 2 ** 63 - 1


def check_seed(seed: object, name: str = "seed") -> int:
    """``seed`` as an int in 0 .. 2^63 - 1; bools, non-integers and other values refused."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(seed).__name__} {seed!r}")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"{name} must be in 0 .. 2^63 - 1 = {MAX_SEED}, got {seed}")
    return int(seed)


def check_device(device: object, name: str | None = "--device") -> torch.device:
    """A device this machine has: cpu (also for None), an available cuda[:i], or an available
    mps; anything else is a ValueError that says what to use instead.

    ``name`` (the flag or argument) starts the messages; None leaves it out (argparse adds
    "argument --device:" itself).
    """
    if device is None or device == "":
        return torch.device("cpu")
    what = f"{name} {device}" if name else f"{device}"
    try:
        dev = torch.device(device)  # type: ignore[arg-type]
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"{name + ' ' if name else ''}{device!r} is not a torch device; use "
                         f"cpu, cuda or cuda:N") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            why = ("this torch build has no CUDA support" if torch.version.cuda is None
                   else "no CUDA GPU is visible (check the driver and CUDA_VISIBLE_DEVICES)")
            raise ValueError(f"{what}: CUDA is not available here ({why}); use --device cpu")
        count = torch.cuda.device_count()
        if dev.index is not None and dev.index >= count:
            raise ValueError(f"{what}: this machine has {count} CUDA device(s), numbered "
                             f"0 .. {count - 1}")
    elif dev.type == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise ValueError(f"{what}: MPS is not available here; use --device cpu")
    elif dev.type != "cpu":
        raise ValueError(f"{what}: only cpu, cuda and mps devices are supported")
    return dev


def check_clamped(clamped: torch.Tensor | None, n_units: int,
                  device: torch.device) -> torch.Tensor | None:
    """Clamped units: None or a bool (N,) mask of units that keep their current value."""
    if clamped is None:
        return None
    if not isinstance(clamped, torch.Tensor) or clamped.dtype != torch.bool:
        raise TypeError("clamped must be a bool tensor of shape (N,)")
    if clamped.shape != (n_units,):
        raise ValueError(f"clamped must have shape ({n_units},), got {tuple(clamped.shape)}")
    return clamped.to(device)


def check_n_hidden(n_hidden: object) -> int:
    """N_h: an int >= 1 (the number of hidden units of an embodied controller)."""
    if isinstance(n_hidden, bool) or not isinstance(n_hidden, (int, np.integer)):
        raise TypeError(f"n_hidden must be an int, got {type(n_hidden).__name__}")
    if n_hidden < 1:
        raise ValueError(f"n_hidden (N_h, the number of hidden units) must be >= 1, "
                         f"got {n_hidden}")
    return int(n_hidden)
