"""The compiled form of a body: per-chain scalar functions the fused numba kernels run.

An [`Embodiment`][torch_ising.sampler.rules.embodied.Embodiment] runs on the eager torch path from
its batched callables. Its ``kernel`` (a [`KernelForm`][]: a [`KernelBody`][] and the
constants it runs under) lets the compiled backends (``"numba"``, ``"numba-lanes"``,
``"numba-cuda"`` and the kernel sessions of beta sweeps and Zipf counts) run the body inside
the fused sweep instead. Every body goes this one way, the built-in Mountain Car and Acrobot
as much as a user's: the backends know no body by name. The three functions work on ONE
chain, on float64 scalars and 1-D arrays, and must compile with numba in nopython mode (plain
Python functions are compiled with ``numba.njit`` when the kernel is made; already
``@njit``-decorated ones are used as they are); they may not allocate arrays if the body is to
run on CUDA::

    def step(state, action, p):      # state: float64[:] (D,), advanced IN PLACE; returns None
        ...                          # action: float64 in {-1.0, 0.0, +1.0} (decoded motors)
    def sense(state, p, out):        # out: float64[:] (n_sensors,), written with the sensor
        ...                          #   inputs I (+-1 for binary sensors); returns None
    def height(state, p):            # -> float64, the behavioural quantity (paper's y)
        ...

``p`` is float64[:] (P,): [`KernelForm.constants`][], the preset's constants packed by
``KernelBody.pack(params) -> np.ndarray`` (default [`pack_params`][]: every int, float and
bool field of the params dataclass, in declaration order, as float64; strings such as
``speed_coding`` are skipped). A body that senses with the library's speed code (its module
has no ``sense`` of its own) gets ``pack(params)`` followed by the 2^n_sensors - 1 bin edges of
its speed sensor, so its kernel ``sense`` is one call of [`speed_bits`][]. Motors are decoded
by the library's rule (mean of the motor spins rounded to {-1, 0, +1}, ties to even).

Nothing checks at run time that the compiled functions agree with the torch ones: a wrong
compiled form gives wrong trajectories on the compiled backends. Check a body once with
``torch_ising.envs.check_kernel_body(spec)`` (the test suite does it for every registered
body). The kernel of a body is generated from the library's own chain code with these three
calls in place and cached on disk (``torch_ising.sampler.backends.body_kernels``), so the
compiled trajectory equals the eager one given the same random draws.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any
from collections.abc import Callable

import numpy as np

__all__ = ["KernelBody", "KernelForm", "pack_params", "kernel_function", "speed_bits"]


def kernel_function(fn: Callable) -> Callable:
    """``numba.njit(cache=True)(fn)`` when numba is installed, else ``fn`` unchanged.

    For the helpers a body's kernel functions call (numba compiles a call only to a compiled
    function), in a module that must import without numba."""
    try:
        from numba import njit
    except ImportError:  # numba is optional: the eager path never calls these
        return fn
    return njit(cache=True)(fn)


@kernel_function
def speed_bits(speed, edges, out):
    """The library's speed sensor in a kernel: ``out`` (n,) <- the bits (+-1, most significant
    first) of the bin index of ``speed``, the number of ``edges`` ((2^n - 1,) float64,
    increasing, ``torch_ising.envs.coding.speed_bin_edges``) at or below it. The comparisons
    are exact, so this reads the same bits as the torch encoder for every float64 speed."""
    k = 0
    for j in range(edges.shape[0]):
        k += speed >= edges[j]
    n_bits = out.shape[0]
    for q in range(n_bits):
        out[q] = 2.0 * ((k >> (n_bits - 1 - q)) & 1) - 1.0


def pack_params(params: Any) -> np.ndarray:
    """Float64 (P,) of the int, float and bool fields of a params dataclass, in declaration
    order (strings and other types are skipped): the ``p`` the kernel functions receive."""
    if not dataclasses.is_dataclass(params):
        raise TypeError(f"pack_params needs a dataclass of constants, got "
                        f"{type(params).__name__}; give KernelBody a pack function")
    values = [float(getattr(params, f.name)) for f in dataclasses.fields(params)
              if isinstance(getattr(params, f.name), (bool, int, float, np.floating, np.integer))]
    return np.array(values, dtype=np.float64)


def _always(params: Any) -> bool:
    return True


@dataclass(frozen=True, eq=False)
class KernelBody:
    """A body's per-chain scalar functions for the compiled kernels (see the module docstring).

    Attributes:
        step: ``(state float64[:] (D,), action float64, p float64[:]) -> None``, in place.
        sense: ``(state, p, out float64[:] (n_sensors,)) -> None``.
        height: ``(state, p) -> float64``.
        pack: ``params -> float64 (P,)`` (default [`pack_params`][]).
        describes: ``params -> bool``: whether these functions are the body under ``params``
            (default: always; the Acrobot's are not when its torque noise is on, since the
            noise draws from the torch generator).

    Compared by identity (``eq=False``): build one per body, at module level. For the kernel
    to be cached on disk, ``step``, ``sense`` and ``height`` must be importable by their module
    and qualified name (defined at the top level of a module); others are compiled once per
    process.
    """

    step: Callable[..., None]
    sense: Callable[..., None]
    height: Callable[..., float]
    pack: Callable[[Any], np.ndarray] = pack_params
    describes: Callable[[Any], bool] = _always

    def __post_init__(self) -> None:
        for name in ("step", "sense", "height", "pack", "describes"):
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


@dataclass(frozen=True, eq=False)
class KernelForm:
    """What a compiled backend needs to run an embodiment's body: made by the envs layer
    (``EnvSpec.kernel_form``) when the embodiment is made.

    Attributes:
        body: the per-chain functions.
        constants: float64 (P,), the ``p`` every function receives.
        state_dim: D, the width of the body's state rows.
        n_sensors: the length of the ``out`` row ``body.sense`` writes (the sensor units).
    """

    body: KernelBody
    constants: np.ndarray
    state_dim: int
    n_sensors: int

    def __post_init__(self) -> None:
        if not isinstance(self.body, KernelBody):
            raise TypeError(f"KernelForm.body must be a KernelBody, got "
                            f"{type(self.body).__name__}")
        p = np.array(self.constants, dtype=np.float64).reshape(-1)
        if p.size == 0:
            p = np.zeros(1)
        if np.isnan(p).any():  # +-inf are valid (bounds), NaN is not
            raise ValueError("KernelForm.constants contain NaN")
        object.__setattr__(self, "constants", p)
        for name in ("state_dim", "n_sensors"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"KernelForm.{name} must be an int >= 1, got {value!r}")
            object.__setattr__(self, name, int(value))

