"""numba's threading layer for the compiled backends: ``workqueue`` unless the user chose one.

Why: numba's ``omp`` layer (its default when no TBB is installed) shares the process's
libgomp with torch, and on its first parallel call it runs
``omp_set_num_threads(NUMBA_NUM_THREADS)`` and ``omp_set_nested(1)`` on the calling thread. That
overwrites torch's own thread count (``torch.set_num_threads(1)``, as the test suite sets, reads
back as 2 afterwards), so every later eager torch op of that thread runs an OpenMP team again; on a
machine whose other cores are busy its barriers wait on descheduled threads, and eager code ran
25-30x slower after any numba call (``benchmarks/bench_threading.py`` reproduces it and measures the
layers). The ``workqueue`` layer is numba's own pthread pool: it touches no OpenMP state, and the
sweep kernels (one ``prange`` over chains per call) run as fast on it (same benchmark).

Its one limit: two Python threads must not launch numba parallel kernels at the same moment
(workqueue aborts the process); the library never does. A user who needs that sets
``NUMBA_THREADING_LAYER`` (e.g. ``tbb``, or ``omp`` with ``OMP_WAIT_POLICY=passive``), which is
respected, as is a ``numba.config.THREADING_LAYER`` set before this module runs.

`configure` must run before numba launches its threads (its first parallel call);
``torch_ising.sampler.backends`` calls it first thing. It imports ``numba.core.config`` only.
"""

from __future__ import annotations

import os

__all__ = ["DEFAULT_LAYER", "configure", "chosen_layer"]

#: the layer the library picks when the user chose none
DEFAULT_LAYER = "workqueue"
_ENV = "NUMBA_THREADING_LAYER"


def configure() -> str | None:
    """Set numba's threading layer to `DEFAULT_LAYER` unless the user chose one.

    Returns the configured layer name, or None when numba is not installed. Leaves things as
    they are when ``NUMBA_THREADING_LAYER`` is set in the environment, when
    ``numba.config.THREADING_LAYER`` already holds something other than ``"default"``, or when
    numba's threads are already running (then nothing can change the layer).
    """
    try:
        from numba.core import config
    except ImportError:
        return None
    if os.environ.get(_ENV, "").strip() or config.THREADING_LAYER != "default":
        return config.THREADING_LAYER
    try:
        from numba.np.ufunc import parallel
        if parallel._is_initialized:  # a numba parallel call already launched a layer
            return config.THREADING_LAYER
    except (ImportError, AttributeError):  # a numba without that private flag: set it anyway
        pass
    config.THREADING_LAYER = DEFAULT_LAYER
    return DEFAULT_LAYER


def chosen_layer() -> str:
    """The layer numba runs (``numba.threading_layer()``), or the configured one before the
    first parallel call launched any."""
    import numba
    try:
        return numba.threading_layer()
    except ValueError:  # no parallel call yet
        return numba.config.THREADING_LAYER
