"""Sensor encoders and motor decoders, separate from the environments so they compose freely.

Sensors (SPEC section 4): a speed v in [-v_max, v_max] is cut into 2^n_bits equal bins; the bin
index k is written in binary, most significant bit first, and bit b becomes the sensor input
I = 2b - 1 in {-1, +1}. Speeds at or beyond the ends fall in the end bins (v >= v_max -> k = 2^n-1,
v <= -v_max -> k = 0).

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

from typing import Any

import torch

__all__ = ["BinarySpeedEncoder", "MotorDecoder", "speed_bin", "encode_speed", "decode_motors"]


def _check_speed(speed: torch.Tensor) -> None:
    if not isinstance(speed, torch.Tensor) or not speed.is_floating_point():
        raise TypeError(f"speed must be a floating torch.Tensor of shape (B,), got {speed!r:.60}")
    if speed.ndim != 1:
        raise ValueError(f"speed must have shape (B,), got {tuple(speed.shape)}")
    if not bool(torch.isfinite(speed).all()):
        raise ValueError("speed contains non-finite values (nan or inf)")


def speed_bin(speed: torch.Tensor, v_max: float, n_bits: int = 4) -> torch.Tensor:
    """Bin index k (B,) int64 in 0..2^n_bits-1 of each speed (B,) on [-v_max, v_max]."""
    _check_speed(speed)
    n_bins = 2 ** n_bits
    k = torch.floor((speed + v_max) / (2 * v_max) * n_bins).to(torch.int64)
    return torch.clamp(k, 0, n_bins - 1)


def encode_speed(speed: torch.Tensor, v_max: float, n_bits: int = 4) -> torch.Tensor:
    """Sensor inputs (B, n_bits) in {-1, +1} (speed's dtype), most significant bit first."""
    k = speed_bin(speed, v_max, n_bits)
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
    """Speed (B,) -> sensor inputs (B, n_bits) in {-1, +1}; see the module docstring."""

    def __init__(self, n_bits: int = 4, v_max: float | None = None) -> None:
        if isinstance(n_bits, bool) or not isinstance(n_bits, int) or n_bits < 1:
            raise ValueError(f"n_bits must be an int >= 1, got {n_bits!r}")
        if v_max is None:
            # No silent default: a wrong range would squeeze all speeds into a few codes.
            raise TypeError("v_max is required (e.g. envs.mountain_car.sensor_range(params))")
        if not float(v_max) > 0:
            raise ValueError(f"v_max must be > 0, got {v_max!r}")
        self.n_bits = n_bits
        self.v_max = float(v_max)

    @classmethod
    def for_env(cls, params: Any, n_bits: int = 4) -> "BinarySpeedEncoder":
        """The encoder of an environment's speed sensor: v_max = that env's ``sensor_range``."""
        from .presets import module_for

        return cls(n_bits=n_bits, v_max=module_for(params).sensor_range(params))

    @property
    def n_codes(self) -> int:
        """Number of distinct codes, 2^n_bits."""
        return 2 ** self.n_bits

    def bin(self, speed: torch.Tensor) -> torch.Tensor:
        """Bin index (B,) int64 of each speed (B,)."""
        return speed_bin(speed, self.v_max, self.n_bits)

    def __call__(self, speed: torch.Tensor) -> torch.Tensor:
        """Sensor inputs (B, n_bits) in {-1, +1} of each speed (B,)."""
        return encode_speed(speed, self.v_max, self.n_bits)

    def __repr__(self) -> str:
        return f"BinarySpeedEncoder(n_bits={self.n_bits}, v_max={self.v_max!r})"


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
