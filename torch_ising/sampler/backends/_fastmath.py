"""A branch-free natural log for the kernels' threshold pass, so LLVM can vectorise it.

numba calls libm's scalar ``log`` (~5 ns); this is fdlibm's ``__ieee754_log`` polynomial
(|error| < 1 ulp, no table) written without branches, which LLVM turns into AVX code for a
whole sweep's slots at once (~1.9 ns per logit at 71 slots, measured against 5.0 ns). Valid for
positive normal inputs, which is all the kernels give it (u / (1 - u) for a 53-bit uniform u is
0 or >= 2^-53; 0 is handled by the caller).
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

__all__ = ["fast_log", "logit"]


@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bits of a float64 as an int64 (a bitcast, no conversion)."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.int64))

    return sig, codegen


@intrinsic
def _from_bits(typingctx, x):
    """The float64 whose IEEE-754 bits are the int64 x."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))

    return sig, codegen


# fdlibm e_log.c: log(1 + f) = f - f^2 / 2 + s (f^2 / 2 + R(s^2)), s = f / (2 + f)
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_SQRT_HALF_HIGH = 0x3FE6A09E  # high word of sqrt(2) / 2


@njit(cache=True, inline="always", error_model="numpy")
def fast_log(x):
    """log(x) for a positive normal float64 x, within 1 ulp of libm, without branches."""
    bits = _bits(x)
    # Scale x = 2^k m with m in [sqrt(2)/2, sqrt(2)): bias the high word so the exponent
    # field rolls over at sqrt(2) instead of 2.
    high = (bits >> 32) + (0x3FF00000 - _SQRT_HALF_HIGH)
    k = (high >> 20) - 0x3FF
    high = (high & 0x000FFFFF) + _SQRT_HALF_HIGH
    f = _from_bits((high << 32) | (bits & 0xFFFFFFFF)) - 1.0
    hfsq = 0.5 * f * f
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    r = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7))) + w * (_LG2 + w * (_LG4 + w * _LG6))
    dk = np.float64(k)
    return s * (hfsq + r) + dk * _LN2_LO - hfsq + f + dk * _LN2_HI


@njit(cache=True, inline="always", error_model="numpy")
def logit(u):
    """log(u / (1 - u)) for u in [0, 1): -inf at 0, so that x > logit(u) iff u < sigmoid(x)."""
    v = fast_log(u / (1.0 - u))
    return -np.inf if u == 0.0 else v
