"""Tests of the quasi-LPV gain model (eq. 1, 3) and its regression fit."""

from __future__ import annotations

import numpy as np
import pytest

from clearance.errors import ConfigError, RangeError
from clearance.fdd.lpv import (
    COEFFICIENT_FIELDS,
    NORM_FIELDS,
    LpvCoefficients,
    LpvNorm,
    fit_lpv_regression,
    load_lpv,
    lpv_coefficients_at,
    lpv_gain,
    lpv_to_toml,
)

NORM = LpvNorm(250.0, 100.0, 20000.0, 20000.0, 60000.0, 15000.0, 0.30, 0.10)


def _samples(rng: np.random.Generator, s: int) -> tuple[np.ndarray, ...]:
    vc = rng.uniform(150.0, 350.0, s)
    h = rng.uniform(0.0, 40000.0, s)
    m = rng.uniform(45000.0, 75000.0, s)
    xg = rng.uniform(0.2, 0.4, s)
    x = rng.uniform(-30.0, 30.0, s)
    sg = rng.choice([-1.0, 0.0, 1.0], size=s, p=[0.45, 0.1, 0.45])
    return vc, h, m, xg, x, sg


def _coef(c0: list[float], c1: list[float], c2: list[float]) -> LpvCoefficients:
    return LpvCoefficients(*c0, *c1, *c2, *NORM)


C_TRUE = _coef(
    [14.0, 0.8, -0.5, -0.3, 0.2],  # C0 [1/s]
    [0.06, 0.0, 0.0, 0.0, 0.0],  # C1 [1/(s mm)], constant => D = C1*C2 exactly affine
    [4.0, -1.5, 0.7, 2.0, -0.4],  # C2 [mm]
)


def test_toml_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(1)
    coef = LpvCoefficients(*rng.normal(size=15), *NORM)
    path = tmp_path / "lpv.toml"
    path.write_text(lpv_to_toml(coef, header="fitted\nby a test"), encoding="utf-8")
    back = load_lpv(path)
    assert back == coef
    assert back.norm == NORM
    assert lpv_to_toml(back, header="fitted\nby a test") == path.read_text(encoding="utf-8")


def test_loader_rejects_bad_tables(tmp_path) -> None:
    good = dict(zip(COEFFICIENT_FIELDS + NORM_FIELDS, [0.0] * 15 + list(NORM), strict=True))
    text = lpv_to_toml(LpvCoefficients(**good))
    path = tmp_path / "a.toml"
    path.write_text(text.replace("h_scale_ft = 20000.0", "h_scale_ft = 0.0"), encoding="utf-8")
    with pytest.raises(RangeError, match="h_scale_ft"):
        load_lpv(path)
    path.write_text(text.replace("c1_m =", "c1_mass ="), encoding="utf-8")
    with pytest.raises(ConfigError, match="c1_mass"):
        load_lpv(path)


def test_coefficients_at_against_explicit_formula() -> None:
    rng = np.random.default_rng(2)
    vc, h, m, xg, x, sg = _samples(rng, 50)
    c0, c1, c2 = lpv_coefficients_at(C_TRUE, vc, h, m, xg)
    p = np.stack(
        [
            np.ones(50),
            (vc - 250.0) / 100.0,
            (h - 20000.0) / 20000.0,
            (m - 60000.0) / 15000.0,
            (xg - 0.3) / 0.1,
        ]
    )
    ct = np.array(C_TRUE[:15]).reshape(3, 5)
    np.testing.assert_allclose(c0, ct[0] @ p, rtol=1e-14)
    np.testing.assert_allclose(c1, ct[1] @ p, rtol=1e-14)
    np.testing.assert_allclose(c2, ct[2] @ p, rtol=1e-14)
    k = lpv_gain(c0, c1, c2, x, sg)
    np.testing.assert_allclose(k, ct[0] @ p + (ct[1] @ p) * sg * (x + ct[2] @ p), rtol=1e-14)
    # scalar call gives the same value as the array call
    s0 = lpv_coefficients_at(C_TRUE, float(vc[3]), float(h[3]), float(m[3]), float(xg[3]))
    assert lpv_gain(*s0, float(x[3]), float(sg[3])) == pytest.approx(k[3], rel=1e-15)


def test_njit_compiled_matches_numpy() -> None:
    numba = pytest.importorskip("numba")
    coefs_at = numba.njit(lpv_coefficients_at)
    gain = numba.njit(lpv_gain)
    rng = np.random.default_rng(3)
    vc, h, m, xg, x, sg = _samples(rng, 5)
    c0, c1, c2 = lpv_coefficients_at(C_TRUE, vc, h, m, xg)
    k = lpv_gain(c0, c1, c2, x, sg)
    for i in range(5):
        ci = coefs_at(C_TRUE, vc[i], h[i], m[i], xg[i])
        np.testing.assert_allclose(ci, (c0[i], c1[i], c2[i]), rtol=1e-14)
        assert gain(ci[0], ci[1], ci[2], x[i], sg[i]) == pytest.approx(k[i], rel=1e-14)


