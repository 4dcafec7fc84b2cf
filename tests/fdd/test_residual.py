"""Tests of the discrete LPV residual generator (eq. 7, 10, 11).

Every test compares against a reference computed independently of clearance.fdd.residual:
the ZOH plant in the form ``y_{n+1} = u_n + (y_n - u_n) exp(-k_n Ts)``, or the continuous LPV
plant (eq. 1) solved by scipy.integrate.solve_ivp.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from clearance.fdd.lpv import lpv_gain
from clearance.fdd.residual import (
    residual_constants,
    residual_signal,
    residual_step,
)

TS, A, K0 = 0.01, 30.0, 14.0
C0, C1, C2 = 14.0, 0.1, 5.0  # k = 14 +- 0.1*(x + 5): 11.5 ... 16.5 1/s for |x| <= 20 mm
E_A = np.exp(-A * TS)


def _random_command(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Arbitrary ZOH command: random steps held 1-30 samples plus per-sample jitter [mm]."""
    n = shape[-1]
    u = np.empty(shape)
    for idx in np.ndindex(shape[:-1]):
        i = 0
        while i < n:
            j = i + int(rng.integers(1, 30))
            u[idx + (slice(i, j),)] = rng.uniform(-20.0, 20.0)
            i = j
    return u + rng.normal(0.0, 0.5, shape)


def _filter_gain_bound(e_max: np.ndarray, k: np.ndarray) -> float:
    """Bound of |r| from a per-step equation-error bound e_max: |r| <= max(g)/(1-e_a) max e."""
    g = (k / K0) * (1 - E_A) / (1 - np.exp(-k * TS))
    return float(np.max(g) * np.max(e_max) / (1 - E_A))


def test_exact_decoupling_zoh_lpv_plant_with_sign_switches() -> None:
    """Fault-free ZOH LPV plant, random u, k from eq. (3) with random sign flips: r ~ 0.

    Round-off: each step forms y_{n+1} - y_n and y_n - u_n with absolute error ~eps*max|u|, times
    g ~ a/k0 ~ 2, accumulated by 1/(1 - e_a) ~ 3.9; 1e-12*max|u| leaves a margin > 100.
    """
    rng = np.random.default_rng(10)
    b, n = 4, 3000
    u = _random_command(rng, (b, n))
    sgn = rng.choice([-1.0, 0.0, 1.0], size=(b, n))
    y = np.empty((b, n))
    k = np.empty((b, n))
    y[:, 0] = rng.uniform(-5, 5, b)
    for i in range(n - 1):
        k[:, i] = lpv_gain(C0, C1, C2, y[:, i], sgn[:, i])
        y[:, i + 1] = u[:, i] + (y[:, i] - u[:, i]) * np.exp(-k[:, i] * TS)
    k[:, -1] = C0
    assert np.ptp(k) > 4.0 and np.any(np.diff(sgn) != 0)  # really time-varying, with jumps

    r = residual_signal(u, y, k, A, K0, TS)
    bound = 1e-12 * np.max(np.abs(u))
    assert np.max(np.abs(r)) <= bound

    # per-step (B,) evaluation gives the same signal
    c = residual_constants(A, K0, TS)
    rs = np.zeros((b, n))
    for i in range(n - 1):
        rs[:, i + 1] = residual_step(rs[:, i], y[:, i], y[:, i + 1], u[:, i], k[:, i], c)
    assert np.max(np.abs(rs)) <= bound


def _solve_step(fun, y0: np.ndarray) -> np.ndarray:
    sol = solve_ivp(fun, (0.0, TS), y0, method="DOP853", rtol=1e-10, atol=1e-13)
    assert sol.success
    return sol.y[:, -1]


def test_decoupling_against_continuous_plant_piecewise_constant_k() -> None:
    """Continuous LPV plant (solve_ivp, rtol 1e-10) with ZOH u and k constant per step.

    Same bound as the exact discrete case: over one 10 ms step (k Ts <= 0.17) DOP853's actual
    error is far below its tolerance (measured ~1e-15 relative).
    """
    rng = np.random.default_rng(11)
    b, n = 3, 300
    u = _random_command(rng, (b, n))
    sgn = rng.choice([-1.0, 1.0], size=(b, n))
    y = np.empty((b, n))
    k = np.full((b, n), C0)
    y[:, 0] = 0.0
    for i in range(n - 1):
        k[:, i] = lpv_gain(C0, C1, C2, y[:, i], sgn[:, i])
        ki, ui = k[:, i], u[:, i]
        y[:, i + 1] = _solve_step(lambda t, x, ki=ki, ui=ui: -ki * (x - ui), y[:, i])
    r = residual_signal(u, y, k, A, K0, TS)
    assert np.max(np.abs(r)) <= 1e-12 * np.max(np.abs(u))


