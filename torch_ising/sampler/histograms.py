"""State codes and per-chain histograms of joint states: what the sampler's state counts hold.

Packing convention ([`pack_states`][]): ``BITS_PER_WORD = 63`` spins per int64 word, so
every code is non-negative. Word ``w`` holds units ``63 w .. 63 w + 62``; within a word the
lowest-numbered unit is the most significant bit, and bit value 1 means spin +1. Hence for
n <= 63 units the single code is the row index of the state in
[`torch_ising.model.exact.all_states`][], and comparing codes word by word orders states
lexicographically.

Counts convention ([`state_counts`][], [`StateHistogram`][]): per chain, the distinct codes
in increasing order with their counts, zero-padded to the largest number of distinct states K
over chains (padding codes are -1, padding counts 0). Zero counts are harmless to every
entropy estimator (0 log 0 = 0), so the padded (B, K) counts can be passed straight on
([`torch_ising.analysis.entropy`][]).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = ["BITS_PER_WORD", "DENSE_MAX_UNITS", "n_words_for", "pack_states", "unpack_states",
           "CountTable", "state_counts", "counts_from_table", "StateHistogram", "check_codes"]

# 63, not 64: a full 64-bit word would make codes with unit 0 = +1 negative in int64 and break
# the "code = all_states index" convention and the ordering of codes.
BITS_PER_WORD = 63
# a dense (B, 2^16) int64 table is 0.5 MiB per chain; beyond that the sparse sort-based path
DENSE_MAX_UNITS = 16


def n_words_for(n_units: int) -> int:
    """Number of int64 words [`pack_states`][] uses for ``n_units`` spins."""
    if isinstance(n_units, bool) or not isinstance(n_units, int):
        raise TypeError(f"n_units must be an int, got {type(n_units).__name__}")
    if n_units < 1:
        raise ValueError(f"n_units must be >= 1, got {n_units}")
    return -(-n_units // BITS_PER_WORD)


def _word_shifts(width: int, device: torch.device) -> torch.Tensor:
    return torch.arange(width - 1, -1, -1, device=device, dtype=torch.int64)


def pack_states(states: torch.Tensor) -> torch.Tensor:
    """Pack spins into integer codes.

    Args:
        states: (..., n_units) entries exactly -1 or +1, any float or integer dtype.

    Returns:
        (..., n_words) int64 codes, n_words = ceil(n_units / 63), on the device of ``states``.
    """
    if not isinstance(states, torch.Tensor):
        raise TypeError(f"states must be a torch.Tensor, got {type(states).__name__}")
    if states.dtype == torch.bool or states.is_complex():
        raise TypeError(f"states must be a real float or integer tensor of +-1, got {states.dtype}")
    if states.ndim < 1:
        raise ValueError("states must have at least one dimension (the units), got a scalar")
    n_units = int(states.shape[-1])
    n_words = n_words_for(n_units)
    if not bool(((states == 1) | (states == -1)).all()):
        raise ValueError("states entries must be exactly -1 or +1")
    bits = (states > 0).to(torch.int64)
    words = []
    for w in range(n_words):
        chunk = bits[..., w * BITS_PER_WORD:(w + 1) * BITS_PER_WORD]
        # distinct powers of two below 2^63: the sum is exact and cannot overflow
        words.append((chunk << _word_shifts(chunk.shape[-1], states.device)).sum(-1))
    return torch.stack(words, -1)


def unpack_states(codes: torch.Tensor, n_units: int,
                  dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Exact inverse of [`pack_states`][].

    Args:
        codes: (..., n_words) int64 with n_words = ceil(n_units / 63).
        n_units: number of spins that were packed.
        dtype: dtype of the returned spins.

    Returns:
        (..., n_units) spins +-1 of ``dtype``, on the device of ``codes``.
    """
    n_words = n_words_for(n_units)
    check_codes(codes, "codes")
    if codes.shape[-1] != n_words:
        raise ValueError(f"codes for {n_units} units need {n_words} words in the last dimension, "
                         f"got {codes.shape[-1]}")
    widths = [min(BITS_PER_WORD, n_units - w * BITS_PER_WORD) for w in range(n_words)]
    if widths[-1] < BITS_PER_WORD and bool((codes[..., -1] >> widths[-1]).any()):
        raise ValueError(f"codes[..., -1] has bits set above the {widths[-1]} units it holds")
    parts = [(codes[..., w, None] >> _word_shifts(width, codes.device)) & 1
             for w, width in enumerate(widths)]
    return (2 * torch.cat(parts, -1) - 1).to(dtype)


def check_codes(codes: object, name: str, ndim: int | None = None) -> torch.Tensor:
    """``codes`` as an int64 tensor of state codes (``ndim`` dimensions when given); a clear
    error naming ``name`` otherwise."""
    if not isinstance(codes, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(codes).__name__}")
    if codes.dtype != torch.int64:
        raise TypeError(f"{name} must be int64 (from pack_states), got {codes.dtype}")
    if ndim is not None and codes.ndim != ndim:
        raise ValueError(f"{name} must have shape (B, T, n_words), got {tuple(codes.shape)}")
    if codes.numel() and bool((codes < 0).any()):
        raise ValueError(f"{name} must be non-negative (codes from pack_states)")
    return codes


