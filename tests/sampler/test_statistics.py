import pytest
import torch

from torch_ising.sampler.statistics import SweepStatistics


def test_streaming_moments_equal_batch_formulas():
    g = torch.Generator()
    g.manual_seed(0)
    samples = torch.where(torch.rand(50, 3, 7, generator=g) < 0.3, -1.0, 1.0).double()
    energies = 1e6 + torch.randn(50, 3, generator=g, dtype=torch.float64)  # large offset
    st = SweepStatistics(3, 7)
    for s, e in zip(samples, energies):
        st.update(s, e)
    assert torch.allclose(st.means, samples.mean(0), atol=1e-14)
    corr = torch.einsum("tbi,tbj->bij", samples, samples) / 50
    assert torch.allclose(st.correlations, corr, atol=1e-14)
    m = samples.mean(0)
    assert torch.allclose(st.connected_correlations, corr - m[:, :, None] * m[:, None, :],
                          atol=1e-14)
    assert torch.allclose(st.energy_mean, energies.mean(0), rtol=1e-15)
    # The shift keeps the variance accurate despite the 1e6 offset.
    assert torch.allclose(st.energy_var, energies.var(0, unbiased=False), rtol=1e-9)
    assert torch.allclose(st.heat_capacity(2.0), 4 * energies.var(0, unbiased=False), rtol=1e-9)


def test_merge_sums_equals_updates():
    g = torch.Generator()
    g.manual_seed(1)
    samples = torch.where(torch.rand(20, 2, 5, generator=g) < 0.5, -1.0, 1.0).double()
    energies = torch.randn(20, 2, generator=g, dtype=torch.float64) * 3 + 10
    full = SweepStatistics(2, 5)
    for s, e in zip(samples, energies):
        full.update(s, e)
    part = SweepStatistics(2, 5)
    for s, e in zip(samples[:7], energies[:7]):
        part.update(s, e)
    shift = energies[7]
    rest_s, rest_e = samples[7:], energies[7:] - shift
    part.merge_sums(13, rest_s.sum(0), torch.einsum("tbi,tbj->bij", rest_s, rest_s), shift,
                    rest_e.sum(0), (rest_e ** 2).sum(0))
    assert part.count == 20
    assert torch.allclose(part.means, full.means, atol=1e-14)
    assert torch.allclose(part.correlations, full.correlations, atol=1e-14)
    assert torch.allclose(part.energy_mean, full.energy_mean, rtol=1e-13)
    assert torch.allclose(part.energy_var, full.energy_var, rtol=1e-10)


def test_empty_and_without_correlations():
    st = SweepStatistics(2, 3, correlations=False)
    with pytest.raises(ValueError, match="no samples"):
        st.means
    st.update(torch.ones(2, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="not accumulated"):
        st.correlations
