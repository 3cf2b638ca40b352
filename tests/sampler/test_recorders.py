"""Recorders as data and the Recording that holds their accumulators (torch_ising.sampler.recorders)."""

from __future__ import annotations

import pytest
import torch

from torch_ising.sampler.histograms import pack_states, state_counts
from torch_ising.sampler.recorders import (
    Behaviour,
    EnergyMoments,
    Moments,
    Recording,
    StateCounts,
    code_weights,
)
from torch_ising.sampler.statistics import SweepStatistics

B, T, N = 3, 17, 7  # distinct small primes: a transposed axis fails loudly


def _states(seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.where(torch.rand(B, T, N, generator=g) < 0.5, -1.0, 1.0).double()


def test_recorders_are_hashable_data_with_checked_groups():
    assert StateCounts({"a": [0, 1]}) == StateCounts({"a": (0, 1)})
    assert len({Moments(), Moments(), EnergyMoments(), Behaviour()}) == 3
    with pytest.raises(ValueError, match="no units"):
        StateCounts({"a": ()})
    with pytest.raises(ValueError, match="lists a unit twice"):
        StateCounts({"a": (1, 1)})
    with pytest.raises(ValueError, match="outside 0..6"):
        Recording.of([StateCounts({"a": (0, 7)})], B, N)
    with pytest.raises(ValueError, match="each recorder may be given once"):
        Recording.of([Moments(), Moments(False)], B, N)
    with pytest.raises(TypeError, match="recorders must be instances"):
        Recording.of(["moments"], B, N)


def test_accumulators_follow_the_recorders():
    rec = Recording.of([EnergyMoments()], B, N)
    assert rec.statistics is not None and rec.statistics.sum_ss is None  # no correlations
    assert rec.behaviour is None and rec.histograms is None
    rec = Recording.of([Moments(), Behaviour()], B, N)
    assert rec.statistics.sum_ss.shape == (B, N, N) and rec.behaviour is not None
    with pytest.raises(ValueError, match="no StateCounts recorder"):
        rec.counts()


def test_add_states_counts_like_state_counts_of_packed_codes():
    s = _states()
    groups = {"low": (0, 1, 2), "all": tuple(range(N)), "odd": (5, 3, 1)}
    rec = Recording.of([StateCounts(groups), Behaviour()], B, N)
    heights = torch.linspace(-1, 1, T * B, dtype=torch.float64).reshape(T, B)
    rec.add_states(s[:, :11], heights[:11])
    rec.add_states(s[:, 11:], heights[11:])
    assert rec.counted_by == "torch" and rec.eager_counts == T
    for g, units in groups.items():
        want = state_counts(pack_states(s[..., list(units)]))
        assert torch.equal(rec.counts()[g], want.counts), g
    torch.testing.assert_close(rec.behaviour.mean_height, heights.mean(0), rtol=0, atol=1e-15)
    torch.testing.assert_close(rec.behaviour.max_height, heights.max(0).values)


def test_code_weights_give_pack_states_codes():
    s = _states(1)
    groups = {"a": (6, 0, 2), "b": (1,)}
    codes = ((s > 0).double() @ code_weights(groups, N, s.device)).long()
    for col, units in enumerate(groups.values()):
        assert torch.equal(codes[..., col], pack_states(s[..., list(units)])[..., 0])


