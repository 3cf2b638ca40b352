"""The body of the isolated network: none (these are never called, since an isolated sweep has
no environment slot; the kernels are typed with them).

The kernel modules import their body's per-chain functions under these names on one marked
line (``body_kernels.BODY_LINE``); a body's generated kernel imports the body's functions
there instead ([`body_kernels`][]).
"""

from __future__ import annotations

from numba import njit


@njit(cache=True)
def body_step(state, action, p):
    """No step."""
    return None


@njit(cache=True)
def body_sense(state, p, out):
    """No sensors."""
    return None


@njit(cache=True)
def body_height(state, p):
    """No height."""
    return 0.0
