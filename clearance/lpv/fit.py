"""Generation of the LPV gain model k(ρ) of eq. (3) from the nonlinear actuator (paper §3).

Two methods (``clearance fit-lpv --method``):

* ``regression`` (:func:`regression_fit`): flight points of Π are drawn from a scrambled
  Sobol sequence (seeded), each is trimmed, and the nonlinear gain K(p, x, ẋ) of eq. (2) is
  sampled at rod positions around the trimmed deflection, both motion directions, and tail
  angles of attack around the trimmed one (manoeuvres and gusts move α_t).  A linear
  least-squares fit of eq. (3) (C1·C2 written as one affine term) gives the coefficients.
* ``output-error`` (:func:`output_error_fit`, the paper's method): a design of experiments
  over Π (Sobol flight points, seeded) and a set of excitation inputs of the rod command
  (steps, doublets, chirps, the manoeuvres' own rod commands from closed-loop runs) under the
  hinge loads of each flight point; the nonlinear actuator (eq. 2, :func:`actuator_step`) is
  simulated on them, and the 15 affine coefficients are fitted with CasADi/IPOPT so that the
  LPV model (eq. 1), simulated inside the NLP, reproduces the nonlinear rod positions:
  ``min Σ (x_nl − x_lpv)²``.  It starts from a regression on the nonlinear gain along the
  same trajectories (:func:`regression_on_trajectories`) and is validated on held-out flight
  points and held-out inputs (:func:`evaluate_models`), against the regression start and the
  constant gain k0 ("no LPV"), including the effect that matters: the fault-free residual of
  the detector with each model.

Conventions of the output-error method
--------------------------------------
* Time: Ts (default 0.01 s), the command ``u_n`` held over ``[t_n, t_{n+1})`` (ZOH), as in the
  simulator.  Arrays of a trajectory set have shape (R, T): R trajectories, T samples,
  ``x[:, 0]`` the initial (rest) position, ``u[:, -1]`` unused.
* The LPV model is discretised exactly as the detector assumes it (ZOH, k frozen over the
  step): ``x_{n+1} = x_n + (1 − exp(−k_n Ts)) (u_n − x_n)``, ``k_n = k(p, x_n, sign(u_n − x_n))``,
  so the residual generator decouples u exactly on it.  Inside the NLP sign is replaced by
  ``tanh(e/ε)`` (ε = ``smooth_mm``); every evaluation uses the true sign.
* Current saturation (the rate limit, ``|u − x| > i_max/Kp``) is kept **out of the data**: the
  largest command jump of the designed inputs is ``amplitude_frac`` (0.7) times ``i_max/Kp``,
  the trajectories are checked after the nonlinear simulation, and any trajectory that
  saturates the valve current or touches a rod stop is excluded from the fit and from the
  validation (and counted).  The LPV model has no rate limit; it is not meant for that regime.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy.stats import qmc

from clearance.errors import ClearanceError, ConfigError
from clearance.fdd.lpv import (
    COEFFICIENT_FIELDS,
    NORM_FIELDS,
    LpvCoefficients,
    LpvFitReport,
    LpvNorm,
    fit_lpv_regression,
    lpv_coefficients_at,
    lpv_gain,
    lpv_norm_from_data,
    lpv_to_toml,
)
from clearance.fdd.residual import K_MIN_PER_S, residual_signal
from clearance.models.actuator import (
    ActuatorParams,
    actuator_step,
    nonlinear_gain,
    resisting_force,
)
from clearance.models.aircraft import envelope_margin, hinge_condition, trim
from clearance.simulation.plant import Plant


class GainSamples(NamedTuple):
    """Samples of the nonlinear gain, arrays of shape (S,)."""

    vcas_kt: np.ndarray
    altitude_ft: np.ndarray
    mass_kg: np.ndarray
    xcg_frac_mac: np.ndarray
    x_mm: np.ndarray
    sgn: np.ndarray
    alpha_tail_rad: np.ndarray
    gain_per_s: np.ndarray


def sample_flight_points(plant: Plant, n: int, seed: int) -> np.ndarray:
    """``n`` points of Π (inside the box and below the Mach limit), shape (n, 4).

    Columns: V_cas [kt], h [ft], m [kg], X_cg [frac MAC].  Scrambled Sobol points of the box,
    the points above the Mach limit rejected, drawn until ``n`` remain.
    """
    env = plant.envelope
    lo = np.array([env.vcas_min_kt, env.altitude_min_ft, env.mass_min_kg, env.xcg_min_frac_mac])
    hi = np.array([env.vcas_max_kt, env.altitude_max_ft, env.mass_max_kg, env.xcg_max_frac_mac])
    if np.any(hi <= lo):
        raise ConfigError("the envelope box is degenerate (some max <= min)", key="envelope")
    sob = qmc.Sobol(4, scramble=True, seed=np.random.default_rng(np.random.SeedSequence(seed)))
    out = np.empty((0, 4))
    # Sobol draws keep the total a power of 2 (balance): 2^m points, then doubling
    m_draw = int(np.ceil(np.log2(max(64, 2 * n))))
    for i in range(8):
        pts = qmc.scale(sob.random_base2(m_draw + max(i - 1, 0)), lo, hi)
        ok = envelope_margin(env, *pts.T) <= 0.0
        out = np.vstack([out, pts[ok]])
        if len(out) >= n:
            return out[:n]
    raise ConfigError("could not draw enough points inside the envelope (Mach limit cuts "
                      "off nearly all of the box?)", key="envelope")


def gain_samples(plant: Plant, n_points: int = 256, per_point: int = 24, seed: int = 0,
                 x_span_mm: float = 12.0, alpha_span_rad: float = 0.03) -> GainSamples:
    """Samples of the nonlinear gain K(p, x, ẋ) of eq. (2) over Π.

    Parameters
    ----------
    n_points
        Flight points (Sobol over Π).
    per_point
        Samples per flight point: rod positions uniform within ±``x_span_mm`` of the trimmed
        rod position (clipped to the stops), sign(ẋ) = ±1 alternately, tail angle of attack
        uniform within ±``alpha_span_rad`` of its trimmed value.
    """
    P, Pa = plant.actuator, plant.aircraft
    pts = sample_flight_points(plant, n_points, seed)
    tp = trim(Pa, plant.envelope, *pts.T)
    qbar, a_t = hinge_condition(Pa, tp.v_tas_ms, tp.alpha_rad, 0.0 * tp.alpha_rad, tp.h_m,
                                0.0 * tp.h_m, 0.0 * tp.h_m)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 1]))
    rep = np.repeat(np.arange(n_points), per_point)
    x_trim = tp.de_rad[rep] * 1000.0 * P.lever_arm_m
    x = np.clip(x_trim + rng.uniform(-x_span_mm, x_span_mm, rep.size), P.rod_min_mm,
                P.rod_max_mm)
    sgn = np.where(np.arange(rep.size) % 2 == 0, 1.0, -1.0)
    alpha_t = a_t[rep] + rng.uniform(-alpha_span_rad, alpha_span_rad, rep.size)
    f = resisting_force(P, qbar[rep], alpha_t, x)
    k = nonlinear_gain(P, x, sgn, f)
    return GainSamples(pts[rep, 0], pts[rep, 1], pts[rep, 2], pts[rep, 3], x, sgn, alpha_t, k)


def regression_fit(plant: Plant, n_points: int = 256, seed: int = 0
                   ) -> tuple[LpvCoefficients, LpvFitReport, dict[str, float]]:
    """Direct regression of eq. (3) on the nonlinear gain, with held-out errors.

    Returns the coefficients, the in-sample report and held-out figures
    (``rms_per_s``, ``max_per_s``, ``rms_constant_per_s``: the same for the constant k0 = 14)
    on an independent sample (seed + 1).
    """
    s = gain_samples(plant, n_points=n_points, seed=seed)
    coef, rep = fit_lpv_regression(s.vcas_kt, s.altitude_ft, s.mass_kg, s.xcg_frac_mac,
                                   s.x_mm, s.sgn, s.gain_per_s)
    h = gain_samples(plant, n_points=max(64, n_points // 2), seed=seed + 1)
    c0, c1, c2 = lpv_coefficients_at(coef, h.vcas_kt, h.altitude_ft, h.mass_kg, h.xcg_frac_mac)
    err = h.gain_per_s - lpv_gain(c0, c1, c2, h.x_mm, h.sgn)
    k0 = plant.actuator.no_load_gain_per_s
    held = {
        "rms_per_s": float(np.sqrt(np.mean(err**2))),
        "max_per_s": float(np.max(np.abs(err))),
        "rms_constant_per_s": float(np.sqrt(np.mean((h.gain_per_s - k0) ** 2))),
        "max_constant_per_s": float(np.max(np.abs(h.gain_per_s - k0))),
        "n_samples": int(h.gain_per_s.size),
    }
    return coef, rep, held


# ============================================================================ output-error fit
#
# Design of experiments -> nonlinear simulation -> regression start -> CasADi/IPOPT fit ->
# held-out validation.  See the module docstring for the conventions.


class FitError(ClearanceError, RuntimeError):
    """The LPV fit failed (IPOPT did not converge, or the problem is ill-posed)."""


#: Excitation input kinds (the order is part of the results-file format: ``kind`` codes).
INPUT_KINDS = ("steps", "doublet", "chirp", "multisine", "maneuver")
STEPS, DOUBLET, CHIRP, MULTISINE, MANEUVER = range(5)
#: Inputs of the fit data and of the held-out data (the multisine is never fitted on).
TRAIN_INPUTS = (STEPS, DOUBLET, CHIRP, MANEUVER)
HELDOUT_INPUTS = (STEPS, DOUBLET, MULTISINE, MANEUVER)
#: Pilot manoeuvres whose closed-loop rod commands are used (fit / held-out).
TRAIN_MANEUVERS = ("pitch_doublet", "pull_up", "push_over", "profile")
HELDOUT_MANEUVERS = ("turn", "fpa_capture", "profile", "pitch_doublet")
#: Fewest flight points accepted for the fit (15 coefficients, affine in 4 parameters).
MIN_POINTS = 16
#: Narrowest envelope ranges that can be scheduled on (below them the normalised parameter
#: would be rounding noise and the detector's scheduling errors would be amplified without
#: bound): V_cas [kt], h [ft], m [kg], X_cg [frac MAC].
MIN_RANGE = {"vcas": 1.0, "altitude": 100.0, "mass": 100.0, "xcg": 1e-3}
#: Lower clip of k inside the NLP [s^-1] (keeps exp(-k Ts) finite far from the solution).
_K_FLOOR = 0.1

Progress = Callable[[str], None]


def _no_progress(_msg: str) -> None:
    pass


def _derived_seed(seed: int, *tags: int) -> int:
    return int(np.random.SeedSequence([int(seed), *tags]).generate_state(1)[0])


class Experiments(NamedTuple):
    """A set of R excitation experiments at P flight points, T samples each.

    Attributes
    ----------
    flight : (P, 4)
        Flight points: V_cas [kt], h [ft], m [kg], X_cg [frac MAC].
    point : (R,) int
        Flight point of each trajectory (row of ``flight``).
    kind : (R,) int
        Input kind (index into :data:`INPUT_KINDS`).
    u_mm : (R, T)
        Rod command, ``u[:, n]`` held over ``[t_n, t_{n+1})``.
    qbar_pa, alpha_tail_rad : (R, T)
        Hinge-load condition (tail dynamic pressure, tail angle of attack without the
        elevator term) held over each step.
    x0_mm : (R,)
        Initial rod position (at rest: equal to ``u[:, 0]``).
    ts_s : float
        Sampling period.
    """

    flight: np.ndarray
    point: np.ndarray
    kind: np.ndarray
    u_mm: np.ndarray
    qbar_pa: np.ndarray
    alpha_tail_rad: np.ndarray
    x0_mm: np.ndarray
    ts_s: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.u_mm.shape

    def take(self, idx: np.ndarray) -> Experiments:
        """The trajectories ``idx`` (flight points kept)."""
        return self._replace(point=self.point[idx], kind=self.kind[idx], u_mm=self.u_mm[idx],
                             qbar_pa=self.qbar_pa[idx], alpha_tail_rad=self.alpha_tail_rad[idx],
                             x0_mm=self.x0_mm[idx])

    def flight_of_trajectories(self) -> np.ndarray:
        """(R, 4) flight point of each trajectory."""
        return self.flight[self.point]


class TrajectoryData(NamedTuple):
    """Experiments with the nonlinear actuator's response.

    Attributes
    ----------
    exp : Experiments
        The inputs (only the valid trajectories).
    x_mm : (R, T)
        Nonlinear rod position (noise-free), ``x[:, 0] = x0``.
    gain_per_s : (R, T)
        Nonlinear gain K = ẋ/(u − x) of eq. (2) at ``(x_n, u_n)`` (with the Kd·ẋ² term);
        NaN where ``u_n = x_n``.
    n_excluded_saturation, n_excluded_stop : int
        Trajectories dropped because they saturated the valve current / touched a stop.
    """

    exp: Experiments
    x_mm: np.ndarray
    gain_per_s: np.ndarray
    n_excluded_saturation: int
    n_excluded_stop: int


def check_envelope_for_fit(plant: Plant, n_points: int) -> None:
    """Refuse an ill-posed fit up front: too few points, degenerate envelope ranges."""
    if n_points < MIN_POINTS:
        raise ConfigError(f"the LPV fit needs at least {MIN_POINTS} flight points (15 affine "
                          f"coefficients over 4 scheduling parameters), got {n_points}",
                          key="samples")
    env = plant.envelope
    for name, lo, hi, unit in (
        ("vcas", env.vcas_min_kt, env.vcas_max_kt, "kt"),
        ("altitude", env.altitude_min_ft, env.altitude_max_ft, "ft"),
        ("mass", env.mass_min_kg, env.mass_max_kg, "kg"),
        ("xcg", env.xcg_min_frac_mac, env.xcg_max_frac_mac, "MAC"),
    ):
        if not hi - lo >= MIN_RANGE[name]:
            raise ConfigError(
                f"the envelope range of {name} ({lo:g} .. {hi:g} {unit}) is degenerate: the "
                f"LPV fit cannot schedule on it (need a width of at least {MIN_RANGE[name]:g} "
                f"{unit})", key=f"envelope.{name}")


# ---------------------------------------------------------------------------- inputs


def _staircase(rng, t, jump, n_levels=4):
    T = t.size
    dur = t[-1] + (t[1] - t[0])
    times = np.sort(rng.uniform(0.15, dur - 0.4, n_levels - 1))
    u = np.zeros(T)
    level = 0.0
    for tk in times:
        step = rng.choice([-1.0, 1.0]) * rng.uniform(0.25, 1.0) * jump
        if abs(level + step) > 1.2 * jump:  # stay within +-1.2 jump of the base
            step = -step
        level += step
        u[t >= tk] = level
    return u


def _doublet(rng, t, jump):
    dur = t[-1] + (t[1] - t[0])
    u = np.zeros(t.size)
    t0 = rng.uniform(0.15, 0.5)
    sign = rng.choice([-1.0, 1.0])
    for j in range(2):  # two doublets of opposite signs and different sizes and widths
        a = rng.uniform(0.15, 0.5) * jump * sign * (1.0 if j == 0 else -1.0)
        w = rng.uniform(0.2, min(0.8, max(0.2, (dur - t0 - 0.3) / 2.0)))
        if t0 + 2.0 * w > dur - 0.1:
            break
        u += a * ((t >= t0) & (t < t0 + w)) - a * ((t >= t0 + w) & (t < t0 + 2.0 * w))
        t0 += 2.0 * w + rng.uniform(0.2, 0.6)
    return u


def _chirp(rng, t, jump, f0=0.2, f1=5.0):
    dur = t[-1] + (t[1] - t[0])
    amp = rng.uniform(0.2, 0.5) * jump
    tt = np.maximum(t - 0.1, 0.0)
    tspan = dur - 0.1
    rate = np.log(f1 / f0) / tspan
    phase = 2.0 * np.pi * f0 * np.expm1(rate * tt) / rate
    return amp * np.sin(phase) * (t >= 0.1)


def _multisine(rng, t, jump, f_lo=0.1, f_hi=6.0, n=6):
    freqs = np.exp(rng.uniform(np.log(f_lo), np.log(f_hi), n))
    ph = rng.uniform(0.0, 2.0 * np.pi, n)
    w = np.sin(2.0 * np.pi * freqs[:, None] * t[None, :] + ph[:, None]).sum(axis=0)
    w = w - w[0]
    u = np.clip(t / 0.3, 0.0, 1.0) * w  # faded in over 0.3 s
    # peak scaled to 0.3..0.6 jump: the tracking error stays below the peak
    return rng.uniform(0.3, 0.6) * jump / max(np.max(np.abs(u)), 1e-12) * u


def _maneuver_commands(plant: Plant, flight: np.ndarray, kinds: tuple[str, ...], seed: int,
                       n_steps: int, ts_s: float, turbulence: str | None):
    """Closed-loop rod commands and hinge loads of pilot manoeuvres, (P, T) each."""
    from clearance.fdd.params import load_fdd
    from clearance.models.aircraft import hinge_condition as _hinge
    from clearance.simulation.engine import simulate
    from clearance.simulation.scenario import ScenarioBatch, parse_scenario

    rng = np.random.default_rng(_derived_seed(seed, 31))
    dur = n_steps * ts_s
    scen = []
    for i, p in enumerate(flight):
        kind = kinds[i % len(kinds)]
        m: dict[str, Any] = {"kind": kind, "start_s": float(rng.uniform(0.2, 0.6))}
        if kind == "pitch_doublet":
            m.update(amplitude=float(rng.uniform(0.15, 0.5)),
                     half_period_s=float(rng.uniform(0.4, min(1.5, dur / 2.5))))
        elif kind in ("pull_up", "push_over"):
            m.update(amplitude=float(rng.uniform(0.15, 0.5)),
                     duration_s=float(rng.uniform(0.5, 1.5)), ramp_s=float(rng.uniform(0.3, 0.8)))
        elif kind == "turn":
            m.update(bank_deg=float(rng.choice([-1, 1]) * rng.uniform(15.0, 33.0)),
                     duration_s=float(rng.uniform(0.5, 1.5)), roll_rate_deg_s=10.0)
        elif kind == "fpa_capture":
            m.update(gamma_deg=float(rng.choice([-1, 1]) * rng.uniform(1.5, 5.0)))
        elif kind == "profile":
            tb = np.sort(rng.uniform(0.2, 0.9 * dur, 5))
            sv = rng.uniform(-0.4, 0.4, 5)
            m = {"kind": "profile", "start_s": 0.0, "t_s": [0.0, *tb.tolist()],
                 "stick": [0.0, *sv.tolist()]}
        else:  # pragma: no cover - the kinds above are the only ones used
            raise ValueError(kind)
        wind = ({"kind": "none"} if turbulence is None
                else {"kind": "dryden", "intensity": turbulence, "seed": int(i + 1)})
        scen.append(parse_scenario({
            "flight": {"vcas_kt": float(p[0]), "altitude_ft": float(p[1]),
                       "mass_kg": float(p[2]), "xcg_frac_mac": float(p[3])},
            "maneuver": m, "wind": wind, "run": {"duration_s": dur, "seed": int(i + 1)},
        }, source=f"<lpv-fit manoeuvre {i}>"))
    batch = ScenarioBatch.from_scenarios(scen)
    res = simulate(batch, plant, load_fdd(), history=list(range(len(scen))), backend="numpy")
    P = len(scen)
    u = np.empty((P, n_steps))
    q = np.empty((P, n_steps))
    a = np.empty((P, n_steps))
    for i in range(P):
        h = res.histories[i]
        u[i] = h.u_mm[:n_steps]
        q[i], a[i] = _hinge(plant.aircraft, h.v_tas_ms[:n_steps], h.alpha_rad[:n_steps],
                            h.q_rad_s[:n_steps], h.h_m[:n_steps], h.ug_ms[:n_steps],
                            h.wg_ms[:n_steps])
    return u, q, a


def design_experiments(plant: Plant, n_points: int, seed: int, *, heldout: bool = False,
                       duration_s: float = 4.0, ts_s: float = 0.01, x_span_mm: float = 10.0,
                       alpha_span_rad: float = 0.03, amplitude_frac: float = 0.7
                       ) -> Experiments:
    """Design of experiments over Π and the excitation inputs (seeded, reproducible).

    ``n_points`` Sobol flight points of Π (independent draws for ``heldout``); at each, one
    trajectory per input kind of :data:`TRAIN_INPUTS` (or :data:`HELDOUT_INPUTS`):

    * ``steps``: a staircase of three command jumps of random sizes and signs;
    * ``doublet``: two doublets of opposite signs, random sizes and widths;
    * ``chirp``: logarithmic sweep 0.2 → 5 Hz (fit data only);
    * ``multisine``: six sines 0.1 – 6 Hz, random phases (held-out data only);
    * ``maneuver``: the rod command of a closed-loop pilot manoeuvre at that flight point
      (:data:`TRAIN_MANEUVERS` / :data:`HELDOUT_MANEUVERS`; held-out ones in light
      turbulence), with its time-varying hinge load.

    The synthetic inputs start at rest at a base position, the trimmed rod position plus a
    uniform offset within ``±x_span_mm`` (kept inside the stops), under the trimmed tail
    dynamic pressure and the trimmed tail angle of attack plus a uniform offset within
    ``±alpha_span_rad`` (held over the trajectory).  Their command jumps are at most
    ``amplitude_frac·i_max/Kp`` (below the current saturation).
    """
    P_act = plant.actuator
    n_steps = int(round(duration_s / ts_s))
    if n_steps < 100:
        raise ConfigError(f"experiments of {duration_s:g} s are too short (need >= {100 * ts_s:g}"
                          " s)", key="duration_s")
    tag = 1 if heldout else 0
    flight = sample_flight_points(plant, n_points, _derived_seed(seed, 11, tag))
    tp = trim(plant.aircraft, plant.envelope, *flight.T)
    zeros = np.zeros(n_points)
    qbar, a_t = hinge_condition(plant.aircraft, tp.v_tas_ms, tp.alpha_rad, zeros, tp.h_m, zeros,
                                zeros)
    x_trim = tp.de_rad * 1000.0 * P_act.lever_arm_m
    e_sat = P_act.current_max_ma / P_act.kp_ma_per_mm
    jump = amplitude_frac * e_sat
    kinds = HELDOUT_INPUTS if heldout else TRAIN_INPUTS
    rng = np.random.default_rng(_derived_seed(seed, 21, tag))
    t = np.arange(n_steps) * ts_s
    us, qs, als, x0s, pts, kds = [], [], [], [], [], []
    man = None
    if MANEUVER in kinds:
        man = _maneuver_commands(plant, flight, HELDOUT_MANEUVERS if heldout else
                                 TRAIN_MANEUVERS, _derived_seed(seed, 41, tag), n_steps, ts_s,
                                 "light" if heldout else None)
    lo = P_act.rod_min_mm + 1.5 * jump + 1.0
    hi = P_act.rod_max_mm - 1.5 * jump - 1.0
    for i in range(n_points):
        for kd in kinds:
            if kd == MANEUVER:
                u, q, a = man[0][i], man[1][i], man[2][i]
            else:
                base = float(np.clip(x_trim[i] + rng.uniform(-x_span_mm, x_span_mm), lo, hi))
                shape = {STEPS: _staircase, DOUBLET: _doublet, CHIRP: _chirp,
                         MULTISINE: _multisine}[kd](rng, t, jump)
                u = base + shape
                q = np.full(n_steps, qbar[i])
                a = np.full(n_steps, a_t[i] + rng.uniform(-alpha_span_rad, alpha_span_rad))
            us.append(u)
            qs.append(q)
            als.append(a)
            x0s.append(u[0])
            pts.append(i)
            kds.append(kd)
    return Experiments(flight=flight, point=np.array(pts, np.int64), kind=np.array(kds, np.int64),
                       u_mm=np.array(us), qbar_pa=np.array(qs), alpha_tail_rad=np.array(als),
                       x0_mm=np.array(x0s), ts_s=float(ts_s))


# ---------------------------------------------------------------------------- simulation


def effective_gain(P: ActuatorParams, x_mm, u_mm, f_res_n):
    """The nonlinear gain K = ẋ/(u − x) of eq. (2) at a state, with the Kd·ẋ² term and the
    current saturation (ufunc-only; at u = x the small-signal limit).  [s^-1]"""
    e = u_mm - x_mm
    sgn = np.sign(e)
    cur = np.minimum(np.maximum(P.kp_ma_per_mm * e, -P.current_max_ma), P.current_max_ma)
    c_m = P.kci_mm_per_s_per_ma * cur * 0.001
    num = np.maximum(P.supply_pressure_pa - sgn * f_res_n / P.piston_area_m2, 0.0)
    den = P.reference_pressure_pa + c_m * c_m * (P.damping_kd_n_s2_per_m2 / P.piston_area_m2)
    ratio = np.where(e != 0.0, cur / np.where(e != 0.0, e, 1.0), P.kp_ma_per_mm)
    return P.kci_mm_per_s_per_ma * ratio * np.sqrt(num / den)


def simulate_nonlinear(plant: Plant, exp: Experiments) -> TrajectoryData:
    """Simulate the nonlinear actuator (eq. 2, :func:`actuator_step`) on the experiments and
    drop the trajectories that saturate the valve current or touch a rod stop."""
    P = plant.actuator
    R, T = exp.shape
    x = np.empty((R, T))
    x[:, 0] = exp.x0_mm
    for n in range(T - 1):
        x[:, n + 1] = actuator_step(P, x[:, n], exp.u_mm[:, n], exp.qbar_pa[:, n],
                                    exp.alpha_tail_rad[:, n], exp.ts_s)
    f = resisting_force(P, exp.qbar_pa, exp.alpha_tail_rad, x)
    gain = effective_gain(P, x, exp.u_mm, f)
    e = exp.u_mm - x
    gain = np.where(e != 0.0, gain, np.nan)
    e_sat = P.current_max_ma / P.kp_ma_per_mm
    sat = np.any(np.abs(e[:, :-1]) >= e_sat, axis=1)
    stop = np.any((x <= P.rod_min_mm + 1e-9) | (x >= P.rod_max_mm - 1e-9), axis=1)
    ok = ~(sat | stop)
    return TrajectoryData(exp=exp.take(np.flatnonzero(ok)), x_mm=x[ok], gain_per_s=gain[ok],
                          n_excluded_saturation=int(sat.sum()),
                          n_excluded_stop=int((stop & ~sat).sum()))


def lpv_response(model: LpvCoefficients | float, flight: np.ndarray, u_mm: np.ndarray,
                 x0_mm: np.ndarray, ts_s: float) -> np.ndarray:
    """Free-run response of the LPV model (eq. 1) with the true sign(ẋ) = sign(u − x).

    ``model`` is a set of coefficients (eq. 3) or a constant gain [s^-1].  ``flight`` (R, 4)
    is each trajectory's flight point, ``u_mm`` (R, T) the command.  Returns x (R, T), exact
    ZOH discretisation with k frozen over each step (the detector's plant model).
    """
    R, T = u_mm.shape
    x = np.empty((R, T))
    x[:, 0] = x0_mm
    if isinstance(model, LpvCoefficients):
        c0, c1, c2 = lpv_coefficients_at(model, *np.asarray(flight, float).T)
    for n in range(T - 1):
        e = u_mm[:, n] - x[:, n]
        if isinstance(model, LpvCoefficients):
            k = lpv_gain(c0, c1, c2, x[:, n], np.sign(e))
        else:
            k = float(model)
        k = np.maximum(k, K_MIN_PER_S)
        x[:, n + 1] = x[:, n] - np.expm1(-k * ts_s) * e
    return x


def model_gain(model: LpvCoefficients | float, flight: np.ndarray, x_mm: np.ndarray,
               u_mm: np.ndarray) -> np.ndarray:
    """k(ρ) of a model along given trajectories (R, T), sign(ẋ) = sign(u − x)."""
    if not isinstance(model, LpvCoefficients):
        return np.full(np.shape(x_mm), float(model))
    c0, c1, c2 = lpv_coefficients_at(model, *(np.asarray(flight, float).T[:, :, None]))
    return lpv_gain(c0, c1, c2, x_mm, np.sign(u_mm - x_mm))


# ---------------------------------------------------------------------------- regression start


def regression_on_trajectories(data: TrajectoryData, norm: LpvNorm | None = None
                               ) -> tuple[LpvCoefficients, LpvFitReport]:
    """Least squares of eq. (3) on the nonlinear gain K along the trajectories (C1·C2 as one
    affine term: linear), over every sample where the rod moves (u ≠ x)."""
    fl = data.exp.flight_of_trajectories()
    moving = np.isfinite(data.gain_per_s)
    sel = np.nonzero(moving)
    rep = np.broadcast_to(fl[:, None, :], (*data.x_mm.shape, 4))[sel]
    sgn = np.sign(data.exp.u_mm - data.x_mm)[sel]
    if norm is None:
        norm = lpv_norm_from_data(*data.exp.flight.T)
    coef, report = fit_lpv_regression(rep[:, 0], rep[:, 1], rep[:, 2], rep[:, 3],
                                      data.x_mm[sel], sgn, data.gain_per_s[sel], norm=norm)
    if report.rank < 15:
        raise ConfigError(f"the LPV fit is ill-posed: the regression design has rank "
                          f"{report.rank} < 15 (degenerate envelope or too few flight points)",
                          key="samples")
    return coef, report


# ---------------------------------------------------------------------------- CasADi / IPOPT


class OutputErrorFit(NamedTuple):
    """Result of :func:`fit_output_error`.

    Attributes
    ----------
    coef : LpvCoefficients
        Fitted coefficients.
    converged : bool
        IPOPT reported success.
    status : str
        IPOPT return status.
    iterations : int
    objective_start_mm2, objective_mm2 : float
        Mean square of ``y − x_lpv`` (smooth-sign model) at the start and at the solution.
    theta_std : (15,)
        Standard errors of the 15 coefficients from the Gauss-Newton covariance
        ``σ̂² (JᵀJ)⁻¹``, ``σ̂² = SSE/(N − 15)`` (meaningful for white output noise).
    condition : float
        Condition number of the scaled ``JᵀJ`` at the start (identifiability).
    history : (iterations + 1, 3)
        Per IPOPT iteration: objective (normalised to 1 at the start), dual infeasibility,
        step size.
    smooth_mm : float
        ε of the smooth sign used in the NLP.
    seconds : float
        Wall time of the NLP (build and solve).
    """

    coef: LpvCoefficients
    converged: bool
    status: str
    iterations: int
    objective_start_mm2: float
    objective_mm2: float
    theta_std: np.ndarray
    condition: float
    history: np.ndarray
    smooth_mm: float
    seconds: float


def _theta(coef: LpvCoefficients) -> np.ndarray:
    return np.array([getattr(coef, f) for f in COEFFICIENT_FIELDS], dtype=float)


def _with_theta(coef: LpvCoefficients, theta: np.ndarray) -> LpvCoefficients:
    return coef._replace(**{f: float(v) for f, v in zip(COEFFICIENT_FIELDS, theta)})


def _regressors(norm: LpvNorm | LpvCoefficients, flight: np.ndarray) -> np.ndarray:
    """(R, 5) affine regressors [1, p~] of each trajectory."""
    p = (
        (flight[:, 0] - norm.vcas_ref_kt) / norm.vcas_scale_kt,
        (flight[:, 1] - norm.h_ref_ft) / norm.h_scale_ft,
        (flight[:, 2] - norm.m_ref_kg) / norm.m_scale_kg,
        (flight[:, 3] - norm.xcg_ref) / norm.xcg_scale,
    )
    return np.column_stack((np.ones(flight.shape[0]), *p))


def _theta_scales(start: LpvCoefficients, phi: np.ndarray, x_mm: np.ndarray,
                  u_mm: np.ndarray) -> np.ndarray:
    """RMS sensitivity dk/dθ_i over the samples, inverted: δθ_i = 1 moves k by ~1 s^-1."""
    th = _theta(start)
    c1 = phi @ th[5:10]
    c2 = phi @ th[10:15]
    sg = np.sign(u_mm - x_mm)
    a = (sg * (x_mm + c2[:, None]))  # dk/dC1
    b = sg * c1[:, None]  # dk/dC2
    rms = np.empty(15)
    for j in range(5):
        pj = phi[:, j][:, None]
        rms[j] = np.sqrt(np.mean(pj**2))
        rms[5 + j] = np.sqrt(np.mean((a * pj) ** 2))
        rms[10 + j] = np.sqrt(np.mean((b * pj) ** 2))
    return 1.0 / np.maximum(rms, 1e-12)


def _iteration_callback(nx: int, report: Progress, every: int = 1) -> Any:
    """IPOPT iteration callback reporting the objective (a ``casadi.Callback``)."""
    import casadi as ca

    class _CB(ca.Callback):
        def __init__(self) -> None:
            ca.Callback.__init__(self)
            self.nx = nx
            self.count = 0
            self.construct("lpv_fit_progress", {})

        def get_n_in(self) -> int:
            return ca.nlpsol_n_out()

        def get_n_out(self) -> int:
            return 1

        def get_name_in(self, i: int) -> str:
            return ca.nlpsol_out(i)

        def get_name_out(self, i: int) -> str:
            return "ret"

        def get_sparsity_in(self, i: int):
            name = ca.nlpsol_out(i)
            if name == "f":
                return ca.Sparsity.scalar()
            if name in ("x", "lam_x"):
                return ca.Sparsity.dense(self.nx)
            return ca.Sparsity(0, 0)

        def eval(self, arg):
            if self.count % every == 0:
                f = float(arg[1])
                report(f"  IPOPT iteration {self.count:3d}: objective {f:.6e} (start = 1)")
            self.count += 1
            return [0]

    return _CB()


def _output_error_residuals(ca: Any, start: LpvCoefficients, phi: np.ndarray, th0: np.ndarray,
                            scales: np.ndarray, u_mm: np.ndarray, y_mm: np.ndarray,
                            x0_mm: np.ndarray, ts_s: float, smooth_mm: float) -> tuple:
    """The NLP of :func:`fit_output_error` as CasADi expressions of the 15 scaled deviations
    ``d``: the LPV model of eq. (1) simulated by single shooting (ZOH, k frozen over each
    step, sign(ẋ) replaced by tanh((u − x)/ε)) from ``x0_mm``, for the (R, T) commands and
    measured positions.  Returns (d, residual vector (R (T − 1),), mean square, N)."""
    R, T = u_mm.shape
    xs = ca.SX.sym("x", R)
    us = ca.SX.sym("u", R)
    cs = ca.SX.sym("c", R, 3)
    e = us - xs
    k = ca.fmax(cs[:, 0] + cs[:, 1] * ca.tanh(e / smooth_mm) * (xs + cs[:, 2]), _K_FLOOR)
    step = ca.Function("lpv_step", [xs, us, cs], [xs - ca.expm1(-k * ts_s) * e])
    sim = step.mapaccum("lpv_sim", T - 1)
    d = ca.MX.sym("d", 15)
    theta = ca.DM(th0) + ca.DM(scales) * d
    C = ca.mtimes(ca.DM(phi), ca.reshape(theta, 5, 3))  # (R, 3): C0, C1, C2 per trajectory
    X = sim(ca.DM(x0_mm), ca.DM(u_mm[:, :-1]), ca.repmat(C, 1, T - 1))
    res = ca.vec(X - ca.DM(y_mm[:, 1:]))
    N = R * (T - 1)
    return d, res, ca.sumsqr(res) / N, N


def _jacobian_condition(f_jac: Any) -> float:
    """Condition number of JᵀJ at the start (d = 0); FitError above 1e12 (the output
    responses do not determine the 15 coefficients)."""
    j0 = np.array(f_jac(np.zeros(15)))
    ev = np.linalg.eigvalsh(j0.T @ j0)
    condition = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
    if not condition < 1e12:
        raise FitError(f"the LPV fit is ill-posed: the output responses do not determine the "
                       f"15 coefficients (condition number {condition:.3g}); use more flight "
                       "points (--samples) or a wider envelope")
    return condition


def _solve_ipopt(ca: Any, d: Any, jac: Any, mse: Any, N: int, f_ref: float,
                 report: Progress, max_iter: int, tol: float) -> tuple:
    """IPOPT on ``mse / f_ref`` from d = 0 with the Gauss-Newton Hessian ``2 JᵀJ/N``.
    Returns (solution, status text, converged, history (iterations, 3: objective, dual
    infeasibility, primal step), iteration count)."""
    lam_f = ca.MX.sym("lam_f")
    hess = ca.Function("hess_lag", [d, ca.MX.sym("p", 0), lam_f, ca.MX.sym("lam_g", 0)],
                       [ca.triu(lam_f * (2.0 / (N * f_ref)) * ca.mtimes(jac.T, jac))],
                       ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
    cb = _iteration_callback(15, report)
    opts = {
        "hess_lag": hess,
        "iteration_callback": cb,
        "print_time": False,
        "error_on_fail": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": int(max_iter),
        "ipopt.tol": float(tol),
        "ipopt.acceptable_tol": 1e-5,
        "ipopt.acceptable_iter": 5,
    }
    solver = ca.nlpsol("lpv_output_error", "ipopt", {"x": d, "f": mse / f_ref}, opts)
    sol = solver(x0=np.zeros(15))
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    converged = bool(stats.get("success", False))
    it = stats.get("iterations", {})
    history = np.column_stack([np.asarray(it.get(k, []), float)
                               for k in ("obj", "inf_du", "alpha_pr")]) if it else np.zeros((0, 3))
    n_iter = int(stats.get("iter_count", max(len(history) - 1, 0)))
    return sol, status, converged, history, n_iter


def _theta_std(j1: np.ndarray, sse: float, N: int, scales: np.ndarray) -> np.ndarray:
    """Standard deviations of the 15 coefficients from the Jacobian ``j1`` at the optimum
    (covariance (JᵀJ)⁻¹ SSE/(N − 15)); NaN where JᵀJ is singular."""
    try:
        cov = np.linalg.inv(j1.T @ j1) * (sse / max(N - 15, 1))
        return scales * np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        return np.full(15, np.nan)


def fit_output_error(flight: np.ndarray, u_mm: np.ndarray, y_mm: np.ndarray,
                     x0_mm: np.ndarray, start: LpvCoefficients, ts_s: float, *,
                     smooth_mm: float = 0.01, max_iter: int = 50, tol: float = 1e-6,
                     progress: Progress | None = None) -> OutputErrorFit:
    """Output-error fit of the 15 affine coefficients of eq. (3) with CasADi/IPOPT.

    ``min_θ (1/N) Σ_{r,n≥1} (y[r, n] − x_lpv[r, n](θ))²`` where x_lpv is the LPV model of
    eq. (1) simulated inside the NLP (single shooting, ZOH, k frozen over each step, sign(ẋ)
    replaced by tanh((u − x)/ε)), each trajectory from its rest position ``x0``.  Decision
    variables are the scaled deviations from ``start`` (each scaled so that a unit change
    moves k by about 1 s^-1); the normalisation of p is the one of ``start``.  IPOPT with a
    Gauss-Newton Hessian ``2 JᵀJ/N`` (J by forward AD through the simulation).

    Parameters
    ----------
    flight : (R, 4)
        Flight point of each trajectory (V_cas kt, h ft, m kg, X_cg).
    u_mm, y_mm : (R, T)
        Command and measured (or nonlinear-model) rod position.
    x0_mm : (R,)
        Initial rod positions.
    start
        Initial coefficients (e.g. the regression), which also fix the normalisation.

    Raises
    ------
    FitError
        The scaled problem is not identifiable (condition number > 1e12), or IPOPT fails to
        solve it (the message has IPOPT's status).
    """
    import casadi as ca

    report = progress or _no_progress
    t_start = time.perf_counter()
    u_mm = np.asarray(u_mm, float)
    y_mm = np.asarray(y_mm, float)
    R, T = u_mm.shape
    phi = _regressors(start, np.asarray(flight, float))
    th0 = _theta(start)
    scales = _theta_scales(start, phi, y_mm, u_mm)

    d, res, mse, N = _output_error_residuals(ca, start, phi, th0, scales, u_mm, y_mm,
                                             np.asarray(x0_mm, float), ts_s, smooth_mm)
    f_mse = ca.Function("mse", [d], [mse])
    mse0 = float(f_mse(np.zeros(15)))
    if not np.isfinite(mse0):
        raise FitError("the LPV model diverges at the start coefficients")
    f_ref = max(mse0, 1e-30)
    jac = ca.jacobian(res, d)
    f_jac = ca.Function("lpv_jacobian", [d], [jac])
    condition = _jacobian_condition(f_jac)
    report(f"  NLP: {R} trajectories x {T - 1} steps, 15 coefficients, start mean-square "
           f"error {mse0:.4e} mm^2, condition {condition:.3g}")
    sol, status, converged, history, n_iter = _solve_ipopt(ca, d, jac, mse, N, f_ref, report,
                                                           max_iter, tol)
    if not converged:
        raise FitError(f"IPOPT did not converge ({status}) after {n_iter} iterations of the "
                       "output-error fit (raise --max-iter, or check the design); no "
                       "coefficients written")
    d_opt = np.array(sol["x"]).ravel()
    mse_opt = float(f_mse(d_opt))
    std = _theta_std(np.array(f_jac(d_opt)), mse_opt * N, N, scales)
    coef = _with_theta(start, th0 + scales * d_opt)
    return OutputErrorFit(coef=coef, converged=converged, status=status, iterations=n_iter,
                          objective_start_mm2=mse0, objective_mm2=mse_opt, theta_std=std,
                          condition=condition, history=history, smooth_mm=float(smooth_mm),
                          seconds=time.perf_counter() - t_start)


# ---------------------------------------------------------------------------- validation


def evaluate_models(data: TrajectoryData, models: dict[str, LpvCoefficients | float], *,
                    a_per_s: float, k0_per_s: float, noise_std_mm: float = 0.0,
                    noise_seed: int = 0) -> dict[str, dict[str, Any]]:
    """Figures of merit of each model on a trajectory set.

    For each model: ``rms_mm``, ``max_mm`` of ``x_nl − x_model`` (free-run LPV response with
    the true sign); ``gain_rms_per_s``, ``gain_max_per_s`` of ``k − K`` along the nonlinear
    trajectories (where the rod moves; sign(ẋ) = sign(u − x)); ``residual_rms_mm``,
    ``residual_max_mm``: the fault-free residual of the detector (:func:`residual_signal`,
    pole ``a``, nominal ``k0``) fed with u and the noise-free nonlinear y, scheduled with that
    model (k from y and sign(u − y)); ``residual_rms_noisy_mm``: the same with white sensor
    noise of ``noise_std_mm`` on y (seeded; the same noise for every model).  ``per_kind``
    holds ``rms_mm`` and ``residual_rms_mm`` per input kind, ``per_trajectory`` the RMS
    values per trajectory (arrays (R,)).
    """
    exp = data.exp
    fl = exp.flight_of_trajectories()
    x_nl = data.x_mm
    u = exp.u_mm
    moving = np.isfinite(data.gain_per_s)
    rng = np.random.default_rng(_derived_seed(noise_seed, 51))
    y_noisy = x_nl + noise_std_mm * rng.standard_normal(x_nl.shape)
    out: dict[str, dict[str, Any]] = {}
    for name, model in models.items():
        x_m = lpv_response(model, fl, u, exp.x0_mm, exp.ts_s)
        err = x_nl - x_m
        k = model_gain(model, fl, x_nl, u)
        kerr = (k - data.gain_per_s)[moving]
        r = residual_signal(u, x_nl, k, a_per_s, k0_per_s, exp.ts_s)
        kn = model_gain(model, fl, y_noisy, u)
        rn = residual_signal(u, y_noisy, kn, a_per_s, k0_per_s, exp.ts_s)
        per_kind = {}
        for kd in np.unique(exp.kind):
            m = exp.kind == kd
            per_kind[INPUT_KINDS[int(kd)]] = {
                "rms_mm": float(np.sqrt(np.mean(err[m] ** 2))),
                "residual_rms_mm": float(np.sqrt(np.mean(r[m] ** 2))),
            }
        out[name] = {
            "rms_mm": float(np.sqrt(np.mean(err**2))),
            "max_mm": float(np.max(np.abs(err))),
            "gain_rms_per_s": float(np.sqrt(np.mean(kerr**2))),
            "gain_max_per_s": float(np.max(np.abs(kerr))),
            "residual_rms_mm": float(np.sqrt(np.mean(r**2))),
            "residual_max_mm": float(np.max(np.abs(r))),
            "residual_rms_noisy_mm": float(np.sqrt(np.mean(rn**2))),
            "per_kind": per_kind,
            "per_trajectory": {
                "rms_mm": np.sqrt(np.mean(err**2, axis=1)),
                "max_mm": np.max(np.abs(err), axis=1),
                "residual_rms_mm": np.sqrt(np.mean(r**2, axis=1)),
            },
        }
    return out


# ---------------------------------------------------------------------------- the pipeline


@dataclasses.dataclass(frozen=True)
class LpvFitResult:
    """Everything :func:`output_error_fit` produced (stored by :func:`write_fit_results`).

    ``figures`` and ``figures_train`` map a model name (``"fit"``, ``"regression"``,
    ``"constant_gain"``, ``"configured"``: the plant's current lpv.toml) to the figures of
    :func:`evaluate_models` on the held-out and on the fit data.
    """

    coef: LpvCoefficients
    start: LpvCoefficients
    start_report: LpvFitReport
    fit: OutputErrorFit
    train: TrajectoryData
    heldout: TrajectoryData
    figures: dict[str, dict[str, Any]]
    figures_train: dict[str, dict[str, Any]]
    settings: dict[str, Any]
    seconds: float

    def _worst_point(self) -> dict[str, Any]:
        """Held-out trajectory with the largest |y_nl − y_fit|: its flight point and input."""
        i = int(np.argmax(self.figures["fit"]["per_trajectory"]["max_mm"]))
        e = self.heldout.exp
        v, h, m, x = (float(a) for a in e.flight[e.point[i]])
        return {"vcas_kt": v, "altitude_ft": h, "mass_kg": m, "xcg_frac_mac": x,
                "input": INPUT_KINDS[int(e.kind[i])]}

    def summary(self) -> dict[str, Any]:
        """JSON-ready held-out figures (the ``--json`` output of ``fit-lpv``)."""
        f = self.figures
        fit, reg, cst = f["fit"], f["regression"], f["constant_gain"]

        def gain(a: float, b: float) -> float:
            return float(100.0 * (1.0 - a / b)) if b > 0 else 0.0

        out: dict[str, Any] = {
            "method": "output-error",
            **{k: self.settings[k] for k in ("n_points", "n_heldout_points", "seed",
                                             "duration_s", "smooth_mm")},
            "n_trajectories": int(self.train.x_mm.shape[0]),
            "n_heldout_trajectories": int(self.heldout.x_mm.shape[0]),
            "n_excluded_saturation": self.train.n_excluded_saturation
            + self.heldout.n_excluded_saturation,
            "n_excluded_stop": self.train.n_excluded_stop + self.heldout.n_excluded_stop,
            "converged": self.fit.converged,
            "ipopt_status": self.fit.status,
            "iterations": self.fit.iterations,
            "rms_fit_mm": fit["rms_mm"],
            "max_fit_mm": fit["max_mm"],
            "rms_regression_mm": reg["rms_mm"],
            "max_regression_mm": reg["max_mm"],
            "rms_constant_gain_mm": cst["rms_mm"],
            "max_constant_gain_mm": cst["max_mm"],
            "gain_rms_fit_per_s": fit["gain_rms_per_s"],
            "gain_max_fit_per_s": fit["gain_max_per_s"],
            "gain_rms_regression_per_s": reg["gain_rms_per_s"],
            "gain_max_regression_per_s": reg["gain_max_per_s"],
            "gain_rms_constant_gain_per_s": cst["gain_rms_per_s"],
            "gain_max_constant_gain_per_s": cst["gain_max_per_s"],
            "max_fit_at": self._worst_point(),
            "residual_rms_fit_mm": fit["residual_rms_mm"],
            "residual_rms_regression_mm": reg["residual_rms_mm"],
            "residual_rms_constant_gain_mm": cst["residual_rms_mm"],
            "residual_max_fit_mm": fit["residual_max_mm"],
            "residual_max_regression_mm": reg["residual_max_mm"],
            "residual_max_constant_gain_mm": cst["residual_max_mm"],
            "residual_rms_fit_noisy_mm": fit["residual_rms_noisy_mm"],
            "residual_rms_regression_noisy_mm": reg["residual_rms_noisy_mm"],
            "residual_rms_constant_gain_noisy_mm": cst["residual_rms_noisy_mm"],
            "noise_std_mm": self.settings["noise_std_mm"],
            "improvement_rms_vs_regression_pct": gain(fit["rms_mm"], reg["rms_mm"]),
            "improvement_rms_vs_constant_gain_pct": gain(fit["rms_mm"], cst["rms_mm"]),
            "improvement_residual_vs_regression_pct": gain(fit["residual_rms_mm"],
                                                           reg["residual_rms_mm"]),
            "improvement_residual_vs_constant_gain_pct": gain(fit["residual_rms_mm"],
                                                              cst["residual_rms_mm"]),
            "beats_regression": bool(fit["rms_mm"] < reg["rms_mm"]
                                     and fit["residual_rms_mm"] < reg["residual_rms_mm"]),
            "beats_constant_gain": bool(fit["rms_mm"] < cst["rms_mm"]
                                        and fit["residual_rms_mm"] < cst["residual_rms_mm"]),
            "fit_in_sample_rms_mm": self.figures_train["fit"]["rms_mm"],
            "regression_in_sample_rms_mm": self.figures_train["regression"]["rms_mm"],
            "seconds": self.seconds,
        }
        if "configured" in f:
            out["rms_configured_mm"] = f["configured"]["rms_mm"]
            out["residual_rms_configured_mm"] = f["configured"]["residual_rms_mm"]
        return out


def _fit_trajectories(plant: Plant, n_points: int, n_held: int, seed: int, duration_s: float,
                      ts_s: float, report: Progress) -> tuple[TrajectoryData, TrajectoryData]:
    """Steps 1 and 2 of :func:`output_error_fit`: the fit and held-out designs of experiments
    and the nonlinear actuator (eq. 2) on them; ConfigError with too few valid fit
    trajectories."""
    report(f"[1/5] design of experiments: {n_points} flight points x {len(TRAIN_INPUTS)} inputs "
           f"(fit), {n_held} x {len(HELDOUT_INPUTS)} (held-out), {duration_s:g} s each")
    exp_tr = design_experiments(plant, n_points, seed, duration_s=duration_s, ts_s=ts_s)
    exp_ho = design_experiments(plant, n_held, seed, heldout=True, duration_s=duration_s,
                                ts_s=ts_s)
    report("[2/5] nonlinear actuator (eq. 2) on every experiment")
    train = simulate_nonlinear(plant, exp_tr)
    held = simulate_nonlinear(plant, exp_ho)
    for nm, dd in (("fit", train), ("held-out", held)):
        if dd.n_excluded_saturation or dd.n_excluded_stop:
            report(f"      {nm}: excluded {dd.n_excluded_saturation} trajectories (current "
                   f"saturation), {dd.n_excluded_stop} (rod stop)")
    if train.x_mm.shape[0] < MIN_POINTS:
        raise ConfigError("the LPV fit is ill-posed: too few valid fit trajectories "
                          f"({train.x_mm.shape[0]})", key="samples")
    return train, held


def output_error_fit(plant: Plant, n_points: int = 64, seed: int = 0, *,
                     n_heldout: int | None = None, duration_s: float = 4.0,
                     smooth_mm: float = 0.01, max_iter: int = 50,
                     a_per_s: float | None = None, k0_per_s: float | None = None,
                     ts_s: float = 0.01, progress: Progress | None = None) -> LpvFitResult:
    """The paper's LPV model generation: design, simulate, fit by output error, validate.

    Parameters
    ----------
    plant
        Actuator, aircraft and envelope; its ``lpv`` is only evaluated (as ``"configured"``).
    n_points, seed
        Flight points of the fit design (Sobol over Π) and the seed of everything random.
    n_heldout
        Held-out flight points (independent Sobol draw; default ``max(16, n_points // 2)``).
    duration_s
        Length of each experiment.
    smooth_mm, max_iter
        ε of the smooth sign in the NLP, IPOPT iteration limit.
    a_per_s, k0_per_s
        Detector pole and nominal gain of the residual comparison (default: configs/fdd.toml).
    progress
        Called with one line of text per stage / IPOPT iteration.

    Raises
    ------
    ConfigError
        Ill-posed design (too few points, degenerate envelope ranges).
    FitError
        IPOPT did not converge, or the problem is not identifiable.
    """
    report = progress or _no_progress
    t0 = time.perf_counter()
    check_envelope_for_fit(plant, n_points)
    n_held = int(n_heldout) if n_heldout is not None else max(MIN_POINTS, n_points // 2)
    if n_held < 1:
        raise ConfigError(f"need at least 1 held-out flight point, got {n_held}",
                          key="heldout_samples")
    if a_per_s is None or k0_per_s is None:
        from clearance.fdd.params import load_fdd

        fdd = load_fdd()
        a_per_s = fdd.a_per_s if a_per_s is None else a_per_s
        k0_per_s = fdd.k0_per_s if k0_per_s is None else k0_per_s
    train, held = _fit_trajectories(plant, n_points, n_held, seed, duration_s, ts_s, report)
    report("[3/5] start: regression on the nonlinear gain along the trajectories")
    start, start_rep = regression_on_trajectories(train)
    report(f"      regression RMS of k - K: {start_rep.rms_per_s:.4f} 1/s over "
           f"{start_rep.n_samples} samples")
    report("[4/5] output-error fit (CasADi/IPOPT)")
    fit = fit_output_error(train.exp.flight_of_trajectories(), train.exp.u_mm, train.x_mm,
                           train.exp.x0_mm, start, ts_s, smooth_mm=smooth_mm,
                           max_iter=max_iter, progress=report)
    report(f"      {fit.status} after {fit.iterations} iterations: mean-square error "
           f"{fit.objective_start_mm2:.4e} -> {fit.objective_mm2:.4e} mm^2")
    report("[5/5] validation on held-out flight points and inputs")
    k0 = plant.actuator.no_load_gain_per_s
    models: dict[str, LpvCoefficients | float] = {
        "fit": fit.coef, "regression": start, "constant_gain": float(k0),
        "configured": plant.lpv,
    }
    kw = {"a_per_s": float(a_per_s), "k0_per_s": float(k0_per_s),
          "noise_std_mm": float(plant.sensor.rod_noise_std_mm), "noise_seed": seed}
    figures = evaluate_models(held, models, **kw)
    figures_train = evaluate_models(train, {"fit": fit.coef, "regression": start,
                                            "constant_gain": float(k0)}, **kw)
    settings = {
        "n_points": int(n_points), "n_heldout_points": n_held, "seed": int(seed),
        "duration_s": float(duration_s), "ts_s": float(ts_s), "smooth_mm": float(smooth_mm),
        "max_iter": int(max_iter), "a_per_s": float(a_per_s), "k0_per_s": float(k0_per_s),
        "constant_gain_per_s": float(k0), "noise_std_mm": float(plant.sensor.rod_noise_std_mm),
        "amplitude_frac": 0.7, "x_span_mm": 10.0, "alpha_span_rad": 0.03,
    }
    return LpvFitResult(coef=fit.coef, start=start, start_report=start_rep, fit=fit,
                        train=train, heldout=held, figures=figures, figures_train=figures_train,
                        settings=settings, seconds=time.perf_counter() - t0)


# ---------------------------------------------------------------------------- storage


def _coef_attrs(coef: LpvCoefficients) -> dict[str, float]:
    return {k: float(v) for k, v in coef._asdict().items()}


def write_fit_results(rf: Any, result: LpvFitResult, plant: Plant, *,
                      command: str = "") -> None:
    """Store a fit in an open results file (``clearance.io.storage.ResultsFile``, kind
    ``"lpv-fit"``); the caller marks it complete.

    Layout: root attrs ``method``, ``command``, the settings; ``/config/<part>`` the plant's
    TOML texts; ``/coefficients/{fit,regression,configured}`` attrs (the 23 fields of
    :class:`LpvCoefficients`) and ``/coefficients/fit/theta_std`` (15,);
    ``/fit`` attrs (status, iterations, objectives, condition) and ``history`` (iterations+1,
    3: objective, dual infeasibility, step); ``/data/{train,heldout}``: ``flight`` (P, 4),
    ``point``, ``kind`` (R,), ``u_mm``, ``x_nl_mm``, ``qbar_pa``, ``alpha_tail_rad`` (R, T),
    ``x0_mm`` (R,); ``/validation/{heldout,train}/<model>`` attrs (figures) and per-trajectory
    arrays ``rms_mm``, ``max_mm``, ``residual_rms_mm`` (R,).
    """
    summ = result.summary()
    rf.write_attrs("/", {"method": "output-error", "command": command,
                         **{k: v for k, v in result.settings.items()}})
    for part, text in plant.texts:
        rf.write_text("config", part, text)
    rf.write_attrs("config", {"plant_source": plant.source})
    rf.write_attrs("coefficients", {"fields": list(COEFFICIENT_FIELDS) + list(NORM_FIELDS),
                                    "note": "k = C0 + C1 sign(xdot) (x + C2), C_i affine in "
                                            "the normalised p (see clearance.fdd.lpv)"})
    for name, coef in (("fit", result.coef), ("regression", result.start),
                       ("configured", plant.lpv)):
        rf.write_attrs(f"coefficients/{name}", _coef_attrs(coef))
    rf.write_array("coefficients/fit", "theta_std", result.fit.theta_std)
    fit = result.fit
    rf.write_attrs("fit", {"converged": fit.converged, "status": fit.status,
                           "iterations": fit.iterations,
                           "objective_start_mm2": fit.objective_start_mm2,
                           "objective_mm2": fit.objective_mm2, "condition": fit.condition,
                           "smooth_mm": fit.smooth_mm, "seconds": fit.seconds,
                           "regression_rms_per_s": result.start_report.rms_per_s,
                           "regression_samples": result.start_report.n_samples})
    rf.write_array("fit", "history", fit.history,
                   attrs={"columns": ["objective_normalised", "inf_du", "alpha_pr"]})
    for name, dd in (("train", result.train), ("heldout", result.heldout)):
        g = f"data/{name}"
        e = dd.exp
        rf.write_array(g, "flight", e.flight,
                       attrs={"columns": ["vcas_kt", "altitude_ft", "mass_kg", "xcg_frac_mac"]})
        rf.write_array(g, "point", e.point)
        rf.write_array(g, "kind", e.kind)
        rf.write_array(g, "u_mm", e.u_mm)
        rf.write_array(g, "x_nl_mm", dd.x_mm)
        rf.write_array(g, "qbar_pa", e.qbar_pa)
        rf.write_array(g, "alpha_tail_rad", e.alpha_tail_rad)
        rf.write_array(g, "x0_mm", e.x0_mm)
        rf.write_attrs(g, {"ts_s": e.ts_s, "input_kinds": list(INPUT_KINDS),
                           "n_excluded_saturation": dd.n_excluded_saturation,
                           "n_excluded_stop": dd.n_excluded_stop})
    for name, figs in (("heldout", result.figures), ("train", result.figures_train)):
        for model, fg in figs.items():
            g = f"validation/{name}/{model}"
            rf.write_attrs(g, {k: v for k, v in fg.items()
                               if k not in ("per_kind", "per_trajectory")})
            for kd, vals in fg["per_kind"].items():
                rf.write_attrs(f"{g}/per_kind/{kd}", vals)
            for k, arr in fg["per_trajectory"].items():
                rf.write_array(g, k, arr)
    rf.write_attrs("validation", {k: v for k, v in summ.items() if not isinstance(v, dict)})
    rf.write_attrs("validation/max_fit_at", summ["max_fit_at"])


def write_lpv_config(path: str | Path, coef: LpvCoefficients, header: str = "") -> Path:
    """Write ``coef`` as the ``[lpv]`` config (TOML) atomically: a temporary file in the same
    directory, then renamed over ``path``, so a reader never sees a half-written file."""
    path = Path(path)
    text = lpv_to_toml(coef, header=header)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            mode = path.stat().st_mode & 0o777
        else:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
        try:
            os.chmod(tmp, mode)
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
