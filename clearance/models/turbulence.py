"""Dryden turbulence (MIL-F-8785C), longitudinal ``ug`` and vertical ``wg``, discretised exactly.

Spectra (MIL-F-8785C, Dryden form; spatial frequency ``Omega`` [rad/m], one-sided, integrating
to the variance over ``[0, inf)``)::

    Phi_u(Omega) = sigma_u**2 * (2 L_u / pi) / (1 + (L_u Omega)**2)
    Phi_w(Omega) = sigma_w**2 * (L_w / pi) * (1 + 3 (L_w Omega)**2) / (1 + (L_w Omega)**2)**2

Frozen field flown through at true airspeed ``V``: ``omega = V Omega`` and
``Phi(omega) = Phi(Omega) / V``.  Forming filters driven by unit-intensity white noise ``xi``
(``E[xi(t) xi(s)] = delta(t - s)``)::

    H_u(s) = sigma_u sqrt(2 L_u / V) / (1 + T_u s),                     T_u = L_u / V
    H_w(s) = sigma_w sqrt(L_w / V) (1 + sqrt(3) T_w s) / (1 + T_w s)**2, T_w = L_w / V

(their outputs have variances ``sigma_u**2`` and ``sigma_w**2`` and the one-sided temporal
spectra above).  Realisations (states)::

    u:  x_u' = -x_u / T_u + sigma_u sqrt(2 / T_u) xi_u,          ug = x_u
    w:  x_1' = -x_1 / T_w + xi_w,   x_2' = -x_2 / T_w + x_1,
        wg = sigma_w sqrt(T_w) [sqrt(3) x_1 / T_w + (1 - sqrt(3)) x_2 / T_w**2]

The white noise is replaced by a zero-order-held sequence ``xi = n_k / sqrt(dt)`` on
``[k dt, (k+1) dt)``, ``n_k ~ N(0, 1)`` supplied by the caller (a counter-based generator
elsewhere), and the filters are discretised *exactly* for that held input (matrix exponential
of the Jordan block in closed form).  The discrete output spectrum equals the analytic Dryden
spectrum times the ZOH factor ``sinc(f dt)**2`` (plus aliasing): for ``T >> dt`` (here
``T_w >= 0.1 s`` at 10 ft and 150 m/s, ``T ~ 2-8 s`` in cruise) the difference is negligible;
:func:`dryden_discrete_variance` gives the exact variance of the discrete output.

Scales and intensities (MIL-F-8785C):

- *low altitude* (``h < 1000 ft``): ``L_w = h``, ``L_u = h / (0.177 + 0.000823 h)**1.2`` (ft),
  ``sigma_w = 0.1 W20``, ``sigma_u = sigma_w / (0.177 + 0.000823 h)**0.4``, with the wind speed
  at 20 ft ``W20`` = 15 / 30 / 45 kt for light / moderate / severe;
- *medium/high altitude* (``h > 2000 ft``): ``L_u = L_w = 1750 ft``; ``sigma_u = sigma_w`` from
  the exceedance-probability table (MIL-F-8785C Fig. 7): light 1e-2, moderate 1e-3,
  severe 1e-5;
- between 1000 and 2000 ft: linear interpolation in altitude of scales and intensities.

The scales and intensities depend on ``V`` and ``h``; :func:`dryden_coefficients` is called once
per scenario (at the trim point: turbulence is a small perturbation of a given flight point) and
:func:`dryden_step` is the ufunc-only per-step update.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, FloatArray, isa
from clearance.vmath import sincos

__all__ = [
    "DRYDEN_STATE_SIZE",
    "DRYDEN_STATE_FIELDS",
    "INTENSITY_NAMES",
    "DrydenCoefficients",
    "turbulence_scales",
    "dryden_coefficients",
    "dryden_initial_state",
    "dryden_step",
    "dryden_psd",
    "dryden_discrete_variance",
    "gust_reference_velocity",
    "gust_design_velocity",
    "discrete_gust",
]

#: Intensity codes: 0 none, 1 light, 2 moderate, 3 severe.
INTENSITY_NAMES = ("none", "light", "moderate", "severe")

#: Names of the Dryden filter states, in order.
DRYDEN_STATE_FIELDS = ("x_u", "x_w1", "x_w2")
#: Number of Dryden filter states.
DRYDEN_STATE_SIZE = len(DRYDEN_STATE_FIELDS)

#: MIL-F-8785C Fig. 7 altitudes [ft] of the medium/high-altitude intensity table.
POE_ALTITUDES_FT = np.array(
    [500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0]
    + [75000.0, 80000.0]
)
#: MIL-F-8785C Fig. 7 RMS intensities [ft/s] (sigma_u = sigma_v = sigma_w), rows: none (zero),
#: light (probability of exceedance 1e-2), moderate (1e-3), severe (1e-5).
POE_SIGMA_FPS = np.array(
    [
        [0.0] * 12,
        [6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0],
        [8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0],
        [15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1],
    ]
)
#: MIL-F-8785C low-altitude wind speed at 20 ft [kt] per intensity code.
W20_KT = np.array([0.0, 15.0, 30.0, 45.0])
#: MIL-F-8785C medium/high-altitude scale length [ft] (Dryden form).
L_HIGH_FT = 1750.0
#: Low-altitude law used below this altitude [ft]; table above H_HIGH_FT; linear in between.
H_LOW_FT = 1000.0
H_HIGH_FT = 2000.0
#: Altitude floor of the low-altitude law [ft] (L_w = h would vanish on the ground).
H_FLOOR_FT = 10.0
#: Airspeed floor [m/s] for the time constants L / V.
V_FLOOR_MS = 1.0

_SQRT3 = 3.0**0.5


class DrydenCoefficients(NamedTuple):
    """Coefficients of the discretised Dryden filters; every field has shape (B,).

    ``a_u``, ``b_u``: ``x_u <- a_u x_u + b_u n_u`` (``ug = x_u``).
    ``a_w``, ``f_w``, ``b_w1``, ``b_w2``: ``x_1 <- a_w x_1 + b_w1 n_w``,
    ``x_2 <- f_w x_1 + a_w x_2 + b_w2 n_w``; ``wg = c_w1 x_1 + c_w2 x_2``.
    Also the physical quantities (for reports and tests): ``sigma_u_ms``, ``sigma_w_ms``,
    ``l_u_m``, ``l_w_m``, ``v_ms``, ``dt_s``.
    """

    a_u: np.ndarray
    b_u: np.ndarray
    a_w: np.ndarray
    f_w: np.ndarray
    b_w1: np.ndarray
    b_w2: np.ndarray
    c_w1: np.ndarray
    c_w2: np.ndarray
    sigma_u_ms: np.ndarray
    sigma_w_ms: np.ndarray
    l_u_m: np.ndarray
    l_w_m: np.ndarray
    v_ms: np.ndarray
    dt_s: np.ndarray


def turbulence_scales(
    h_m: FloatArray, intensity_code: FloatArray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """MIL-F-8785C scale lengths and RMS intensities.

    Parameters
    ----------
    h_m : float or ndarray, shape (B,)
        Altitude above ground [m].
    intensity_code : int or ndarray, shape (B,)
        0 none, 1 light, 2 moderate, 3 severe.

    Returns
    -------
    l_u_m, l_w_m, sigma_u_ms, sigma_w_ms : ndarray, shape (B,)
        Scale lengths [m] and RMS intensities [m/s] of ``ug`` and ``wg``.
    """
    h_m, code = np.broadcast_arrays(
        np.atleast_1d(np.asarray(h_m, dtype=float)), np.atleast_1d(np.asarray(intensity_code))
    )
    code_i = np.asarray(code).astype(int)
    if np.any((code_i < 0) | (code_i > 3)) or np.any(code_i != np.asarray(code)):
        raise ValueError(f"intensity_code must be 0, 1, 2 or 3, got {np.unique(code)}")
    h_ft = np.maximum(np.asarray(h_m, dtype=float) / FT_TO_M, H_FLOOR_FT)

    def low(hf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        k = 0.177 + 0.000823 * hf
        l_w = hf
        l_u = hf / k**1.2
        s_w = 0.1 * W20_KT[code_i] * KT_TO_MS
        s_u = s_w / k**0.4
        return l_u * FT_TO_M, l_w * FT_TO_M, s_u, s_w

    sig_hi = np.empty_like(h_ft)
    for c in range(4):
        sel = code_i == c
        sig_hi[sel] = np.interp(h_ft[sel], POE_ALTITUDES_FT, POE_SIGMA_FPS[c]) * FT_TO_M
    l_hi = np.full_like(h_ft, L_HIGH_FT * FT_TO_M)
    lu_lo, lw_lo, su_lo, sw_lo = low(np.minimum(h_ft, H_LOW_FT))
    # interpolate between the low-altitude law at 1000 ft and the table at 2000 ft
    sig_2000 = np.empty_like(h_ft)
    for c in range(4):
        sel = code_i == c
        sig_2000[sel] = np.interp(H_HIGH_FT, POE_ALTITUDES_FT, POE_SIGMA_FPS[c]) * FT_TO_M
    t = np.clip((h_ft - H_LOW_FT) / (H_HIGH_FT - H_LOW_FT), 0.0, 1.0)
    below = h_ft <= H_LOW_FT
    above = h_ft >= H_HIGH_FT
    l_u = np.where(below, lu_lo, np.where(above, l_hi, lu_lo + t * (l_hi - lu_lo)))
    l_w = np.where(below, lw_lo, np.where(above, l_hi, lw_lo + t * (l_hi - lw_lo)))
    s_u = np.where(below, su_lo, np.where(above, sig_hi, su_lo + t * (sig_2000 - su_lo)))
    s_w = np.where(below, sw_lo, np.where(above, sig_hi, sw_lo + t * (sig_2000 - sw_lo)))
    return l_u, l_w, s_u, s_w


def dryden_coefficients(
    V_ms: FloatArray, h_m: FloatArray, intensity_code: FloatArray, dt: float
) -> DrydenCoefficients:
    """Exact ZOH discretisation of the Dryden forming filters at airspeed ``V`` and altitude ``h``.

    Parameters
    ----------
    V_ms : float or ndarray, shape (B,)
        True airspeed [m/s] (floored at 1 m/s).
    h_m : float or ndarray, shape (B,)
        Altitude [m].
    intensity_code : int or ndarray, shape (B,)
        0 none (coefficients exactly zero: ``ug = wg = 0``), 1 light, 2 moderate, 3 severe.
    dt : float
        Step [s].

    Returns
    -------
    DrydenCoefficients
        Fields of shape (B,).
    """
    V_ms, h_m, intensity_code = np.broadcast_arrays(
        np.atleast_1d(np.asarray(V_ms, dtype=float)),
        np.atleast_1d(np.asarray(h_m, dtype=float)),
        np.atleast_1d(np.asarray(intensity_code)),
    )
    l_u, l_w, s_u, s_w = turbulence_scales(h_m, intensity_code)
    v = np.maximum(np.asarray(V_ms, dtype=float), V_FLOOR_MS)
    dt = float(dt)
    # u: first order, ug = x_u
    t_u = l_u / v
    a_u = np.exp(-dt / t_u)
    # x_u' = -x_u/T + sigma sqrt(2/T) xi, xi = n/sqrt(dt) held: gain int_0^dt e^{-s/T} ds = T(1-a)
    b_u = s_u * np.sqrt(2.0 / t_u) * t_u * (-np.expm1(-dt / t_u)) / np.sqrt(dt)
    # w: Jordan block, p = 1/T_w
    t_w = l_w / v
    p = 1.0 / t_w
    x = p * dt
    a_w = np.exp(-x)
    f_w = dt * a_w
    g1 = -np.expm1(-x) / p  # int_0^dt e^{-p s} ds
    g2 = (-np.expm1(-x) - x * a_w) / (p * p)  # int_0^dt s e^{-p s} ds
    small = x < 1e-4  # series for the cancellation-prone g2
    g2 = np.where(small, dt * dt * (0.5 - x / 3.0 + x * x / 8.0), g2)
    b_w1 = g1 / np.sqrt(dt)
    b_w2 = g2 / np.sqrt(dt)
    gain = s_w * np.sqrt(t_w)
    c_w1 = gain * _SQRT3 / t_w
    c_w2 = gain * (1.0 - _SQRT3) / (t_w * t_w)
    return DrydenCoefficients(
        a_u=a_u,
        b_u=b_u,
        a_w=a_w,
        f_w=f_w,
        b_w1=b_w1,
        b_w2=b_w2,
        c_w1=c_w1,
        c_w2=c_w2,
        sigma_u_ms=s_u,
        sigma_w_ms=s_w,
        l_u_m=l_u,
        l_w_m=l_w,
        v_ms=v,
        dt_s=np.full_like(v, dt),
    )


@register_jitable
def dryden_step(
    state: tuple, coeffs: tuple, n_u: FloatArray, n_w: FloatArray
) -> tuple[tuple, FloatArray, FloatArray]:
    """Advance the Dryden filters by one step (ufunc-only).

    Parameters
    ----------
    state : tuple (x_u, x_w1, x_w2) of floats or arrays (B,)
        Filter states (``DRYDEN_STATE_FIELDS``).
    coeffs : DrydenCoefficients (or a tuple with its first 8 fields in order)
        From :func:`dryden_coefficients`.
    n_u, n_w : float or ndarray (B,)
        Independent unit-variance normal samples for this step.

    Returns
    -------
    new_state : tuple of 3
    ug : longitudinal gust [m/s] (positive = headwind in the aircraft model)
    wg : vertical gust [m/s] (positive = updraft in the aircraft model)
        Outputs of the *new* state, i.e. the gust over the coming step.
    """
    x_u, x1, x2 = state
    a_u = coeffs[0]
    b_u = coeffs[1]
    a_w = coeffs[2]
    f_w = coeffs[3]
    b_w1 = coeffs[4]
    b_w2 = coeffs[5]
    c_w1 = coeffs[6]
    c_w2 = coeffs[7]
    xu_new = a_u * x_u + b_u * n_u
    x1_new = a_w * x1 + b_w1 * n_w
    x2_new = f_w * x1 + a_w * x2 + b_w2 * n_w
    return (xu_new, x1_new, x2_new), xu_new, c_w1 * x1_new + c_w2 * x2_new


def _w_matrices(c: DrydenCoefficients) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = c.a_w.shape[0]
    phi = np.zeros((n, 2, 2))
    phi[:, 0, 0] = c.a_w
    phi[:, 1, 0] = c.f_w
    phi[:, 1, 1] = c.a_w
    gam = np.stack([c.b_w1, c.b_w2], axis=-1)
    cc = np.stack([c.c_w1, c.c_w2], axis=-1)
    return phi, gam, cc


def _w_stationary_cov(c: DrydenCoefficients) -> np.ndarray:
    """Stationary covariance (B, 2, 2) of the discrete w-filter state (exact, closed form)."""
    a = c.a_w
    f = c.f_w
    g1 = c.b_w1
    g2 = c.b_w2
    # P = Phi P Phi' + g g' with Phi = [[a, 0], [f, a]]:
    p11 = g1 * g1 / (1.0 - a * a)
    p12 = (a * f * p11 + g1 * g2) / (1.0 - a * a)
    p22 = (f * f * p11 + 2.0 * a * f * p12 + g2 * g2) / (1.0 - a * a)
    out = np.empty((a.shape[0], 2, 2))
    out[:, 0, 0] = p11
    out[:, 0, 1] = out[:, 1, 0] = p12
    out[:, 1, 1] = p22
    return out


def dryden_discrete_variance(c: DrydenCoefficients) -> tuple[np.ndarray, np.ndarray]:
    """Exact stationary variances of the discrete ``ug`` and ``wg`` (shape (B,) each) [m2/s2].

    They differ from ``sigma**2`` only by the ZOH effect (relative ``O(dt / T)``).
    """
    var_u = c.b_u * c.b_u / (1.0 - c.a_u * c.a_u)
    cov = _w_stationary_cov(c)
    _, _, cc = _w_matrices(c)
    var_w = np.einsum("bi,bij,bj->b", cc, cov, cc)
    return var_u, var_w


def dryden_initial_state(
    c: DrydenCoefficients, n0: FloatArray, n1: FloatArray, n2: FloatArray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A state drawn from the stationary distribution of the discrete filters.

    Starting from it (rather than from zero) makes the turbulence stationary from ``t = 0``;
    useful since ``T_u = L_u / V`` is ~2-8 s in cruise, comparable to a scenario.

    Parameters
    ----------
    c : DrydenCoefficients
    n0, n1, n2 : float or ndarray, shape (B,)
        Independent unit normal samples.

    Returns
    -------
    tuple (x_u, x_w1, x_w2) of arrays (B,)
    """
    n0, n1, n2 = np.broadcast_arrays(
        *[np.atleast_1d(np.asarray(x, dtype=float)) for x in (n0, n1, n2)]
    )
    sd_u = np.sqrt(c.b_u * c.b_u / (1.0 - c.a_u * c.a_u))
    cov = _w_stationary_cov(c)
    # 2x2 Cholesky, zero-safe
    l11 = np.sqrt(np.maximum(cov[:, 0, 0], 0.0))
    l21 = np.where(l11 > 0.0, cov[:, 1, 0] / np.where(l11 > 0.0, l11, 1.0), 0.0)
    l22 = np.sqrt(np.maximum(cov[:, 1, 1] - l21 * l21, 0.0))
    return sd_u * n0, l11 * n1, l21 * n1 + l22 * n2


