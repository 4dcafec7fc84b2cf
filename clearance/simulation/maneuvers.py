"""Pilot manoeuvres (the class U of the paper) and OFC faults (the class F), as batch arrays.

A manoeuvre is a kind plus bounded parameters; every kind maps to the same five parameter
slots so that a batch mixes kinds freely and an optimizer can search inside a class.  The
per-step evaluation :func:`maneuver_inputs` is ufunc-only and branch-free (kinds are
selected by masks), so it runs on (B,) arrays and inside the compiled kernel.

Outputs per step, for the flight control law:
stick [-1, 1] (positive = pull), fpa_mode (0/1), gamma_cmd [rad], bank angle phi [rad],
speed-target offset dvcas_cmd [m/s].
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

KT = 0.514444  # m/s per knot
DEG = np.pi / 180.0

#: Codes of the manoeuvre kinds (the order is part of the results-file format).
MANEUVER_KINDS = (
    "level",
    "pitch_doublet",
    "pull_up",
    "push_over",
    "fpa_capture",
    "speed_change",
    "turn",
    "profile",
)
LEVEL, DOUBLET, PULL_UP, PUSH_OVER, FPA, SPEED, TURN, PROFILE = range(8)

#: Largest number of breakpoints of a ``profile`` manoeuvre (a sanity bound on the input,
#: not a truncation: 10^6 breakpoints are 2.8 h of a trace sampled at 100 Hz; the batch
#: arrays are as wide as the widest profile of the batch, so memory is B x width x 16 bytes).
MAX_BREAKPOINTS = 1_000_000


class ManeuverKey(NamedTuple):
    """One parameter of a manoeuvre kind: name in the TOML file, slot, unit, bounds, default."""

    name: str
    slot: int  # 1, 2 or 3 (slot 0 is start_s)
    unit: str
    lo: float
    hi: float
    default: float | None
    help: str


_START = ManeuverKey("start_s", 0, "s", 0.0, 600.0, 1.0, "time at which the manoeuvre begins")

#: Keys of each kind (besides ``kind``); slot 0 is always ``start_s``.
MANEUVER_KEYS: dict[str, tuple[ManeuverKey, ...]] = {
    "level": (_START,),
    "pitch_doublet": (
        _START,
        ManeuverKey("amplitude", 1, "stick", 0.0, 1.0, None, "stick deflection of each half"),
        ManeuverKey("half_period_s", 2, "s", 0.2, 10.0, 1.0, "duration of each half"),
    ),
    "pull_up": (
        _START,
        ManeuverKey("amplitude", 1, "stick", 0.0, 1.0, None, "nose-up stick (1 = +1.5 g)"),
        ManeuverKey("duration_s", 2, "s", 0.0, 60.0, 3.0, "hold time at full amplitude"),
        ManeuverKey("ramp_s", 3, "s", 0.05, 10.0, 0.5, "ramp-in and ramp-out time"),
    ),
    "push_over": (
        _START,
        ManeuverKey("amplitude", 1, "stick", 0.0, 1.0, None, "nose-down stick (1 = -1 g)"),
        ManeuverKey("duration_s", 2, "s", 0.0, 60.0, 3.0, "hold time at full amplitude"),
        ManeuverKey("ramp_s", 3, "s", 0.05, 10.0, 0.5, "ramp-in and ramp-out time"),
    ),
    "fpa_capture": (
        _START,
        ManeuverKey("gamma_deg", 1, "deg", -6.0, 6.0, None, "flight-path angle to capture"),
    ),
    "speed_change": (
        _START,
        ManeuverKey("delta_vcas_kt", 1, "kt", -60.0, 60.0, None, "change of the speed target"),
        ManeuverKey("rate_kt_per_s", 2, "kt/s", 0.1, 5.0, 1.0, "rate of the target change"),
    ),
    "turn": (
        _START,
        ManeuverKey("bank_deg", 1, "deg", -33.0, 33.0, None, "bank angle (normal-law limit)"),
        ManeuverKey("duration_s", 2, "s", 0.0, 300.0, 10.0, "time held at the bank angle"),
        ManeuverKey("roll_rate_deg_s", 3, "deg/s", 1.0, 15.0, 5.0, "roll-in / roll-out rate"),
    ),
    "profile": (
        ManeuverKey("start_s", 0, "s", 0.0, 600.0, 0.0, "time shift of the breakpoints"),
    ),
}


class ManeuverBatch(NamedTuple):
    """Manoeuvres of B scenarios: arrays with a leading batch axis.

    kind : (B,) int codes into MANEUVER_KINDS; start_s, p1, p2, p3 : (B,) parameters in the
    internal units (stick, s, rad, m/s) of each kind; bp_t_s, bp_v : (B, W) profile
    breakpoints, W >= 2 the widest profile of the batch, each row padded by repeating its
    last breakpoint (times relative to start_s; rows of other kinds are zeros).
    """

    kind: np.ndarray
    start_s: np.ndarray
    p1: np.ndarray
    p2: np.ndarray
    p3: np.ndarray
    bp_t_s: np.ndarray
    bp_v: np.ndarray


def to_internal(kind: str, name: str, value: float) -> float:
    """Convert a manoeuvre key from its file unit to the internal unit."""
    if name in ("gamma_deg", "bank_deg", "roll_rate_deg_s"):
        return value * DEG
    if name in ("delta_vcas_kt", "rate_kt_per_s"):
        return value * KT
    return value


def from_internal(kind: str, name: str, value: float) -> float:
    """Inverse of :func:`to_internal`."""
    if name in ("gamma_deg", "bank_deg", "roll_rate_deg_s"):
        return value / DEG
    if name in ("delta_vcas_kt", "rate_kt_per_s"):
        return value / KT
    return value


def _ramp(t, t0, inv_len):
    """0 before t0, linear to 1 at t0 + 1/inv_len, 1 after (ufunc-only; inv_len > 0)."""
    return np.minimum(np.maximum((t - t0) * inv_len, 0.0), 1.0)


def _trapezoid(t, t0, ramp, inv_ramp, hold):
    """0 → 1 over [t0, t0+ramp], hold, 1 → 0 over the next ramp (``inv_ramp`` = 1/ramp)."""
    return _ramp(t, t0, inv_ramp) - _ramp(t, t0 + ramp + hold, inv_ramp)


def pad_breakpoints(a: np.ndarray, width: int) -> np.ndarray:
    """(B, W) breakpoint rows widened to (B, width) by repeating each row's last column."""
    a = np.asarray(a, float)
    if a.shape[1] >= width:
        return a
    return np.concatenate([a, np.repeat(a[:, -1:], width - a.shape[1], axis=1)], axis=1)


