"""Sensor encoder (speed -> 4 bits in {-1,+1}) and motor decoder (spins -> action)."""

import itertools
import math

import pytest
import torch

from torch_ising.envs.registry import speed_encoder
from torch_ising.envs.coding import (
    BinarySpeedEncoder,
    MotorDecoder,
    decode_motors,
    encode_speed,
    speed_bin,
)

V_MAX = 0.045


def _code_index(inputs: torch.Tensor) -> torch.Tensor:
    bits = ((inputs + 1) / 2).long()
    weights = 2 ** torch.arange(bits.shape[1] - 1, -1, -1)
    return (bits * weights).sum(dim=1)


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_encoder_covers_all_codes_monotonically_including_ends(dtype):
    enc = BinarySpeedEncoder(n_bits=4, v_max=V_MAX)
    v = torch.linspace(-V_MAX, V_MAX, 1601, dtype=dtype)
    out = enc(v)
    assert out.shape == (1601, 4) and out.dtype == dtype
    assert set(out.unique().tolist()) == {-1.0, 1.0}
    k = _code_index(out)
    assert torch.equal(k, enc.bin(v))
    assert torch.all(k[1:] >= k[:-1])  # monotone
    assert set(k.tolist()) == set(range(16))  # all 16 codes
    assert k[0].item() == 0 and k[-1].item() == 15  # both ends, v = +-v_max
    # ~100 samples per bin: equal bins get equal shares (+-2 for the grid's end effects).
    counts = torch.bincount(k, minlength=16)
    assert counts.min().item() >= 98 and counts.max().item() <= 103


def test_encoder_bin_centres_bits_msb_first_and_clamping():
    width = 2 * V_MAX / 16
    centres = -V_MAX + width * (torch.arange(16, dtype=torch.float64) + 0.5)
    assert speed_bin(centres, V_MAX).tolist() == list(range(16))
    out = encode_speed(torch.tensor([centres[1].item(), centres[8].item(), centres[13].item()],
                                    dtype=torch.float64), V_MAX)
    assert out.tolist() == [[-1, -1, -1, 1], [1, -1, -1, -1], [1, 1, -1, 1]]
    beyond = torch.tensor([-1.0, -V_MAX, V_MAX, 1.0], dtype=torch.float64)
    assert speed_bin(beyond, V_MAX).tolist() == [0, 0, 15, 15]
    assert encode_speed(beyond, V_MAX)[0].tolist() == [-1, -1, -1, -1]
    assert encode_speed(beyond, V_MAX)[-1].tolist() == [1, 1, 1, 1]


def test_encoder_float32_agrees_with_float64_away_from_edges():
    g = torch.Generator().manual_seed(0)
    v = (torch.rand(1009, generator=g, dtype=torch.float64) * 2 - 1) * V_MAX
    width = 2 * V_MAX / 16
    frac = ((v + V_MAX) / width) % 1
    keep = (frac > 1e-4) & (frac < 1 - 1e-4)  # float32 may round across an edge
    assert torch.equal(speed_bin(v[keep].float(), V_MAX), speed_bin(v[keep], V_MAX))


def test_encoder_for_env_uses_sensor_range():
    import torch_ising.envs as envs
    assert speed_encoder(envs.MountainCarParams.paper()).v_max == 0.045
    acro = speed_encoder(envs.AcrobotParams.paper())
    assert acro.v_max == 4 * math.pi and acro.n_codes == 16
    s = torch.tensor([[0.0, 0.0, -4 * math.pi, 0.0], [0.0, 0.0, 4 * math.pi, 0.0]],
                     dtype=torch.float64)
    out = acro(envs.acrobot.sensor_speed(s, envs.AcrobotParams.paper()))
    assert out.tolist() == [[-1, -1, -1, -1], [1, 1, 1, 1]]


def test_decoder_table_exact():
    dec = MotorDecoder(n_motors=2)
    spins = torch.tensor([[-1, -1], [-1, 1], [1, -1], [1, 1]], dtype=torch.float64)
    assert dec(spins).tolist() == [-1.0, 0.0, 0.0, 1.0]
    assert dec(spins.float()).dtype == torch.float32
    assert decode_motors(spins.long()).tolist() == [-1, 0, 0, 1]
    # 3 motors: mean +-1/3 -> 0, +-1 -> +-1; 4 motors: mean +-1/2 is a tie -> 0 (to even).
    for n, table in [(3, {-3: -1, -1: 0, 1: 0, 3: 1}), (4, {-4: -1, -2: 0, 0: 0, 2: 0, 4: 1})]:
        rows = torch.tensor(list(itertools.product([-1.0, 1.0], repeat=n)))
        expected = [table[int(r.sum())] for r in rows]
        assert decode_motors(rows).tolist() == expected
    assert not torch.signbit(decode_motors(spins)[1:3]).any()  # the zeros are +0, never -0


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="non-finite"):
        encode_speed(torch.tensor([0.0, float("nan")]), V_MAX)
    with pytest.raises(ValueError, match=r"speed must have shape \(B,\)"):
        encode_speed(torch.zeros(3, 1), V_MAX)
    with pytest.raises(TypeError, match="floating"):
        encode_speed(torch.zeros(3, dtype=torch.int64), V_MAX)
    with pytest.raises(ValueError, match="v_max must be > 0"):
        BinarySpeedEncoder(v_max=0.0)
    with pytest.raises(TypeError, match="v_max is required"):
        BinarySpeedEncoder(4)
    with pytest.raises(ValueError, match="motor spins must be -1 or \\+1"):
        decode_motors(torch.tensor([[1.0, 0.0]]))
    with pytest.raises(ValueError, match="2 columns"):
        MotorDecoder(2)(torch.ones(5, 3))
    with pytest.raises(ValueError, match=r"shape \(B, n_motors >= 1\)"):
        decode_motors(torch.ones(4))


