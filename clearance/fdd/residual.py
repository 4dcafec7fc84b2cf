"""LPV residual generator (paper eq. 7, 10, 11), discretised so that it decouples u exactly.

Continuous time
---------------
The detector (7) with the realisation (10), (11),

    x_Q' = -a x_Q + a ((k - a)/k0) y - a (k/k0) u,        r = x_Q + (a/k0) y,

gives ``r' = -a r + (a/k0) (y' + k y - k u)``.  For the LPV plant (1), ``y' + k (y - u)``
vanishes identically, even with ``k(t)`` varying, so ``r' = -a r``: u is decoupled exactly;
an input fault (``u -> u + f``) gives ``r' = -a r + (a k/k0) f``, ``R_f = (k/k0) a/(s + a)``.

Discrete time (this module), Ts, time index n
---------------------------------------------
``u_n`` is held over ``[t_n, t_{n+1})`` (ZOH), ``y_n`` is sampled at ``t_n`` and ``k_n`` is frozen
over the step.  The ZOH-discretised LPV plant is ``y_{n+1} = phi_n y_n + (1 - phi_n) u_n``,
``phi_n = exp(-k_n Ts)``.  The detector is driven by that plant's one-step equation error:

    r_{n+1} = e_a r_n + g_n (y_{n+1} - phi_n y_n - (1 - phi_n) u_n),
    e_a = exp(-a Ts),   g_n = (k_n/k0) (1 - e_a)/(1 - phi_n),

so the decoupling of u is exact up to round-off, for any u and any sequence k_n (sign jumps
included).  An input fault adds ``(1 - phi_n) f_n`` to the equation error (f held over the
step), hence ``R_f(z) = (k/k0) (1 - e_a)/(z - e_a)``: the ZOH equivalent of ``(k/k0) a/(s + a)``.
It is evaluated in the form

    r_{n+1} = e_a r_n + g_n (y_{n+1} - y_n) + (k_n/k0)(1 - e_a)(y_n - u_n),

with ``g_n = ((1 - e_a)/(k0 Ts)) psi(k_n Ts)``, ``psi(x) = x/(1 - e^{-x})`` computed with
``expm1`` (accurate for all x > 0, psi -> 1 as k -> 0: no division by zero) and ``k_n`` clipped
at :data:`K_MIN_PER_S` > 0.

Relation to (10), (11): with ``x_{Q,n+1} = r_{n+1} - g_n y_{n+1}`` the recursion reads

    x_{Q,n+1} = e_a r_n - g_n phi_n y_n - g_n (1 - phi_n) u_n,   r_{n+1} = x_{Q,n+1} + g_n y_{n+1}:

a direct feed-through ``g_n`` on y, which tends to the constant ``D_Q = a/k0`` of (11) as
``Ts -> 0`` (``g_n = a/k0 (1 + O(Ts))``).  As in the continuous case, it is this feed-through
that keeps the jumps of k (sign(x') in eq. 3, from the noisy measured y) out of r: r depends on
k_n only through the products ``g_n (y_{n+1} - y_n)`` and ``(k_n/k0)(1 - e_a)(y_n - u_n)``, so a
jump ``dk`` moves ``r_{n+1}`` by ``O(Ts) dk/k0`` times (rod increment, tracking error), never by
a multiple of the rod position itself.

Functions
---------
:func:`residual_step` is *ufunc-only* (arithmetic, ``np.exp``/``np.expm1``/``np.maximum``; no
branches, no allocation): it works on scalars (also inside ``numba.njit``) and on arrays of
shape (B,).  :func:`residual_signal` evaluates whole time histories (time on the last axis).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from scipy.signal import lfilter

__all__ = [
    "K_MIN_PER_S",
    "ResidualConstants",
    "residual_constants",
    "residual_signal",
    "residual_step",
    "residual_step_pair",
]

#: Gains below this value [s^-1] are clipped (the plant model needs k > 0).
K_MIN_PER_S = 1e-9
#: Largest k·Ts the residual generator accepts (k ≤ 60 s⁻¹ at Ts = 0.01 s, four times the
#: nominal gain): beyond it the LPV gain is not physical for this actuator, and the
#: polynomial :func:`_psi` below is exact to round-off only up to here.
K_MAX_TS = 0.6

# x/(1 - e^-x) = sum_n B_n^+ x^n/n! (Bernoulli numbers), |x| < 2π; through x^16 the
# truncation error at x = 0.6 is below 3e-17 relative.
_PSI_COEF = (
    1.0, 0.5, 1.0 / 12.0, 0.0, -1.0 / 720.0, 0.0, 1.0 / 30240.0, 0.0, -1.0 / 1209600.0, 0.0,
    1.0 / 47900160.0, 0.0, -691.0 / 1307674368000.0, 0.0, 1.0 / 74724249600.0, 0.0,
    -3617.0 / 10670622842880000.0,
)


def _psi(x: Any) -> Any:
    """x / (1 − e^{−x}) for 0 ≤ x ≤ K_MAX_TS by its Bernoulli series (Horner, ufunc-only).

    Arithmetic only, so that the compiled kernel vectorises it; checked against
    ``x / -expm1(-x)`` in tests/fdd/test_residual.py.
    """
    x2 = x * x
    # odd part: only the x term (0.5 x); even part in x^2
    even = _PSI_COEF[16]
    even = even * x2 + _PSI_COEF[14]
    even = even * x2 + _PSI_COEF[12]
    even = even * x2 + _PSI_COEF[10]
    even = even * x2 + _PSI_COEF[8]
    even = even * x2 + _PSI_COEF[6]
    even = even * x2 + _PSI_COEF[4]
    even = even * x2 + _PSI_COEF[2]
    even = even * x2 + _PSI_COEF[0]
    return even + 0.5 * x


class ResidualConstants(NamedTuple):
    """Precomputed constants of the discrete residual generator.

    Attributes
    ----------
    e_a
        ``exp(-a Ts)``.
    q_s
        ``(1 - e_a)/k0`` [s].
    ts_s
        Sampling period Ts [s].
    k_min_per_s
        Lower clip of k [s^-1].
    """

    e_a: float
    q_s: float
    ts_s: float
    k_min_per_s: float
    gate_mm: float = math.inf


def residual_constants(a_per_s: float, k0_per_s: float, ts_s: float,
                       saturation_gate_mm: float = 0.0) -> ResidualConstants:
    """Constants of :func:`residual_step` for detector pole a, nominal gain k0 and period Ts.

    Parameters
    ----------
    a_per_s
        Detector pole a > 0 [s^-1] (eq. 7).
    k0_per_s
        Nominal gain k0 > 0 [s^-1] (eq. 7).
    ts_s
        Sampling period Ts > 0 [s].
    saturation_gate_mm
        Tracking error ``|u - y|`` [mm] from which the equation error is gated off (the
        servo-valve current saturates); 0: no gate.

    Returns
    -------
    ResidualConstants
        ``(e_a, q_s, ts_s, k_min_per_s, gate_mm)``, a tuple of floats (numba-friendly).
    """
    for name, v in (("a_per_s", a_per_s), ("k0_per_s", k0_per_s), ("ts_s", ts_s)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    e_a = math.exp(-a_per_s * ts_s)
    return ResidualConstants(
        e_a=e_a,
        q_s=-math.expm1(-a_per_s * ts_s) / k0_per_s,
        ts_s=float(ts_s),
        k_min_per_s=K_MIN_PER_S,
        gate_mm=float(saturation_gate_mm) if saturation_gate_mm > 0.0 else math.inf,
    )


def residual_step(
    r: Any, y_prev: Any, y: Any, u_prev: Any, k: Any, consts: ResidualConstants
) -> Any:
    """One step ``r_n -> r_{n+1}`` of the discrete residual generator (ufunc-only).

    Parameters
    ----------
    r : float or ndarray, shape (B,)
        Residual r_n [mm].
    y_prev, y : float or ndarray, shape (B,)
        Measured rod positions y_n and y_{n+1} [mm].
    u_prev : float or ndarray, shape (B,)
        Rod command u_n [mm], held over [t_n, t_{n+1}).
    k : float or ndarray, shape (B,)
        Scheduled LPV gain k_n [s^-1] (eq. 3 at step n), clipped at ``consts.k_min_per_s``.
    consts
        From :func:`residual_constants`.

    Returns
    -------
    float or ndarray, shape (B,)
        r_{n+1} [mm].

    Notes
    -----
    Saturation gate: the driving term is the one-step equation error of the LPV model,
    which has neither the servo-valve current limit nor the resulting rate limit of the
    actuator (eq. 2: ``i = Kp (u - x)`` clipped at ``i_max``, rod rate ``<= Kci i_max``).  While
    the measured tracking error is at or beyond ``consts.gate_mm`` (set just below the
    current-saturation error ``i_max / Kp``), the model does not apply, and the equation
    error is not fed in: ``r_{n+1} = e_a r_n``.  The gate uses only the monitor's own signals
    (u_n and y_n).  A liquid OFC (a command the monitor never sees) makes ``|u - y|`` about
    as large as its residual amplitude, below the gate up to ~4 mm.  A solid OFC (the rod
    oscillates around the command held at the onset) does not: the control law's reaction
    drives ``|u - y|`` far beyond the gate (21.9 mm, the gate open 64 % of the time, for the
    0.17 Hz, 3.6 mm OFC of tests/data/solid-gate-opening.toml); it is still detected at once,
    but the identification is fed the ungated residual (:func:`residual_step_pair`).
    """
    return residual_step_pair(r, r, y_prev, y, u_prev, k, consts)[0]


def residual_step_pair(
    r: Any, r_id: Any, y_prev: Any, y: Any, u_prev: Any, k: Any, consts: ResidualConstants
) -> tuple[Any, Any]:
    """:func:`residual_step` for the decision residual ``r`` and, from the same driving term,
    the *identification residual* ``r_id`` without the saturation gate (ufunc-only).

    The saturation gate protects the decision (eq. 14) from the LPV model's mismatch while the
    servo-valve current saturates.  The identification bank (eq. 18-20) runs only after an
    alarm, and a large OFC -- a solid OFC, against which the control law drives ``u`` far
    from the held rod, or a liquid one of several mm -- itself opens the gate; a gated residual
    is then chopped into pulses whose spectrum is not the OFC's (measured: a solid 0.17 Hz,
    3.6 mm OFC named in the 7.5 Hz bin).  So the bank is fed ``r_id``: equal to ``r`` bit for
    bit while the gate is closed, the plain LPV residual (eq. 10) while it is open.

    Returns
    -------
    (r_{n+1}, r_id_{n+1}) : float or ndarray, shape (B,)
    """
    kc = np.minimum(np.maximum(k, consts.k_min_per_s), K_MAX_TS / consts.ts_s)
    x = kc * consts.ts_s
    psi = _psi(x)  # k Ts / (1 - phi), in [1, inf), -> 1 as k -> 0
    e = y_prev - u_prev
    w = 1.0 * (np.abs(e) < consts.gate_mm)
    drive = consts.q_s * (kc * e + (psi / consts.ts_s) * (y - y_prev))
    return consts.e_a * r + w * drive, consts.e_a * r_id + drive


def residual_signal(
    u: np.ndarray,
    y: np.ndarray,
    k: np.ndarray,
    a_per_s: float,
    k0_per_s: float,
    ts_s: float,
    r0: float | np.ndarray = 0.0,
    saturation_gate_mm: float = 0.0,
) -> np.ndarray:
    """Residual time history from command, measurement and gain histories (offline).

    Same recursion as :func:`residual_step` (vectorised: the driving term is formed for all
    steps at once, then the first-order recursion is run by ``scipy.signal.lfilter``).

    Parameters
    ----------
    u, y, k : array_like, broadcastable to shape (..., T)
        Command u_n [mm], measured rod position y_n [mm], gain k_n [s^-1]; time on the last
        axis.  ``u[..., -1]`` and ``k[..., -1]`` are not used.
    a_per_s, k0_per_s, ts_s
        Detector pole, nominal gain, sampling period.
    r0 : float or array_like, shape (...)
        Initial residual r_0 (default 0).
    saturation_gate_mm : float
        The saturation gate of :func:`residual_step` (0: none).

    Returns
    -------
    ndarray, shape (..., T)
        r_n, with ``r[..., 0] = r0``.
    """
    c = residual_constants(a_per_s, k0_per_s, ts_s, saturation_gate_mm)
    u, y, k = np.broadcast_arrays(
        np.asarray(u, dtype=float), np.asarray(y, dtype=float), np.asarray(k, dtype=float)
    )
    kc = np.maximum(k[..., :-1], c.k_min_per_s)
    x = kc * c.ts_s
    psi = x / (-np.expm1(-x))
    e = y[..., :-1] - u[..., :-1]
    drive = (np.abs(e) < c.gate_mm) * c.q_s * (kc * e + (psi / c.ts_s) * np.diff(y, axis=-1))
    r = np.empty(y.shape)
    r0 = np.broadcast_to(np.asarray(r0, dtype=float), y.shape[:-1])
    r[..., 0] = r0
    if y.shape[-1] > 1:
        zi = (c.e_a * r0)[..., None]
        r[..., 1:], _ = lfilter([1.0], [1.0, -c.e_a], drive, axis=-1, zi=zi)
    return r