def test_decoupling_with_k_varying_within_the_step() -> None:
    """Plant gain k(x(t)) of eq. (3) varies continuously inside each step; the detector uses
    k_n = k(y_n).  sign(x') = sign(u_n - x) is constant within a step (first-order plant).

    Equation error of a step: e_n = (y_n - u_n)(exp(-int k dt) - exp(-k_n Ts)), and
    |int k dt - k_n Ts| <= |C1| k_max |u_n - y_n| Ts^2 / 2 (|k'| = |C1 x'| <= |C1| k |u - x|), so
    |e_n| <= |C1| k_max Ts^2 (u_n - y_n)^2 / 2 and |r| <= max(g)/(1 - e_a) max|e_n| = O(Ts):
    (1/(k0 Ts)) * |C1| k_max Ts^2 max(u - y)^2 / 2 to first order.
    """
    rng = np.random.default_rng(12)
    b, n = 3, 300
    u = _random_command(rng, (b, n))
    y = np.empty((b, n))
    k = np.full((b, n), C0)
    y[:, 0] = 0.0
    for i in range(n - 1):
        sg = np.sign(u[:, i] - y[:, i])
        k[:, i] = lpv_gain(C0, C1, C2, y[:, i], sg)
        ui = u[:, i]
        y[:, i + 1] = _solve_step(
            lambda t, x, sg=sg, ui=ui: -lpv_gain(C0, C1, C2, x, sg) * (x - ui), y[:, i]
        )
    r = residual_signal(u, y, k, A, K0, TS)
    k_max = np.max(np.abs(lpv_gain(C0, C1, C2, np.array([-25.0, 25.0]), 1.0)))
    e_max = abs(C1) * k_max * TS**2 * (u[:, :-1] - y[:, :-1]) ** 2 / 2
    bound = _filter_gain_bound(e_max, k[:, :-1])
    r_max = np.max(np.abs(r))
    assert r_max <= 1.05 * bound  # 5 %: exp(.) - exp(.) linearisation, k_max over the step
    assert r_max >= 1e-3 * bound  # the bound is not vacuous: r really is O(Ts) here
    assert bound < 0.1 * np.max(np.abs(u))  # and it is small compared with the command


def _sine_amplitude(r: np.ndarray, t: np.ndarray, w: float) -> float:
    """Least-squares fit r ~ c + a cos(w t) + b sin(w t); return sqrt(a^2 + b^2)."""
    m = np.column_stack([np.ones_like(t), np.cos(w * t), np.sin(w * t)])
    c = np.linalg.lstsq(m, r, rcond=None)[0]
    return float(np.hypot(c[1], c[2]))


def _zoh_detector_response(f_hz: float, k: float) -> complex:
    """f -> r response of the ZOH-discretised detector for a continuous input fault.

    e_n = int_{t_n}^{t_n+Ts} k e^{-k(t_{n+1}-tau)} f(tau) dtau, then r = g e/(z - e_a).
    """
    w = 2 * np.pi * f_hz
    z = np.exp(1j * w * TS)
    phi = np.exp(-k * TS)
    g = (k / K0) * (1 - E_A) / (1 - phi)
    return complex(g * k * (z - phi) / (k + 1j * w) / (z - E_A))


def test_fault_frequency_response_against_continuous_rf() -> None:
    """|R_f(e^{jwTs})| of the discretised detector against |(k/k0) a/(jw + a)|, 0.1-10 Hz.

    Simulated: sinusoidal input fault through the continuous LPV plant (solve_ivp, rtol 1e-10),
    detector on the samples, steady-state amplitude by least-squares sine fit.  Tolerances:
    (i) against the exact ZOH response of the sampled detector, 1e-7 (solver error only);
    (ii) against the continuous R_f, wTs/2 relative per frequency (ZOH and sampling: the
    half-sample delays of the two ZOH factors cancel, the actual difference is O((wTs)^2),
    6e-5 at 10 Hz).
    """
    k = 12.0  # != k0 so that the factor k/k0 is checked
    freqs = np.geomspace(0.1, 10.0, 12)
    for f in freqs:
        w = 2 * np.pi * f
        t_fit = max(1.0, 1.0 / f)
        t_end = 3.0 + t_fit  # e^{-k 3} ~ 2e-16: plant and detector transients are gone
        n = int(round(t_end / TS)) + 1
        t = np.arange(n) * TS
        sol = solve_ivp(
            lambda tt, x, w=w: -k * (x - np.sin(w * tt)),
            (0.0, t[-1]),
            [0.0],
            t_eval=t,
            method="DOP853",
            rtol=1e-10,
            atol=1e-13,
        )
        y = sol.y[0]
        r = residual_signal(np.zeros(n), y, np.full(n, k), A, K0, TS)
        sel = t >= 3.0
        amp = _sine_amplitude(r[sel], t[sel], w)
        exact = abs(_zoh_detector_response(f, k))
        cont = abs((k / K0) * A / (1j * w + A))
        assert amp == pytest.approx(exact, rel=1e-7), f
        assert abs(amp / cont - 1) <= w * TS / 2, f


