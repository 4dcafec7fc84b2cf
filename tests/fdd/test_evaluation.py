"""Tests of the Narendra evaluation (eq. 12, 13), the decision (eq. 14) and FddParams."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lsim

from clearance.errors import ConfigError, RangeError
from clearance.fdd.evaluation import (
    decision,
    narendra_constants,
    narendra_signal,
    narendra_step,
)
from clearance.fdd.params import FddParams, fdd_from_table, fdd_to_toml, load_fdd

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TS = 0.01
ALPHA, BETA, GAMMA = 0.85, 0.8, 0.08


def _residuals(rng: np.random.Generator, b: int, n: int) -> np.ndarray:
    t = np.arange(n) * TS
    return (
        0.3 * np.sin(2 * np.pi * 1.5 * t) * (t > 5.0)
        + rng.normal(0.0, 0.05, (b, n))
        + 0.2 * np.sign(np.sin(0.7 * t))
    )


def test_against_lsim_of_eq13() -> None:
    """theta against scipy.signal.lsim of eq. (13): A=-gamma, B=beta, C=1, D=alpha, input |r|
    held constant over each step (interp=False), to 1e-12 relative."""
    rng = np.random.default_rng(20)
    b, n = 3, 3000
    r = _residuals(rng, b, n)
    theta = narendra_signal(r, ALPHA, BETA, GAMMA, TS)
    t = np.arange(n) * TS
    for i in range(b):
        _, y_ref, _ = lsim(
            ([[-GAMMA]], [[BETA]], [[1.0]], [[ALPHA]]), np.abs(r[i]), t, interp=False
        )
        assert np.max(np.abs(theta[i] - y_ref)) <= 1e-12 * np.max(np.abs(y_ref))


def test_step_response_closed_form() -> None:
    """|r| = 1 from t = 0: theta(t_n) = alpha + beta (1 - exp(-gamma t_n))/gamma (eq. 12)."""
    t = np.arange(5000) * TS
    theta = narendra_signal(np.ones_like(t), ALPHA, BETA, GAMMA, TS)
    np.testing.assert_allclose(theta, ALPHA + BETA * (-np.expm1(-GAMMA * t)) / GAMMA, rtol=1e-12)


def test_step_loop_matches_signal() -> None:
    rng = np.random.default_rng(21)
    r = _residuals(rng, 4, 800)
    c = narendra_constants(ALPHA, BETA, GAMMA, TS)
    xi = np.zeros(4)
    out = np.empty_like(r)
    for i in range(r.shape[1]):
        xi, out[:, i] = narendra_step(xi, np.abs(r[:, i]), c)
    np.testing.assert_allclose(out, narendra_signal(r, ALPHA, BETA, GAMMA, TS), rtol=1e-12)


def test_theta_linear_in_alpha_beta() -> None:
    rng = np.random.default_rng(22)
    r = _residuals(rng, 2, 1000)
    base = narendra_signal(r, ALPHA, BETA, GAMMA, TS)
    for cfac in (0.1, 3.7):
        np.testing.assert_allclose(
            narendra_signal(r, cfac * ALPHA, cfac * BETA, GAMMA, TS), cfac * base, rtol=1e-12
        )
    # and additive in (alpha, beta): theta(a, b) = theta(a, 0) + theta(0, b)
    np.testing.assert_allclose(
        narendra_signal(r, ALPHA, 0.0, GAMMA, TS) + narendra_signal(r, 0.0, BETA, GAMMA, TS),
        base,
        rtol=1e-12,
    )


def test_discrete_forgetting_factor_mapping() -> None:
    c = narendra_constants(ALPHA, BETA, GAMMA, TS)
    assert c.e_g == pytest.approx(math.exp(-GAMMA * TS), rel=1e-15)
    assert c.b_d_s == pytest.approx(BETA * (1 - math.exp(-GAMMA * TS)) / GAMMA, rel=1e-12)
    with pytest.raises(ValueError):
        narendra_constants(ALPHA, -1.0, GAMMA, TS)
    with pytest.raises(ValueError):
        narendra_constants(ALPHA, BETA, 0.0, TS)


def test_decision_eq14() -> None:
    theta = np.array([0.0, 0.69999, 0.7, 0.9])
    np.testing.assert_array_equal(decision(theta, 0.7), [False, False, True, True])
    assert bool(decision(0.7, 0.7)) is True


def test_njit_compiled_matches_numpy() -> None:
    numba = pytest.importorskip("numba")
    step = numba.njit(narendra_step)
    dec = numba.njit(decision)
    c = narendra_constants(ALPHA, BETA, GAMMA, TS)
    xi, ra = np.array([0.0, 0.5, 2.0]), np.array([0.3, 0.0, 1.1])
    ref_xi, ref_th = narendra_step(xi, ra, c)
    for i in range(3):
        g_xi, g_th = step(xi[i], ra[i], c)
        assert g_xi == pytest.approx(ref_xi[i], rel=1e-15)
        assert g_th == pytest.approx(ref_th[i], rel=1e-15)
        assert dec(g_th, 0.7) == (ref_th[i] >= 0.7)


# ------------------------------------------------------------------------- FddParams


def test_shipped_paper_fdd_config_has_paper_values() -> None:
    p = load_fdd(CONFIGS / "fdd-paper.toml")
    assert (p.alpha, p.beta, p.gamma_per_s, p.threshold) == (0.85, 0.8, 0.08, 0.7)
    # the shipped default (the tuned design) differs from it in the tuned values (alpha, beta,
    # gamma, J_th and, since 2026-12-25, A_id: 0.7 mm against the 0.8 mm the paper's file
    # keeps) and the identification rule only (the paper's file keeps the paper's rule; the
    # selective rule's dominance test and its signal, neighbour rule, edge deferral, rod veto
    # and staggered windows do not apply to it)
    d = load_fdd()
    assert p.identification == "paper" and d.identification == "selective"
    assert (p.a_id_mm, d.a_id_mm) == (0.8, 0.6)
    assert d._replace(alpha=p.alpha, beta=p.beta, gamma_per_s=p.gamma_per_s,
                      threshold=p.threshold, identification=p.identification,
                      a_id_mm=p.a_id_mm,
                      dft_dominance=p.dft_dominance,
                      dft_dominance_confirmed=p.dft_dominance_confirmed,
                      dft_neighbour_rule=p.dft_neighbour_rule,
                      dft_edge_deferral=p.dft_edge_deferral,
                      dft_dominance_signal=p.dft_dominance_signal,
                      dft_rod_veto=p.dft_rod_veto,
                      dft_rod_veto_misfit=p.dft_rod_veto_misfit, dft_hop=p.dft_hop,
                      dft_first_deferral=p.dft_first_deferral,
                      dft_first_clear=p.dft_first_clear, dft_rod_rescue=p.dft_rod_rescue,
                      dft_first_deferral_rod=p.dft_first_deferral_rod) == p
    assert d.alpha > 0 and d.beta > 0 and d.gamma_per_s > 0 and d.threshold > 0
    assert (p.f_min_hz, p.f_max_hz, p.ts_s, p.k0_per_s) == (0.15, 10.0, 0.01, 14.0)
    assert p.window in ("restart", "sliding") and p.a_id_mm > 0
    assert p.j_n == pytest.approx(2 / math.pi, rel=1e-15)
    # the chosen pole: |R_f| at 7 Hz ~ 0.56, noise gain a/k0 ~ 2
    w = 2 * math.pi * 7.0
    assert abs(p.a_per_s / (1j * w + p.a_per_s)) == pytest.approx(0.56, abs=0.01)


def test_fdd_toml_round_trip(tmp_path) -> None:
    p = load_fdd()._replace(alpha=0.123456789012345, window="sliding", gamma_per_s=1 / 3,
                            identification="paper", dft_rod_veto=0.0, dft_hop=1,
                            dft_first_deferral=0.0, dft_first_clear=0.0, dft_rod_rescue=0.0,
                            dft_first_deferral_rod=0.0)
    path = tmp_path / "fdd.toml"
    path.write_text(fdd_to_toml(p), encoding="utf-8")
    q = load_fdd(path)
    assert q == p
    assert fdd_to_toml(q) == path.read_text(encoding="utf-8")


def _table(**kw: object) -> dict:
    t = tomllib.loads(fdd_to_toml(load_fdd()))["fdd"]
    t.update(kw)
    return t


@pytest.mark.parametrize(
    ("change", "key", "exc"),
    [
        ({"window": "slide"}, "window", ConfigError),
        ({"beta": -0.1}, "beta", RangeError),
        ({"gamma_per_s": 0.0}, "gamma_per_s", RangeError),
        ({"f_min_hz": 10.0}, "f_min_hz", RangeError),
        ({"f_max_hz": 60.0}, "f_max_hz", RangeError),  # above Nyquist
        ({"f_max_hz": 9.0}, "f_max_hz", RangeError),  # 2/(f_max Ts) not an integer
        ({"alhpa": 0.8}, "alhpa", ConfigError),
    ],
)
def test_fdd_validation_names_the_key(change: dict, key: str, exc: type) -> None:
    with pytest.raises(exc, match=rf"\[fdd\.{key}\]"):
        fdd_from_table(_table(**change), source="test.toml")


def test_defaults_of_optional_fields() -> None:
    t = _table()
    for k in ("j_n", "window", "ts_s"):
        del t[k]
    p = fdd_from_table(t)
    assert isinstance(p, FddParams)
    assert (p.j_n, p.window, p.ts_s) == (2 / math.pi, "restart", 0.01)
