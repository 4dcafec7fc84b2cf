"""Tests of the LPV model generation (clearance.lpv.fit) and of ``clearance fit-lpv``."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from clearance.cli import main
from clearance.config import CONFIG_DIR
from clearance.fdd.lpv import (
    COEFFICIENT_FIELDS,
    LpvCoefficients,
    load_lpv,
    lpv_coefficients_at,
    lpv_gain,
    lpv_norm_from_data,
)
from clearance.fdd.residual import residual_signal
from clearance.io.storage import open_results
from clearance.lpv.fit import (
    CHIRP,
    INPUT_KINDS,
    MANEUVER,
    MULTISINE,
    design_experiments,
    effective_gain,
    fit_output_error,
    lpv_response,
    output_error_fit,
    simulate_nonlinear,
)
from clearance.models.actuator import nonlinear_gain, resisting_force, rod_speed
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

# small design for the tests: 16 flight points x 4 inputs x 3 s (the default run is 64 x 4 x 4 s)
SMALL = ["--samples", "16", "--duration", "3"]



@pytest.fixture(scope="module")
def small_fit(plant):
    return output_error_fit(plant, 16, 0, duration_s=3.0)


def _theta(c: LpvCoefficients) -> np.ndarray:
    return np.array([getattr(c, f) for f in COEFFICIENT_FIELDS])


def _coef(theta, norm) -> LpvCoefficients:
    return LpvCoefficients(*theta, *norm)


# ---------------------------------------------------------------------------- design


def test_design_seeded_below_saturation_and_held_out(plant) -> None:
    a = design_experiments(plant, 16, 5, duration_s=3.0)
    b = design_experiments(plant, 16, 5, duration_s=3.0)
    np.testing.assert_array_equal(a.u_mm, b.u_mm)
    np.testing.assert_array_equal(a.flight, b.flight)
    h = design_experiments(plant, 16, 5, duration_s=3.0, heldout=True)
    assert not np.isin(h.flight[:, 0], a.flight[:, 0]).any()  # other flight points
    assert CHIRP in a.kind and CHIRP not in h.kind and MULTISINE in h.kind
    assert (a.kind == MANEUVER).sum() == 16
    np.testing.assert_array_equal(a.x0_mm, a.u_mm[:, 0])  # at rest
    e_sat = plant.actuator.current_max_ma / plant.actuator.kp_ma_per_mm
    synth = a.kind != MANEUVER
    assert np.abs(np.diff(a.u_mm[synth], axis=1)).max() <= 0.7 * e_sat + 1e-12
    d = simulate_nonlinear(plant, a)
    assert d.n_excluded_saturation == 0 and d.n_excluded_stop == 0
    assert np.abs(a.u_mm - d.x_mm).max() < e_sat
    # the manoeuvres move the rod and the load (time-varying hinge condition)
    man = a.kind == MANEUVER
    assert np.ptp(a.u_mm[man], axis=1).min() > 0.05
    assert np.ptp(a.qbar_pa[man], axis=1).max() > 0.0


def test_effective_gain_is_the_gain_of_eq2(plant) -> None:
    P = plant.actuator
    rng = np.random.default_rng(0)
    x = rng.uniform(-20, 10, 200)
    u = x + rng.uniform(-5, 5, 200)
    f = resisting_force(P, rng.uniform(5e3, 2e4, 200), rng.uniform(-0.15, -0.05, 200), x)
    k = effective_gain(P, x, u, f)
    np.testing.assert_allclose(k * (u - x), rod_speed(P, x, u, f), rtol=1e-12, atol=1e-12)
    p0 = P._replace(damping_kd_n_s2_per_m2=0.0)
    np.testing.assert_allclose(effective_gain(p0, x, u, f),
                               nonlinear_gain(p0, x, np.sign(u - x), f), rtol=1e-12)


def test_lpv_response_is_the_detector_plant(plant, small_fit) -> None:
    """The LPV model simulated by the fit is the discrete plant the residual generator
    decouples exactly: its residual is round-off."""
    d = small_fit.heldout
    fl = d.exp.flight_of_trajectories()
    coef = small_fit.coef
    y = lpv_response(coef, fl, d.exp.u_mm, d.exp.x0_mm, d.exp.ts_s)
    c0, c1, c2 = lpv_coefficients_at(coef, *(fl.T[:, :, None]))
    k = lpv_gain(c0, c1, c2, y, np.sign(d.exp.u_mm - y))
    r = residual_signal(d.exp.u_mm, y, k, 30.0, 14.0, d.exp.ts_s)
    assert np.abs(r).max() < 1e-11
    # and a constant gain is a constant-gain first-order lag
    y0 = lpv_response(14.0, fl[:1], d.exp.u_mm[:1], d.exp.x0_mm[:1], d.exp.ts_s)
    r0 = residual_signal(d.exp.u_mm[:1], y0, 14.0, 30.0, 14.0, d.exp.ts_s)
    assert np.abs(r0).max() < 1e-11


# ---------------------------------------------------------------------------- synthetic recovery


@pytest.fixture(scope="module")
def synthetic(plant):
    """Outputs of an LPV model with known coefficients (true sign) on the fit design."""
    exp = design_experiments(plant, 16, 3, duration_s=3.0)
    norm = lpv_norm_from_data(*exp.flight.T)
    theta = np.array([14.0, -0.3, 0.2, 0.1, -0.05,  # C0 [1/s]
                      -0.06, -0.02, 0.005, 0.002, -0.003,  # C1 [1/(s mm)]
                      -6.0, -1.5, 0.5, 0.3, -0.2])  # C2 [mm]
    fl = exp.flight_of_trajectories()
    y = lpv_response(_coef(theta, norm), fl, exp.u_mm, exp.x0_mm, exp.ts_s)
    # start well away from the truth (as a poor regression would)
    start = _coef(theta + np.array([0.4, 0.1, -0.1, 0.1, 0.1, 0.02, 0.01, 0.01, -0.01, 0.01,
                                    2.0, 1.0, -1.0, 1.0, 0.5]), norm)
    return exp, fl, theta, y, start


def test_recovers_known_coefficients_noise_free(synthetic) -> None:
    """No noise: what is left is the bias of the smooth sign (tanh(e/0.01 mm)) in the NLP."""
    exp, fl, theta, y, start = synthetic
    fit = fit_output_error(fl, exp.u_mm, y, exp.x0_mm, start, exp.ts_s)
    assert fit.converged
    err = _theta(fit.coef) - theta
    assert np.abs(err[:5]).max() < 1e-3  # C0 terms [1/s] (start off by up to 0.4)
    assert np.abs(err[5:10]).max() < 1e-4  # C1 terms [1/(s mm)] (start off by 0.01..0.02)
    assert np.abs(err[10:]).max() < 2e-2  # C2 terms [mm] (start off by 0.5..2)
    assert np.sqrt(fit.objective_mm2) < 1e-4


def test_recovers_known_coefficients_with_noise(synthetic) -> None:
    """White noise σ = 0.02 mm (the project's sensor) on every sample of the 'measured' output.

    Tolerance: output error is least squares, so the estimate is unbiased to first order with
    covariance σ² (JᵀJ)⁻¹ (J: sensitivity of the simulated output, Gauss-Newton).  The fit
    reports those standard errors; every coefficient must lie within 4 of them of the truth
    (4σ: a two-sided probability of 6e-5 per coefficient), and the smooth-sign bias measured
    noise-free above is below a tenth of them.  The noise estimate σ̂ must match σ.
    """
    exp, fl, theta, y, start = synthetic
    sigma = 0.02
    y_meas = y + sigma * np.random.default_rng(7).standard_normal(y.shape)
    fit = fit_output_error(fl, exp.u_mm, y_meas, exp.x0_mm, start, exp.ts_s)
    assert fit.converged
    err = _theta(fit.coef) - theta
    assert np.all(np.abs(err) < 4.0 * fit.theta_std), np.round(err / fit.theta_std, 2)
    assert np.sqrt(fit.objective_mm2) == pytest.approx(sigma, rel=0.02)
    # the standard errors are small enough to make the test meaningful
    assert fit.theta_std[0] < 0.02 and fit.theta_std[5] < 2e-3 and fit.theta_std[10] < 0.5


# ---------------------------------------------------------------------------- against baselines


def test_fit_beats_regression_and_constant_gain_on_held_out(small_fit) -> None:
    s = small_fit.summary()
    assert s["converged"] and s["n_excluded_saturation"] == 0
    for key in ("rms_fit_mm", "max_fit_mm", "rms_regression_mm", "rms_constant_gain_mm",
                "residual_rms_fit_mm", "residual_rms_constant_gain_mm"):
        assert np.isfinite(s[key]) and s[key] > 0.0
    # output error and fault-free residual, held-out flight points and inputs
    assert s["rms_fit_mm"] < 0.95 * s["rms_regression_mm"]
    assert s["residual_rms_fit_mm"] < 0.95 * s["residual_rms_regression_mm"]
    assert s["rms_fit_mm"] < 0.2 * s["rms_constant_gain_mm"]
    assert s["residual_rms_fit_mm"] < 0.2 * s["residual_rms_constant_gain_mm"]
    assert s["max_fit_mm"] < s["max_regression_mm"] < s["max_constant_gain_mm"]
    assert s["beats_regression"] and s["beats_constant_gain"]
    # with sensor noise the residual is dominated by the noise, the LPV models still win
    assert s["residual_rms_fit_noisy_mm"] < s["residual_rms_constant_gain_noisy_mm"]
    assert set(small_fit.figures["fit"]["per_kind"]) == {INPUT_KINDS[k] for k in
                                                         (0, 1, 3, 4)}


# ---------------------------------------------------------------------------- CLI


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _plant_dir(tmp_path: Path) -> Path:
    d = tmp_path / "configs"
    d.mkdir()
    for f in CONFIG_DIR.glob("*.toml"):
        shutil.copy(f, d / f.name)
    return d


def test_cli_fit_writes_results_and_config_the_simulator_uses(tmp_path, capsys) -> None:
    h5 = tmp_path / "results" / "lpv.h5"
    cfg = _plant_dir(tmp_path)
    toml = cfg / "lpv.toml"
    code, out, err = _run(capsys, ["fit-lpv", *SMALL, "-o", str(h5), "--write-config",
                                   str(toml), "--json"])
    assert code == 0, err
    assert "[4/5] output-error fit" in err and "IPOPT iteration" in err  # progress display
    s = json.loads(out)
    for key in ("rms_fit_mm", "max_fit_mm", "rms_regression_mm", "rms_constant_gain_mm",
                "residual_rms_fit_mm", "residual_rms_constant_gain_mm"):
        assert isinstance(s[key], float)
    assert s["written"] == str(toml) and s["output"] == str(h5)
    assert not [p for p in (h5.parent.iterdir()) if p.name != "lpv.h5"]  # no temp files
    assert not list(cfg.glob(".*partial"))
    coef = load_lpv(toml)
    with open_results(h5, kind="lpv-fit") as rf:
        a = rf.read_attrs()
        assert a["status"] == "complete" and a["method"] == "output-error"
        stored = rf.read_attrs("coefficients/fit")
        assert LpvCoefficients(**stored) == coef  # TOML round trip, full precision
        assert rf.read_array("data/train", "u_mm").shape == (64, 300)
        assert rf.read_array("data/heldout", "x_nl_mm").shape == (64, 300)
        assert rf.read_attrs("validation")["rms_fit_mm"] == s["rms_fit_mm"]
        assert "[actuator]" in rf.read_array("config", "actuator")
        assert rf.read_array("fit", "history").shape[1] == 3
    # the simulator reads the written config and schedules the detector with it
    plant = load_plant(cfg / "plant.toml")
    assert plant.lpv == coef
    scen = parse_scenario({
        "flight": {"vcas_kt": 280.0, "altitude_ft": 25000.0, "mass_kg": 120000.0,
                   "xcg_frac_mac": 0.27},
        "maneuver": {"kind": "level"}, "run": {"duration_s": 1.0, "seed": 3}})
    batch = ScenarioBatch.from_scenarios([scen])
    from clearance.fdd.params import load_fdd

    fdd = load_fdd()
    res = simulate(batch, plant, fdd, history=[0], backend="numpy")
    hist = res.histories[0]
    c0, c1, c2 = lpv_coefficients_at(coef, 280.0, 25000.0, 120000.0, 0.27)
    n = hist.k_lpv.size - 1
    k_expect = lpv_gain(c0, c1, c2, hist.y_mm[:n], np.sign(hist.u_mm[:n] - hist.y_mm[:n]))
    np.testing.assert_allclose(hist.k_lpv[:n], k_expect, atol=1e-6)
    other = simulate(batch, dataclasses.replace(plant, lpv=coef._replace(c0_0=coef.c0_0 + 1.0)),
                     fdd, history=[0], backend="numpy").histories[0]
    assert np.abs(other.k_lpv[:n] - hist.k_lpv[:n] - 1.0).max() < 1e-9


def test_cli_refuses_existing_results_before_fitting(tmp_path, capsys) -> None:
    h5 = tmp_path / "lpv.h5"
    h5.write_bytes(b"old results")
    code, out, err = _run(capsys, ["fit-lpv", *SMALL, "-o", str(h5)])
    assert code == 2
    assert err.strip().splitlines()[-1] == (f"clearance: error: {h5}: exists already; pass "
                                            "--overwrite (overwrite=True) to replace it")
    assert "[1/5]" not in err  # refused before any work
    assert h5.read_bytes() == b"old results"


def test_cli_needs_output_for_output_error(capsys) -> None:
    code, _, err = _run(capsys, ["fit-lpv", *SMALL])
    assert code == 2 and "needs -o RESULTS.h5" in err


@pytest.mark.parametrize("case", ["few-samples", "degenerate-envelope", "ipopt-fails"])
def test_cli_bad_input_writes_nothing(tmp_path, capsys, case) -> None:
    cfg = _plant_dir(tmp_path)
    toml = cfg / "lpv.toml"
    before = toml.read_text(encoding="utf-8")
    h5 = tmp_path / "r" / "lpv.h5"
    argv = ["fit-lpv", "--plant", str(cfg / "plant.toml"), "-o", str(h5), "--write-config",
            str(toml), "--duration", "3"]
    if case == "few-samples":
        argv += ["--samples", "4"]
        expect = "needs at least 16 flight points"
    elif case == "degenerate-envelope":
        env = cfg / "envelope.toml"
        env.write_text(env.read_text(encoding="utf-8").replace(
            "vcas_max_kt = 340.0", "vcas_max_kt = 200.5"), encoding="utf-8")
        argv += ["--samples", "16"]
        expect = "envelope range of vcas (200 .. 200.5 kt) is degenerate"
    else:
        argv += ["--samples", "16", "--max-iter", "1"]
        expect = "IPOPT did not converge (Maximum_Iterations_Exceeded)"
    code, out, err = _run(capsys, argv)
    assert code == 2
    last = err.strip().splitlines()[-1]
    assert last.startswith("clearance: error: ") and expect in last, last
    assert out == ""
    assert toml.read_text(encoding="utf-8") == before  # the coefficient file is untouched
    assert not h5.exists()
    if h5.parent.exists():
        assert not list(h5.parent.iterdir())  # no partial file left behind
    assert not list(cfg.glob(".*partial"))


def test_cli_regression_method_still_works(tmp_path, capsys) -> None:
    toml = tmp_path / "lpv.toml"
    code, out, err = _run(capsys, ["fit-lpv", "--method", "regression", "--samples", "32",
                                   "--write-config", str(toml), "--json"])
    assert code == 0, err
    s = json.loads(out)
    assert s["method"] == "regression" and s["heldout_rms_per_s"] < s[
        "heldout_rms_constant_gain_per_s"]
    assert load_lpv(toml).c0_0 > 0.0