def profile_segment(t0, t1, v0, v1, t_rel):
    """Linear interpolation on one segment [t0, t1], held outside it (scalars).

    ``v0`` for t_rel <= t0, ``v1`` for t_rel >= t1, else v0 + (v1 − v0)·((t_rel − t0)/(t1 − t0)).
    The compiled kernel (:func:`clearance.simulation.kernel._profile_at`) and
    :func:`profile_value` evaluate exactly these operations, so every backend gets the same
    bits.
    """
    if t_rel <= t0:
        return v0
    if t_rel >= t1:
        return v1
    return v0 + (v1 - v0) * ((t_rel - t0) / (t1 - t0))


def profile_value(t_rel, bp_t, bp_v, cursor):
    """Piecewise-linear stick profile of a batch at t_rel, with a cursor (numpy path).

    Parameters
    ----------
    t_rel : (B,) time since the manoeuvre start [s]; non-decreasing from call to call.
    bp_t, bp_v : (B, W) breakpoints (W >= 2), rows padded by repeating their last one.
    cursor : (B,) int64, the segment index of the previous call (zeros at the start);
        advanced in place, never moved back.

    Returns
    -------
    (B,) stick values: bp_v[:, 0] before the first breakpoint, the last value after the last
    one, linear in between (the same arithmetic as :func:`profile_segment`).

    Each call advances the cursor past the breakpoints that t_rel has reached, so a run of T
    steps over W breakpoints costs O(T + W) per scenario, O(1) amortised per step, whatever
    the number of breakpoints.
    """
    t_rel = np.broadcast_to(np.asarray(t_rel, float), cursor.shape)
    W = bp_t.shape[1]
    rows = np.arange(cursor.shape[0])
    while True:
        nxt = np.minimum(cursor + 1, W - 1)
        adv = (cursor < W - 2) & (t_rel >= bp_t[rows, nxt])
        if not adv.any():
            break
        cursor[adv] += 1
    t0, t1 = bp_t[rows, cursor], bp_t[rows, cursor + 1]
    v0, v1 = bp_v[rows, cursor], bp_v[rows, cursor + 1]
    inside = (t_rel > t0) & (t_rel < t1)
    span = np.where(inside, t1 - t0, 1.0)
    lin = v0 + (v1 - v0) * ((t_rel - t0) / span)
    return np.where(t_rel <= t0, v0, np.where(t_rel >= t1, v1, lin))


