"""Vectorisable sine, cosine, exponential, logarithm and power for the compiled kernel.

The kernel evaluates the aircraft model, the air data and the control law once per scenario
and step, in loops over a block of scenarios that LLVM vectorises.  Calls to the C library's
``sin``, ``cos``, ``exp`` and ``pow`` cannot be vectorised (LLVM has no vector math library
here): each splits a vector loop into scalar calls.  The ``poly_*`` functions below are
arithmetic, ``floor``/``rint``, polynomials, selects and bit casts only, so they vectorise;
they are *ufunc-only* (they also run on numpy arrays, where the bit casts are
``ndarray.view``; tests/test_vmath.py checks that both give the same bits).

The physics calls :func:`sincos`, :func:`exp` and :func:`pow_pos`: numpy's functions on the
numpy path, the ``poly_*`` versions when compiled (:func:`clearance._jit.jitted` substitutes
a function's ``kernel_impl``; a plain ``numba.njit`` finds the overloads registered here).
The numpy path is therefore an independent reference of the kernel's elementary functions
too: the kernel-against-numpy tests (same decisions, θ within 1e-9) see both.

Accuracy (tests/test_vmath.py, against the C library and exact rational arithmetic):
``poly_sincos`` within 2 ulp for |x| < 1e5 (Cody-Waite reduction by π/2 in three parts of
33, 33 and 53 bits, exact for |k| < 2^20, then Taylor polynomials on |r| <= π/4 whose
truncation is below 1e-18; the sign of a zero result is not kept); ``poly_exp`` within
2 ulp (reduction by ln 2 in two parts, Taylor through r^13 on |r| <= ln2/2, truncation
< 5e-18 relative, the scale 2^k applied in two halves so that subnormal results and the
overflow to inf come out right); ``poly_log`` within 2 ulp for positive normal and subnormal
x (exponent from the bits, atanh series of the mantissa in [1/√2, √2]); ``poly_pow(x, y) =
exp(y log x)`` for x >= 0, with about |y log x| ulp more (at most 7 ulp measured for bases
in [0.5, 2] and |y| <= 6, the physics' range).  Special values follow the C library: NaN in,
NaN out; exp(+inf) = inf, exp(-inf) = 0; log 0 = -inf, log(x < 0) = NaN, log inf = inf.

The constants are checked in tests/test_vmath.py against π and ln 2 computed in exact
integer arithmetic (Machin's formula, the atanh series of ln 2).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from llvmlite import ir as _llvm_ir
from numba.core import types as _types
from numba.extending import intrinsic, overload, register_jitable

#: π/2 = PIO2_1 + PIO2_2 + PIO2_3 (+ 1.0e-37): 33, 33 and 53 significant bits, so that
#: k * PIO2_1 and k * PIO2_2 are exact for |k| < 2^20.
PIO2_1 = float.fromhex("0x1.921fb54400000p+0")
PIO2_2 = float.fromhex("0x1.0b4611a600000p-34")
PIO2_3 = float.fromhex("0x1.3198a2e037073p-69")
TWO_OVER_PI = float.fromhex("0x1.45f306dc9c883p-1")
#: ln 2 = LN2_HI + LN2_LO (+ 1.3e-27): LN2_HI has 32 significant bits (k * LN2_HI exact for
#: |k| < 2^21).
LN2_HI = float.fromhex("0x1.62e42ff000000p-1")
LN2_LO = -float.fromhex("0x1.718432a1b0e26p-35")
LOG2E = float.fromhex("0x1.71547652b82fep+0")
SQRT2 = 1.4142135623730951
#: 1/n! for n = 0 .. 13 (the exponential's Taylor coefficients).
_INV_FACT = tuple(1.0 / float(np.prod(np.arange(1, n + 1, dtype=float))) for n in range(14))
#: 1/(2k+1), k = 0 .. 10 (the atanh series of the logarithm).
_INV_ODD = tuple(1.0 / (2 * k + 1) for k in range(11))
_TINY = 2.2250738585072014e-308  # smallest normal float64
_TWO54 = 18014398509481984.0


# ----------------------------------------------------------------------- bit casts, select
def bitcast(src: Any, dst: Any) -> Any:
    """A numba intrinsic that reinterprets the 64 bits of a ``src`` scalar as ``dst`` (numba
    types: float64, int64, uint64)."""
    llvm_dst = _llvm_ir.DoubleType() if dst == _types.float64 else _llvm_ir.IntType(64)

    def typer(typingctx, x):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], llvm_dst)

        return dst(src), codegen

    return intrinsic(typer)


_bitcast_to_int = bitcast(_types.float64, _types.int64)
_bitcast_to_float = bitcast(_types.int64, _types.float64)


def _kernel_impl(impl: Any):
    """Attach ``impl`` (numba-compatible, scalar) as the compiled version of a numpy-path
    function: :func:`clearance._jit.jitted` substitutes it (a plain ``numba.njit`` of a
    caller finds the overloads registered below)."""

    def mark(fn):
        fn.kernel_impl = impl
        return fn

    return mark


def _float_bits_k(x):
    return _bitcast_to_int(x)


def _bits_float_k(b):
    return _bitcast_to_float(b)


@intrinsic
def _select_float(typingctx, c, a, b):
    """An LLVM ``select`` of two float64 (no branch, so nothing for numba to inline as
    control flow)."""

    def codegen(context, builder, signature, args):
        fa = context.cast(builder, args[1], signature.args[1], _types.float64)
        fb = context.cast(builder, args[2], signature.args[2], _types.float64)
        return builder.select(args[0], fa, fb)

    return _types.float64(_types.boolean, a, b), codegen


def _select_k(c, a, b):
    return _select_float(c, a, b)


@_kernel_impl(_float_bits_k)
def float_bits(x: Any) -> Any:
    """The bits of float64 ``x`` as int64 (a bit cast)."""
    return np.asarray(x, np.float64).view(np.int64)[()]


@_kernel_impl(_bits_float_k)
def bits_float(b: Any) -> Any:
    """The float64 whose bits are int64 ``b`` (a bit cast)."""
    return np.asarray(b, np.int64).view(np.float64)[()]


@_kernel_impl(_select_k)
def select(c: Any, a: Any, b: Any) -> Any:
    """``a`` where ``c`` else ``b`` (``np.where`` on arrays, a select on scalars)."""
    return np.where(c, a, b)[()]


@overload(float_bits, inline="always")
def _ov_float_bits(x):
    return _float_bits_k


@overload(bits_float, inline="always")
def _ov_bits_float(b):
    return _bits_float_k


@overload(select, inline="always")
def _ov_select(c, a, b):
    return _select_k


# ----------------------------------------------------------------------- polynomials
@register_jitable
def sin_poly(r):
    """sin r for |r| <= π/4 (+ rounding): Taylor through r^17 (truncation < 1e-18)."""
    r2 = r * r
    p = 1.0 / 355687428096000.0
    p = p * r2 - 1.0 / 1307674368000.0
    p = p * r2 + 1.0 / 6227020800.0
    p = p * r2 - 1.0 / 39916800.0
    p = p * r2 + 1.0 / 362880.0
    p = p * r2 - 1.0 / 5040.0
    p = p * r2 + 1.0 / 120.0
    p = p * r2 - 1.0 / 6.0
    return r * (1.0 + r2 * p)


@register_jitable
def cos_poly(r):
    """cos r for |r| <= π/4 (+ rounding): Taylor through r^18 (truncation < 1e-18)."""
    r2 = r * r
    p = -1.0 / 6402373705728000.0
    p = p * r2 + 1.0 / 20922789888000.0
    p = p * r2 - 1.0 / 87178291200.0
    p = p * r2 + 1.0 / 479001600.0
    p = p * r2 - 1.0 / 3628800.0
    p = p * r2 + 1.0 / 40320.0
    p = p * r2 - 1.0 / 720.0
    p = p * r2 + 1.0 / 24.0
    p = p * r2 - 0.5
    return 1.0 + r2 * p


@register_jitable
def _exp_taylor(r):
    """e^r for |r| <= ln2/2: Taylor through r^13 (truncation < 5e-18 relative)."""
    p = _INV_FACT[13]
    p = p * r + _INV_FACT[12]
    p = p * r + _INV_FACT[11]
    p = p * r + _INV_FACT[10]
    p = p * r + _INV_FACT[9]
    p = p * r + _INV_FACT[8]
    p = p * r + _INV_FACT[7]
    p = p * r + _INV_FACT[6]
    p = p * r + _INV_FACT[5]
    p = p * r + _INV_FACT[4]
    p = p * r + _INV_FACT[3]
    p = p * r + 0.5
    return 1.0 + r + r * (r * p)


@register_jitable
def log_mantissa(m):
    """log m for m in [1/√2, √2]: 2 atanh(s), s = (m-1)/(m+1), series through s^21 (Horner
    in s^2; truncation below 1e-17 relative)."""
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    p = _INV_ODD[10]
    p = p * s2 + _INV_ODD[9]
    p = p * s2 + _INV_ODD[8]
    p = p * s2 + _INV_ODD[7]
    p = p * s2 + _INV_ODD[6]
    p = p * s2 + _INV_ODD[5]
    p = p * s2 + _INV_ODD[4]
    p = p * s2 + _INV_ODD[3]
    p = p * s2 + _INV_ODD[2]
    p = p * s2 + _INV_ODD[1]
    p = p * s2 + _INV_ODD[0]
    return 2.0 * s * p


# ----------------------------------------------------------------------- the functions
@register_jitable
def _quadrant(x):
    """(r, q): x = k π/2 + r with k = rint(2x/π), |r| <= π/4 (+ rounding), q = k mod 4 as a
    float in {0, 1, 2, 3}."""
    k = np.rint(x * TWO_OVER_PI)
    r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3
    q = k - 4.0 * np.floor(0.25 * k)
    return r, q


@register_jitable
def poly_sincos(x: Any) -> tuple[Any, Any]:
    """(sin x, cos x) [x in rad] for |x| < 1e5 (2 ulp; see the module docstring); NaN and
    ±inf give NaN.

    With x = kπ/2 + r: sin x = (s, c, −s, −c) and cos x = (c, −s, −c, s) for k mod 4 =
    0, 1, 2, 3, where s = sin r, c = cos r.  The selects are multiplications by exact 0/1
    and ±1 factors (the terms are finite), so the arithmetic stays branch-free.
    """
    r, q = _quadrant(x)
    s = sin_poly(r)
    c = cos_poly(r)
    odd = q - 2.0 * np.floor(0.5 * q)  # k mod 2
    sign_s = 1.0 - 2.0 * np.floor(0.5 * q)  # + for q in {0, 1}, - for {2, 3}
    t = np.floor(0.5 * (q + 1.0))  # 0, 1, 1, 2
    sign_c = 1.0 - 2.0 * (t - 2.0 * np.floor(0.5 * t))  # + for q in {0, 3}, - for {1, 2}
    sn = sign_s * (s * (1.0 - odd) + c * odd)
    cs = sign_c * (c * (1.0 - odd) + s * odd)
    return sn, cs


@register_jitable
def poly_exp(x: Any) -> Any:
    """e^x (2 ulp; subnormal results, 0 and inf as the C library; NaN gives NaN).

    x is clamped to [−746, 710] (beyond, e^x is 0 or inf in float64 anyway); then x = k ln2
    + r with k = rint(x/ln2), |r| <= ln2/2 (two-part ln 2), and e^x = e^r 2^k, the scale
    applied as 2^(k//2) 2^(k − k//2) so that both factors are normal floats for every k
    the clamp allows (k in [−1077, 1025]): subnormal results round once, 2^1024 overflows.
    """
    xc = np.fmin(np.fmax(x, -746.0), 710.0)  # fmin/fmax: a NaN x gives a finite xc
    k = np.rint(xc * LOG2E)
    r = (xc - k * LN2_HI) - k * LN2_LO
    p = _exp_taylor(r)
    k1 = np.floor(0.5 * k)
    s1 = bits_float(np.int64(k1 + 1023.0) << np.int64(52))
    s2 = bits_float(np.int64(k - k1 + 1023.0) << np.int64(52))
    return select(x != x, x, (p * s1) * s2)


@register_jitable
def poly_log(x: Any) -> Any:
    """Natural logarithm (2 ulp; log 0 = −inf, log of a negative or NaN = NaN, log inf = inf).

    x = 2^e m with m in [1/√2, √2] from the float's bits (subnormal x are scaled by 2^54
    first); log x = e ln2 + log m (two-part ln 2, :func:`log_mantissa`).
    """
    small = x < _TINY
    xs = select(small, x * _TWO54, x)
    b = float_bits(xs)
    e = np.float64((b >> np.int64(52)) & np.int64(0x7FF)) - 1023.0 - select(small, 54.0, 0.0)
    m = bits_float((b & np.int64(0x000FFFFFFFFFFFFF)) | np.int64(0x3FF0000000000000))
    big = m > SQRT2
    m = select(big, 0.5 * m, m)
    e = e + select(big, 1.0, 0.0)
    y = e * LN2_HI + (e * LN2_LO + log_mantissa(m))
    # special values: 0 -> -inf, negative or NaN -> NaN, +inf -> inf
    y = select(x == 0.0, -np.inf, y)
    y = select(x < 0.0, np.nan, y)
    y = select(x == np.inf, np.inf, y)
    return select(x != x, x, y)


@register_jitable
def poly_pow(x: Any, y: Any) -> Any:
    """x^y for x >= 0 as e^(y log x) (:func:`poly_exp`, :func:`poly_log`; relative error about
    (2 + |y log x|) ulp); 0^y = 0 for y > 0.  Negative x give NaN (the physics' bases are
    temperature, pressure and density ratios and Mach terms, all positive)."""
    return poly_exp(y * poly_log(x))


# ----------------------------------------------------------------------- the physics' face
@_kernel_impl(poly_sincos)
def sincos(x: Any) -> tuple[Any, Any]:
    """(sin x, cos x): numpy's on the numpy path, :func:`poly_sincos` compiled."""
    return np.sin(x), np.cos(x)


@_kernel_impl(poly_exp)
def exp(x: Any) -> Any:
    """e^x: numpy's on the numpy path, :func:`poly_exp` compiled."""
    return np.exp(x)


@_kernel_impl(poly_pow)
def pow_pos(x: Any, y: Any) -> Any:
    """x^y for x >= 0: numpy's on the numpy path, :func:`poly_pow` compiled."""
    return np.power(x, y)


@overload(sincos, inline="always")
def _ov_sincos(x: Any) -> Any:
    return poly_sincos


@overload(exp, inline="always")
def _ov_exp(x: Any) -> Any:
    return poly_exp


@overload(pow_pos, inline="always")
def _ov_pow_pos(x: Any, y: Any) -> Any:
    return poly_pow
