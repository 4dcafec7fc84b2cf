"""Quasi-LPV gain model of the actuator (paper eq. 1, 3).

The LPV actuator model (eq. 1) is ``x' = -k(rho) x + k(rho) u``, ``y = x``, with the gain (eq. 3)

    k = C0(p) + C1(p) sign(x') (x + C2(p)),

each ``C_i`` affine in the *normalised* scheduling vector

    p~ = ((V_cas - V_ref)/V_scale, (h - h_ref)/h_scale, (m - m_ref)/m_scale,
          (X_cg - xcg_ref)/xcg_scale),

i.e. ``C_i = c_i_0 + c_i_vcas p~_1 + c_i_h p~_2 + c_i_m p~_3 + c_i_xcg p~_4``.

Units: V_cas [kt], h [ft], m [kg], X_cg in the envelope's unit (fraction of the mean
aerodynamic chord; only the normalised value enters), rod position x [mm], k and C0 [s^-1],
C1 [s^-1/mm], C2 [mm].

:func:`lpv_coefficients_at` and :func:`lpv_gain` are *ufunc-only* (arithmetic only, no
branches, no allocation): they accept scalars (also inside ``numba.njit``) or arrays of any
broadcastable shape, e.g. (B,).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from clearance.config import (
    build_record,
    check_keys,
    default_config_path,
    dict_to_toml,
    load_toml,
    record_to_dict,
)
from clearance.errors import ConfigError, RangeError

__all__ = [
    "COEFFICIENT_FIELDS",
    "LpvCoefficients",
    "LpvFitReport",
    "LpvNorm",
    "NORM_FIELDS",
    "fit_lpv_regression",
    "load_lpv",
    "lpv_coefficients_at",
    "lpv_from_table",
    "lpv_gain",
    "lpv_norm_from_data",
    "lpv_to_toml",
]

_TERMS = ("0", "vcas", "h", "m", "xcg")
#: The 15 affine coefficients, in the order C0 (5), C1 (5), C2 (5); terms (1, vcas, h, m, xcg).
COEFFICIENT_FIELDS = tuple(f"c{i}_{t}" for i in range(3) for t in _TERMS)
#: The 8 normalisation constants.
NORM_FIELDS = (
    "vcas_ref_kt",
    "vcas_scale_kt",
    "h_ref_ft",
    "h_scale_ft",
    "m_ref_kg",
    "m_scale_kg",
    "xcg_ref",
    "xcg_scale",
)

_SCALE_BOUND = (1e-12, None)


class LpvNorm(NamedTuple):
    """Normalisation of the scheduling vector: p~_j = (p_j - ref_j) / scale_j (scales > 0)."""

    vcas_ref_kt: float
    vcas_scale_kt: float
    h_ref_ft: float
    h_scale_ft: float
    m_ref_kg: float
    m_scale_kg: float
    xcg_ref: float
    xcg_scale: float

    BOUNDS = {  # class attribute read by build_record (not a field)
        "vcas_scale_kt": _SCALE_BOUND,
        "h_scale_ft": _SCALE_BOUND,
        "m_scale_kg": _SCALE_BOUND,
        "xcg_scale": _SCALE_BOUND,
    }


class LpvCoefficients(NamedTuple):
    """Affine coefficients of C0, C1, C2 of eq. (3) and the scheduling normalisation.

    Attributes
    ----------
    c0_0, c0_vcas, c0_h, c0_m, c0_xcg
        C0 = nominal gain [s^-1] (constant term, then per unit of normalised V_cas, h, m, X_cg).
    c1_0, c1_vcas, c1_h, c1_m, c1_xcg
        C1 = position sensitivity of the gain [s^-1/mm].
    c2_0, c2_vcas, c2_h, c2_m, c2_xcg
        C2 = position offset [mm].
    vcas_ref_kt, vcas_scale_kt, h_ref_ft, h_scale_ft, m_ref_kg, m_scale_kg, xcg_ref, xcg_scale
        Normalisation (see :class:`LpvNorm`).
    """

    c0_0: float
    c0_vcas: float
    c0_h: float
    c0_m: float
    c0_xcg: float
    c1_0: float
    c1_vcas: float
    c1_h: float
    c1_m: float
    c1_xcg: float
    c2_0: float
    c2_vcas: float
    c2_h: float
    c2_m: float
    c2_xcg: float
    vcas_ref_kt: float
    vcas_scale_kt: float
    h_ref_ft: float
    h_scale_ft: float
    m_ref_kg: float
    m_scale_kg: float
    xcg_ref: float
    xcg_scale: float

    BOUNDS = LpvNorm.BOUNDS  # class attribute read by build_record (not a field)

    @property
    def norm(self) -> LpvNorm:
        """The normalisation constants as an :class:`LpvNorm`."""
        return LpvNorm(*(getattr(self, f) for f in NORM_FIELDS))


class LpvFitReport(NamedTuple):
    """Quality of :func:`fit_lpv_regression` over the fitted samples.

    Attributes
    ----------
    rms_per_s, max_per_s
        RMS and max of ``K - k`` with the returned coefficients (C2 affine) [s^-1].
    rms_linear_per_s, max_linear_per_s
        Same for the linear stage (``C1 C2`` replaced by the free affine term D) [s^-1].
    d_rms_per_s
        RMS of ``sign * (C1 C2 - D)`` over the samples: the cost of the C2 approximation.
    n_samples
        Number of samples S.
    rank
        Rank of the (S, 15) design matrix of the linear stage (15 = fully determined).
    theta_linear : ndarray, shape (15,)
        Linear-stage solution ``[c0 (5), c1 (5), d (5)]`` (D in s^-1, terms 1, vcas, h, m, xcg).
    """

    rms_per_s: float
    max_per_s: float
    rms_linear_per_s: float
    max_linear_per_s: float
    d_rms_per_s: float
    n_samples: int
    rank: int
    theta_linear: np.ndarray


def _normalised(
    norm: LpvNorm | LpvCoefficients, vcas_kt: Any, altitude_ft: Any, mass_kg: Any, xcg: Any
) -> tuple[Any, Any, Any, Any]:
    """Normalised scheduling vector p~ (for the regression; the kernels inline it)."""
    return (
        (vcas_kt - norm.vcas_ref_kt) / norm.vcas_scale_kt,
        (altitude_ft - norm.h_ref_ft) / norm.h_scale_ft,
        (mass_kg - norm.m_ref_kg) / norm.m_scale_kg,
        (xcg - norm.xcg_ref) / norm.xcg_scale,
    )


def lpv_coefficients_at(
    coef: LpvCoefficients,
    vcas_kt: Any,
    altitude_ft: Any,
    mass_kg: Any,
    xcg: Any,
) -> tuple[Any, Any, Any]:
    """Evaluate C0, C1, C2 of eq. (3) at a flight point (ufunc-only).

    Parameters
    ----------
    coef
        Affine coefficients and normalisation.
    vcas_kt, altitude_ft, mass_kg, xcg : float or ndarray, broadcastable (e.g. shape (B,))
        Calibrated airspeed [kt], altitude [ft], mass [kg], centre of gravity (normalised unit
        of the coefficients).

    Returns
    -------
    (C0 [s^-1], C1 [s^-1/mm], C2 [mm])
        Scalars or arrays of the broadcast shape.
    """
    # inlined (not a call to _normalised) so that numba.njit can compile this function
    p1 = (vcas_kt - coef.vcas_ref_kt) / coef.vcas_scale_kt
    p2 = (altitude_ft - coef.h_ref_ft) / coef.h_scale_ft
    p3 = (mass_kg - coef.m_ref_kg) / coef.m_scale_kg
    p4 = (xcg - coef.xcg_ref) / coef.xcg_scale
    c0 = coef.c0_0 + coef.c0_vcas * p1 + coef.c0_h * p2 + coef.c0_m * p3 + coef.c0_xcg * p4
    c1 = coef.c1_0 + coef.c1_vcas * p1 + coef.c1_h * p2 + coef.c1_m * p3 + coef.c1_xcg * p4
    c2 = coef.c2_0 + coef.c2_vcas * p1 + coef.c2_h * p2 + coef.c2_m * p3 + coef.c2_xcg * p4
    return c0, c1, c2


def lpv_gain(c0: Any, c1: Any, c2: Any, x_mm: Any, sgn: Any) -> Any:
    """LPV gain k = C0 + C1 sgn (x + C2) of eq. (3) [s^-1] (ufunc-only).

    Parameters
    ----------
    c0, c1, c2 : float or ndarray
        Coefficients from :func:`lpv_coefficients_at` [s^-1, s^-1/mm, mm].
    x_mm : float or ndarray
        Rod position [mm].
    sgn : float or ndarray
        sign(x') in {-1, 0, +1} (e.g. ``np.sign`` of the measured rod speed).

    Returns
    -------
    float or ndarray
        k [s^-1], broadcast shape of the inputs.  No clipping: the caller (residual generator)
        clips k at a small positive value.
    """
    return c0 + c1 * sgn * (x_mm + c2)


# ---------------------------------------------------------------------------- TOML I/O


def lpv_from_table(
    table: dict[str, Any], *, source: str | None = None, prefix: str = "lpv."
) -> LpvCoefficients:
    """Build and validate :class:`LpvCoefficients` from the ``[lpv]`` TOML table."""
    return build_record(LpvCoefficients, table, source=source, prefix=prefix)


def load_lpv(path: str | Path | None = None) -> LpvCoefficients:
    """Read the LPV coefficients (table ``[lpv]``) from ``path`` (default ``configs/lpv.toml``)."""
    path = Path(path) if path is not None else default_config_path("lpv.toml")
    doc = load_toml(path)
    check_keys(doc, ("lpv",), required=("lpv",), source=str(path))
    if not isinstance(doc["lpv"], dict):
        raise ConfigError("expected a table", source=str(path), key="lpv")
    return lpv_from_table(doc["lpv"], source=str(path))


def lpv_to_toml(coef: LpvCoefficients, header: str = "") -> str:
    """TOML text (table ``[lpv]``, full float precision) that :func:`load_lpv` reads back."""
    table = {k: float(v) for k, v in record_to_dict(coef).items()}  # numpy scalars -> float
    return dict_to_toml({"lpv": table}, header=header)


# ---------------------------------------------------------------------------- regression


def lpv_norm_from_data(
    vcas_kt: np.ndarray, altitude_ft: np.ndarray, mass_kg: np.ndarray, xcg: np.ndarray
) -> LpvNorm:
    """Normalisation mapping each scheduling variable's sample range onto [-1, 1].

    ``ref = (max + min)/2``, ``scale = (max - min)/2``; a constant variable gets scale 1.
    """
    vals = []
    for v in (vcas_kt, altitude_ft, mass_kg, xcg):
        v = np.asarray(v, dtype=float)
        lo, hi = float(v.min()), float(v.max())
        half = 0.5 * (hi - lo)
        vals += [0.5 * (hi + lo), half if half > 0.0 else 1.0]
    return LpvNorm(*vals)


def fit_lpv_regression(
    vcas_kt: np.ndarray,
    altitude_ft: np.ndarray,
    mass_kg: np.ndarray,
    xcg: np.ndarray,
    x_mm: np.ndarray,
    sgn: np.ndarray,
    gain_per_s: np.ndarray,
    norm: LpvNorm | None = None,
) -> tuple[LpvCoefficients, LpvFitReport]:
    """Fit eq. (3) to samples of the nonlinear gain K by linear least squares.

    Stage 1 (exact linear least squares): with ``Phi = [1, p~_1, p~_2, p~_3, p~_4]`` (S, 5),

        K ~ Phi c0 + sgn x Phi c1 + sgn Phi d,

    i.e. ``k = C0 + sgn (C1 x + D)`` with C0, C1, D affine: eq. (3) with the product ``C1 C2``
    replaced by one affine term ``D``, which makes the model linear in its 15 coefficients.

    Stage 2 (approximation): ``C1 C2`` is a product of two affine functions, generally not
    affine, so ``D = C1 C2`` cannot hold everywhere.  C2 is fitted, again by linear least
    squares, to minimise ``sum_s (C1(p_s) C2(p_s) - D(p_s))^2`` over the samples with
    ``sgn != 0`` (the error that the replacement causes in k, in s^-1).  It is exact when
    C1 is constant over the samples (or when D is affinely proportional to C1).  Samples with
    ``sgn = 0`` inform C0 only.

    Parameters
    ----------
    vcas_kt, altitude_ft, mass_kg, xcg, x_mm, sgn, gain_per_s : array_like, shape (S,)
        Scheduling samples, rod position [mm], sign(x') in {-1, 0, 1} and the nonlinear gain
        K(p, x, x') [s^-1] of eq. (2) at those samples.
    norm
        Normalisation of p; default :func:`lpv_norm_from_data`.

    Returns
    -------
    (LpvCoefficients, LpvFitReport)
        The coefficients (with ``norm``) and the fit errors over the samples.  Held-out errors
        are the caller's business (evaluate :func:`lpv_gain` on other samples).
    """
    arrs = [
        np.asarray(a, dtype=float).ravel()
        for a in (vcas_kt, altitude_ft, mass_kg, xcg, x_mm, sgn, gain_per_s)
    ]
    s = arrs[0].size
    if any(a.size != s for a in arrs):
        raise RangeError("all sample arrays must have the same length", key="samples")
    if s < 15:
        raise RangeError(f"need at least 15 samples, got {s}", key="samples")
    vc, h, m, xg, x, sg, k_nl = arrs
    if norm is None:
        norm = lpv_norm_from_data(vc, h, m, xg)
    p = _normalised(norm, vc, h, m, xg)
    phi = np.column_stack((np.ones(s), *p))  # (S, 5)
    design = np.hstack((phi, (sg * x)[:, None] * phi, sg[:, None] * phi))  # (S, 15)
    theta, _, rank, _ = np.linalg.lstsq(design, k_nl, rcond=None)
    c0, c1, d = theta[:5], theta[5:10], theta[10:]
    res_lin = k_nl - design @ theta

    c1_s, d_s = phi @ c1, phi @ d
    moving = sg != 0.0
    if moving.any():
        c2, *_ = np.linalg.lstsq(c1_s[moving, None] * phi[moving], d_s[moving], rcond=None)
    else:
        c2 = np.zeros(5)
    coef = LpvCoefficients(*(float(v) for v in np.concatenate((c0, c1, c2))), *norm)
    c0_s, c1_f, c2_s = lpv_coefficients_at(coef, vc, h, m, xg)
    res = k_nl - lpv_gain(c0_s, c1_f, c2_s, x, sg)
    d_err = sg * (c1_s * c2_s - d_s)
    report = LpvFitReport(
        rms_per_s=float(np.sqrt(np.mean(res**2))),
        max_per_s=float(np.max(np.abs(res))),
        rms_linear_per_s=float(np.sqrt(np.mean(res_lin**2))),
        max_linear_per_s=float(np.max(np.abs(res_lin))),
        d_rms_per_s=float(np.sqrt(np.mean(d_err**2))),
        n_samples=int(s),
        rank=int(rank),
        theta_linear=theta,
    )
    return coef, report