#: Number of per-scenario constants of :func:`maneuver_constants`.
MANEUVER_CONSTANTS = 5


def maneuver_constants(p1, p2, p3):
    """Per-scenario constants of :func:`maneuver_inputs_at` (ufunc-only, (B,) arrays).

    The ramp lengths and their reciprocals do not change during a run, so the compiled
    kernel computes them once per scenario instead of dividing at every step.

    Returns
    -------
    ramp_s, inv_ramp : the pull-up/push-over ramp max(p3, 1 ms) and its reciprocal;
    roll_s, inv_roll : the turn's roll-in time |p1|/max(p3, 1e-6) + 1 ns and its reciprocal;
    inv_dv : reciprocal of the speed-change ramp time |p1|/max(p2, 1e-6) + 1 ns.
    """
    ramp = np.maximum(p3, 1e-3)
    roll = np.abs(p1) / np.maximum(p3, 1e-6) + 1e-9
    tdv = np.abs(p1) / np.maximum(p2, 1e-6) + 1e-9
    return ramp, 1.0 / ramp, roll, 1.0 / roll, 1.0 / tdv


def maneuver_inputs(kind, start_s, p1, p2, p3, prof, t):
    """Pilot/auto-pilot inputs at time t for a batch of manoeuvres (ufunc-only).

    Parameters
    ----------
    kind, start_s, p1, p2, p3 : (B,) see :class:`ManeuverBatch`.
    prof : (B,) value of the profile stick at t (from :func:`profile_value`), used where
        kind == profile.
    t : time [s].

    Returns
    -------
    stick, fpa_mode, gamma_cmd_rad, phi_rad, dvcas_cmd_ms : (B,) each.

    Equal (bit for bit) to :func:`maneuver_inputs_at` with :func:`maneuver_constants`.
    """
    ramp, inv_ramp, roll, inv_roll, inv_dv = maneuver_constants(p1, p2, p3)
    return maneuver_inputs_at(kind, start_s, p1, p2, ramp, inv_ramp, roll, inv_roll, inv_dv,
                              prof, t)