class CountTable(NamedTuple):
    """Distinct states per chain and how often each was seen (zero-padded over chains).

    Attributes:
        codes: (B, K, n_words) int64, distinct codes in increasing order; padding is -1.
        counts: (B, K) int64 counts; padding is 0.
        lengths: (B,) int64 number of distinct states per chain (K = lengths.max()).
    """

    codes: torch.Tensor
    counts: torch.Tensor
    lengths: torch.Tensor


def _reduce(codes: torch.Tensor, weights: torch.Tensor) -> CountTable:
    """Merge equal codes within each chain, summing weights; drops zero-weight codes.

    codes (B, T, W), weights (B, T) int64. Batched: one stable sort per word along T (an LSD
    radix sort over the words), then run-length counting on the flattened sorted rows.
    """
    b, t, w = codes.shape
    order = None
    for k in range(w - 1, -1, -1):
        # only the passes after the first must be stable for the radix sort to be correct
        if order is None:
            order = torch.sort(codes[:, :, k], dim=1).indices
        else:
            key = codes[:, :, k].gather(1, order)
            order = order.gather(1, torch.sort(key, dim=1, stable=True).indices)
    srt = codes.gather(1, order.unsqueeze(-1).expand(b, t, w))
    wts = weights.gather(1, order)
    new = torch.ones(b, t, dtype=torch.bool, device=codes.device)
    new[:, 1:] = (srt[:, 1:] != srt[:, :-1]).any(-1)
    flat_new = new.reshape(-1)
    run_id = flat_new.cumsum(0) - 1
    starts = flat_new.nonzero().squeeze(1)
    run_counts = torch.zeros(starts.numel(), dtype=torch.int64, device=codes.device)
    run_counts.index_add_(0, run_id, wts.reshape(-1))
    keep = run_counts > 0
    starts, run_counts = starts[keep], run_counts[keep]
    return _padded(b, starts // t, srt.reshape(b * t, w)[starts], run_counts)


def _padded(b: int, run_chain: torch.Tensor, run_codes: torch.Tensor,
            run_counts: torch.Tensor) -> CountTable:
    """Scatter runs (ordered by chain, then code) into the zero-padded (B, K) layout."""
    device = run_codes.device
    lengths = torch.bincount(run_chain, minlength=b)
    first = lengths.cumsum(0) - lengths
    pos = torch.arange(run_chain.numel(), device=device) - first[run_chain]
    k_max = int(lengths.max()) if b else 0
    out_codes = torch.full((b, k_max, run_codes.shape[1]), -1, dtype=torch.int64, device=device)
    out_counts = torch.zeros(b, k_max, dtype=torch.int64, device=device)
    out_codes[run_chain, pos] = run_codes
    out_counts[run_chain, pos] = run_counts
    return CountTable(out_codes, out_counts, lengths)


def counts_from_table(table: torch.Tensor) -> CountTable:
    """Dense per-chain count tables (B, M) (column = state code) -> [`CountTable`][] of the
    visited states only, zero-padded as [`state_counts`][] returns them."""
    chain, code = table.nonzero(as_tuple=True)  # row-major: by chain, then code
    return _padded(table.shape[0], chain, code.unsqueeze(1), table[chain, code])


def state_counts(codes: torch.Tensor) -> CountTable:
    """Histogram of the states visited by each chain.

    Args:
        codes: (B, T, n_words) int64 codes from [`pack_states`][] (B chains, T samples each).

    Returns:
        [`CountTable`][] with codes (B, K, n_words), counts (B, K), lengths (B,), zero-padded
        to the largest number of distinct states K (see the module docstring).
    """
    check_codes(codes, "codes", ndim=3)
    if codes.shape[1] < 1 or codes.shape[2] < 1:
        raise ValueError(f"codes must have T >= 1 samples and n_words >= 1, got shape "
                         f"{tuple(codes.shape)}")
    weights = torch.ones(codes.shape[:2], dtype=torch.int64, device=codes.device)
    return _reduce(codes, weights)


class StateHistogram:
    """Streaming per-chain histogram of packed states for runs too long to keep.

    Feed chunks of codes with [`update`][]. Two storage modes, same results:

    - sparse (default): chunks are buffered and, once the buffer holds as many samples as the
      reduced distinct codes (or ``MIN_MERGE`` per chain), sorted together with them and
      re-reduced; memory O(B x distinct states + buffer), no Python dict, any number of units,
      any device. The doubling rule sorts each sample O(log T) times in all (re-reducing at
      every chunk would sort the whole stored set per chunk: quadratic in a long run).
    - dense (``n_units`` given and <= ``DENSE_MAX_UNITS`` = 16): a (B, 2^n_units) count table
      updated by scatter-add, O(chunk) per update whatever the number of distinct states. This is
      the paper's case (hidden units for N_h <= 16, the 4 sensors).

    Args:
        n_chains: B, or None to take it from the first chunk.
        n_units: number of packed units, or None; selects dense storage when <= 16.
    """

    def __init__(self, n_chains: int | None = None, n_units: int | None = None) -> None:
        if n_chains is not None and (isinstance(n_chains, bool) or not isinstance(n_chains, int)
                                     or n_chains < 1):
            raise ValueError(f"n_chains must be a positive int or None, got {n_chains!r}")
        self.n_words = None if n_units is None else n_words_for(n_units)
        self.n_units = n_units
        self.dense = n_units is not None and n_units <= DENSE_MAX_UNITS
        self.n_chains = n_chains
        self._state: CountTable | None = None
        self._pending: list[torch.Tensor] = []  # sparse: chunks not yet reduced
        self._pending_samples = 0
        self._table: torch.Tensor | None = None  # dense (B, 2^n_units) counts
        self.n_samples = 0

    def update(self, codes: torch.Tensor) -> StateHistogram:
        """Add a chunk of codes (B, T_chunk, n_words) int64; returns self."""
        check_codes(codes, "codes", ndim=3)
        b, t, w = codes.shape
        if self.n_chains is None:
            self.n_chains = b
        if b != self.n_chains:
            raise ValueError(f"codes has {b} chains, the histogram has {self.n_chains}")
        if self.n_words is None:
            self.n_words = w
        if w != self.n_words:
            raise ValueError(f"codes has {w} words per state, expected {self.n_words}")
        stored = self._table if self.dense else getattr(self._state, "codes", None)
        if stored is None and self._pending:
            stored = self._pending[0]
        if stored is not None and codes.device != stored.device:
            raise ValueError(f"codes is on {codes.device}, earlier chunks on {stored.device}")
        if t == 0:
            return self
        if self.dense:
            self._update_dense(codes)
        else:
            self._pending.append(codes)
            self._pending_samples += t
            stored_k = 0 if self._state is None else self._state.codes.shape[1]
            if self._pending_samples >= max(stored_k, self.MIN_MERGE):
                self._merge()
        self.n_samples += t
        return self

    MIN_MERGE = 1 << 14  # samples per chain buffered at least before a merge

    def _merge(self) -> None:
        """Reduce the buffered chunks together with the stored distinct codes."""
        if not self._pending:
            return
        codes = torch.cat(self._pending, 1)
        weights = torch.ones(codes.shape[:2], dtype=torch.int64, device=codes.device)
        if self._state is not None:
            codes = torch.cat([self._state.codes, codes], 1)
            weights = torch.cat([self._state.counts, weights], 1)
        self._state = _reduce(codes, weights)
        self._pending, self._pending_samples = [], 0

    def _update_dense(self, codes: torch.Tensor) -> None:
        size = 2 ** self.n_units
        if bool((codes >= size).any()):
            raise ValueError(f"codes has values >= 2^{self.n_units}: not codes of "
                             f"n_units={self.n_units} units")
        if self._table is None:
            self._table = torch.zeros(codes.shape[0], size, dtype=torch.int64,
                                      device=codes.device)
        self._table.scatter_add_(1, codes[:, :, 0], torch.ones_like(codes[:, :, 0]))

    def add_table(self, table: torch.Tensor, n_samples: int) -> StateHistogram:
        """Fold in dense counts (B, 2^n_units) int64 (column = state code) of ``n_samples``
        samples per chain counted elsewhere (e.g. inside a compiled kernel); returns self."""
        if self.n_units is None or table.ndim != 2 or table.shape[1] != 2 ** self.n_units:
            raise ValueError(f"table must have shape (B, 2^n_units) for n_units="
                             f"{self.n_units}, got {tuple(table.shape)}")
        if self.n_chains is None:
            self.n_chains = table.shape[0]
        if table.shape[0] != self.n_chains:
            raise ValueError(f"table has {table.shape[0]} chains, the histogram has "
                             f"{self.n_chains}")
        if self.dense:
            if self._table is None:
                self._table = table.to(torch.int64).clone()
            else:
                self._table += table.to(device=self._table.device, dtype=torch.int64)
        else:
            self._merge()
            found = counts_from_table(table)
            if self._state is None:
                self._state = found
            else:
                self._state = _reduce(torch.cat([self._state.codes, found.codes], 1),
                                      torch.cat([self._state.counts, found.counts], 1))
        self.n_samples += int(n_samples)
        return self

    def result(self) -> CountTable:
        """The histogram so far: [`CountTable`][] (codes (B, K, W), counts (B, K), lengths)."""
        if self.n_samples == 0:
            raise ValueError("the histogram is empty: call update() with some codes first")
        if not self.dense:
            self._merge()
            return self._state
        return counts_from_table(self._table)

    @property
    def counts(self) -> torch.Tensor:
        """(B, K) int64 counts of the distinct states, zero-padded (as [`state_counts`][])."""
        return self.result().counts
