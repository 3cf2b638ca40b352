"""The dense state-histogram layout of the compiled kernels (``run_kernel``'s ``do_hist``
arguments): which unit groups are counted, and where each group's 2^k bins sit in one
(B, width) int64 table. Pure numpy, shared by the CPU kernel, its sessions and the lane
kernel."""

from __future__ import annotations

import numpy as np

__all__ = ["HistogramLayout"]


class HistogramLayout:
    """The kernel's dense group histograms (``run_kernel``'s ``do_hist`` arguments).

    Args:
        groups: G unit-index sequences of 1..30 units each (first unit = most significant bit).

    Attributes: ``units`` (G, K_max) int64, ``sizes`` (G,) int64, ``offsets`` (G,) int64 column
    of each group's 2^k_g bins in a (B, ``width``) int64 counts table. The table costs
    8 B width bytes: callers choose which groups are worth a dense table (analysis.beta_sweep
    keeps Zipf's full state dense up to a memory budget).
    """

    MAX_UNITS = 30

    def __init__(self, groups) -> None:
        groups = [tuple(int(i) for i in g) for g in groups]
        for g in groups:
            if not 1 <= len(g) <= self.MAX_UNITS:
                raise ValueError(f"every histogram group needs 1..{self.MAX_UNITS} units, got "
                                 f"{len(g)}")
        k_max = max((len(g) for g in groups), default=0)
        self.units = np.zeros((len(groups), k_max), dtype=np.int64)
        for row, g in enumerate(groups):
            self.units[row, :len(g)] = g
        self.sizes = np.array([len(g) for g in groups], dtype=np.int64)
        bins = 2 ** self.sizes
        self.offsets = (np.cumsum(bins) - bins).astype(np.int64)
        self.width = int(bins.sum())

    def new_counts(self, batch: int) -> np.ndarray:
        """(batch, width) int64 zeros for the kernel to count into."""
        return np.zeros((batch, self.width), dtype=np.int64)

    def split(self, counts):
        """Per group g the (B, 2^k_g) view of a (B, width) counts table (numpy or torch)."""
        return [counts[:, o:o + 2 ** int(k)]
                for o, k in zip(self.offsets, self.sizes, strict=False)]
