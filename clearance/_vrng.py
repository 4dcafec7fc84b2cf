"""Vectorisable Box-Muller for the compiled kernel (arithmetic and integer ops only).

:func:`clearance.rng.normal_pair` calls ``log``, ``sqrt``, ``cos`` and ``sin`` from libm,
which LLVM cannot vectorise without a vector math library.  The kernel instead fills the
normals of a whole block of scenarios at once with :func:`fill_normal_pairs`: the same
random words (so the same uniforms), the logarithm from the float's exponent and an
atanh series of its mantissa, and sine/cosine of 2πu from a quadrant split and Taylor
polynomials, all in loops over the block that vectorise.  Results agree with the libm
version to a few ulp (checked in tests/test_vrng.py); like every draw here they are a
function of (key, stream, counter) alone.
"""

from __future__ import annotations

import numpy as np
from numba.core import types as _types

from clearance.rng import random_word
from clearance.vmath import bitcast, cos_poly, log_mantissa, sin_poly

_LOW32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_S52 = np.uint64(52)
_MANT = np.uint64(0x000FFFFFFFFFFFFF)
_ONE_BITS = np.uint64(0x3FF0000000000000)
_LN2 = 0.6931471805599453
_TWO_M32 = 2.0**-32
_SQRT2 = 1.4142135623730951


_as_bits = bitcast(_types.float64, _types.uint64)
_as_float = bitcast(_types.uint64, _types.float64)


def fill_normal_pairs(keys, i0, nb, stream, counter, f_buf, b_buf, out_c, out_s):
    """Box-Muller normals (cos and sin halves) of scenarios i0..i0+nb-1 for one counter.

    ``f_buf`` (nb,) float64 and ``b_buf`` (nb,) uint64 are scratch arrays (unused: kept for
    the callers); results go to ``out_c[:nb]`` and ``out_s[:nb]``.  Same uniforms as
    :func:`clearance.rng.normal_pair`; one loop over the block, the float's exponent and
    mantissa split by bitcasts.
    """
    for j in range(nb):
        w = random_word(keys[i0 + j], stream, counter)
        # b1 + 0.5 = 2^e * m with m in [1, 2), from the bits of the float
        bj = _as_bits(np.float64(w >> _S32) + 0.5)
        u2 = (np.float64(w & _LOW32) + 0.5) * _TWO_M32
        m = _as_float((bj & _MANT) | _ONE_BITS)
        e = np.float64(np.int64(bj >> _S52) - 1023)
        # log(u1) = (e ln2 + log m) - 32 ln2, radius, angle 2πu2 by quadrants
        big = 1.0 * (m > _SQRT2)
        m = m * (1.0 - 0.5 * big)
        e = e + big
        log_u1 = (e - 32.0) * _LN2 + log_mantissa(m)
        rad = np.sqrt(-2.0 * log_u1)
        c, sn = _sincos_cycles(u2)
        out_c[j] = rad * c
        out_s[j] = rad * sn


def _sincos_cycles(u):
    """(cos 2πu, sin 2πu) for u in [0, 1): the angle is π/4 + qπ/2 + r with the quadrant
    q = floor(4u) and |r| <= π/4, whose sine and cosine come from Taylor polynomials; the
    quadrant centre's cosine and sine are ±sqrt(1/2) (arithmetic only, vectorises)."""
    qf = np.floor(4.0 * u)
    r = (u - 0.25 * qf - 0.125) * (2.0 * np.pi)
    sr = sin_poly(r)
    cr = cos_poly(r)
    odd = qf - 2.0 * np.floor(0.5 * qf)  # q mod 2
    hi = np.floor(0.5 * qf)  # q >= 2
    # (c0, s0) for q = 0, 1, 2, 3: (+,+), (-,+), (-,-), (+,-) times sqrt(1/2)
    c0 = (1.0 - 2.0 * odd) * (1.0 - 2.0 * hi) * 0.7071067811865476
    s0 = (1.0 - 2.0 * hi) * 0.7071067811865476
    return c0 * cr - s0 * sr, s0 * cr + c0 * sr


def sin_cycles(u):
    """sin(2πu) for u in [0, 1) (see :func:`_sincos_cycles`)."""
    return _sincos_cycles(u)[1]
