"""International Standard Atmosphere (ISA, ICAO Doc 7488) and air-data conversions.

Troposphere (0-11 km geopotential, lapse rate -6.5 K/km) and lower stratosphere (11-20 km,
isothermal at 216.65 K).  Altitudes are geopotential metres (the difference to geometric altitude
is 0.2 % at 12 km and is ignored).  Below sea level the tropospheric law is continued; above
20 km the isothermal law is continued (outside the range of use, no error is raised: these
functions run inside the simulation kernel).

Every function here is *ufunc-only*: arithmetic and NumPy ufuncs, no branches on values, no array
creation.  It accepts NumPy arrays of any shape (typically ``(B,)``, one entry per scenario) and
plain floats, also inside a ``numba.njit`` function: each is registered with
:func:`numba.extending.register_jitable`, so a compiled kernel can call it (and functions that
call it) directly, while a Python caller gets the plain NumPy function.

The calibrated-airspeed conversions use the compressible, subsonic Saint-Venant (isentropic
pitot) relations:

- impact pressure from CAS (sea-level reference):
  ``qc = p0 * ((1 + (gamma-1)/2 * (vcas/a0)**2) ** (gamma/(gamma-1)) - 1)``
- Mach number from impact pressure and static pressure:
  ``M = sqrt(2/(gamma-1) * ((qc/p + 1) ** ((gamma-1)/gamma) - 1))``

They are valid below Mach 1 (the cruise envelope of this package stops at M 0.82).
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from clearance.vmath import exp, pow_pos

#: Type of the arguments of the ufunc-only functions: a float or an array (typically (B,)).
FloatArray = float | np.ndarray

#: Knot in m/s (1 kt = 1852 m / 3600 s, exact).
KT_TO_MS = 1852.0 / 3600.0
#: Foot in m (international foot, exact).
FT_TO_M = 0.3048

#: Sea-level standard temperature [K].
T0_K = 288.15
#: Sea-level standard pressure [Pa].
P0_PA = 101325.0
#: Standard gravity [m/s2].
G0_MS2 = 9.80665
#: Specific gas constant of dry air [J/(kg K)] (ISA value 287.05287).
R_AIR = 287.05287
#: Ratio of specific heats of air [-].
GAMMA_AIR = 1.4
#: Tropospheric temperature lapse rate [K/m].
LAPSE_K_PER_M = 0.0065
#: Tropopause altitude [m].
H_TROPOPAUSE_M = 11000.0
#: Tropopause temperature [K].
T11_K = T0_K - LAPSE_K_PER_M * H_TROPOPAUSE_M
#: Exponent of the tropospheric pressure law g0 / (L R) [-].
_P_EXP = G0_MS2 / (LAPSE_K_PER_M * R_AIR)
#: Sea-level density [kg/m3] (1.2250).
RHO0_KGM3 = P0_PA / (R_AIR * T0_K)
#: Sea-level speed of sound [m/s] (340.294).
A0_MS = (GAMMA_AIR * R_AIR * T0_K) ** 0.5

_KAPPA = (GAMMA_AIR - 1.0) / GAMMA_AIR  # 2/7
_INV_KAPPA = GAMMA_AIR / (GAMMA_AIR - 1.0)  # 3.5
_HALF_GM1 = 0.5 * (GAMMA_AIR - 1.0)  # 0.2


@register_jitable
def isa(h_m: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """ISA temperature, pressure, density and speed of sound.

    Parameters
    ----------
    h_m : float or ndarray, shape (B,)
        Geopotential altitude [m], meant for 0-20 000 m.

    Returns
    -------
    temperature_k, pressure_pa, density_kgm3, sound_speed_ms : same shape as ``h_m``
        Static temperature [K], static pressure [Pa], density [kg/m3], speed of sound [m/s].
    """
    h_trop = np.minimum(h_m, H_TROPOPAUSE_M)
    h_strat = np.maximum(h_m - H_TROPOPAUSE_M, 0.0)
    temperature = T0_K - LAPSE_K_PER_M * h_trop
    pressure = (
        P0_PA * pow_pos(temperature / T0_K, _P_EXP) * exp(-G0_MS2 / (R_AIR * T11_K) * h_strat)
    )
    density = pressure / (R_AIR * temperature)
    sound_speed = np.sqrt(GAMMA_AIR * R_AIR * temperature)
    return temperature, pressure, density, sound_speed


@register_jitable
def dynamic_pressure(rho: FloatArray, v: FloatArray) -> FloatArray:
    """Incompressible dynamic pressure ``0.5 rho v**2`` [Pa].

    Parameters
    ----------
    rho : float or ndarray, shape (B,)
        Density [kg/m3].
    v : float or ndarray, shape (B,)
        True airspeed [m/s].
    """
    return 0.5 * rho * v * v


@register_jitable
def impact_pressure_from_cas(vcas_ms: FloatArray) -> FloatArray:
    """Impact (pitot minus static) pressure ``qc`` [Pa] from calibrated airspeed [m/s]."""
    ratio = vcas_ms / A0_MS
    return P0_PA * (pow_pos(1.0 + _HALF_GM1 * ratio * ratio, _INV_KAPPA) - 1.0)


@register_jitable
def mach_from_impact_pressure(qc_pa: FloatArray, p_pa: FloatArray) -> FloatArray:
    """Subsonic Mach number from impact pressure and static pressure (both Pa)."""
    return np.sqrt(np.maximum(pow_pos(qc_pa / p_pa + 1.0, _KAPPA) - 1.0, 0.0) / _HALF_GM1)


@register_jitable
def mach_from_tas(vtas_ms: FloatArray, h_m: FloatArray) -> FloatArray:
    """Mach number from true airspeed [m/s] and altitude [m] (ISA)."""
    _, _, _, a = isa(h_m)
    return vtas_ms / a


@register_jitable
def cas_to_tas(vcas_ms: FloatArray, h_m: FloatArray) -> FloatArray:
    """True airspeed [m/s] from calibrated airspeed [m/s] at ISA altitude ``h_m`` [m].

    Parameters
    ----------
    vcas_ms : float or ndarray, shape (B,)
        Calibrated airspeed [m/s] (subsonic).
    h_m : float or ndarray, shape (B,)
        Geopotential altitude [m].

    Returns
    -------
    vtas_ms : same shape
        True airspeed [m/s].
    """
    _, p, _, a = isa(h_m)
    mach = mach_from_impact_pressure(impact_pressure_from_cas(vcas_ms), p)
    return mach * a


@register_jitable
def tas_to_cas(vtas_ms: FloatArray, h_m: FloatArray) -> FloatArray:
    """Calibrated airspeed [m/s] from true airspeed [m/s] at ISA altitude ``h_m`` [m].

    Parameters
    ----------
    vtas_ms : float or ndarray, shape (B,)
        True airspeed [m/s] (subsonic).
    h_m : float or ndarray, shape (B,)
        Geopotential altitude [m].

    Returns
    -------
    vcas_ms : same shape
        Calibrated airspeed [m/s].
    """
    _, p, _, a = isa(h_m)
    mach = vtas_ms / a
    z = 1.0 + _HALF_GM1 * mach * mach
    qc = p * (z * z * z * np.sqrt(z) - 1.0)  # z ** 3.5, without a pow call
    return A0_MS * np.sqrt(np.maximum(pow_pos(qc / P0_PA + 1.0, _KAPPA) - 1.0, 0.0) / _HALF_GM1)
