"""Nonlinear hydraulic servo-actuator of the elevator (paper eq. 2) and its sub-stepping.

Eq. (2):  ẋ = Kci·Kp·(u − x)·sqrt((ΔP − (F_aero + Kd·ẋ²)/S) / ΔP_ref)

ẋ appears on both sides.  With the servo-valve current ``i = sat(Kp·(u − x), ±i_max)``
(the saturation is the rod-speed limit) and ``c = Kci·i`` (rod speed at full reference
pressure), squaring gives an equation *linear* in ẋ²:

    ẋ² · (ΔP_ref + c²·Kd/S) = c² · (ΔP − σ·F_res/S),    σ = sign(ẋ) = sign(u − x),

so ẋ = σ·|c|·sqrt(max(0, ΔP − σ·F_res/S) / (ΔP_ref + c²·Kd/S)) -- explicit, no iteration.
The radicand is clipped at zero (stall: the load exceeds what the pressure can hold).

Load: the aerodynamic hinge moment ``H = q̄·S_e·c_e·(Ch0 + Chα·α_t + Chδ·δ)`` acts through
the lever arm; ``F_res = −H/arm`` is the force that resists a *positive* rod motion, so
``F_aero = σ·F_res`` opposes or aids the motion depending on its direction.  Positive rod
extension is positive elevator deflection δ = x/arm (trailing edge down).  With Chδ < 0 a
motion away from neutral is resisted (gain drops), a motion back towards it is aided (gain
rises): this is the ``sign(ẋ)·(x + C2)`` structure of the quasi-LPV gain, eq. (3).

Units: rod position x and command u in mm, rod speed in mm/s; pressures in Pa, forces in N,
areas in m², moments in N·m.  All per-step functions are ufunc-only (numpy arrays of shape
(B,) or scalars inside compiled code).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from clearance.config import build_record, default_config_path, load_toml


class ActuatorParams(NamedTuple):
    """Parameters of eq. (2), the load model and the integration (see configs/actuator.toml)."""

    kci_mm_per_s_per_ma: float
    kp_ma_per_mm: float
    current_max_ma: float
    supply_pressure_pa: float
    reference_pressure_pa: float
    piston_area_m2: float
    damping_kd_n_s2_per_m2: float
    lever_arm_m: float
    surface_area_m2: float
    surface_chord_m: float
    ch0: float
    ch_alpha_per_rad: float
    ch_delta_per_rad: float
    rod_min_mm: float
    rod_max_mm: float
    n_substeps: int = 5

    BOUNDS = {
        "kci_mm_per_s_per_ma": (1e-6, None),
        "kp_ma_per_mm": (1e-6, None),
        "current_max_ma": (1e-6, None),
        "supply_pressure_pa": (1e5, 1e8),
        "reference_pressure_pa": (1e5, 1e8),
        "piston_area_m2": (1e-5, 1.0),
        "damping_kd_n_s2_per_m2": (0.0, None),
        "lever_arm_m": (1e-3, 2.0),
        "surface_area_m2": (0.0, 100.0),
        "surface_chord_m": (0.0, 20.0),
        "ch0": (-1.0, 1.0),
        "ch_alpha_per_rad": (-5.0, 5.0),
        "ch_delta_per_rad": (-5.0, 5.0),
        "rod_min_mm": (-500.0, 0.0),
        "rod_max_mm": (0.0, 500.0),
        "n_substeps": (1, 1000),
    }
    INTEGERS = frozenset({"n_substeps"})

    @property
    def no_load_gain_per_s(self) -> float:
        """Kci·Kp·sqrt(ΔP/ΔP_ref) [1/s]: the gain k0 of the unloaded actuator."""
        return self.kci_mm_per_s_per_ma * self.kp_ma_per_mm * np.sqrt(
            self.supply_pressure_pa / self.reference_pressure_pa
        )

    @property
    def rate_limit_mm_per_s(self) -> float:
        """No-load rod-speed limit Kci·i_max·sqrt(ΔP/ΔP_ref) [mm/s]."""
        return self.kci_mm_per_s_per_ma * self.current_max_ma * np.sqrt(
            self.supply_pressure_pa / self.reference_pressure_pa
        )


def load_actuator(path: str | Path | None = None) -> ActuatorParams:
    """Read an actuator config (TOML table ``[actuator]``)."""
    path = Path(path) if path is not None else default_config_path("actuator.toml")
    data = load_toml(path)
    from clearance.config import check_keys

    check_keys(data, ["actuator"], required=["actuator"], source=str(path))
    p = build_record(ActuatorParams, data["actuator"], source=str(path), prefix="actuator.")
    if p.rod_min_mm >= p.rod_max_mm:
        from clearance.errors import RangeError

        raise RangeError("rod_min_mm must be below rod_max_mm", source=str(path), key="actuator")
    return p


def resisting_force(P: ActuatorParams, qbar_pa, alpha_tail_rad, x_mm):
    """Force [N] resisting a positive rod motion, F_res = −H/arm (ufunc-only).

    Parameters
    ----------
    qbar_pa : (B,) dynamic pressure at the surface.
    alpha_tail_rad : (B,) tail angle of attack without the elevator term.
    x_mm : (B,) rod position.
    """
    inv_arm = 1.0 / P.lever_arm_m  # loop-invariant: one multiply per call in the kernel
    delta = x_mm * (0.001 * inv_arm)
    hinge = (
        qbar_pa
        * P.surface_area_m2
        * P.surface_chord_m
        * (P.ch0 + P.ch_alpha_per_rad * alpha_tail_rad + P.ch_delta_per_rad * delta)
    )
    return -hinge * inv_arm


def rod_speed(P: ActuatorParams, x_mm, u_mm, f_res_n):
    """Explicit solution of eq. (2) for ẋ [mm/s] (ufunc-only, see module docstring).

    Parameters
    ----------
    x_mm, u_mm : (B,) rod position and (effective) command.
    f_res_n : (B,) force resisting positive motion (from :func:`resisting_force`).
    """
    e = u_mm - x_mm
    sgn = np.sign(e)
    cur = np.minimum(np.maximum(P.kp_ma_per_mm * e, -P.current_max_ma), P.current_max_ma)
    c = P.kci_mm_per_s_per_ma * cur  # mm/s at reference pressure
    c_m = c * 0.001
    inv_area = 1.0 / P.piston_area_m2
    num = np.maximum(P.supply_pressure_pa - sgn * f_res_n * inv_area, 0.0)
    den = P.reference_pressure_pa + c_m * c_m * (P.damping_kd_n_s2_per_m2 * inv_area)
    return c * np.sqrt(num / den)


def nonlinear_gain(P: ActuatorParams, x_mm, sgn, f_res_n):
    """The nonlinear gain K(p, x, ẋ) of eq. (2) without current saturation [1/s].

    K = Kci·Kp·sqrt((ΔP − σ·F_res/S − Kd·ẋ²/S)/ΔP_ref) with ẋ = K·(u − x); for the small
    tracking errors where the LPV model applies, the Kd·ẋ² term is second order and is
    evaluated at the speed ẋ = K·e; here it is omitted (e → 0 limit), which is the gain
    that governs small oscillations.  ``sgn`` is sign(ẋ).
    """
    num = np.maximum(P.supply_pressure_pa - sgn * f_res_n / P.piston_area_m2, 0.0)
    return P.kci_mm_per_s_per_ma * P.kp_ma_per_mm * np.sqrt(num / P.reference_pressure_pa)


def actuator_substep(P: ActuatorParams, x_mm, u_mm, qbar_pa, alpha_tail_rad, h_s):
    """One explicit-midpoint sub-step of eq. (2) of length ``h_s``, then the stops (ufunc-only)."""
    v1 = rod_speed(P, x_mm, u_mm, resisting_force(P, qbar_pa, alpha_tail_rad, x_mm))
    xm = x_mm + 0.5 * h_s * v1
    v2 = rod_speed(P, xm, u_mm, resisting_force(P, qbar_pa, alpha_tail_rad, xm))
    return np.minimum(np.maximum(x_mm + h_s * v2, P.rod_min_mm), P.rod_max_mm)


def actuator_step(P: ActuatorParams, x_mm, u_mm, qbar_pa, alpha_tail_rad, dt_s):
    """Advance the rod over one FCS step with ``P.n_substeps`` explicit-midpoint sub-steps.

    The command u and the load condition (q̄, α_t) are held over the step (zero-order hold).
    Each sub-step is the explicit midpoint rule (second order) on eq. (2); the rod is kept
    within the mechanical stops after every sub-step.  Ufunc-only.

    Parameters
    ----------
    x_mm : (B,) rod position at t_n.
    u_mm : (B,) effective command (with the fault) held over [t_n, t_{n+1}).
    qbar_pa, alpha_tail_rad : (B,) load condition held over the step.
    dt_s : FCS step (0.01 s).

    Returns
    -------
    x_mm : (B,) rod position at t_{n+1}.
    """
    h = dt_s / P.n_substeps
    for _ in range(P.n_substeps):
        x_mm = actuator_substep(P, x_mm, u_mm, qbar_pa, alpha_tail_rad, h)
    return x_mm


def actuator_rhs(P: ActuatorParams, x_mm, u_mm, qbar_pa, alpha_tail_rad):
    """ẋ [mm/s] of eq. (2) at a state (for reference solvers), with the stops enforced."""
    v = rod_speed(P, x_mm, u_mm, resisting_force(P, qbar_pa, alpha_tail_rad, x_mm))
    at_hi = (x_mm >= P.rod_max_mm) & (v > 0)
    at_lo = (x_mm <= P.rod_min_mm) & (v < 0)
    return v * ~(at_hi | at_lo)
