"""Sensor encoders and motor decoders, separate from the environments so they compose freely.

Sensors ([protocol: embodied agents][embodied-agents]): a speed v in [-v_max, v_max] is cut into
2^n_bits bins; the bin index k is written in binary, most significant bit first, and bit b becomes
the sensor input I = 2b - 1 in {-1, +1}. Speeds at or beyond the ends fall in the end bins.

Where exactly the bin edges lie is a [`SpeedCoding`][], named in [`SPEED_CODINGS`][].
Each is one float64 formula, ``k = floor((v * speed_scale + v_max) / (2 v_max + range_pad) *
2^n_bits)`` clamped to 0..2^n_bits - 1:

===========================  ===========  ==========  ==========================================
coding                       speed_scale  range_pad   used by
===========================  ===========  ==========  ==========================================
``uniform``                  1            0           the classic presets; v = 0 reads bin 8
``mountain_car_published``   1            10 eps      the paper's Mountain Car: v = 0 reads bin 7
``acrobot_published``        1 - 10 eps   0           the paper's Acrobot: v = 0 reads bin 8
===========================  ===========  ==========  ==========================================

(eps = float64 machine epsilon.) The two published forms are those of the authors' experiment
code; the ``10 eps`` matters because a car pinned at a wall has v = 0 exactly.

The formula is monotone in v, so a coding is also exactly a list of 2^n_bits - 1 edges: k is
the number of edges <= v ([`speed_bin_edges`][], found by bisection over the float64 numbers).
Every encoder of the library (the torch encoder here, the numba CPU and CUDA kernels) bins by
comparing against these edges, so all of them read the same bin for every float64 speed, bit for
bit, whatever fused multiply-adds a compiler makes of the formula. Speeds of another dtype are
binned by their float64 value.

Motors: the action is the mean of the motor spins rounded to the nearest of {-1, 0, +1}, ties
to even (so 0.5 -> 0). With 2 motors the mean is already in {-1, 0, +1}:

    =======  =======  ======
    motor 1  motor 2  action
    =======  =======  ======
      -1       -1       -1
      -1       +1        0
      +1       -1        0
      +1       +1       +1
    =======  =======  ======
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["BinarySpeedEncoder", "MotorDecoder", "SpeedCoding", "SPEED_CODINGS",
           "FLOAT64_EPS", "speed_coding", "speed_bin_edges", "speed_bin", "encode_speed",
           "decode_motors"]

FLOAT64_EPS = float(np.finfo(np.float64).eps)


@dataclass(frozen=True)
class SpeedCoding:
    """One way of cutting [-v_max, v_max] into 2^n_bits bins (see the module docstring):
    ``k = floor((v * speed_scale + v_max) / (2 v_max + range_pad) * 2^n_bits)``, in float64,
    clamped to the end bins."""

    name: str
    speed_scale: float = 1.0
    range_pad: float = 0.0

    def bin_float64(self, speed: np.ndarray | float, v_max: float, n_bits: int) -> np.ndarray:
        """The defining formula on float64 numpy values: bin index (int64) of each speed.

        This is the reference the edges are derived from; the encoders use the edges.
        """
        v = np.asarray(speed, dtype=np.float64)
        n_bins = 2 ** n_bits
        vm = np.float64(v_max)
        with np.errstate(invalid="ignore"):
            x = (v * np.float64(self.speed_scale) + vm) / (np.float64(2.0) * vm
                                                          + np.float64(self.range_pad))
            k = np.floor(x * np.float64(n_bins))
        return np.clip(k, 0, n_bins - 1).astype(np.int64)


#: name -> coding; the env params' ``speed_coding`` field names one of these.
SPEED_CODINGS: dict[str, SpeedCoding] = {
    c.name: c for c in (
        SpeedCoding("uniform"),
        SpeedCoding("mountain_car_published", range_pad=10 * FLOAT64_EPS),
        SpeedCoding("acrobot_published", speed_scale=1.0 - 10 * FLOAT64_EPS),
    )
}


def speed_coding(name: str | SpeedCoding) -> SpeedCoding:
    """The [`SpeedCoding`][] called ``name`` (a SpeedCoding is returned as it is)."""
    if isinstance(name, SpeedCoding):
        return name
    if name not in SPEED_CODINGS:
        raise ValueError(f"unknown speed coding {name!r}; expected one of {sorted(SPEED_CODINGS)}")
    return SPEED_CODINGS[name]


def _order_key(x: float) -> int:
    """An integer that orders float64 values as the numbers do (-0.0 and 0.0 alike)."""
    i = int(np.float64(x).view(np.int64))
    return i if i >= 0 else -(i & 0x7FFF_FFFF_FFFF_FFFF)


def _from_order_key(key: int) -> float:
    bits = key if key >= 0 else (-key) | (1 << 63)
    return float(np.uint64(bits).view(np.float64))


def _check_range(v_max: float, n_bits: int) -> tuple[float, int]:
    if isinstance(n_bits, bool) or not isinstance(n_bits, (int, np.integer)) or n_bits < 1:
        raise ValueError(f"n_bits must be an int >= 1, got {n_bits!r}")
    if n_bits > 16:
        raise ValueError(f"n_bits must be <= 16 (2^16 bins), got {n_bits}")
    v_max = float(v_max)
    if not (math.isfinite(v_max) and v_max > 0):
        raise ValueError(f"v_max must be finite and > 0, got {v_max!r}")
    return v_max, int(n_bits)


@functools.lru_cache(maxsize=64)
def _edges(v_max: float, n_bits: int, coding: SpeedCoding) -> tuple[float, ...]:
    # The formula is monotone non-decreasing in v (each float operation rounds monotonically),
    # so {v : k(v) >= j} is [e_j, inf): bisect on the integers that order the floats to find
    # the smallest such v exactly.
    edges = []
    lo_key, hi_key = _order_key(-2 * v_max), _order_key(2 * v_max)
    for j in range(1, 2 ** n_bits):
        lo, hi = lo_key, hi_key  # k(lo) < j <= k(hi)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if int(coding.bin_float64(_from_order_key(mid), v_max, n_bits)) >= j:
                hi = mid
            else:
                lo = mid
        edges.append(_from_order_key(hi))
    return tuple(edges)


def speed_bin_edges(v_max: float, n_bits: int = 4,
                    coding: str | SpeedCoding = "uniform") -> np.ndarray:
    """The 2^n_bits - 1 bin edges (float64, increasing) of ``coding`` on [-v_max, v_max]:
    the bin of a speed v is the number of edges <= v, exactly as the coding's formula gives
    for every float64 v."""
    v_max, n_bits = _check_range(v_max, n_bits)
    return np.array(_edges(v_max, n_bits, speed_coding(coding)), dtype=np.float64)


def _check_speed(speed: torch.Tensor) -> None:
    if not isinstance(speed, torch.Tensor) or not speed.is_floating_point():
        raise TypeError(f"speed must be a floating torch.Tensor of shape (B,), got {speed!r:.60}")
    if speed.ndim != 1:
        raise ValueError(f"speed must have shape (B,), got {tuple(speed.shape)}")
    if not bool(torch.isfinite(speed).all()):
        raise ValueError("speed contains non-finite values (nan or inf)")


def speed_bin(speed: torch.Tensor, v_max: float, n_bits: int = 4,
              coding: str | SpeedCoding = "uniform") -> torch.Tensor:
    """Bin index k (B,) int64 in 0..2^n_bits-1 of each speed (B,) on [-v_max, v_max] under
    ``coding`` (a name in [`SPEED_CODINGS`][])."""
    _check_speed(speed)
    edges = torch.from_numpy(speed_bin_edges(v_max, n_bits, coding)).to(speed.device)
    # right=True: edges[k-1] <= v < edges[k] gives k, the number of edges <= v.
    return torch.bucketize(speed.to(torch.float64).contiguous(), edges, right=True)


def encode_speed(speed: torch.Tensor, v_max: float, n_bits: int = 4,
                 coding: str | SpeedCoding = "uniform") -> torch.Tensor:
    """Sensor inputs (B, n_bits) in {-1, +1} (speed's dtype), most significant bit first."""
    k = speed_bin(speed, v_max, n_bits, coding)
    shifts = torch.arange(n_bits - 1, -1, -1, device=speed.device)
    bits = (k[:, None] >> shifts) & 1
    return (2 * bits - 1).to(speed.dtype)


def decode_motors(spins: torch.Tensor) -> torch.Tensor:
    """Action (B,) in {-1, 0, +1} (in the spins' dtype) from motor spins (B, n_motors) in {-1, +1}:
    the mean of the spins rounded to the nearest integer, ties to even."""
    if not isinstance(spins, torch.Tensor):
        raise TypeError(f"spins must be a torch.Tensor of shape (B, n_motors), got "
                        f"{type(spins).__name__}")
    if spins.ndim != 2 or spins.shape[1] < 1:
        raise ValueError(f"spins must have shape (B, n_motors >= 1), got {tuple(spins.shape)}")
    if not bool(((spins == 1) | (spins == -1)).all()):
        raise ValueError("motor spins must be -1 or +1")
    # |mean| is in [0, 1], so rounding it (ties to even) gives 1 exactly when 2|sum| > n; the
    # integer comparison avoids any float rounding of the mean.
    total = spins.to(torch.int64).sum(dim=1)
    mag = (2 * total.abs() > spins.shape[1]).to(torch.int64)
    return (torch.sign(total) * mag).to(spins.dtype)


class BinarySpeedEncoder:
    """Speed (B,) -> sensor inputs (B, n_bits) in {-1, +1}; see the module docstring.

    ``coding`` names the bin edges ([`SPEED_CODINGS`][]);
    [`speed_encoder`][torch_ising.envs.registry.speed_encoder] takes the
    environment's own (the paper presets use the published experiments' codings).
    """

    def __init__(self, n_bits: int = 4, v_max: float | None = None,
                 coding: str | SpeedCoding = "uniform") -> None:
        if isinstance(n_bits, bool) or not isinstance(n_bits, int) or n_bits < 1:
            raise ValueError(f"n_bits must be an int >= 1, got {n_bits!r}")
        if v_max is None:
            # No silent default: a wrong range would squeeze all speeds into a few codes.
            raise TypeError("v_max is required (e.g. envs.mountain_car.sensor_range(params))")
        if not float(v_max) > 0:
            raise ValueError(f"v_max must be > 0, got {v_max!r}")
        self.n_bits = n_bits
        self.v_max = float(v_max)
        self.coding = speed_coding(coding)

    @property
    def n_codes(self) -> int:
        """Number of distinct codes, 2^n_bits."""
        return 2 ** self.n_bits

    @property
    def edges(self) -> np.ndarray:
        """The 2^n_bits - 1 bin edges (float64); see [`speed_bin_edges`][]."""
        return speed_bin_edges(self.v_max, self.n_bits, self.coding)

    def bin(self, speed: torch.Tensor) -> torch.Tensor:
        """Bin index (B,) int64 of each speed (B,)."""
        return speed_bin(speed, self.v_max, self.n_bits, self.coding)

    def __call__(self, speed: torch.Tensor) -> torch.Tensor:
        """Sensor inputs (B, n_bits) in {-1, +1} of each speed (B,)."""
        return encode_speed(speed, self.v_max, self.n_bits, self.coding)

    def __repr__(self) -> str:
        return (f"BinarySpeedEncoder(n_bits={self.n_bits}, v_max={self.v_max!r}, "
                f"coding={self.coding.name!r})")


class MotorDecoder:
    """Motor spins (B, n_motors) in {-1, +1} -> action (B,) in {-1, 0, +1}; see the module
    docstring for the rounding rule and the 2-motor table."""

    def __init__(self, n_motors: int = 2) -> None:
        if isinstance(n_motors, bool) or not isinstance(n_motors, int) or n_motors < 1:
            raise ValueError(f"n_motors must be an int >= 1, got {n_motors!r}")
        self.n_motors = n_motors

    def __call__(self, spins: torch.Tensor) -> torch.Tensor:
        """Action (B,) of each row of motor spins (B, n_motors)."""
        if spins.ndim == 2 and spins.shape[1] != self.n_motors:
            raise ValueError(f"spins must have {self.n_motors} columns (n_motors), got "
                             f"{spins.shape[1]}")
        return decode_motors(spins)

    def __repr__(self) -> str:
        return f"MotorDecoder(n_motors={self.n_motors})"