def dryden_psd(
    f_hz: np.ndarray,
    V_ms: float,
    l_u_m: float,
    l_w_m: float,
    sigma_u_ms: float,
    sigma_w_ms: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic one-sided Dryden temporal PSDs [(m/s)^2 / Hz] of ``ug`` and ``wg`` at ``f_hz``.

    ``S(f) = 2 pi Phi(omega) = 2 pi Phi(Omega = 2 pi f / V) / V`` (one-sided: integrates to
    ``sigma**2`` over ``f`` in ``[0, inf)``), the convention of ``scipy.signal.welch``.
    """
    omega = 2.0 * np.pi * np.asarray(f_hz, dtype=float)
    tu = l_u_m / V_ms
    tw = l_w_m / V_ms
    phi_u = sigma_u_ms**2 * (2.0 * tu / np.pi) / (1.0 + (tu * omega) ** 2)
    phi_w = sigma_w_ms**2 * (tw / np.pi) * (1.0 + 3.0 * (tw * omega) ** 2)
    phi_w = phi_w / (1.0 + (tw * omega) ** 2) ** 2
    return 2.0 * np.pi * phi_u, 2.0 * np.pi * phi_w


# --------------------------------------------------------------------------------------------
# discrete 1-cosine gusts (CS-25.341(a))
# --------------------------------------------------------------------------------------------

#: CS-25.341(a)(5) reference gust velocity U_ref [m/s EAS] at its breakpoint altitudes [ft]:
#: 17.07 at sea level, linear to 13.41 at 15 000 ft, then linear to 6.36 at 60 000 ft.
GUST_UREF_ALT_FT = np.array([0.0, 15000.0, 60000.0])
GUST_UREF_EAS_MS = np.array([17.07, 13.41, 6.36])
#: CS-25.341(a)(2) gust gradient distance H (half the gust length) [m]: 9 .. 107 m.
GUST_H_MIN_M = 9.0
GUST_H_MAX_M = 107.0


def gust_reference_velocity(h_m: FloatArray) -> np.ndarray:
    """CS-25.341(a)(5) reference gust velocity U_ref at altitude h, as TAS [m/s].

    ``U_ref`` is defined in equivalent airspeed (linear in altitude between 0, 15 000 and
    60 000 ft); the true-airspeed value is ``U_ref sqrt(rho0 / rho(h))`` with the ISA
    densities of :func:`clearance.models.atmosphere.isa` (rho0 at sea level).

    Parameters
    ----------
    h_m : float or ndarray, shape (B,)
        Altitude [m].
    """
    h = np.asarray(h_m, dtype=float)
    u_eas = np.interp(h / FT_TO_M, GUST_UREF_ALT_FT, GUST_UREF_EAS_MS)
    _, _, rho, _ = isa(h)
    _, _, rho0, _ = isa(0.0)
    return u_eas * np.sqrt(rho0 / rho)


def gust_design_velocity(h_m: FloatArray, length_m: FloatArray,
                         alleviation: FloatArray) -> np.ndarray:
    """CS-25.341(a)(4) design gust velocity ``U_ds = U_ref F_g (H / 107 m)^(1/6)`` as TAS [m/s].

    Parameters
    ----------
    h_m, length_m, alleviation : float or ndarray, shape (B,)
        Altitude [m], gradient distance H [m] (9 .. 107 m) and flight-profile alleviation
        factor F_g (0 < F_g <= 1; 1 is the conservative value at the maximum operating
        altitude).
    """
    H = np.asarray(length_m, dtype=float)
    return gust_reference_velocity(h_m) * np.asarray(alleviation, float) * (
        H / GUST_H_MAX_M) ** (1.0 / 6.0)


@register_jitable
def discrete_gust(t: FloatArray, onset_s: FloatArray, rate_per_s: FloatArray,
                  amplitude_ms: FloatArray) -> FloatArray:
    """One-minus-cosine gust of CS-25.341(a)(1) at time t (ufunc-only).

    ``U = (U_ds / 2) (1 - cos(pi s / H))`` for a penetration distance ``0 <= s = V (t - t_g)
    <= 2 H``, zero outside; written with the cycle count ``c = (t - t_g) rate``,
    ``rate = V / (2 H)`` [1/s], as ``U = (A / 2)(1 - cos(2 pi c))`` for ``0 <= c <= 1``.

    Parameters
    ----------
    t, onset_s, rate_per_s, amplitude_ms : float or ndarray, shape (B,)
        Time [s], gust onset t_g [s], ``V / (2 H)`` [1/s] and signed amplitude A = U_ds [m/s]
        (zero: no gust).

    Returns
    -------
    Gust velocity [m/s], same shape.
    """
    c = (t - onset_s) * rate_per_s
    inside = 1.0 * (c >= 0.0) * (c <= 1.0)
    cc = np.minimum(np.maximum(c, 0.0), 1.0)
    return inside * (0.5 * amplitude_ms) * (1.0 - sincos(2.0 * np.pi * cc)[1])
