"""Actuator (eq. 2): explicit solution and sub-stepping against an independent fine solve."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from clearance.models.actuator import (
    actuator_rhs,
    actuator_step,
    load_actuator,
    nonlinear_gain,
    resisting_force,
    rod_speed,
)

P = load_actuator()
TS = 0.01


def test_explicit_speed_satisfies_eq2():
    """ẋ from the explicit formula satisfies the implicit eq. (2) (with current saturation)."""
    rng = np.random.default_rng(1)
    x = rng.uniform(-40, 15, 2000)
    u = rng.uniform(-40, 15, 2000)
    q = rng.uniform(2e3, 2e4, 2000)
    a_t = rng.uniform(-0.1, 0.1, 2000)
    f = resisting_force(P, q, a_t, x)
    v = rod_speed(P, x, u, f)
    cur = np.clip(P.kp_ma_per_mm * (u - x), -P.current_max_ma, P.current_max_ma)
    v_m = v * 1e-3
    rad = (P.supply_pressure_pa - (np.sign(v) * f + P.damping_kd_n_s2_per_m2 * v_m**2)
           / P.piston_area_m2) / P.reference_pressure_pa
    rhs = P.kci_mm_per_s_per_ma * cur * np.sqrt(np.maximum(rad, 0.0))
    np.testing.assert_allclose(v, rhs, rtol=1e-12, atol=1e-9)


def test_gain_range_over_loads():
    """The hinge load moves the gain by roughly +-10..30 % at high q̄ (docs/design.md §2.1)."""
    x = np.linspace(P.rod_min_mm, P.rod_max_mm, 50)
    f = resisting_force(P, 19000.0, 0.0, x)
    k = np.concatenate([nonlinear_gain(P, x, 1.0, f), nonlinear_gain(P, x, -1.0, f)])
    assert 0.6 < k.min() / 14.0 < 0.92
    assert 1.08 < k.max() / 14.0 < 1.4


def _reference(x0, u_seq, q_seq, a_seq):
    """Radau (rtol 1e-9) on each 10 ms interval separately (the command jumps between)."""
    x = [x0]
    for u, q, a in zip(u_seq, q_seq, a_seq):
        sol = solve_ivp(
            lambda t, s, u=u, q=q, a=a: [actuator_rhs(P, s[0], u, q, a)],
            (0.0, TS),
            [x[-1]],
            method="Radau",
            rtol=1e-9,
            atol=1e-10,
        )
        x.append(sol.y[0, -1])
    return np.array(x)


def _substepped(n_sub, x0, u_seq, q_seq, a_seq):
    p = P._replace(n_substeps=n_sub)
    x = [x0]
    for u, q, a in zip(u_seq, q_seq, a_seq):
        x.append(float(actuator_step(p, np.float64(x[-1]), u, q, a, TS)))
    return np.array(x)


@pytest.fixture(scope="module")
def hard_profile():
    """1.2 s of large steps (current saturation), reversals (load aids then resists), a stop."""
    n = 120
    t = np.arange(n) * TS
    u = np.where(t < 0.4, 30.0, -35.0)  # into the upper stop (17.4 mm), then far down
    u = np.where(t > 0.9, -35.0 + 4.0 * np.sin(2 * np.pi * 3.0 * (t - 0.9)), u)
    q = np.full(n, 19000.0)  # high dynamic pressure: strong load
    a = 0.05 * np.sign(np.sin(2 * np.pi * 2.0 * t))  # tail-alpha reversals
    return u, q, a


def test_substepping_matches_radau(hard_profile):
    """Midpoint sub-steps (5 per 10 ms) against Radau at rtol 1e-9.

    Tolerance: the explicit midpoint rule is second order on smooth stretches; the current
    saturation and the stop put kinks in ẋ, which cost O(h²) locally.  With h = 2 ms and
    rod speeds <= 80 mm/s the global error is of order 80 mm/s · h² · k ≈ 5e-3 mm in the
    worst case; we require 2e-3 mm (2 µm, 15x below the 30 µm sensor noise) and check the
    convergence order by halving h (error ratio >= 2.5 ⇒ order > 1.3).
    """
    u, q, a = hard_profile
    ref = _reference(0.0, u, q, a)
    e5 = np.max(np.abs(_substepped(5, 0.0, u, q, a) - ref))
    e10 = np.max(np.abs(_substepped(10, 0.0, u, q, a) - ref))
    assert e5 < 2e-3, e5
    assert e10 < e5 / 2.5, (e5, e10)
    # the profile really exercises saturation and the stop
    v = np.diff(ref) / TS
    assert np.max(np.abs(v)) > 0.95 * P.rate_limit_mm_per_s * np.sqrt(1 - 0.3)
    assert ref.max() == pytest.approx(P.rod_max_mm, abs=1e-6)


def test_batch_equals_scalar(hard_profile):
    u, q, a = hard_profile
    xb = np.zeros(3)
    xs = _substepped(5, 0.0, u, q, a)
    for k in range(len(u)):
        xb = actuator_step(P, xb, np.full(3, u[k]), np.full(3, q[k]), np.full(3, a[k]), TS)
    np.testing.assert_array_equal(xb, np.full(3, xs[-1]))
