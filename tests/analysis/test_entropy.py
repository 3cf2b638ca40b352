"""State packing, histograms and entropy estimators against exactly known entropies."""

from __future__ import annotations

import math

import pytest
import torch

from torch_ising.analysis.entropy import (
    entropy_per_unit,
    entropy_with_error,
    miller_madow_entropy,
    plugin_entropy,
)
from torch_ising.sampler.histograms import (
    BITS_PER_WORD,
    StateHistogram,
    n_words_for,
    pack_states,
    state_counts,
    unpack_states,
)
from torch_ising.model.exact import all_states, exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected

DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(
    not torch.cuda.is_available(), reason="no CUDA device"))]


def random_spins(shape, generator, dtype=torch.float64):
    return (2 * torch.randint(0, 2, shape, generator=generator) - 1).to(dtype)


# ----- packing ------------------------------------------------------------------------
@pytest.mark.parametrize("n_units", [1, 62, 63, 64, 70, 127])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.int8, torch.int64])
def test_pack_round_trip(n_units, dtype):
    g = torch.Generator().manual_seed(n_units)
    states = random_spins((3, 5, n_units), g, dtype)
    codes = pack_states(states)
    assert codes.dtype == torch.int64
    assert codes.shape == (3, 5, math.ceil(n_units / BITS_PER_WORD)) == (3, 5, n_words_for(n_units))
    assert bool((codes >= 0).all())
    back = unpack_states(codes, n_units, dtype=dtype)
    assert back.dtype == dtype and torch.equal(back, states)


@pytest.mark.parametrize("n_units", [1, 62, 63, 64, 127])
def test_pack_extreme_states(n_units):
    # all +1 sets every bit: the largest code a word can hold, still non-negative
    states = torch.stack([torch.ones(n_units), -torch.ones(n_units)])
    codes = pack_states(states)
    assert bool((codes >= 0).all())
    assert int(codes[0, 0]) == 2 ** min(n_units, BITS_PER_WORD) - 1
    assert bool((codes[1] == 0).all())
    assert torch.equal(unpack_states(codes, n_units), states.double())


@pytest.mark.parametrize("n_units", [1, 3, 7, 11])
def test_codes_are_all_states_indices(n_units):
    codes = pack_states(all_states(n_units))
    assert torch.equal(codes.squeeze(-1), torch.arange(2 ** n_units))


def test_distinct_states_distinct_codes_70_units():
    g = torch.Generator().manual_seed(70)
    states = random_spins((2000, 70), g)
    # flip one unit at a time of one state: 70 states at Hamming distance 1, plus the original,
    # each differing in a single bit of one word
    base = states[0]
    flips = base.repeat(70, 1)
    flips[torch.arange(70), torch.arange(70)] *= -1
    states = torch.cat([states, flips])
    n_distinct_states = torch.unique(states, dim=0).shape[0]
    n_distinct_codes = torch.unique(pack_states(states), dim=0).shape[0]
    assert n_distinct_codes == n_distinct_states


def test_pack_rejects_bad_input():
    with pytest.raises(ValueError, match="-1 or \\+1"):
        pack_states(torch.tensor([[0.0, 1.0]]))
    with pytest.raises(TypeError, match="bool"):
        pack_states(torch.tensor([[True, False]]))
    with pytest.raises(TypeError, match="torch.Tensor"):
        pack_states([[1, -1]])
    with pytest.raises(ValueError, match="2 words"):
        unpack_states(torch.zeros(4, 1, dtype=torch.int64), 70)
    with pytest.raises(ValueError, match="bits set above"):
        unpack_states(torch.tensor([[8]]), 3)
    with pytest.raises(TypeError, match="int64"):
        unpack_states(torch.zeros(4, 1, dtype=torch.int32), 3)


