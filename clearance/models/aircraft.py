"""Longitudinal rigid-body model of a twin-jet transport, its trim and its pitch control law.

Aerodynamics
------------
Written from the published equations and constants of the GARTEUR *Research Civil Aircraft
Model* (RCAM, GARTEUR FM(AG08) report TP-088-3, 1997): wing-body lift
``CL_wb = 5.5 (alpha - alpha_L0)`` (``alpha_L0 = -11.5 deg``, cubic above ``alpha = 14.5 deg``,
held constant above 20 deg where the RCAM cubic would turn negative),
tail lift ``CL_t = 3.1 (S_t/S) alpha_t`` with ``alpha_t = alpha - eps + de + 1.3 q l_t / V`` and
downwash ``eps = 0.25 (alpha - alpha_L0)``, drag ``CD = CD0 + 0.07 (5.5 alpha + 0.654)**2``, and
pitching moment about the aerodynamic centre

``Cm_ac = -0.59 - 3.1 (S_t l_t / (S cbar)) (alpha - eps + de)
- 4.03 (S_t l_t**2 / (S cbar**2)) q cbar / V``.

The total aerodynamic force acts at the aerodynamic centre (x_ac = 0.12 cbar); it is
transferred to the centre of gravity at ``xcg`` (fraction of MAC, from the scenario) and
``z_ac`` below it.  The tail term of ``Cm_ac`` is RCAM's: tail lift slope 3.1 times the tail
volume ``S_t l_t / (S cbar)`` times the tail angle without its pitch-rate part, the pitch-rate
part being RCAM's separate damping term (4.03 ~ 3.1 x 1.3).

**Surrogate, not a cruise model.**  RCAM is a low-speed (approach configuration) model; this
package extends it to a cruise envelope (V_cas 200-340 kt, up to 39 000 ft) as a documented
surrogate.  There are no Mach effects (no compressibility on lift slope, pitching moment or
drag, no buffet).  RCAM's ``CD0 = 0.13`` is the approach configuration; with it the RCAM thrust
cannot balance drag above ~250 kt, so ``configs/aircraft.toml`` uses a clean-configuration
``CD0`` (chosen, see there).  Because the lift curve keeps RCAM's flap-down zero-lift angle, the
trim angle of attack in cruise is *negative* (about -10 ... -2 deg) and so is the pitch attitude;
this is an artefact of the surrogate, harmless for the pitch-axis dynamics and actuator loads that
the package studies.

Equations of motion
-------------------
States ``(V, alpha, q, theta, h)``: inertial speed (= true airspeed in still air) [m/s], angle of
attack [rad], pitch rate [rad/s], pitch attitude [rad], altitude [m].  Body axes x forward,
z down, pitching moment positive nose-up.  Winds enter as gusts: ``ug`` [m/s] positive = headwind
(airspeed ``V_a = V + ug``), ``wg`` [m/s] positive = updraft (``alpha_a = alpha + wg / V``).
A coordinated turn at bank angle ``phi`` is represented in the symmetry plane: gravity component
``g cos(theta) cos(phi)`` along body z and ``theta_dot = q cos(phi) - (g/V) sin(phi)**2 cos(theta)``
(the yaw-rate coupling of a steady coordinated turn; for small ``theta`` this is
``q cos(phi) - (g/V) sin(phi)**2``).  Thrust acts along body x on a line ``thrust_arm_m`` below
the CG (nose-up moment).  ``Iyy = iyy_per_mass_m2 * mass`` (RCAM: 64 m).

Sign conventions: elevator ``de`` positive = trailing edge down = nose-down moment; load factor
``nz`` = minus the body-z specific force over g (``cos(theta)`` in steady straight flight, 1 in
level flight at small attitude).

Flight control law
------------------
:func:`fcs_step`: a C*-like pitch law (load-factor demand with pitch-rate reference, integral
action, elevator feedforward, alpha protection), gains scheduled on dynamic pressure, sampled at
10 ms; an auto-thrust PI on V_cas with a first-order engine lag.  Pilot stick in [-1, 1]
(+1 = pull = +1.5 g, -1 = -1 g) through a first-order prefilter; flight-path-angle mode; turn
compensation ``1/cos(phi) - 1``; speed-target offset.  The load-factor demand is an increment
above ``cos(theta)`` (the load factor of steady straight flight at that attitude), so a zero
demand holds the flight path.  Tuned by discrete linearisation of the closed loop (10 ms
sampling, first-order actuator 14 1/s) at the corners of Pi and along its Mach limit: every
oscillatory mode has a damping ratio >= 0.59 (pitch modes 0.9-2.8 rad/s, actuator/pitch-rate
mode 6-9 rad/s, speed mode >= 0.7); a 0.6 g pull settles within 10 % in about 4 s.

All functions meant for the time step (``airframe_derivs``, ``hinge_condition``,
``thrust_limits``, ``fcs_step``) are *ufunc-only*: they work on arrays of shape ``(B,)`` and on
floats inside ``numba.njit`` (registered with ``register_jitable``).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from clearance.config import build_record, check_keys, default_config_path, load_toml
from clearance.errors import ConfigError, FlightPointError
from clearance.models.atmosphere import (
    FT_TO_M,
    G0_MS2,
    KT_TO_MS,
    RHO0_KGM3,
    FloatArray,
    cas_to_tas,
    isa,
)
from clearance.vmath import pow_pos, sincos

__all__ = [
    "AircraftParams",
    "EnvelopeParams",
    "TrimPoint",
    "FCS_STATE_SIZE",
    "FCS_STATE_FIELDS",
    "G",
    "load_aircraft",
    "load_envelope",
    "airframe_derivs",
    "hinge_condition",
    "thrust_limits",
    "trim",
    "envelope_margin",
    "check_flight_point",
    "fcs_initial_state",
    "fcs_step",
    "fcs_step_scheduled",
    "fcs_schedule",
    "FCS_SCHEDULE_SIZE",
]

#: Standard gravity used throughout the aircraft model [m/s2].
G = G0_MS2

_AIRCRAFT_TABLES = ("geometry", "aerodynamics", "propulsion", "limits", "fcs")


# bounds of the keys of each table of aircraft.toml (their records: _table_record)
_GEOMETRY_BOUNDS = {
    "mass_ref_kg": (1.0, None),
    "mac_m": (0.1, None),
    "wing_area_m2": (1.0, None),
    "tail_area_m2": (0.0, None),
    "tail_arm_m": (0.0, None),
    "xac_frac_mac": (-1.0, 2.0),
    "xcg_ref_frac_mac": (-1.0, 2.0),
    "zac_below_cg_m": (-10.0, 10.0),
    "iyy_per_mass_m2": (1.0, None),
}
_AERODYNAMICS_BOUNDS = {
    "cl_alpha_wb_per_rad": (0.0, None),
    "alpha_l0_rad": (-0.5, 0.5),
    "alpha_switch_rad": (0.0, 0.6),
    "cl_wb_alpha_max_rad": (0.0, 1.0),
    "cl_alpha_tail_per_rad": (0.0, None),
    "downwash_gradient": (0.0, 1.0),
    "tail_rate_factor": (0.0, None),
    "tail_dynamic_pressure_ratio": (0.0, 1.5),
    "cd0": (0.0, 1.0),
    "cd_k": (0.0, None),
    "cm_tail_factor": (0.0, None),
    "cm_q_factor": (0.0, None),
}
_PROPULSION_BOUNDS = {
    "n_engines": (1.0, 8.0),
    "throttle_max_rad": (0.0, 1.0),
    "throttle_min_rad": (0.0, 1.0),
    "thrust_lapse_exponent": (0.0, 2.0),
    "thrust_arm_m": (-10.0, 10.0),
    "engine_tau_s": (0.01, 30.0),
}
_LIMITS_BOUNDS = {
    "de_min_rad": (-1.0, 0.0),
    "de_max_rad": (0.0, 1.0),
    "alpha_stall_rad": (0.0, 0.6),
    "alpha_margin_rad": (0.0, 0.5),
}
_FCS_BOUNDS = {
    "qbar_ref_pa": (1.0, None),
    "qbar_min_pa": (1.0, None),
    "kq_s": (0.0, None),
    "knz_rad": (0.0, None),
    "nz_setpoint_weight": (0.0, 1.0),
    "kff_rad": (0.0, None),
    "ki_rad_per_s": (0.0, None),
    "sched_exponent_nz": (0.0, 3.0),
    "sched_exponent_i": (0.0, 3.0),
    "nz_prefilter_tau_s": (0.01, 10.0),
    "stick_pull_g": (0.0, 3.0),
    "stick_push_g": (0.0, 3.0),
    "gamma_gain_per_s": (0.0, 5.0),
    "bank_max_rad": (0.0, 1.4),
    "alpha_prot_rad": (-0.5, 0.6),
    "alpha_prot_gain_per_rad": (0.0, 1000.0),
    "athr_kp_per_s": (0.0, None),
    "athr_ki_per_s2": (0.0, None),
    "athr_speed_tau_s": (0.01, 100.0),
}


class AircraftParams(NamedTuple):
    """Aircraft, engine, limit and control-law parameters (``configs/aircraft.toml``).

    A flat NamedTuple of floats (numba-compatible).  Field groups follow the TOML tables
    ``[geometry]``, ``[aerodynamics]``, ``[propulsion]``, ``[limits]`` and ``[fcs]``; the
    TOML file documents every value.  FCS gains are named ``fcs_*`` / ``athr_*``.
    """

    # geometry and mass (RCAM)
    mass_ref_kg: float
    mac_m: float
    wing_area_m2: float
    tail_area_m2: float
    tail_arm_m: float
    xac_frac_mac: float
    xcg_ref_frac_mac: float
    zac_below_cg_m: float
    iyy_per_mass_m2: float
    # aerodynamics (RCAM)
    cl_alpha_wb_per_rad: float
    alpha_l0_rad: float
    alpha_switch_rad: float
    cl_wb_cubic_a3: float
    cl_wb_cubic_a2: float
    cl_wb_cubic_a1: float
    cl_wb_cubic_a0: float
    cl_wb_alpha_max_rad: float
    cl_alpha_tail_per_rad: float
    downwash_gradient: float
    tail_rate_factor: float
    tail_dynamic_pressure_ratio: float
    cd0: float
    cd_k: float
    cd_alpha_per_rad: float
    cd_offset: float
    cm0_ac: float
    cm_tail_factor: float
    cm_q_factor: float
    # propulsion
    n_engines: float
    throttle_max_rad: float
    throttle_min_rad: float
    thrust_lapse_exponent: float
    thrust_arm_m: float
    engine_tau_s: float
    # limits
    de_min_rad: float
    de_max_rad: float
    alpha_stall_rad: float
    alpha_margin_rad: float
    # flight control law
    fcs_qbar_ref_pa: float
    fcs_qbar_min_pa: float
    fcs_kq_s: float
    fcs_knz_rad: float
    fcs_nz_setpoint_weight: float
    fcs_kff_rad: float
    fcs_ki_rad_per_s: float
    fcs_sched_exponent_nz: float
    fcs_sched_exponent_i: float
    fcs_nz_prefilter_tau_s: float
    fcs_stick_pull_g: float
    fcs_stick_push_g: float
    fcs_gamma_gain_per_s: float
    fcs_bank_max_rad: float
    fcs_alpha_prot_rad: float
    fcs_alpha_prot_gain_per_rad: float
    athr_kp_per_s: float
    athr_ki_per_s2: float
    athr_speed_tau_s: float

def _table_record(name: str, first: str, last: str, bounds: dict, prefix: str = "") -> type:
    """The record of one table of ``aircraft.toml`` (read by
    :func:`clearance.config.build_record`): the fields ``first`` .. ``last`` of
    :class:`AircraftParams`, named as in the table (without ``prefix``), with ``BOUNDS``."""
    fields = AircraftParams._fields
    keys = [f[len(prefix):] if prefix and f.startswith(prefix) else f
            for f in fields[fields.index(first):fields.index(last) + 1]]
    record = NamedTuple(name, [(k, float) for k in keys])
    record.BOUNDS = bounds
    return record


_Geometry = _table_record("_Geometry", "mass_ref_kg", "iyy_per_mass_m2", _GEOMETRY_BOUNDS)
_Aerodynamics = _table_record("_Aerodynamics", "cl_alpha_wb_per_rad", "cm_q_factor",
                              _AERODYNAMICS_BOUNDS)
_Propulsion = _table_record("_Propulsion", "n_engines", "engine_tau_s", _PROPULSION_BOUNDS)
_Limits = _table_record("_Limits", "de_min_rad", "alpha_margin_rad", _LIMITS_BOUNDS)
_Fcs = _table_record("_Fcs", "fcs_qbar_ref_pa", "athr_speed_tau_s", _FCS_BOUNDS, "fcs_")


class EnvelopeParams(NamedTuple):
    """The flight envelope Pi and the measurement/estimation error bounds (``envelope.toml``).

    The envelope is the box ``[vcas] x [altitude] x [mass] x [xcg]`` cut by the Mach limit
    ``mach <= mach_max`` (the high-speed, high-altitude corner).
    """

    vcas_min_kt: float
    vcas_max_kt: float
    altitude_min_ft: float
    altitude_max_ft: float
    mass_min_kg: float
    mass_max_kg: float
    xcg_min_frac_mac: float
    xcg_max_frac_mac: float
    mach_max: float
    vcas_error_max_kt: float
    altitude_error_max_ft: float
    mass_error_max_kg: float
    xcg_error_max_frac_mac: float

    BOUNDS = {
        "vcas_min_kt": (50.0, 500.0),
        "vcas_max_kt": (50.0, 500.0),
        "altitude_min_ft": (0.0, 65000.0),
        "altitude_max_ft": (0.0, 65000.0),
        "mass_min_kg": (1.0, None),
        "mass_max_kg": (1.0, None),
        "xcg_min_frac_mac": (-1.0, 2.0),
        "xcg_max_frac_mac": (-1.0, 2.0),
        "mach_max": (0.05, 0.95),
        "vcas_error_max_kt": (0.0, 50.0),
        "altitude_error_max_ft": (0.0, 5000.0),
        "mass_error_max_kg": (0.0, None),
        "xcg_error_max_frac_mac": (0.0, 0.5),
    }


class TrimPoint(NamedTuple):
    """Trimmed level, wings-level flight; every field is an array of shape ``(B,)``.

    Fields: ``vcas_ms`` [m/s], ``v_tas_ms`` [m/s], ``alpha_rad``, ``theta_rad`` (= alpha),
    ``h_m`` [m], ``de_rad`` (elevator), ``thrust_n`` (total) [N], ``qbar_pa`` (free-stream
    dynamic pressure) [Pa], ``mach``, ``mass_kg``, ``xcg_frac_mac``.
    """

    vcas_ms: np.ndarray
    v_tas_ms: np.ndarray
    alpha_rad: np.ndarray
    theta_rad: np.ndarray
    h_m: np.ndarray
    de_rad: np.ndarray
    thrust_n: np.ndarray
    qbar_pa: np.ndarray
    mach: np.ndarray
    mass_kg: np.ndarray
    xcg_frac_mac: np.ndarray


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------


def load_aircraft(path: str | Path | None = None) -> AircraftParams:
    """Read ``aircraft.toml`` (default: the shipped ``configs/aircraft.toml``).

    Parameters
    ----------
    path
        TOML file with the tables ``[geometry]``, ``[aerodynamics]``, ``[propulsion]``,
        ``[limits]``, ``[fcs]``.  Unknown tables or keys raise :class:`ConfigError`.
    """
    path = Path(path) if path is not None else default_config_path("aircraft.toml")
    doc = load_toml(path)
    source = str(path)
    check_keys(doc, _AIRCRAFT_TABLES, required=_AIRCRAFT_TABLES, source=source)
    values: dict[str, float] = {}
    for name, cls, fprefix in (
        ("geometry", _Geometry, ""),
        ("aerodynamics", _Aerodynamics, ""),
        ("propulsion", _Propulsion, ""),
        ("limits", _Limits, ""),
        ("fcs", _Fcs, "fcs_"),
    ):
        table = doc[name]
        if not isinstance(table, dict):
            raise ConfigError(f"[{name}] must be a table", source=source, key=name)
        rec = build_record(cls, table, source=source, prefix=f"{name}.")
        for k, v in rec._asdict().items():
            key = k if (fprefix == "" or k.startswith("athr_")) else fprefix + k
            values[key] = v
    p = AircraftParams(**values)
    if p.de_min_rad >= p.de_max_rad:
        raise ConfigError("de_min_rad must be below de_max_rad", source=source, key="limits")
    if p.throttle_min_rad >= p.throttle_max_rad:
        raise ConfigError(
            "throttle_min_rad must be below throttle_max_rad", source=source, key="propulsion"
        )
    return p


def load_envelope(path: str | Path | None = None) -> EnvelopeParams:
    """Read ``envelope.toml`` (default: the shipped ``configs/envelope.toml``).

    The file has one table ``[envelope]``; unknown keys raise :class:`ConfigError`.
    """
    path = Path(path) if path is not None else default_config_path("envelope.toml")
    doc = load_toml(path)
    source = str(path)
    check_keys(doc, ("envelope",), required=("envelope",), source=source)
    env = build_record(EnvelopeParams, doc["envelope"], source=source, prefix="envelope.")
    for lo, hi in (
        ("vcas_min_kt", "vcas_max_kt"),
        ("altitude_min_ft", "altitude_max_ft"),
        ("mass_min_kg", "mass_max_kg"),
        ("xcg_min_frac_mac", "xcg_max_frac_mac"),
    ):
        if getattr(env, lo) >= getattr(env, hi):
            raise ConfigError(f"{lo} must be below {hi}", source=source, key=f"envelope.{lo}")
    return env


# --------------------------------------------------------------------------------------------
# airframe (ufunc-only)
# --------------------------------------------------------------------------------------------


@register_jitable
def thrust_limits(P: AircraftParams, h: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Idle and maximum total thrust at altitude ``h`` [m] -> ``(thrust_min_n, thrust_max_n)``.

    RCAM: thrust per engine = throttle [rad] x ``mass_ref_kg`` x g, throttle in
    [``throttle_min_rad``, ``throttle_max_rad``] (RCAM 0.5 ... 10 deg); times the density lapse
    ``(rho / rho0) ** thrust_lapse_exponent`` for altitude.
    """
    _, _, rho, _ = isa(h)
    lapse = pow_pos(rho / RHO0_KGM3, P.thrust_lapse_exponent)
    per_rad = P.n_engines * P.mass_ref_kg * G * lapse
    return P.throttle_min_rad * per_rad, P.throttle_max_rad * per_rad


