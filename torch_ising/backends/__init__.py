"""Compiled sweep backends; importing this package registers the ones that can load.

``"numba"`` (CPU, the ``"auto"`` choice there) needs numba; without it nothing is registered and
the eager ``"torch"`` backend is used. Importing never fails: a broken compiled backend only
warns. CUDA tensors stay on the eager path.
"""

from __future__ import annotations

import warnings

__all__: list[str] = []

try:
    import numba  # noqa: F401
except ImportError:  # numba is optional at run time
    numba = None

if numba is not None:
    try:
        from ..embodied_sweep import register_embodied_backend
        from ..glauber import register_backend
        from .numba_cpu import numba_backend, numba_embodied_backend

        register_backend("numba", numba_backend, auto_for_device="cpu")
        register_embodied_backend("numba", numba_embodied_backend, auto_for_device="cpu")
        __all__ += ["numba_backend", "numba_embodied_backend"]
    except Exception as err:  # never break the eager library over a compiled extra
        warnings.warn(f"the numba sweep backend could not be loaded ({err!r}); using torch",
                      RuntimeWarning)
