"""The backends: one registration table for every implementation of the rules.

Importing this package registers, in [`torch_ising.sampler.registry.BACKENDS`][]:

- ``"torch"`` ([`eager`][]): every rule, any device, the readable reference;
- ``"numba"`` ([`numba_cpu`][]; CPU, the ``"auto"`` choice there): ``"glauber"`` and
  ``"embodied"``, with a kernel session that records inside the kernel;
- ``"numba-lanes"`` ([`numba_lanes`][]; CPU, opt-in): the same rules on chains in groups of
  8 SIMD lanes sharing each sweep's scan order (other streams than ``"numba"``, the same law
  per chain);
- ``"numba-cuda"`` ([`numba_cuda`][]; the ``"auto"`` choice for CUDA tensors) when torch and
  numba both see a CUDA device. Under numba's CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``, no
  GPU) it is registered for CPU tensors as a session only, so the kernel can be tested.

The compiled ones need numba; without it only ``"torch"`` is registered. Importing never
fails: a broken compiled backend only warns, and the eager backend runs its requests.
"""

from __future__ import annotations

import os
import warnings

from torch_ising.sampler.backends._threading import configure as _configure_threading
from torch_ising.sampler.backends.eager import (
    block_gibbs_sweeps,
    embodied_sweeps,
    glauber_sweeps,
)
from torch_ising.sampler.registry import Backend, register_backend
from torch_ising.sampler.backends.sessions import numba_session
import torch
from torch_ising.sampler.backends.sessions import cuda_session

__all__: list[str] = []

#: recorders the compiled backends compute inside their sweep
_FUSED = ("moments", "energy", "behaviour", "histograms")

register_backend(Backend("torch", devices=("any",), rules={
    "glauber": glauber_sweeps, "embodied": embodied_sweeps,
    "block-gibbs": block_gibbs_sweeps}), replace=True)

# Before anything launches numba's threads: its omp layer would reset torch's thread count
# (see _threading).
_configure_threading()

try:
    import numba  # noqa: F401
except ImportError:  # numba is optional at run time
    numba = None


def _register_cpu() -> None:
    from torch_ising.sampler.backends.numba_cpu import numba_backend, numba_embodied_backend
    from torch_ising.sampler.backends.numba_lanes import (
        LaneSession,
        lanes_backend,
        lanes_embodied_backend,
    )

    register_backend(Backend(
        "numba", devices=("cpu",),
        rules={"glauber": numba_backend, "embodied": numba_embodied_backend},
        session=numba_session, recorders=_FUSED, auto_for=("cpu",)), replace=True)
    register_backend(Backend(
        "numba-lanes", devices=("cpu",),
        rules={"glauber": lanes_backend, "embodied": lanes_embodied_backend},
        session=LaneSession.create, recorders=_FUSED), replace=True)


def _not_on_the_simulator(*args, **kwargs):
    return NotImplemented  # the simulated kernel runs through its session only


def _register_cuda() -> None:
    simulator = os.environ.get("NUMBA_ENABLE_CUDASIM") == "1"
    if not (simulator or torch.cuda.is_available()):  # spares CPU runs importing numba.cuda
        return
    from torch_ising.sampler.backends.numba_cuda import (
        cuda_usable,
        numba_cuda_backend,
        numba_cuda_embodied_backend,
    )
    if cuda_usable():
        register_backend(Backend(
            "numba-cuda", devices=("cuda",),
            rules={"glauber": numba_cuda_backend, "embodied": numba_cuda_embodied_backend},
            session=cuda_session, recorders=_FUSED, auto_for=("cuda",)), replace=True)
    elif simulator:
        register_backend(Backend(
            "numba-cuda", devices=("cpu",), rules={"embodied": _not_on_the_simulator},
            session=cuda_session, recorders=_FUSED), replace=True)


if numba is not None:
    try:
        _register_cpu()
    except Exception as err:  # never break the eager library over a compiled extra
        warnings.warn(f"the numba sweep backend could not be loaded ({err!r}); using torch",
                      RuntimeWarning, stacklevel=2)
    try:
        _register_cuda()
    except Exception as err:
        warnings.warn(f"the numba-cuda sweep backend could not be loaded ({err!r}); CUDA "
                      f"tensors use the torch backend", RuntimeWarning, stacklevel=2)