def test_input_fault_amplitude_with_command_present() -> None:
    """Input fault f = A sin(wt) on top of an arbitrary ZOH command: the steady residual
    amplitude is (k/k0)|a/(jw + a)| A (u is decoupled), within wTs/2 relative (see above)."""
    rng = np.random.default_rng(13)
    k, amp_f = 13.0, 0.5
    freqs = np.array([0.5, 1.5, 7.0])  # the paper's Table 1 frequencies
    w = 2 * np.pi * freqs
    n = 500  # 5 s: 1 s transient + 2 periods of 0.5 Hz
    t = np.arange(n) * TS
    seg = np.repeat(rng.uniform(-10.0, 10.0, n // 50 + 1), 50)[:n]  # ZOH command, 0.5 s steps
    y = np.zeros((3, n))
    for s0 in range(0, n - 1, 50):
        s1 = min(s0 + 50, n - 1)
        tt = t[s0 : s1 + 1]
        sol = solve_ivp(
            lambda ti, x, us=seg[s0]: -k * (x - us - amp_f * np.sin(w * ti)),
            (tt[0], tt[-1]),
            y[:, s0],
            t_eval=tt,
            method="DOP853",
            rtol=1e-10,
            atol=1e-13,
        )
        y[:, s0 : s1 + 1] = sol.y
    r = residual_signal(seg, y, k, A, K0, TS)
    sel = t >= 1.0
    for i, f in enumerate(freqs):
        got = _sine_amplitude(r[i, sel], t[sel], w[i])
        want = (k / K0) * abs(A / (1j * w[i] + A)) * amp_f
        assert abs(got / want - 1) <= w[i] * TS / 2, f
        assert got == pytest.approx(abs(_zoh_detector_response(f, k)) * amp_f, rel=1e-7)


def test_gain_jump_does_not_reach_r_at_rest() -> None:
    """r depends on k_n only through (y_{n+1} - y_n) and (y_n - u_n): at rest a jump of k
    (e.g. a flip of sign(x') from noise) leaves r unchanged."""
    c = residual_constants(A, K0, TS)
    r0 = np.array([0.3, -0.2])
    ks = np.array([5.0, 25.0])
    out = residual_step(r0, 7.0, 7.0, 7.0, ks, c)
    np.testing.assert_array_equal(out, E_A * r0)


def test_small_and_nonpositive_gain_is_finite() -> None:
    c = residual_constants(A, K0, TS)
    k = np.array([0.0, -3.0, 1e-300, 1e-9, 1e-6])
    out = residual_step(0.0, 1.0, 1.5, 2.0, k, c)
    assert np.all(np.isfinite(out))
    # k -> 0 limit: g -> (1 - e_a)/(k0 Ts), the (y - u) term vanishes
    lim = (1 - E_A) / (K0 * TS) * 0.5
    np.testing.assert_allclose(out[:3], lim, rtol=1e-8)
    np.testing.assert_allclose(out[4], lim, rtol=1e-6)


def test_residual_signal_matches_step_loop_and_initial_state() -> None:
    rng = np.random.default_rng(14)
    n = 200
    u, y = rng.normal(size=n), rng.normal(size=n)
    k = rng.uniform(8.0, 20.0, n)
    r = residual_signal(u, y, k, A, K0, TS, r0=0.7)
    c = residual_constants(A, K0, TS)
    rs = [0.7]
    for i in range(n - 1):
        rs.append(residual_step(rs[-1], y[i], y[i + 1], u[i], k[i], c))
    np.testing.assert_allclose(r, rs, rtol=1e-12, atol=1e-14)


def test_njit_compiled_step_matches_numpy() -> None:
    pytest.importorskip("numba")
    from clearance._jit import jitted

    step = jitted(residual_step)
    c = residual_constants(A, K0, TS)
    rng = np.random.default_rng(15)
    args = rng.normal(size=(5, 4))
    ks = np.array([14.0, 0.0, 1e-12, 30.0, -1.0])
    ref = residual_step(args[:, 0], args[:, 1], args[:, 2], args[:, 3], ks, c)
    for i in range(5):
        got = step(args[i, 0], args[i, 1], args[i, 2], args[i, 3], ks[i], c)
        assert got == pytest.approx(ref[i], rel=1e-14, abs=1e-15)


def test_psi_series_matches_expm1() -> None:
    """The vectorisable Bernoulli series of x/(1 - e^-x) equals the libm form to 2 ulp."""
    from clearance.fdd.residual import K_MAX_TS, _psi

    x = np.linspace(1e-12, K_MAX_TS, 200001)
    exact = x / (-np.expm1(-x))
    np.testing.assert_allclose(_psi(x), exact, rtol=5e-16, atol=0)
