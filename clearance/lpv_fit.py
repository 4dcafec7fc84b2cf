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

from typing import NamedTuple

import numpy as np
from scipy.stats import qmc

from clearance.errors import ConfigError
from clearance.fdd.lpv import (
    LpvCoefficients,
    LpvFitReport,
    fit_lpv_regression,
    lpv_coefficients_at,
    lpv_gain,
)
from clearance.models.actuator import nonlinear_gain, resisting_force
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
    for _ in range(20):
        pts = qmc.scale(sob.random(max(64, 2 * n)), lo, hi)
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
