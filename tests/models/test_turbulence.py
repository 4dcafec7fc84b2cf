"""Dryden turbulence: MIL-F-8785C scales, exact discretisation, variance and PSD."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from clearance.models.atmosphere import FT_TO_M, KT_TO_MS
from clearance.models.turbulence import (
    DRYDEN_STATE_SIZE,
    dryden_coefficients,
    dryden_discrete_variance,
    dryden_initial_state,
    dryden_psd,
    dryden_step,
    turbulence_scales,
)

DT = 0.01


def test_mil_f_8785c_scales_and_intensities():
    # medium/high altitude: L = 1750 ft, sigma from the exceedance table (ft/s)
    lu, lw, su, sw = turbulence_scales(np.array([15000.0, 15000.0, 15000.0]) * FT_TO_M, [1, 2, 3])
    assert np.allclose(lu, 1750.0 * FT_TO_M) and np.allclose(lw, 1750.0 * FT_TO_M)
    assert np.allclose(su / FT_TO_M, [4.6, 8.0, 22.1]) and np.allclose(sw, su)
    # interpolation in altitude (7500-15000 ft, moderate: 10.1 -> 8.0 ft/s)
    _, _, s, _ = turbulence_scales(11250.0 * FT_TO_M, 2)
    assert s[0] / FT_TO_M == pytest.approx(9.05)
    # low altitude (500 ft, moderate: W20 = 30 kt)
    lu, lw, su, sw = turbulence_scales(500.0 * FT_TO_M, 2)
    k = 0.177 + 0.000823 * 500.0
    assert lw[0] == pytest.approx(500.0 * FT_TO_M)
    assert lu[0] == pytest.approx(500.0 / k**1.2 * FT_TO_M)
    assert sw[0] == pytest.approx(0.1 * 30.0 * KT_TO_MS)
    assert su[0] == pytest.approx(sw[0] / k**0.4)
    # continuity at the ends of the 1000-2000 ft transition
    for h_ft in (1000.0, 2000.0):
        a = turbulence_scales(np.array([h_ft - 1e-6, h_ft + 1e-6]) * FT_TO_M, [3, 3])
        for v in a:
            assert v[0] == pytest.approx(v[1], rel=1e-6)
    with pytest.raises(ValueError):
        turbulence_scales(3000.0, 4)


def test_code_zero_gives_exactly_zero():
    c = dryden_coefficients(np.full(4, 200.0), np.full(4, 8000.0), np.zeros(4, int), DT)
    rng = np.random.default_rng(0)
    state = tuple(np.zeros(4) for _ in range(DRYDEN_STATE_SIZE))
    for _ in range(500):
        state, ug, wg = dryden_step(state, c, rng.normal(size=4), rng.normal(size=4))
        assert np.all(ug == 0.0) and np.all(wg == 0.0)
    init = dryden_initial_state(c, *rng.normal(size=(3, 4)))
    _, ug, wg = dryden_step(init, c, rng.normal(size=4), rng.normal(size=4))
    assert np.all(ug == 0.0) and np.all(wg == 0.0)


def test_discrete_variance_matches_sigma():
    """ZOH discretisation changes the variance only by O(dt/T) (T = L/V >= 0.4 s here)."""
    V = np.array([120.0, 200.0, 250.0, 150.0])
    h = np.array([9000.0, 25000.0, 39000.0, 300.0]) * FT_TO_M
    c = dryden_coefficients(V, h, [3, 2, 3, 2], DT)
    vu, vw = dryden_discrete_variance(c)
    t_min = np.minimum(c.l_u_m, c.l_w_m) / c.v_ms
    assert np.all(t_min > 0.4)
    assert np.all(np.abs(vu / c.sigma_u_ms**2 - 1.0) < DT / t_min)
    assert np.all(np.abs(vw / c.sigma_w_ms**2 - 1.0) < DT / t_min)


def _discrete_psd(c, i, f):
    """Exact one-sided PSD [(m/s)^2/Hz] of the discrete filters driven by unit white n_k."""
    z1 = np.exp(-2j * np.pi * f * DT)  # z^-1
    hu = c.b_u[i] * z1 / (1.0 - c.a_u[i] * z1)
    x1 = c.b_w1[i] * z1 / (1.0 - c.a_w[i] * z1)
    x2 = (c.f_w[i] * x1 + c.b_w2[i]) * z1 / (1.0 - c.a_w[i] * z1)
    hw = c.c_w1[i] * x1 + c.c_w2[i] * x2
    return 2.0 * DT * np.abs(hu) ** 2, 2.0 * DT * np.abs(hw) ** 2


def test_discrete_spectrum_matches_analytic_dryden():
    """Deterministic: the discretised filters have the analytic Dryden spectra up to 5 Hz
    within the zero-order-hold factor sinc(f dt)^2 (< 1 % below 5 Hz)."""
    c = dryden_coefficients([230.0, 150.0], np.array([20000.0, 400.0]) * FT_TO_M, [2, 3], DT)
    f = np.linspace(0.005, 5.0, 400)
    for i in range(2):
        su, sw = _discrete_psd(c, i, f)
        au, aw = dryden_psd(f, c.v_ms[i], c.l_u_m[i], c.l_w_m[i], c.sigma_u_ms[i],
                            c.sigma_w_ms[i])  # fmt: skip
        assert np.max(np.abs(su / au - 1.0)) < 0.01
        assert np.max(np.abs(sw / aw - 1.0)) < 0.01
        # one-sided PSD integrates to the variance
        fa = np.linspace(0.0, 50.0, 200001)
        su_a, sw_a = _discrete_psd(c, i, fa)
        vu, vw = dryden_discrete_variance(c)
        assert np.trapezoid(su_a, fa) == pytest.approx(vu[i], rel=1e-4)
        assert np.trapezoid(sw_a, fa) == pytest.approx(vw[i], rel=1e-4)


def test_sampled_variance_and_welch_psd():
    """Monte Carlo: 2 x 32 independent 328-s realisations (stationary start).

    Tolerances from the sample size: for a process of correlation time T the relative standard
    deviation of a variance estimate over a total time T_tot is about sqrt(2 T / T_tot); with the
    longest T here (L_u/V = 2.3 s) and T_tot = 32 x 328 s it is 2.1 %, so the 4-sigma bound is
    8.5 % per group.  Welch (Hann, 4096 samples, 50 % overlap) averages 15 x 32 = 480 segments:
    per-bin relative standard deviation ~ 1/sqrt(480 / 1.2) = 5 %; averaged over blocks of 16
    bins (adjacent Hann bins correlated, ~8 independent) ~ 1.8 %: 4 sigma = 7 %.
    """
    n_lane, n = 32, 2**15
    V = np.r_[np.full(n_lane, 230.0), np.full(n_lane, 150.0)]
    h = np.r_[np.full(n_lane, 20000.0), np.full(n_lane, 400.0)] * FT_TO_M
    code = np.r_[np.full(n_lane, 2), np.full(n_lane, 3)]
    c = dryden_coefficients(V, h, code, DT)
    rng = np.random.default_rng(12345)
    state = dryden_initial_state(c, *rng.standard_normal((3, V.size)))
    noise = rng.standard_normal((n, 2, V.size))
    ug = np.empty((n, V.size))
    wg = np.empty((n, V.size))
    for k in range(n):
        state, ug[k], wg[k] = dryden_step(state, c, noise[k, 0], noise[k, 1])
    vu, vw = dryden_discrete_variance(c)
    f_w, s_u = signal.welch(ug, fs=1.0 / DT, nperseg=4096, axis=0)
    _, s_w = signal.welch(wg, fs=1.0 / DT, nperseg=4096, axis=0)
    band = (f_w >= 0.1) & (f_w <= 5.0)
    for g in range(2):
        lanes = slice(g * n_lane, (g + 1) * n_lane)
        i = g * n_lane
        t_u = c.l_u_m[i] / c.v_ms[i]
        tol = 4.0 * np.sqrt(2.0 * t_u / (n_lane * n * DT))
        assert np.var(ug[:, lanes]) / vu[i] == pytest.approx(1.0, abs=tol)
        assert np.var(wg[:, lanes]) / vw[i] == pytest.approx(1.0, abs=tol)
        assert abs(np.mean(ug[:, lanes])) < 4.0 * np.sqrt(2.0 * t_u * vu[i] / (n_lane * n * DT))
        au, aw = dryden_psd(f_w[band], c.v_ms[i], c.l_u_m[i], c.l_w_m[i], c.sigma_u_ms[i],
                            c.sigma_w_ms[i])  # fmt: skip
        for est, ana in ((s_u[band, lanes].mean(axis=1), au), (s_w[band, lanes].mean(axis=1), aw)):
            ratio = est / ana
            m = (ratio.size // 16) * 16
            blocks = ratio[:m].reshape(-1, 16).mean(axis=1)
            assert np.all(np.abs(blocks - 1.0) < 0.07), blocks
            assert np.mean(ratio) == pytest.approx(1.0, abs=0.02)