# ----- histograms ---------------------------------------------------------------------
def reference_counts(codes_row: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-chain torch.unique: the obvious (unbatched) way."""
    return torch.unique(codes_row, dim=0, return_counts=True)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("n_units", [5, 70])
def test_state_counts_match_unique(device, n_units):
    g = torch.Generator().manual_seed(11)
    # few distinct states per chain so counts are large: a restricted set of 13 patterns
    patterns = random_spins((3, 13, n_units), g)
    pick = torch.randint(0, 13, (3, 97), generator=g)
    pick[2] = pick[2] % 2  # a chain with only 2 distinct states: exercises padding
    states = patterns.gather(1, pick.unsqueeze(-1).expand(-1, -1, n_units)).to(device)
    codes = pack_states(states)
    result = state_counts(codes)
    assert result.counts.device == codes.device
    assert result.counts.shape[1] == int(result.lengths.max())
    for b in range(3):
        k = int(result.lengths[b])
        ref_codes, ref_counts = reference_counts(codes[b])
        assert torch.equal(result.codes[b, :k], ref_codes)
        assert torch.equal(result.counts[b, :k], ref_counts)
        assert bool((result.counts[b, k:] == 0).all()) and bool((result.codes[b, k:] == -1).all())
        assert int(result.counts[b].sum()) == 97


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("n_units, declared", [(70, 70), (11, None), (11, 11)])
def test_streaming_histogram_equals_one_shot(device, n_units, declared):
    # declared = 11 selects the dense table, None and 70 the sparse sort-based merge
    g = torch.Generator().manual_seed(5)
    patterns = random_spins((7, 29, n_units), g)
    pick = torch.randint(0, 29, (7, 211), generator=g)
    states = patterns.gather(1, pick.unsqueeze(-1).expand(-1, -1, n_units)).to(device)
    codes = pack_states(states)
    hist = StateHistogram(n_units=declared)
    assert hist.dense == (declared == 11)
    for chunk in torch.tensor_split(codes, [1, 50, 50, 123], dim=1):  # includes an empty chunk
        hist.update(chunk)
        # bounded by the distinct states, never by the samples seen
        assert hist.result().counts.shape[1] <= 29
    one_shot = state_counts(codes)
    assert hist.n_samples == 211
    for a, b in zip(hist.result(), one_shot):
        assert torch.equal(a, b)
    assert torch.allclose(miller_madow_entropy(hist.counts), miller_madow_entropy(one_shot.counts),
                          rtol=1e-14, atol=0)


def test_sparse_histogram_merges_by_doubling():
    # Without result() between chunks the sparse histogram buffers chunks and merges when the
    # buffer reaches the stored distinct states (MIN_MERGE lowered to 8 to exercise it here);
    # the result must equal the one-shot histogram and the buffer stay bounded.
    g = torch.Generator().manual_seed(11)
    patterns = random_spins((3, 101, 23), g)
    pick = torch.randint(0, 101, (3, 1009), generator=g)
    codes = pack_states(patterns.gather(1, pick.unsqueeze(-1).expand(-1, -1, 23)))
    hist = StateHistogram(n_units=23)
    hist.MIN_MERGE = 8
    merges = 0
    for chunk in torch.split(codes, 7, dim=1):
        before = hist._state
        hist.update(chunk)
        merges += hist._state is not before
        stored = 0 if hist._state is None else hist._state.codes.shape[1]
        assert hist._pending_samples < max(stored, 8) + 7
    assert 5 <= merges < 1009 // 7  # merged, but not at every chunk
    for a, b in zip(hist.result(), state_counts(codes)):
        assert torch.equal(a, b)


def test_histogram_rejects_mismatched_chunks():
    hist = StateHistogram(n_chains=2)
    with pytest.raises(ValueError, match="chains"):
        hist.update(torch.zeros(3, 4, 1, dtype=torch.int64))
    hist.update(torch.zeros(2, 4, 1, dtype=torch.int64))
    with pytest.raises(ValueError, match="words"):
        hist.update(torch.zeros(2, 4, 2, dtype=torch.int64))
    with pytest.raises(ValueError, match="empty"):
        StateHistogram().result()
    with pytest.raises(ValueError, match="n_units=3"):
        StateHistogram(n_units=3).update(torch.full((1, 2, 1), 8, dtype=torch.int64))
    with pytest.raises(ValueError, match="shape \\(B, T, n_words\\)"):
        state_counts(torch.zeros(4, 1, dtype=torch.int64))


# ----- estimators ---------------------------------------------------------------------
def test_entropy_of_hand_counts():
    counts = torch.tensor([[2, 2, 0, 0], [1, 1, 1, 1], [5, 0, 0, 0]])
    assert torch.allclose(plugin_entropy(counts),
                          torch.tensor([math.log(2), math.log(4), 0.0], dtype=torch.float64))
    assert torch.allclose(miller_madow_entropy(counts),
                          torch.tensor([math.log(2) + 1 / 8, math.log(4) + 3 / 8, 0.0],
                                       dtype=torch.float64))
    assert torch.allclose(entropy_per_unit(plugin_entropy(counts), 2),
                          plugin_entropy(counts) / 2)
    with pytest.raises(ValueError, match="non-negative"):
        plugin_entropy(torch.tensor([1, -1]))
    with pytest.raises(ValueError, match="positive total"):
        plugin_entropy(torch.tensor([[1, 1], [0, 0]]))
    with pytest.raises(TypeError, match="state_counts"):
        plugin_entropy([1, 2])
    with pytest.raises(ValueError, match="method"):
        entropy_with_error(torch.zeros(1, 20, 1, dtype=torch.int64), method="nsb")


@pytest.mark.parametrize("k_bits", [3, 5, 7])
def test_uniform_entropy_bias(k_bits):
    """Uniform over K = 2^k states: H = log K exactly.

    For T samples, 2T (log K - H_plugin) is the G statistic of a goodness-of-fit test, about
    chi^2 with K - 1 degrees of freedom: H_plugin has mean log K - (K-1)/(2T) and sd
    sqrt(2(K-1))/(2T) (Var(log p) = 0, so there is no 1/sqrt(T) term). The next term of the
    bias expansion is -(K^2 - 1)/(12 T^2), kept as an allowance. With T = 40 K every state is
    seen (P(a state missing) < K e^-40), so Miller-Madow adds exactly (K-1)/(2T).
    """
    K = 2 ** k_bits
    T, R = 40 * K, 101  # R independent replicate chains, batched
    g = torch.Generator().manual_seed(k_bits)
    index = torch.randint(0, K, (R, T), generator=g)
    codes = pack_states(all_states(k_bits)[index])
    counts = state_counts(codes).counts
    h_plugin, h_mm = plugin_entropy(counts), miller_madow_entropy(counts)
    first_order = (K - 1) / (2 * T)
    sd = math.sqrt(2 * (K - 1)) / (2 * T)
    second_order = (K ** 2 - 1) / (12 * T ** 2)
    # every replicate: within 5 sd of the first-order mean (p ~ 1e-6 per replicate to fail)
    assert float((h_plugin - (math.log(K) - first_order)).abs().max()) < 5 * sd + second_order
    assert bool((h_plugin < math.log(K)).all())  # the plug-in is biased low
    # the mean over R replicates has sd sd / sqrt(R): a 5-sigma test of the bias itself
    mean_plugin_error = float(h_plugin.mean()) - math.log(K)
    mean_mm_error = float(h_mm.mean()) - math.log(K)
    tol_mean = 5 * sd / math.sqrt(R) + second_order
    assert abs(mean_plugin_error + first_order) < tol_mean
    assert abs(mean_mm_error) < tol_mean
    assert abs(mean_mm_error) < 0.2 * abs(mean_plugin_error)  # Miller-Madow removes the bias


@pytest.mark.parametrize("device", DEVICES)
def test_ising_entropy_against_exact(device):
    """Samples from the exact distribution of 7-unit Ising models (Boltzmann weights at beta=1).

    Paninski (2003) bounds the plug-in bias: -log(1 + (K-1)/T) <= E H_plugin - H <= 0, and
    Miller-Madow adds between 0 and (K-1)/(2T). The estimators' sd is sqrt(Var(log p)/T) to
    first order; averaging R replicate chains divides it by sqrt(R). Tolerance: the bias bound
    plus 5 standard errors of the mean.
    """
    n, B, R, T = 7, 3, 31, 2000
    g = torch.Generator().manual_seed(2018)
    params = IsingParams.random(B, fully_connected(n), g).to(device)
    exact = exact_statistics(params, 1.0, return_probabilities=True)
    p, H = exact.probabilities, exact.entropy
    var_log_p = (p * torch.log(p) ** 2).sum(1) - H ** 2
    se = torch.sqrt(var_log_p / T) / math.sqrt(R)
    K = p.shape[1]
    gd = torch.Generator(device=device).manual_seed(7)
    index = torch.multinomial(p.repeat_interleave(R, 0), T, replacement=True, generator=gd)
    codes = pack_states(all_states(n, device=device)[index])  # (B R, T, 1)
    assert torch.equal(codes.squeeze(-1), index)
    counts = state_counts(codes).counts
    plugin = plugin_entropy(counts).reshape(B, R).mean(1)
    mm = miller_madow_entropy(counts).reshape(B, R).mean(1)
    paninski = math.log(1 + (K - 1) / T)
    assert bool((plugin <= H + 5 * se).all())
    assert bool((plugin >= H - paninski - 5 * se).all())
    assert bool((mm >= H - paninski - 5 * se).all())
    assert bool((mm <= H + (K - 1) / (2 * T) + 5 * se).all())
    # the bias is ~ -(K_eff - 1)/(2T) ~ 3-5 se here, so the correction shows in the mean error
    assert float((mm - H).abs().mean()) < float((plugin - H).abs().mean())
    # per replicate, the estimate is within the bias bound plus 5 sd of the exact entropy
    single = miller_madow_entropy(counts).reshape(B, R) - H.unsqueeze(1)
    assert bool((single.abs() <= paninski + 5 * se.unsqueeze(1) * math.sqrt(R)).all())


def test_batch_means_error_bar_matches_spread():
    """The batch-means stderr against the actual spread of the full-sample estimate.

    Independent samples of one 5-unit model, R chains: the sd over chains of the full estimate
    has relative sampling error 1/sqrt(2(R-1)) ~ 0.09 and the mean stderr (10 blocks, relative
    error ~ 0.24 per chain) ~ 0.03; a ratio within [0.7, 1.4] is a > 3-sigma band.
    """
    n, R, T = 5, 61, 3000
    g = torch.Generator().manual_seed(3)
    params = IsingParams.random(1, fully_connected(n), g)
    exact = exact_statistics(params, 1.0, return_probabilities=True)
    index = torch.multinomial(exact.probabilities.expand(R, -1), T, replacement=True,
                              generator=g)
    codes = pack_states(all_states(n)[index])
    est = entropy_with_error(codes, "plugin", n_batches=10)
    assert est.entropy.shape == est.stderr.shape == (R,)
    assert est.block_entropies.shape == (R, 10)
    assert torch.equal(est.entropy, plugin_entropy(state_counts(codes).counts))
    ratio = float(est.stderr.mean() / est.entropy.std())
    assert 0.7 < ratio < 1.4
    # and it is the right size: sqrt(Var(log p) / T)
    p, H = exact.probabilities[0], exact.entropy[0]
    sd = math.sqrt(float((p * torch.log(p) ** 2).sum() - H ** 2) / T)
    assert 0.7 < float(est.stderr.mean()) / sd < 1.4


@pytest.mark.parametrize("n_units", [5, 19])  # dense storage, and sparse
def test_add_table_merges_like_updates(n_units):
    """Counts made elsewhere (a kernel's dense table) folded in give what feeding the same
    codes would, mixed with codes fed directly."""
    g = torch.Generator().manual_seed(3)
    codes = torch.randint(0, 2 ** min(n_units, 6), (3, 41, 1), generator=g)
    table = torch.zeros(3, 2 ** n_units, dtype=torch.int64)
    table.scatter_add_(1, codes[:, :23, 0], torch.ones_like(codes[:, :23, 0]))
    mixed = StateHistogram(3, n_units).add_table(table, 23).update(codes[:, 23:])
    fed = StateHistogram(3, n_units).update(codes)
    assert torch.equal(mixed.counts, fed.counts) and mixed.n_samples == fed.n_samples == 41
    with pytest.raises(ValueError, match="table must have shape"):
        StateHistogram(3, n_units).add_table(table[:, :7], 1)