@register_jitable
def _aero(P: AircraftParams, V, alpha, q, h, de, xcg, ug, wg):
    """Aerodynamic body forces and CG moment -> (Xa [N], Za [N], M_aero [N m], qbar [Pa])."""
    _, _, rho, _ = isa(h)
    va = V + ug
    alpha_a = alpha + wg / V
    qbar = 0.5 * rho * va * va
    cbar = P.mac_m
    # wing-body lift: RCAM linear law, cubic above alpha_switch (branch-free select)
    cl_lin = P.cl_alpha_wb_per_rad * (alpha_a - P.alpha_l0_rad)
    a_c = np.minimum(alpha_a, P.cl_wb_alpha_max_rad)  # cubic held beyond its range
    cl_cub = ((P.cl_wb_cubic_a3 * a_c + P.cl_wb_cubic_a2) * a_c + P.cl_wb_cubic_a1) * (
        a_c
    ) + P.cl_wb_cubic_a0
    above = 0.5 + 0.5 * np.sign(alpha_a - P.alpha_switch_rad)
    cl_wb = cl_lin + above * (cl_cub - cl_lin)
    eps = P.downwash_gradient * (alpha_a - P.alpha_l0_rad)
    alpha_t = alpha_a - eps + de + P.tail_rate_factor * q * P.tail_arm_m / va
    cl_t = (
        P.cl_alpha_tail_per_rad
        * P.tail_dynamic_pressure_ratio
        * (P.tail_area_m2 / P.wing_area_m2)
        * alpha_t
    )
    cl = cl_wb + cl_t
    cd_arg = P.cd_alpha_per_rad * alpha_a + P.cd_offset
    cd = P.cd0 + P.cd_k * cd_arg * cd_arg
    vt = P.tail_area_m2 * P.tail_arm_m / (P.wing_area_m2 * cbar)
    cm_ac = (
        P.cm0_ac
        - P.cm_tail_factor * P.tail_dynamic_pressure_ratio * vt * (alpha_a - eps + de)
        - P.cm_q_factor * vt * (P.tail_arm_m / cbar) * q * cbar / va
    )
    qs = qbar * P.wing_area_m2
    lift = qs * cl
    drag = qs * cd
    sa, ca = sincos(alpha_a)
    xa = lift * sa - drag * ca
    za = -lift * ca - drag * sa
    # moment transfer AC -> CG: AC is (xcg - xac) cbar ahead of and zac below the CG
    m_cg = qs * cbar * cm_ac + P.zac_below_cg_m * xa - (xcg - P.xac_frac_mac) * cbar * za
    return xa, za, m_cg, qbar


