"""Residual evaluation (Narendra filter, paper eq. 12, 13) and decision (eq. 14).

Continuous time (eq. 13): ``xi' = -gamma xi + beta |r|``, ``theta = xi + alpha |r|``, i.e.
eq. (12) ``theta(t) = alpha |r(t)| + beta int_0^t exp(-gamma (t - tau)) |r(tau)| dtau``, with
alpha, beta >= 0 and the forgetting factor gamma > 0 in s^-1.

Discretisation: exact for ``|r|`` held over each step (zero-order hold):

    xi_{n+1} = e_g xi_n + b_d |r_n|,     theta_n = xi_n + alpha |r_n|,
    e_g = exp(-gamma Ts),   b_d = beta (1 - e_g)/gamma,

with ``xi_0 = 0``.  (FaultDetectionTools.jl's discrete forgetting factor is ``gamma_d = e_g``.)
theta is linear in (alpha, beta): scaling both by c scales theta by c.

:func:`narendra_step` and :func:`decision` are *ufunc-only* (scalars, also in ``numba.njit``,
or arrays of shape (B,)).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from scipy.signal import lfilter

__all__ = [
    "NarendraConstants",
    "decision",
    "narendra_constants",
    "narendra_signal",
    "narendra_step",
]


class NarendraConstants(NamedTuple):
    """Discrete Narendra filter constants.

    Attributes
    ----------
    e_g
        ``exp(-gamma Ts)``.
    b_d_s
        ``beta (1 - e_g)/gamma`` [s].
    alpha
        Instantaneous weight alpha.
    """

    e_g: float
    b_d_s: float
    alpha: float


def narendra_constants(
    alpha: float, beta: float, gamma_per_s: float, ts_s: float
) -> NarendraConstants:
    """Constants of the ZOH-exact Narendra filter (eq. 13).

    Parameters
    ----------
    alpha, beta
        Weights >= 0 (eq. 12).
    gamma_per_s
        Forgetting factor gamma > 0 [s^-1].
    ts_s
        Sampling period Ts > 0 [s].

    Returns
    -------
    NarendraConstants
        ``(e_g, b_d_s, alpha)``.
    """
    if not (math.isfinite(alpha) and alpha >= 0.0):
        raise ValueError(f"alpha must be finite and >= 0, got {alpha!r}")
    if not (math.isfinite(beta) and beta >= 0.0):
        raise ValueError(f"beta must be finite and >= 0, got {beta!r}")
    for name, v in (("gamma_per_s", gamma_per_s), ("ts_s", ts_s)):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(f"{name} must be finite and > 0, got {v!r}")
    x = gamma_per_s * ts_s
    return NarendraConstants(
        e_g=math.exp(-x), b_d_s=beta * (-math.expm1(-x)) / gamma_per_s, alpha=float(alpha)
    )


def narendra_step(xi: Any, r_abs: Any, consts: NarendraConstants) -> tuple[Any, Any]:
    """One step of the Narendra filter (ufunc-only).

    Parameters
    ----------
    xi : float or ndarray, shape (B,)
        Filter state xi_n [mm].
    r_abs : float or ndarray, shape (B,)
        ``|r_n|`` [mm] (the caller takes the absolute value).
    consts
        From :func:`narendra_constants`.

    Returns
    -------
    (xi_{n+1}, theta_n)
        Next state and the evaluation signal at step n, ``theta_n = xi_n + alpha |r_n|``.
    """
    theta = xi + consts.alpha * r_abs
    xi_new = consts.e_g * xi + consts.b_d_s * r_abs
    return xi_new, theta


def narendra_signal(
    r: np.ndarray, alpha: float, beta: float, gamma_per_s: float, ts_s: float
) -> np.ndarray:
    """Evaluation signal theta for residual histories (offline, eq. 12, 13).

    Parameters
    ----------
    r : array_like, shape (..., T)
        Residual r_n [mm], time on the last axis (leading axes: scenarios).
    alpha, beta, gamma_per_s, ts_s
        Filter parameters (see :func:`narendra_constants`).

    Returns
    -------
    ndarray, shape (..., T)
        theta_n, with ``xi_0 = 0``.
    """
    c = narendra_constants(alpha, beta, gamma_per_s, ts_s)
    ra = np.abs(np.asarray(r, dtype=float))
    xi = lfilter([0.0, c.b_d_s], [1.0, -c.e_g], ra, axis=-1)
    return xi + c.alpha * ra


def decision(theta: Any, threshold: Any) -> Any:
    """Decision logic of eq. (14): ``i = 1`` (True) where ``theta >= J_th`` (ufunc-only).

    Parameters
    ----------
    theta : float or ndarray
        Evaluation signal.
    threshold : float or ndarray
        J_th (broadcastable).

    Returns
    -------
    bool or ndarray of bool
        Decision i.
    """
    return np.greater_equal(theta, threshold)
