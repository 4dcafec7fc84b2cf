"""clearance.vmath against exact arithmetic, the C library, and itself compiled.

References: π and ln 2 from exact integer arithmetic (Machin's formula, the atanh series),
``math.sin``/``math.cos``/``math.exp``/``math.log`` of the C library (correctly rounded to
within 1 ulp on glibc), and ``fractions.Fraction`` for the split constants.  Tolerances:
the module's stated 2 ulp for sin, cos, exp and log (Taylor truncations below 1e-18, a few
roundings in Horner's scheme), and 8 ulp for pow_pos on the physics' range (its e^(y log x)
carries the rounding of y log x: about |y log x| ulp more; measured 7 at most).
"""

from __future__ import annotations

import math
from fractions import Fraction

import numba
import numpy as np
import pytest

from clearance import vmath as vm
from clearance._jit import jitted


def _atan_inv(n: int, bits: int) -> int:
    """atan(1/n) * 2^bits (truncated series, integer arithmetic)."""
    s, t, k, n2 = 0, (1 << bits) // n, 0, n * n
    while t:
        s += t // (2 * k + 1) if k % 2 == 0 else -(t // (2 * k + 1))
        t //= n2
        k += 1
    return s


def _atanh_inv(n: int, bits: int) -> int:
    s, t, k, n2 = 0, (1 << bits) // n, 0, n * n
    while t:
        s += t // (2 * k + 1)
        t //= n2
        k += 1
    return s


BITS = 300
PI = Fraction(4 * (4 * _atan_inv(5, BITS) - _atan_inv(239, BITS)), 1 << BITS)
LN2 = Fraction(2 * _atanh_inv(3, BITS), 1 << BITS)


def _sig_bits(x: float) -> int:
    m, _ = math.frexp(x)
    n = Fraction(m).limit_denominator(1 << 60)
    return n.denominator.bit_length() - 1


def test_split_constants_are_exact_splits():
    """π/2 = PIO2_1 + PIO2_2 + PIO2_3 to 1e-36, the first two with 33 bits (so k·PIO2_i is
    exact for |k| < 2^20); ln 2 = LN2_HI + LN2_LO to 1e-26, LN2_HI with 32 bits."""
    rest = PI / 2 - Fraction(vm.PIO2_1) - Fraction(vm.PIO2_2) - Fraction(vm.PIO2_3)
    assert abs(float(rest)) < 1e-36
    assert _sig_bits(vm.PIO2_1) <= 33 and _sig_bits(vm.PIO2_2) <= 33
    rest = LN2 - Fraction(vm.LN2_HI) - Fraction(vm.LN2_LO)
    assert abs(float(rest)) < 1e-26
    assert _sig_bits(vm.LN2_HI) <= 32
    assert vm.TWO_OVER_PI == float(2 / PI)
    assert vm.LOG2E == float(1 / LN2)


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    with np.errstate(all="ignore"):
        d = np.abs(got - want) / np.spacing(np.abs(want))
    d[(got == want) | (np.isnan(got) & np.isnan(want))] = 0.0
    return d


RNG = np.random.default_rng(20261215)
X_TRIG = np.concatenate([RNG.uniform(-4.0, 4.0, 100_000), RNG.uniform(-1e5, 1e5, 20_000),
                         np.pi / 4 * np.arange(-40, 41)])
X_EXP = np.concatenate([RNG.uniform(-40.0, 40.0, 100_000), RNG.uniform(-745.0, 709.0, 20_000)])
X_LOG = np.concatenate([RNG.uniform(0.0, 4.0, 100_000), 10.0 ** RNG.uniform(-300, 300, 20_000),
                        np.array([5e-324, 1e-310, 1.0, 2.0, 0.5])])