@register_jitable
def airframe_derivs(
    P: AircraftParams,
    V: FloatArray,
    alpha: FloatArray,
    q: FloatArray,
    theta: FloatArray,
    h: FloatArray,
    de: FloatArray,
    thrust: FloatArray,
    mass: FloatArray,
    xcg: FloatArray,
    ug: FloatArray,
    wg: FloatArray,
    phi: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """State derivatives of the longitudinal rigid-body model, and the load factor.

    Parameters
    ----------
    P : AircraftParams
    V : float or ndarray, shape (B,)
        Inertial speed = true airspeed in still air [m/s].
    alpha, q, theta : float or ndarray, shape (B,)
        Angle of attack [rad], pitch rate [rad/s], pitch attitude [rad].
    h : float or ndarray, shape (B,)
        Altitude [m].
    de : float or ndarray, shape (B,)
        Elevator deflection [rad], positive trailing edge down (nose-down).
    thrust : float or ndarray, shape (B,)
        Total thrust [N] along body x, ``thrust_arm_m`` below the CG.
    mass : float or ndarray, shape (B,)
        Mass [kg]; ``Iyy = iyy_per_mass_m2 * mass``.
    xcg : float or ndarray, shape (B,)
        CG position [fraction of MAC aft of its leading edge].
    ug, wg : float or ndarray, shape (B,)
        Gusts [m/s]: ``ug`` positive headwind (raises airspeed), ``wg`` positive updraft
        (raises the aerodynamic angle of attack by ``wg / V``).
    phi : float or ndarray, shape (B,)
        Bank angle of a coordinated turn [rad].

    Returns
    -------
    dV [m/s2], dalpha [rad/s], dq [rad/s2], dtheta [rad/s], dh [m/s], nz [-]
        ``nz`` is the load factor along body -z (aerodynamic specific force / g).
    """
    xa, za, m_aero, _ = _aero(P, V, alpha, q, h, de, xcg, ug, wg)
    x = xa + thrust
    sa, ca = sincos(alpha)
    st, ct = sincos(theta)
    sphi, cphi = sincos(phi)
    gx = -G * st
    gz = G * ct * cphi
    inv_m = 1.0 / mass
    dV = (x * ca + za * sa) * inv_m + gx * ca + gz * sa
    dalpha = q + ((za * ca - x * sa) * inv_m + gz * ca - gx * sa) / V
    dq = (m_aero + P.thrust_arm_m * thrust) / (P.iyy_per_mass_m2 * mass)
    dtheta = q * cphi - (G / V) * sphi * sphi * ct
    dh = V * (ca * st - sa * ct * cphi)
    nz = -za * inv_m / G
    return dV, dalpha, dq, dtheta, dh, nz


@register_jitable
def hinge_condition(
    P: AircraftParams,
    V: FloatArray,
    alpha: FloatArray,
    q: FloatArray,
    h: FloatArray,
    ug: FloatArray,
    wg: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Flow condition at the horizontal tail, for the elevator hinge moment.

    Parameters
    ----------
    P : AircraftParams
    V, alpha, q, h, ug, wg : float or ndarray, shape (B,)
        As in :func:`airframe_derivs` (m/s, rad, rad/s, m, m/s, m/s).

    Returns
    -------
    qbar_pa : same shape
        Dynamic pressure at the tail [Pa]
        (``tail_dynamic_pressure_ratio * 0.5 rho (V + ug)**2``).
    alpha_tail_rad : same shape
        Tail angle of attack *without* the elevator term [rad]:
        ``alpha_a - eps(alpha_a) + tail_rate_factor * q * l_t / V_a``.
    """
    _, _, rho, _ = isa(h)
    va = V + ug
    alpha_a = alpha + wg / V
    eps = P.downwash_gradient * (alpha_a - P.alpha_l0_rad)
    alpha_t = alpha_a - eps + P.tail_rate_factor * q * P.tail_arm_m / va
    return P.tail_dynamic_pressure_ratio * 0.5 * rho * va * va, alpha_t


# --------------------------------------------------------------------------------------------
# envelope and trim
# --------------------------------------------------------------------------------------------


def _as_batch(*args) -> list[np.ndarray]:
    arrs = np.broadcast_arrays(*[np.atleast_1d(np.asarray(a, dtype=float)) for a in args])
    return [np.array(a, dtype=float).reshape(-1) for a in arrs]


def envelope_margin(
    env: EnvelopeParams,
    vcas_kt: FloatArray,
    altitude_ft: FloatArray,
    mass_kg: FloatArray,
    xcg: FloatArray,
) -> np.ndarray:
    """Signed distance-like margin to the envelope Pi: ``<= 0`` inside, ``> 0`` outside.

    The largest of the normalised violations: box constraints divided by the box width
    (``(vcas_min - vcas) / (vcas_max - vcas_min)`` etc.) and the Mach limit
    ``mach / mach_max - 1``.  Continuous; usable as an optimizer constraint ``g(x) <= 0``.

    Parameters
    ----------
    env : EnvelopeParams
    vcas_kt, altitude_ft, mass_kg, xcg : float or ndarray, shape (B,)
        Calibrated airspeed [kt], altitude [ft], mass [kg], CG [fraction of MAC].

    Returns
    -------
    margin : ndarray, shape (B,)
    """
    v, a, m, x = _as_batch(vcas_kt, altitude_ft, mass_kg, xcg)
    parts = []
    for val, lo, hi in (
        (v, env.vcas_min_kt, env.vcas_max_kt),
        (a, env.altitude_min_ft, env.altitude_max_ft),
        (m, env.mass_min_kg, env.mass_max_kg),
        (x, env.xcg_min_frac_mac, env.xcg_max_frac_mac),
    ):
        w = hi - lo
        parts.append((lo - val) / w)
        parts.append((val - hi) / w)
    h_m = a * FT_TO_M
    mach = cas_to_tas(v * KT_TO_MS, h_m) / isa(h_m)[3]
    parts.append(mach / env.mach_max - 1.0)
    return np.max(np.stack(parts), axis=0)


def _point_text(i: int, v, a, m, x) -> str:
    return (
        f"flight point {i} (vcas={v[i]:.6g} kt, altitude={a[i]:.6g} ft, "
        f"mass={m[i]:.6g} kg, xcg={x[i]:.6g} MAC)"
    )


def _raise_first(bad: np.ndarray, reasons: list[str], v, a, m, x) -> None:
    idx = np.flatnonzero(bad)
    if idx.size == 0:
        return
    i = int(idx[0])
    more = f" [{idx.size - 1} more infeasible point(s)]" if idx.size > 1 else ""
    raise FlightPointError(f"{_point_text(i, v, a, m, x)}: {reasons[i]}{more}")


def check_flight_point(
    env: EnvelopeParams,
    vcas_kt: FloatArray,
    altitude_ft: FloatArray,
    mass_kg: FloatArray,
    xcg_frac_mac: FloatArray,
) -> None:
    """Raise :class:`FlightPointError` if any point lies outside Pi (box or Mach limit).

    The message is one line naming the first offending point (index and values), the reason
    (which bound, or the Mach number) and how many more points fail.  Bounds are inclusive
    (with a relative tolerance of 1e-9 of the box width for round-off).
    """
    v, a, m, x = _as_batch(vcas_kt, altitude_ft, mass_kg, xcg_frac_mac)
    n = v.size
    reasons = [""] * n
    bad = np.zeros(n, dtype=bool)
    tol = 1e-9
    for name, unit, val, lo, hi in (
        ("vcas", "kt", v, env.vcas_min_kt, env.vcas_max_kt),
        ("altitude", "ft", a, env.altitude_min_ft, env.altitude_max_ft),
        ("mass", "kg", m, env.mass_min_kg, env.mass_max_kg),
        ("xcg", "MAC", x, env.xcg_min_frac_mac, env.xcg_max_frac_mac),
    ):
        w = (hi - lo) * tol
        for i in np.flatnonzero(~np.isfinite(val) | (val < lo - w) | (val > hi + w)):
            if not bad[i]:
                reasons[i] = (
                    f"outside the envelope: {name} {val[i]:.6g} {unit} not in [{lo:g}, {hi:g}]"
                )
                bad[i] = True
    h_m = a * FT_TO_M
    mach = cas_to_tas(v * KT_TO_MS, h_m) / isa(h_m)[3]
    for i in np.flatnonzero(mach > env.mach_max * (1.0 + tol)):
        if not bad[i]:
            reasons[i] = f"above the Mach limit: M {mach[i]:.4f} > M_MO {env.mach_max:g}"
            bad[i] = True
    _raise_first(bad, reasons, v, a, m, x)


def _trim_residual(P, V, h, mass, xcg, alpha, de, tn):
    """Normalised trim residuals (force/weight, force/weight, moment/(qbar S cbar))."""
    zero = 0.0 * V
    thrust = tn * mass * G
    dV, dalpha, dq, _, _, _ = airframe_derivs(
        P, V, alpha, zero, alpha, h, de, thrust, mass, xcg, zero, zero, zero
    )
    _, _, rho, _ = isa(h)
    qsc = 0.5 * rho * V * V * P.wing_area_m2 * P.mac_m
    return np.stack([dV / G, dalpha * V / G, dq * P.iyy_per_mass_m2 * mass / qsc], axis=-1)


def _trim_newton(P: AircraftParams, V: np.ndarray, h: np.ndarray, m: np.ndarray,
                 x: np.ndarray, qbar: np.ndarray, tol: float,
                 max_iter: int) -> tuple[np.ndarray, np.ndarray]:
    """Damped Newton iteration of :func:`trim` on z = (alpha, de, thrust/weight), from the
    lift balance, with central-difference Jacobians.  Returns (z (B, 3), the largest
    normalised residual (B,) at z)."""
    # initial guess from the lift balance
    cla = P.cl_alpha_wb_per_rad + P.cl_alpha_tail_per_rad * P.tail_area_m2 / P.wing_area_m2 * (
        1.0 - P.downwash_gradient
    )
    cl_req = m * G / (qbar * P.wing_area_m2)
    alpha = P.alpha_l0_rad + cl_req / cla
    de = np.zeros_like(V)
    tn = np.full_like(V, 0.05)
    z = np.stack([alpha, de, tn], axis=-1)
    steps = np.array([1e-7, 1e-7, 1e-8])
    converged = np.zeros(V.size, dtype=bool)
    for _ in range(max_iter):
        r = _trim_residual(P, V, h, m, x, z[:, 0], z[:, 1], z[:, 2])
        err = np.max(np.abs(r), axis=-1)
        converged = np.isfinite(err) & (err < tol)
        if converged.all():
            break
        jac = np.empty((V.size, 3, 3))
        for j in range(3):
            zp = z.copy()
            zm = z.copy()
            zp[:, j] += steps[j]
            zm[:, j] -= steps[j]
            rp = _trim_residual(P, V, h, m, x, zp[:, 0], zp[:, 1], zp[:, 2])
            rm = _trim_residual(P, V, h, m, x, zm[:, 0], zm[:, 1], zm[:, 2])
            jac[:, :, j] = (rp - rm) / (2.0 * steps[j])
        dz = np.linalg.solve(jac, -r[..., None])[..., 0]
        # damp large steps (keeps Newton away from the post-stall branch)
        scale = np.minimum(1.0, 0.2 / np.maximum(np.abs(dz[:, 0]), 1e-300))
        z = z + np.where(converged[:, None], 0.0, dz * scale[:, None])
    r = _trim_residual(P, V, h, m, x, z[:, 0], z[:, 1], z[:, 2])
    return z, np.max(np.abs(r), axis=-1)


def _check_trim(P: AircraftParams, h: np.ndarray, err: np.ndarray, alpha: np.ndarray,
                de: np.ndarray, thrust: np.ndarray, v_kt: np.ndarray, a_ft: np.ndarray,
                m: np.ndarray, x: np.ndarray) -> None:
    """FlightPointError naming the first trim point that did not converge or lies beyond the
    stall margin, the elevator stops or the thrust limits (one reason per point, in that
    order)."""
    t_min, t_max = thrust_limits(P, h)
    n = alpha.size
    reasons = [""] * n
    bad = np.zeros(n, dtype=bool)

    def flag(mask: np.ndarray, text) -> None:
        for i in np.flatnonzero(mask & ~bad):
            reasons[i] = text(i)
            bad[i] = True

    alpha_lim = P.alpha_stall_rad - P.alpha_margin_rad
    flag(~(err < 1e-9), lambda i: f"trim did not converge (residual {err[i]:.3g})")
    flag(
        alpha > alpha_lim,
        lambda i: (
            f"trim angle of attack {np.degrees(alpha[i]):.2f} deg beyond the stall margin "
            f"(limit {np.degrees(alpha_lim):.2f} deg)"
        ),
    )
    flag(
        (de < P.de_min_rad) | (de > P.de_max_rad),
        lambda i: (
            f"trim elevator {np.degrees(de[i]):.2f} deg beyond its stops "
            f"[{np.degrees(P.de_min_rad):.1f}, {np.degrees(P.de_max_rad):.1f}] deg"
        ),
    )
    flag(
        thrust > t_max,
        lambda i: f"trim thrust {thrust[i]:.4g} N beyond the maximum {t_max[i]:.4g} N",
    )
    flag(
        thrust < t_min,
        lambda i: f"trim thrust {thrust[i]:.4g} N below idle {t_min[i]:.4g} N",
    )
    _raise_first(bad, reasons, v_kt, a_ft, m, x)


def trim(
    P: AircraftParams,
    env: EnvelopeParams,
    vcas_kt: FloatArray,
    altitude_ft: FloatArray,
    mass_kg: FloatArray,
    xcg_frac_mac: FloatArray,
    *,
    tol: float = 1e-12,
    max_iter: int = 40,
) -> TrimPoint:
    """Trim level, wings-level flight at a batch of flight points (vectorised Newton).

    Unknowns (alpha, de, thrust) with ``theta = alpha`` and ``q = 0``; residuals are the
    derivatives of ``V``, ``alpha`` and ``q`` normalised as forces over weight and moment over
    ``qbar S cbar``; Newton stops when all are below ``tol`` (default 1e-12, the guaranteed
    bound is 1e-9; in practice they reach round-off, ~1e-15).

    Parameters
    ----------
    P, env
        Aircraft parameters and the envelope Pi.
    vcas_kt, altitude_ft, mass_kg, xcg_frac_mac : float or ndarray, shape (B,)
        Flight points (broadcast together).

    Returns
    -------
    TrimPoint
        Arrays of shape (B,).

    Raises
    ------
    FlightPointError
        If a point is outside the envelope box, above the Mach limit, or cannot be trimmed
        (alpha above the stall margin, elevator beyond its stops, thrust above the maximum or
        below idle, Newton not converged).  The one-line message names the first such point
        and the reason.
    """
    v_kt, a_ft, m, x = _as_batch(vcas_kt, altitude_ft, mass_kg, xcg_frac_mac)
    check_flight_point(env, v_kt, a_ft, m, x)
    h = a_ft * FT_TO_M
    vcas = v_kt * KT_TO_MS
    V = cas_to_tas(vcas, h)
    _, _, rho, a_snd = isa(h)
    qbar = 0.5 * rho * V * V
    z, err = _trim_newton(P, V, h, m, x, qbar, tol, max_iter)
    alpha, de, tn = z[:, 0], z[:, 1], z[:, 2]
    thrust = tn * m * G
    mach = V / a_snd
    _check_trim(P, h, err, alpha, de, thrust, v_kt, a_ft, m, x)
    return TrimPoint(
        vcas_ms=vcas,
        v_tas_ms=V,
        alpha_rad=alpha,
        theta_rad=alpha.copy(),
        h_m=h,
        de_rad=de,
        thrust_n=thrust,
        qbar_pa=qbar,
        mach=mach,
        mass_kg=m,
        xcg_frac_mac=x,
    )


# --------------------------------------------------------------------------------------------
# flight control law (ufunc-only, explicit state)
# --------------------------------------------------------------------------------------------

#: Names of the FCS state entries, in order.
FCS_STATE_FIELDS = (
    "dnz_cmd_filtered",  # prefiltered load-factor demand [g]
    "de_integrator_rad",  # integral action of the pitch law [rad of elevator]
    "dvcas_target_ms",  # prefiltered speed-target offset [m/s]
    "thrust_integrator_n",  # integral action of the auto-thrust [N]
    "thrust_actual_n",  # engine response (first-order lag) [N]
)
#: Number of FCS state entries.
FCS_STATE_SIZE = len(FCS_STATE_FIELDS)


def fcs_initial_state(P: AircraftParams, trim_point: TrimPoint) -> tuple[np.ndarray, ...]:
    """FCS state at a trim point: zeros, except the engine state equal to the trim thrust.

    Returns
    -------
    tuple of ``FCS_STATE_SIZE`` arrays of shape (B,), in the order of ``FCS_STATE_FIELDS``.
    """
    thrust = np.asarray(trim_point.thrust_n, dtype=float)
    zero = np.zeros_like(thrust)
    return (zero.copy(), zero.copy(), zero.copy(), zero.copy(), thrust.copy())


@register_jitable
def fcs_step(
    P: AircraftParams,
    state: tuple,
    trim_de_rad: FloatArray,
    trim_thrust_n: FloatArray,
    vcas_trim_ms: FloatArray,
    qbar_pa: FloatArray,
    V: FloatArray,
    alpha: FloatArray,
    q: FloatArray,
    theta: FloatArray,
    h: FloatArray,
    nz: FloatArray,
    vcas_ms: FloatArray,
    stick: FloatArray,
    fpa_mode: FloatArray,
    gamma_cmd_rad: FloatArray,
    phi: FloatArray,
    dvcas_cmd_ms: FloatArray,
    dt: float,
) -> tuple[tuple, FloatArray, FloatArray]:
    """One sample of the pitch control law and the auto-thrust.

    Pitch law (C*-like load-factor / pitch-rate command with integral action); ``stick`` is
    clipped to [-1, 1], ``gamma = theta - alpha cos(phi)`` and ``cos(phi)`` is floored at
    ``cos(bank_max_rad)``::

        dnz_dem  = stick shaping (+1 -> +stick_pull_g, -1 -> -stick_push_g)   if fpa_mode == 0
                 = clip(gamma_gain * V/g * (gamma_cmd - gamma), -push, +pull)  if fpa_mode == 1
        f        = first-order prefilter of dnz_dem (nz_prefilter_tau_s)
        nz_ref   = cos(theta) + (1/cos(phi) - 1) + f          (attitude and turn compensation)
        q_ref    = g/V * (nz_ref - cos(theta) cos(phi))        (steady pitch rate of that demand)
        e        = nz - nz_ref + k_alpha * max(alpha - alpha_prot, 0)   (alpha protection)
        e_p      = e + (1 - b) f                                (set-point weight b)
        de_cmd   = trim_de + r kq (q - q_ref) + r**n_nz knz e_p
                   - r kff (nz_ref - cos(theta) cos(phi)) + I,      I += r**n_i ki e dt
        r = qbar_ref / max(qbar, qbar_min),  n_nz = sched_exponent_nz,  n_i = sched_exponent_i

    with anti-windup (:func:`_pitch_law`); then the auto-thrust (:func:`_auto_thrust`).

    Parameters
    ----------
    P : AircraftParams
    state : tuple of FCS_STATE_SIZE floats or arrays (B,)
        Order of ``FCS_STATE_FIELDS``.
    trim_de_rad, trim_thrust_n, vcas_trim_ms : float or ndarray (B,)
        Trim elevator [rad], trim thrust [N], commanded/trim calibrated airspeed [m/s]
        (fields ``de_rad``, ``thrust_n``, ``vcas_ms`` of :class:`TrimPoint`).
    qbar_pa : float or ndarray (B,)
        Scheduling dynamic pressure [Pa] (from measured air data, or the trim value).
    V, alpha, q, theta, h : float or ndarray (B,)
        Measured true airspeed [m/s], angle of attack [rad], pitch rate [rad/s], attitude [rad],
        altitude [m].
    nz : float or ndarray (B,)
        Measured load factor [-] (``nz`` output of :func:`airframe_derivs`).
    vcas_ms : float or ndarray (B,)
        Measured calibrated airspeed [m/s].
    stick : float or ndarray (B,)
        Pitch stick in [-1, 1], positive = pull = nose up (clipped).
    fpa_mode : float or ndarray (B,)
        1.0 = flight-path-angle mode (stick ignored), 0.0 = stick (load-factor) mode.
    gamma_cmd_rad : float or ndarray (B,)
        Flight-path-angle target [rad] (used if ``fpa_mode`` = 1).
    phi : float or ndarray (B,)
        Bank angle [rad] (turn compensation; cos(phi) floored at cos(bank_max_rad)).
    dvcas_cmd_ms : float or ndarray (B,)
        Speed-target offset from ``vcas_trim_ms`` [m/s].
    dt : float
        Sampling time [s] (0.01).

    Returns
    -------
    new_state : tuple of FCS_STATE_SIZE
    de_cmd_rad : elevator command [rad], within [de_min_rad, de_max_rad]
    thrust_n : total thrust [N] (engine output), within the thrust limits at ``h``
    """
    sched = fcs_schedule(P, qbar_pa, h, dt)
    return fcs_step_scheduled(P, sched, state, trim_de_rad, trim_thrust_n, vcas_trim_ms, V,
                              alpha, q, theta, h, nz, vcas_ms, stick, fpa_mode, gamma_cmd_rad,
                              phi, dvcas_cmd_ms, dt)


@register_jitable
def fcs_schedule(P: AircraftParams, qbar_pa: FloatArray, h: FloatArray, dt: float) -> tuple:
    """The control law's gain schedule and filter constants (ufunc-only).

    Returns the 9-tuple ``(k_nz, k_i, ratio, thrust_min_n, thrust_max_n, a_f, a_v, a_e,
    cos_bank_max)``: the q̄-scheduled gains (ratio = q̄_ref / max(q̄, q̄_min)), the thrust
    limits at altitude ``h`` and the discrete filter factors 1 − e^{−dt/τ}.  The simulators
    evaluate it once per scenario (at the trim q̄ and altitude: the schedule is frozen over a
    scenario, and the thrust limits change by < 2 % over the few hundred feet a scenario
    climbs or descends), which removes six transcendental functions per step.
    """
    ratio = P.fcs_qbar_ref_pa / np.maximum(qbar_pa, P.fcs_qbar_min_pa)
    k_nz = ratio**P.fcs_sched_exponent_nz * P.fcs_knz_rad
    k_i = ratio**P.fcs_sched_exponent_i * P.fcs_ki_rad_per_s
    t_min, t_max = thrust_limits(P, h)
    a_f = 1.0 - np.exp(-dt / P.fcs_nz_prefilter_tau_s) + 0.0 * ratio
    a_v = 1.0 - np.exp(-dt / P.athr_speed_tau_s) + 0.0 * ratio
    a_e = 1.0 - np.exp(-dt / P.engine_tau_s) + 0.0 * ratio
    cbm = np.cos(P.fcs_bank_max_rad) + 0.0 * ratio
    return (k_nz, k_i, ratio, t_min, t_max, a_f, a_v, a_e, cbm)


#: Length of the tuple returned by :func:`fcs_schedule`.
FCS_SCHEDULE_SIZE = 9


@register_jitable
def fcs_step_scheduled(
    P: AircraftParams,
    sched: tuple,
    state: tuple,
    trim_de_rad: FloatArray,
    trim_thrust_n: FloatArray,
    vcas_trim_ms: FloatArray,
    V: FloatArray,
    alpha: FloatArray,
    q: FloatArray,
    theta: FloatArray,
    h: FloatArray,
    nz: FloatArray,
    vcas_ms: FloatArray,
    stick: FloatArray,
    fpa_mode: FloatArray,
    gamma_cmd_rad: FloatArray,
    phi: FloatArray,
    dvcas_cmd_ms: FloatArray,
    dt: float,
) -> tuple[tuple, FloatArray, FloatArray]:
    """:func:`fcs_step` with a precomputed :func:`fcs_schedule` (same arithmetic otherwise):
    :func:`_fcs_demand`, :func:`_pitch_law`, :func:`_auto_thrust`."""
    f_nz, integ, dv_tgt, t_int, t_act = state
    f_new, cphi = _fcs_demand(P, sched, f_nz, V, alpha, theta, stick, fpa_mode,
                              gamma_cmd_rad, phi)
    integ_new, de_cmd = _pitch_law(P, sched, integ, f_new, cphi, trim_de_rad, V, alpha, q,
                                   theta, nz, dt)
    dv_new, t_int_new, t_act_new = _auto_thrust(P, sched, dv_tgt, t_int, t_act, trim_thrust_n,
                                                vcas_trim_ms, vcas_ms, dvcas_cmd_ms, dt)
    return (f_new, integ_new, dv_new, t_int_new, t_act_new), de_cmd, t_act_new


@register_jitable
def _fcs_demand(P: AircraftParams, sched: tuple, f_nz: FloatArray, V: FloatArray,
                alpha: FloatArray, theta: FloatArray, stick: FloatArray, fpa_mode: FloatArray,
                gamma_cmd_rad: FloatArray, phi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The load-factor demand of the pitch law (ufunc-only; see :func:`fcs_step`): stick
    shaping or the flight-path-angle mode, then the first-order prefilter.  Returns (the
    prefiltered demand f, cos(phi) floored at cos(bank_max_rad))."""
    pull = P.fcs_stick_pull_g
    push = P.fcs_stick_push_g
    s = np.minimum(np.maximum(stick, -1.0), 1.0)
    dnz_stick = pull * np.maximum(s, 0.0) + push * np.minimum(s, 0.0)
    cphi = np.maximum(np.cos(phi), sched[8])
    gamma = theta - alpha * cphi
    dnz_fpa = P.fcs_gamma_gain_per_s * V / G * (gamma_cmd_rad - gamma)
    dnz_fpa = np.minimum(np.maximum(dnz_fpa, -push), pull)
    mode = np.minimum(np.maximum(fpa_mode, 0.0), 1.0)
    dnz_dem = dnz_stick + mode * (dnz_fpa - dnz_stick)
    a_f = sched[5]
    f_new = f_nz + a_f * (dnz_dem - f_nz)
    return f_new, cphi


@register_jitable
def _pitch_law(P: AircraftParams, sched: tuple, integ: FloatArray, f_new: FloatArray,
               cphi: FloatArray, trim_de_rad: FloatArray, V: FloatArray, alpha: FloatArray,
               q: FloatArray, theta: FloatArray, nz: FloatArray,
               dt: float) -> tuple[FloatArray, FloatArray]:
    """The pitch law's elevator command with integral action (ufunc-only; the law is in
    :func:`fcs_step`) and anti-windup: the integrator is not allowed to move further into a
    saturated stop (it is frozen, never pushed back) and stays within ``[de_min - trim_de,
    de_max - trim_de]``; ``de_cmd`` is limited to the elevator stops.  Returns (the new
    integrator, de_cmd)."""
    ct = np.cos(theta)
    nz_ref = ct + (1.0 / cphi - 1.0) + f_new
    q_ref = G / V * (nz_ref - ct * cphi)
    ratio = sched[2]
    # alpha protection: alpha above alpha_prot counts as excess load factor (nose-down)
    a_excess = np.maximum(alpha - P.fcs_alpha_prot_rad, 0.0)
    err = nz - nz_ref + P.fcs_alpha_prot_gain_per_rad * a_excess
    k_nz = sched[0]
    k_i = sched[1]
    # proportional path sees only the weighted demand (set-point weighting: smooth elevator)
    err_p = err + (1.0 - P.fcs_nz_setpoint_weight) * f_new
    prop = (
        trim_de_rad
        + ratio * P.fcs_kq_s * (q - q_ref)
        + k_nz * err_p
        - ratio * P.fcs_kff_rad * (nz_ref - ct * cphi)
    )
    # anti-windup: the integrator may not move further into the stops (it is never pushed)
    integ_new = integ + k_i * err * dt
    integ_new = np.minimum(
        np.maximum(integ_new, np.minimum(integ, P.de_min_rad - prop)),
        np.maximum(integ, P.de_max_rad - prop),
    )
    integ_new = np.minimum(
        np.maximum(integ_new, P.de_min_rad - trim_de_rad), P.de_max_rad - trim_de_rad
    )
    de_cmd = np.minimum(np.maximum(prop + integ_new, P.de_min_rad), P.de_max_rad)
    return integ_new, de_cmd


@register_jitable
def _auto_thrust(P: AircraftParams, sched: tuple, dv_tgt: FloatArray, t_int: FloatArray,
                 t_act: FloatArray, trim_thrust_n: FloatArray, vcas_trim_ms: FloatArray,
                 vcas_ms: FloatArray, dvcas_cmd_ms: FloatArray,
                 dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The auto-thrust (ufunc-only): PI on the calibrated-airspeed error to the (prefiltered)
    target ``vcas_trim + dvcas_cmd``, gains per unit ``mass_ref_kg``, the anti-windup of
    :func:`_pitch_law` against the thrust limits, then a first-order engine lag
    (``engine_tau_s``).  Returns (the new speed-target offset, integrator, engine thrust)."""
    a_v = sched[6]
    dv_new = dv_tgt + a_v * (dvcas_cmd_ms - dv_tgt)
    ev = vcas_trim_ms + dv_new - vcas_ms
    t_min = sched[3]
    t_max = sched[4]
    k = P.mass_ref_kg
    t_prop = trim_thrust_n + k * P.athr_kp_per_s * ev
    t_int_new = t_int + k * P.athr_ki_per_s2 * ev * dt
    t_int_new = np.minimum(
        np.maximum(t_int_new, np.minimum(t_int, t_min - t_prop)),
        np.maximum(t_int, t_max - t_prop),
    )
    t_int_new = np.minimum(np.maximum(t_int_new, t_min - trim_thrust_n), t_max - trim_thrust_n)
    t_cmd = np.minimum(np.maximum(t_prop + t_int_new, t_min), t_max)
    a_e = sched[7]
    t_act_new = t_act + a_e * (t_cmd - t_act)
    return dv_new, t_int_new, t_act_new
