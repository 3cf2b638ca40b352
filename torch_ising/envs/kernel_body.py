"""The compiled form of a user's body: scalar per-chain functions the numba kernel fuses.

A registered body ([`EnvSpec`][torch_ising.envs.registry.EnvSpec]) runs on the eager torch path
from its batched module functions. Give it a ``kernel=KernelBody(step, sense, height)`` and the
``"numba"`` backend (and the kernel sessions of beta sweeps and Zipf counts) runs it inside the
fused sweep instead, at built-in speed. The three functions work on ONE chain, on float64
scalars and 1-D arrays, and must be numba-compilable in nopython mode (plain Python functions
are compiled with ``numba.njit`` on first use; already ``@njit``-decorated ones are used as they
are):

    def step(state, action, p):      # state: float64[:] (D,), advanced IN PLACE; returns None
        ...                          # action: float64 in {-1.0, 0.0, +1.0} (decoded motors)
    def sense(state, p, out):        # out: float64[:] (n_sensors,), written with the sensor
        ...                          #   inputs I (+-1 for binary sensors); returns None
    def height(state, p):            # -> float64, the behavioural quantity (paper's y)
        ...

``p`` is float64[:] (P,): the preset's constants packed by ``pack(params) -> np.ndarray``
(default [`pack_params`][]: every int, float and bool field of the params dataclass, in
declaration order, as float64; strings such as ``speed_coding`` are skipped). Motors are decoded
by the library's rule (mean of the motor spins rounded to {-1, 0, +1}, ties to even,
``envs.coding.decode_motors``); a body whose module has its own ``act`` must agree with it on
every motor pattern to run compiled.

Before running compiled, the backend checks these functions against the body's torch ones on a
few states (sensor inputs exactly, one step for each action and the height to 1e-9); a body
whose compiled form disagrees runs on the eager path under ``backend="auto"`` and is refused by
an explicit ``backend="numba"``. The kernel is generated from the library's own chain code with
these three calls in place of the built-in physics, compiled once per KernelBody per process
(a few seconds; numba cannot cache generated code on disk), so the compiled trajectory equals
the eager one given the same random draws (``numba_embodied_sweeps_with_randomness``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any
from collections.abc import Callable

import numpy as np

__all__ = ["KernelBody", "pack_params"]


def pack_params(params: Any) -> np.ndarray:
    """Float64 (P,) of the int, float and bool fields of a params dataclass, in declaration
    order (strings and other types are skipped): the ``p`` the kernel functions receive."""
    if not dataclasses.is_dataclass(params):
        raise TypeError(f"pack_params needs a dataclass of constants, got "
                        f"{type(params).__name__}; give KernelBody a pack function")
    values = [float(getattr(params, f.name)) for f in dataclasses.fields(params)
              if isinstance(getattr(params, f.name), (bool, int, float, np.floating, np.integer))]
    return np.array(values, dtype=np.float64)


@dataclass(frozen=True, eq=False)
class KernelBody:
    """A body's per-chain scalar functions for the compiled kernel (see the module docstring).

    Attributes:
        step: ``(state float64[:] (D,), action float64, p float64[:]) -> None``, in place.
        sense: ``(state, p, out float64[:] (n_sensors,)) -> None``.
        height: ``(state, p) -> float64``.
        pack: ``params -> float64 (P,)`` (default [`pack_params`][]).

    Compared by identity (``eq=False``): the compiled kernel is cached per object, so build
    one per body (at module level) rather than one per call.
    """

    step: Callable[..., None]
    sense: Callable[..., None]
    height: Callable[..., float]
    pack: Callable[[Any], np.ndarray] = pack_params

    def __post_init__(self) -> None:
        for name in ("step", "sense", "height", "pack"):
            if not callable(getattr(self, name)):
                raise TypeError(f"KernelBody.{name} must be callable")

    def packed(self, params: Any) -> np.ndarray:
        """``pack(params)`` checked: a float64 (P,) array without NaN (P >= 1; a body with no
        constants gets one dummy 0 so the kernel's array type stays 1-D float64)."""
        p = np.ascontiguousarray(np.asarray(self.pack(params), dtype=np.float64))
        if p.ndim != 1:
            raise ValueError(f"KernelBody.pack must return a 1-D array, got shape {p.shape}")
        if np.isnan(p).any():
            raise ValueError("KernelBody.pack returned NaN constants")
        return p if p.size else np.zeros(1)