@pytest.mark.parametrize("name, fn, ref, x", [
    ("sin", lambda x: vm.poly_sincos(x)[0], math.sin, X_TRIG),
    ("cos", lambda x: vm.poly_sincos(x)[1], math.cos, X_TRIG),
    ("exp", vm.poly_exp, math.exp, X_EXP),
    ("log", vm.poly_log, math.log, X_LOG),
])
def test_within_two_ulp_of_the_c_library(name, fn, ref, x):
    want = np.array([ref(v) for v in x])
    got = fn(x)
    assert _ulps(got, want).max() <= 2.0, name


def test_pow_pos_on_the_physics_range():
    """Bases in [0.5, 2] and exponents in [-6, 6] (temperature, pressure and density ratios;
    the ISA exponent 5.256, Mach terms 2/7 and 3.5): within 8 ulp of x**y."""
    x = RNG.uniform(0.5, 2.0, 100_000)
    y = RNG.uniform(-6.0, 6.0, 100_000)
    assert _ulps(vm.poly_pow(x, y), x**y).max() <= 8.0
    assert vm.poly_pow(1.0, 5.3) == 1.0
    assert vm.poly_pow(0.0, 2.0) == 0.0


def test_special_values_follow_the_c_library():
    with np.errstate(all="ignore"):
        s, c = vm.poly_sincos(np.array([np.nan, np.inf]))
        assert np.isnan(s).all() and np.isnan(c).all()
        e, lg = vm.poly_exp, vm.poly_log
        assert e(np.inf) == np.inf and e(-np.inf) == 0.0 and np.isnan(e(np.nan))
        assert e(709.79) == np.inf and e(-746.0) == 0.0
        assert e(-745.1) == 5e-324  # the smallest subnormal, as math.exp
        assert lg(0.0) == -np.inf and lg(np.inf) == np.inf
        assert np.isnan(lg(-1.0)) and np.isnan(lg(np.nan))
        assert lg(5e-324) == math.log(5e-324)


def _loop(x, y, out):
    for i in range(x.shape[0]):
        s, c = vm.sincos(x[i])
        out[0, i] = s
        out[1, i] = c
        out[2, i] = vm.exp(y[i])
        out[3, i] = vm.poly_log(np.abs(x[i]))
        out[4, i] = vm.pow_pos(np.abs(x[i]), 0.2857142857142857)


@pytest.mark.parametrize("compile_with", ["jitted", "njit"])
def test_compiled_scalars_equal_numpy_arrays_bit_for_bit(compile_with):
    """Compiled, the physics' face (sincos, exp, pow_pos) is the poly_* functions: the
    kernel's path (``jitted`` substitutes them and the bit casts) and a plain ``numba.njit``
    (the overloads) give the bits of the poly_* functions run by numpy on arrays."""
    x = np.concatenate([X_TRIG[:20_000], [0.0, np.inf, -np.inf, np.nan, 1e-310]])
    y = np.concatenate([X_EXP[:20_000], [0.0, np.inf, -np.inf, np.nan, -745.1]])
    fn = jitted(_loop) if compile_with == "jitted" else numba.njit(_loop)
    out = np.empty((5, x.size))
    fn(x, y, out)
    with np.errstate(all="ignore"):
        want = [*vm.poly_sincos(x), vm.poly_exp(y), vm.poly_log(np.abs(x)),
                vm.poly_pow(np.abs(x), 0.2857142857142857)]
    for k in range(5):
        np.testing.assert_array_equal(out[k], want[k])


def test_numpy_path_is_numpy():
    """On arrays the physics' face is numpy's own functions (the independent reference)."""
    x = X_TRIG[:1000]
    np.testing.assert_array_equal(vm.sincos(x)[0], np.sin(x))
    np.testing.assert_array_equal(vm.exp(x), np.exp(x))
    np.testing.assert_array_equal(vm.pow_pos(np.abs(x), 5.2559), np.abs(x) ** 5.2559)


def test_scalars_come_back_as_scalars():
    assert np.ndim(vm.poly_sincos(0.5)[0]) == 0 and np.ndim(vm.poly_exp(1.0)) == 0
    assert vm.float_bits(1.0) == 0x3FF0000000000000 and vm.bits_float(0x3FF0000000000000) == 1.0
