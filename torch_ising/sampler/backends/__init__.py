"""Compiled sweep backends; importing this package registers the ones that can load in
[`torch_ising.sampler.registry.BACKENDS`][] (with what each one can run).

``"numba"`` (CPU, the ``"auto"`` choice there) and ``"numba-lanes"`` (CPU, opt-in: the lane
kernel, `numba_lanes`) need numba; without it nothing is registered and
the eager ``"torch"`` backend is used. ``"numba-cuda"`` (the ``"auto"`` choice for CUDA tensors)
is registered when torch and numba both see a CUDA device (never under numba's CUDA
simulator); otherwise CUDA tensors run on the eager path. Importing never fails: a broken
compiled backend only warns.
"""

from __future__ import annotations

import warnings

from torch_ising.sampler.backends._threading import configure as _configure_threading

__all__: list[str] = []

# Before anything launches numba's threads: its omp layer would reset torch's thread count
# (see _threading).
_configure_threading()

try:
    import numba  # noqa: F401
except ImportError:  # numba is optional at run time
    numba = None

if numba is not None:
    try:
        from torch_ising.sampler.registry import Backend, register_backend
        from torch_ising.sampler.backends.numba_cpu import (
            numba_backend,
            numba_embodied_backend,
        )

        register_backend(Backend(
            "numba", devices=("cpu",), isolated=numba_backend, embodied=numba_embodied_backend,
            session=True, recorders=("moments", "energy", "behaviour", "histograms"),
            auto_for=("cpu",)), replace=True)
        __all__ += ["numba_backend", "numba_embodied_backend"]
        from torch_ising.sampler.backends.numba_lanes import (
            lanes_backend,
            lanes_embodied_backend,
        )

        # opt-in: chains in groups of 8 SIMD lanes sharing each sweep's scan order (other
        # streams than "numba", the same law per chain; see numba_lanes)
        register_backend(Backend(
            "numba-lanes", devices=("cpu",), isolated=lanes_backend,
            embodied=lanes_embodied_backend, session=True,
            recorders=("moments", "energy", "behaviour", "histograms")), replace=True)
        __all__ += ["lanes_backend", "lanes_embodied_backend"]
    except Exception as err:  # never break the eager library over a compiled extra
        warnings.warn(f"the numba sweep backend could not be loaded ({err!r}); using torch",
                      RuntimeWarning, stacklevel=2)


def _register_cuda() -> None:
    import torch
    if not torch.cuda.is_available():  # cheap, and spares CPU-only runs importing numba.cuda
        return
    from torch_ising.sampler.registry import Backend, register_backend
    from torch_ising.sampler.backends.numba_cuda import (
        cuda_usable,
        numba_cuda_backend,
        numba_cuda_embodied_backend,
    )
    if cuda_usable():
        register_backend(Backend(
            "numba-cuda", devices=("cuda",), isolated=numba_cuda_backend,
            embodied=numba_cuda_embodied_backend, session=True,
            recorders=("moments", "energy", "behaviour", "histograms"), auto_for=("cuda",)),
            replace=True)
        __all__.extend(["numba_cuda_backend", "numba_cuda_embodied_backend"])


if numba is not None:
    try:
        _register_cuda()
    except Exception as err:
        warnings.warn(f"the numba-cuda sweep backend could not be loaded ({err!r}); CUDA "
                      f"tensors use the torch backend", RuntimeWarning, stacklevel=2)
