"""ISA atmosphere and air-data conversions against published reference values."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from scipy.optimize import brentq

from clearance.models.atmosphere import (
    A0_MS,
    FT_TO_M,
    KT_TO_MS,
    P0_PA,
    cas_to_tas,
    dynamic_pressure,
    impact_pressure_from_cas,
    isa,
    mach_from_tas,
    tas_to_cas,
)

# ICAO Standard Atmosphere (Doc 7488) table values: h [m], T [K], p [Pa], rho [kg/m3], a [m/s]
ISA_TABLE = [
    (0.0, 288.15, 101325.0, 1.2250, 340.294),
    (5000.0, 255.65, 54019.9, 0.73612, 320.529),
    (11000.0, 216.65, 22632.1, 0.36392, 295.070),
    (15000.0, 216.65, 12044.6, 0.19367, 295.070),
    (20000.0, 216.65, 5474.9, 0.088035, 295.070),
]


@pytest.mark.parametrize("h, T, p, rho, a", ISA_TABLE)
def test_isa_reference_values(h, T, p, rho, a):
    t_k, p_pa, rho_k, a_ms = isa(np.array([h]))
    # table values are printed to 5-6 significant digits
    assert t_k[0] == pytest.approx(T, abs=1e-9)
    assert p_pa[0] == pytest.approx(p, rel=2e-5)
    assert rho_k[0] == pytest.approx(rho, rel=5e-5)
    assert a_ms[0] == pytest.approx(a, rel=1e-5)


def test_isa_scalar_and_batch_agree_and_are_continuous():
    h = np.linspace(0.0, 20000.0, 2001)
    batch = isa(h)
    for i in (0, 1100, 2000):
        scalar = isa(float(h[i]))
        for b, s in zip(batch, scalar):
            assert b[i] == pytest.approx(s, rel=1e-15)
    # continuity across the tropopause
    lo = isa(11000.0 - 1e-6)
    hi = isa(11000.0 + 1e-6)
    for x, y in zip(lo, hi):
        assert x == pytest.approx(y, rel=1e-8)


def test_constants():
    assert KT_TO_MS == pytest.approx(0.514444, rel=1e-6)
    assert FT_TO_M == 0.3048
    assert A0_MS == pytest.approx(340.294, rel=1e-6)


def test_cas_equals_tas_at_sea_level():
    v = np.linspace(50.0, 300.0, 11)
    assert np.allclose(cas_to_tas(v, 0.0 * v), v, rtol=1e-12)
    assert np.allclose(tas_to_cas(v, 0.0 * v), v, rtol=1e-12)


def test_cas_tas_round_trip():
    rng = np.random.default_rng(0)
    vc = rng.uniform(80.0, 180.0, 500)
    h = rng.uniform(0.0, 13000.0, 500)
    vt = cas_to_tas(vc, h)
    assert np.all(vt[h > 100.0] > vc[h > 100.0])  # TAS > CAS above sea level
    assert np.allclose(tas_to_cas(vt, h), vc, rtol=1e-12, atol=0.0)


def test_cas_to_tas_against_independent_solve():
    """Mach from CAS solved independently from the isentropic pitot relation (brentq)."""
    for vcas_kt, h_ft in ((250.0, 10000.0), (300.0, 30000.0), (280.0, 39000.0)):
        h = h_ft * FT_TO_M
        qc = P0_PA * ((1.0 + 0.2 * (vcas_kt * KT_TO_MS / A0_MS) ** 2) ** 3.5 - 1.0)
        _, p, _, a = isa(h)
        mach = brentq(lambda m, p=p, qc=qc: p * ((1.0 + 0.2 * m * m) ** 3.5 - 1.0) - qc, 0.01, 1.0)
        assert cas_to_tas(vcas_kt * KT_TO_MS, h) == pytest.approx(mach * a, rel=1e-10)
        assert mach_from_tas(mach * a, h) == pytest.approx(mach, rel=1e-12)
    # published rule-of-thumb check: 250 kt CAS at 10 000 ft is about 288-289 kt TAS
    vt = cas_to_tas(250.0 * KT_TO_MS, 10000.0 * FT_TO_M) / KT_TO_MS
    assert 287.0 < vt < 290.0


def test_impact_and_dynamic_pressure_low_speed_limit():
    # at low speed the impact pressure tends to the incompressible dynamic pressure
    v = 20.0
    assert impact_pressure_from_cas(v) == pytest.approx(dynamic_pressure(1.225, v), rel=1e-3)
    assert dynamic_pressure(2.0, 3.0) == 9.0


def test_numba_scalar_equivalence():
    @numba.njit
    def kernel(h, vc):
        t, p, rho, a = isa(h)
        return t, p, rho, a, cas_to_tas(vc, h), tas_to_cas(vc, h)

    for h, vc in ((0.0, 100.0), (7000.0, 150.0), (12000.0, 170.0)):
        ref = isa(np.array([h])) + (cas_to_tas(np.array([vc]), h), tas_to_cas(np.array([vc]), h))
        got = kernel(h, vc)
        for g, r in zip(got, ref):
            assert g == pytest.approx(float(np.asarray(r).reshape(-1)[0]), rel=1e-13)