def test_regression_recovers_exact_coefficients() -> None:
    rng = np.random.default_rng(4)
    vc, h, m, xg, x, sg = _samples(rng, 400)
    kk = lpv_gain(*lpv_coefficients_at(C_TRUE, vc, h, m, xg), x, sg)
    coef, rep = fit_lpv_regression(vc, h, m, xg, x, sg, kk, norm=NORM)
    np.testing.assert_allclose(coef[:15], C_TRUE[:15], rtol=0, atol=1e-9)
    assert coef.norm == NORM
    assert rep.rank == 15 and rep.n_samples == 400
    assert rep.rms_per_s < 1e-10 and rep.max_per_s < 1e-9 and rep.d_rms_per_s < 1e-10


def test_regression_with_noise_within_statistical_tolerance() -> None:
    """K = k_true + N(0, sigma^2): each estimate within 5 standard errors.

    Linear stage: the errors of theta = [c0, c1, d] have covariance sigma^2 (X^T X)^-1 (X the
    (S, 15) design).  C2 stage: first-order (delta-method) propagation of that covariance
    through the C2 least-squares map, Jacobian by finite differences.  5 sigma: a false
    failure has probability ~6e-7 per coefficient (and the seed is fixed).  The RMS residual
    estimates sigma sqrt((S - 15)/S) with relative standard error ~1/sqrt(2S).
    """
    rng = np.random.default_rng(5)
    s, sigma = 4000, 0.05
    vc, h, m, xg, x, sg = _samples(rng, s)
    k_true = lpv_gain(*lpv_coefficients_at(C_TRUE, vc, h, m, xg), x, sg)
    kk = k_true + rng.normal(0.0, sigma, s)
    coef, rep = fit_lpv_regression(vc, h, m, xg, x, sg, kk, norm=NORM)

    phi = np.column_stack(
        [
            np.ones(s),
            (vc - 250.0) / 100.0,
            (h - 20000.0) / 20000.0,
            (m - 60000.0) / 15000.0,
            (xg - 0.3) / 0.1,
        ]
    )
    xd = np.hstack([phi, (sg * x)[:, None] * phi, sg[:, None] * phi])
    cov = sigma**2 * np.linalg.inv(xd.T @ xd)
    ct = np.array(C_TRUE[:15]).reshape(3, 5)
    theta_true = np.concatenate([ct[0], ct[1], ct[1, 0] * ct[2]])  # d = C1 * C2 (C1 constant)
    std = np.sqrt(np.diag(cov))
    assert np.all(np.abs(rep.theta_linear - theta_true) <= 5 * std)

    mv = sg != 0

    def stage2(theta: np.ndarray) -> np.ndarray:
        c1s, ds = phi @ theta[5:10], phi @ theta[10:]
        return np.linalg.lstsq(c1s[mv, None] * phi[mv], ds[mv], rcond=None)[0]

    jac = np.empty((5, 15))
    for j in range(15):
        dt = np.zeros(15)
        dt[j] = 1e-6
        jac[:, j] = (stage2(theta_true + dt) - stage2(theta_true - dt)) / 2e-6
    std_c2 = np.sqrt(np.diag(jac @ cov @ jac.T))
    assert np.all(np.abs(np.array(coef[10:15]) - ct[2]) <= 5 * std_c2)
    np.testing.assert_allclose(coef[10:15], stage2(rep.theta_linear), rtol=1e-12, atol=1e-12)

    expected_rms = sigma * np.sqrt((s - 15) / s)
    assert abs(rep.rms_linear_per_s / expected_rms - 1) < 5 / np.sqrt(2 * s)
    # the C2 approximation costs next to nothing here (C1 nearly constant)
    assert rep.d_rms_per_s < 0.1 * sigma
    assert rep.rms_per_s < rep.rms_linear_per_s + rep.d_rms_per_s + 1e-15


def test_regression_default_normalisation_and_input_checks() -> None:
    rng = np.random.default_rng(6)
    vc, h, m, xg, x, sg = _samples(rng, 200)
    m[:] = 60000.0  # a constant scheduling variable: scale 1, its coefficients stay 0
    kk = lpv_gain(*lpv_coefficients_at(C_TRUE._replace(c0_m=0.0, c2_m=0.0), vc, h, m, xg), x, sg)
    coef, rep = fit_lpv_regression(vc, h, m, xg, x, sg, kk)
    assert coef.m_ref_kg == 60000.0 and coef.m_scale_kg == 1.0
    assert rep.rank == 12
    assert rep.max_per_s < 1e-9
    with pytest.raises(RangeError):
        fit_lpv_regression(vc, h, m, xg, x, sg, kk[:-1])