# ----- the published experiments' bin edges (SPEC 4, issue 13) --------------------------------
import numpy as np  # noqa: E402

from tests._support.speed_probes import PAPER_SENSORS, edge_probes, published_bin, uniform_bin  # noqa: E402
from torch_ising.envs import AcrobotParams, MountainCarParams  # noqa: E402
from torch_ising.envs.coding import SPEED_CODINGS, speed_bin_edges  # noqa: E402

PAPER_PARAMS = {"mountain_car": MountainCarParams.paper(), "acrobot": AcrobotParams.paper()}


def test_paper_presets_use_the_published_codings_and_classic_ones_uniform():
    assert MountainCarParams.paper().speed_coding == "mountain_car_published"
    assert AcrobotParams.paper().speed_coding == "acrobot_published"
    assert MountainCarParams.classic().speed_coding == "uniform"
    assert AcrobotParams.classic().speed_coding == "uniform"
    with pytest.raises(ValueError, match="unknown speed coding 'closed-right'"):
        MountainCarParams(speed_coding="closed-right")


@pytest.mark.parametrize("env", ["mountain_car", "acrobot"])
def test_known_bins_at_the_ends_and_at_zero(env):
    v_max, coding = PAPER_SENSORS[env]
    v = torch.tensor([-v_max, -0.0, 0.0, v_max], dtype=torch.float64)
    zero = 7 if env == "mountain_car" else 8  # a car pinned at a wall reads bin 7
    assert speed_bin(v, v_max, 4, coding).tolist() == [0, zero, zero, 15]
    assert speed_bin(v, v_max, 4, "uniform").tolist() == [0, 8, 8, 15]
    enc = speed_encoder(PAPER_PARAMS[env])
    assert enc.coding.name == coding and enc.v_max == v_max
    assert enc(v[2:3]).tolist() == [[-1, 1, 1, 1] if zero == 7 else [1, -1, -1, -1]]


@pytest.mark.parametrize("env", ["mountain_car", "acrobot"])
def test_torch_encoder_equals_the_published_formula_at_every_edge(env):
    v_max, coding = PAPER_SENSORS[env]
    probes = edge_probes(v_max, speed_bin_edges(v_max, 4, coding))
    g = torch.Generator().manual_seed(13)
    rand = ((2 * torch.rand(1009, generator=g, dtype=torch.float64) - 1) * v_max).numpy()
    v = np.concatenate((probes, rand))
    expected = published_bin(env, v)
    got = speed_bin(torch.from_numpy(v), v_max, 4, coding).numpy()
    np.testing.assert_array_equal(got, expected)
    # the probes reach both sides of all 15 edges: every bin is read, and each edge splits two
    assert set(expected[:len(probes)].tolist()) == set(range(16))
    bits = encode_speed(torch.from_numpy(v), v_max, 4, coding)
    assert torch.equal(_code_index(bits), torch.from_numpy(expected))


@pytest.mark.parametrize("name", sorted(SPEED_CODINGS))
@pytest.mark.parametrize("v_max", [0.045, 4 * math.pi, 0.07, 1.0])
def test_edges_split_the_formula_exactly(name, v_max):
    coding = SPEED_CODINGS[name]
    edges = speed_bin_edges(v_max, 4, name)
    assert edges.shape == (15,) and np.all(np.diff(edges) > 0)
    below = np.nextafter(edges, -np.inf)
    np.testing.assert_array_equal(coding.bin_float64(edges, v_max, 4), np.arange(1, 16))
    np.testing.assert_array_equal(coding.bin_float64(below, v_max, 4), np.arange(0, 15))


def test_uniform_coding_is_the_previous_formula_bit_for_bit():
    g = torch.Generator().manual_seed(2)
    v_max = 0.07
    v = np.concatenate((edge_probes(v_max, speed_bin_edges(v_max, 4, "uniform")),
                        ((2 * torch.rand(2003, generator=g, dtype=torch.float64) - 1)
                         * 1.1 * v_max).numpy()))
    np.testing.assert_array_equal(speed_bin(torch.from_numpy(v), v_max).numpy(),
                                  uniform_bin(v, v_max))


def test_float32_speeds_are_binned_by_their_float64_value():
    v_max, coding = PAPER_SENSORS["mountain_car"]
    v32 = torch.from_numpy(edge_probes(v_max, speed_bin_edges(v_max, 4, coding))).float()
    assert torch.equal(speed_bin(v32, v_max, 4, coding),
                       torch.from_numpy(published_bin("mountain_car", v32.double().numpy())))