def maneuver_inputs_at(kind, start_s, p1, p2, ramp, inv_ramp, roll, inv_roll, inv_dv, prof, t):
    """:func:`maneuver_inputs` from the per-scenario :func:`maneuver_constants` (no division).

    Kinds are selected by masks (branch-free): doublet ±p1 over [t0, t0+p2], [t0+p2,
    t0+2p2]; pull-up/push-over a trapezoid of amplitude p1, ramp p3, hold p2; FPA capture
    of p1 from t0; speed change of p1 at rate p2; turn to bank p1 at roll rate p3, held p2.
    """
    is_d = 1.0 * (kind == DOUBLET)
    is_pu = 1.0 * (kind == PULL_UP)
    is_po = 1.0 * (kind == PUSH_OVER)
    is_f = 1.0 * (kind == FPA)
    is_s = 1.0 * (kind == SPEED)
    is_t = 1.0 * (kind == TURN)
    is_p = 1.0 * (kind == PROFILE)
    # doublet: +A over [t0, t0+T], -A over [t0+T, t0+2T]
    first = 1.0 * (t >= start_s) * (t < start_s + p2)
    second = 1.0 * (t >= start_s + p2) * (t < start_s + 2.0 * p2)
    doublet = p1 * (first - second)
    # pull-up / push-over trapezoids (p1 amplitude, p2 hold, p3 ramp)
    trap = p1 * _trapezoid(t, start_s, ramp, inv_ramp, p2)
    stick = is_d * doublet + is_pu * trap - is_po * trap + is_p * prof
    # flight-path angle capture: the FPA mode holds gamma = 0 before start, then p1
    fpa_mode = is_f
    gamma_cmd = is_f * p1 * (t >= start_s)
    # speed change: target ramps by p1 at rate p2
    dv = is_s * p1 * _ramp(t, start_s, inv_dv)
    # turn: roll in at rate p3 to bank p1, hold p2, roll out
    phi = is_t * p1 * _trapezoid(t, start_s, roll, inv_roll, p2)
    return stick, fpa_mode, gamma_cmd, phi, dv


# --------------------------------------------------------------------------------------
# Faults (docs/design.md §2.3)

FAULT_KINDS = ("none", "liquid", "solid")
NO_FAULT, LIQUID, SOLID = range(3)


class FaultBatch(NamedTuple):
    """OFC faults of B scenarios, arrays (B,).

    kind : int codes into FAULT_KINDS; amplitude_mm, frequency_hz, phase_rad, onset_s;
    offset_mm : solid-fault offset; offset_hold : 1 where the solid fault oscillates around
    the rod command held at the onset (the default), 0 where around ``offset_mm``.
    """

    kind: np.ndarray
    amplitude_mm: np.ndarray
    frequency_hz: np.ndarray
    phase_rad: np.ndarray
    onset_s: np.ndarray
    offset_mm: np.ndarray
    offset_hold: np.ndarray


class GustBatch(NamedTuple):
    """Discrete 1-cosine gusts (CS-25.341) of B scenarios, arrays (B,).

    length_m : gradient distance H [m] (9 .. 107 m); onset_s : time the gust front reaches
    the aircraft [s]; vertical, longitudinal : signed fractions of the design gust velocity
    U_ds (vertical > 0 updraft, longitudinal > 0 headwind; 0 and 0 = no gust);
    alleviation : flight-profile alleviation factor F_g (0 < F_g <= 1).
    """

    length_m: np.ndarray
    onset_s: np.ndarray
    vertical: np.ndarray
    longitudinal: np.ndarray
    alleviation: np.ndarray

    @staticmethod
    def none(B: int) -> GustBatch:
        """No gust for B scenarios."""
        return GustBatch(np.full(B, 107.0), np.full(B, 1e9), np.zeros(B), np.zeros(B),
                         np.ones(B))


def apply_fault(kind, u_mm, f_mm, active, offset_mm):
    """Effective rod command inside the positioning loop (ufunc-only).

    liquid: u_eff = u + f;  solid: u_eff = offset + f (replaces the command) once active.
    ``offset_mm`` is the solid fault's centre (the held command or the configured offset).
    """
    liquid = 1.0 * (kind == LIQUID)
    solid = 1.0 * (kind == SOLID) * active
    return u_mm + liquid * f_mm + solid * (offset_mm + f_mm - u_mm)
