"""The closed loop with the FDD chain: shipped scenarios, determinism, batch independence."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "configs" / "scenarios"




def _scenario(fault=None, maneuver=None, wind=None, duration=12.0, seed=1, flight=None):
    d = {
        "flight": flight or {"vcas_kt": 280.0, "altitude_ft": 25000.0, "mass_kg": 120000.0,
                             "xcg_frac_mac": 0.25},
        "run": {"duration_s": duration, "seed": seed},
    }
    if fault:
        d["fault"] = fault
    if maneuver:
        d["maneuver"] = maneuver
    if wind:
        d["wind"] = wind
    return parse_scenario(d)


def test_fault_free_shipped_no_alarm(plant, fdd):
    s = load_scenario(SCEN / "fault-free-doublet.toml")
    res = simulate(ScenarioBatch.from_scenarios([s]), plant, fdd)
    out = res.summary(0)
    assert out["alarm"] is False, out
    assert out["max_theta"] < fdd.threshold
    assert out["normalized_detection_time"] is None
    assert not res.diverged[0]


def test_liquid_ofc_1p5hz_identified_in_right_bin(plant, fdd):
    """A liquid OFC of a few mm at 1.5 Hz: detected, identified in the 1.875 Hz bin
    (whose band is [1.25, 2.5] Hz), within three periods (2 s)."""
    f = {"kind": "liquid", "amplitude_mm": 2.0, "frequency_hz": 1.5, "onset_s": 4.0}
    res = simulate(ScenarioBatch.from_scenarios([_scenario(fault=f)]), plant, fdd)
    out = res.summary(0)
    assert out["alarm"] and out["identified"], out
    assert out["frequency_hz"] == pytest.approx(1.875)
    assert out["t_detect_s"] >= 4.0
    assert out["t_identify_s"] - 4.0 <= 2.0
    assert 0 < out["normalized_detection_time"] <= 1.0


def test_solid_ofc_shipped_identified(plant, fdd):
    s = load_scenario(SCEN / "solid-1p5hz.toml")
    out = simulate(ScenarioBatch.from_scenarios([s]), plant, fdd).summary(0)
    assert out["identified"], out
    assert out["frequency_hz"] == pytest.approx(1.875)


def _mixed():
    return [
        _scenario(),
        _scenario(maneuver={"kind": "pitch_doublet", "amplitude": 0.3, "start_s": 1.0},
                  wind={"kind": "dryden", "intensity": "moderate", "seed": 4}),
        _scenario(fault={"kind": "liquid", "amplitude_mm": 1.5, "frequency_hz": 0.5,
                         "onset_s": 3.0}, seed=9),
        _scenario(fault={"kind": "solid", "amplitude_mm": 1.0, "frequency_hz": 7.0,
                         "onset_s": 5.0},
                  maneuver={"kind": "turn", "bank_deg": 25.0, "start_s": 1.0}),
        _scenario(maneuver={"kind": "speed_change", "delta_vcas_kt": -20.0, "start_s": 0.5},
                  duration=8.0),
    ]


def _fields(res, i):
    return {f.name: getattr(res, f.name)[i] for f in dataclasses.fields(res)
            if isinstance(getattr(res, f.name), np.ndarray) and getattr(res, f.name).ndim == 1
            and f.name not in ("grid_hz", "grid_threshold_mm", "grid_lower_hz", "grid_upper_hz")}


def _same(a, b):
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), (k, a[k], b[k])


def test_determinism_same_seed_identical(plant, fdd):
    b = ScenarioBatch.from_scenarios(_mixed())
    r1 = simulate(b, plant, fdd, history=[1, 3])
    r2 = simulate(b, plant, fdd, history=[1, 3])
    for i in range(len(b)):
        _same(_fields(r1, i), _fields(r2, i))
    for i in (1, 3):
        for f in dataclasses.fields(r1.histories[i]):
            assert np.array_equal(getattr(r1.histories[i], f.name),
                                  getattr(r2.histories[i], f.name))


def test_batch_independence(plant, fdd):
    """A scenario's result does not depend on the batch it is in, its position or the size."""
    scen = _mixed()
    full = simulate(ScenarioBatch.from_scenarios(scen), plant, fdd)
    rev = simulate(ScenarioBatch.from_scenarios(scen[::-1]), plant, fdd)
    n = len(scen)
    for i in range(n):
        alone = simulate(ScenarioBatch.from_scenarios([scen[i]]), plant, fdd)
        _same(_fields(full, i), _fields(alone, 0))
        _same(_fields(full, i), _fields(rev, n - 1 - i))


def test_different_noise_seed_changes_noise(plant, fdd):
    b = ScenarioBatch.from_scenarios([_scenario(seed=1), _scenario(seed=2)])
    res = simulate(b, plant, fdd, history=[0, 1])
    assert not np.array_equal(res.histories[0].y_mm, res.histories[1].y_mm)
    noise = res.histories[0].y_mm - res.histories[0].x_mm
    assert np.std(noise) == pytest.approx(plant.sensor.rod_noise_std_mm, rel=0.1)


def test_closed_loop_stable_over_envelope(plant, fdd):
    """60 s of level flight at 96 Sobol points of Π (Mach limit respected) with the full
    simulator (nonlinear actuator, control law, auto-thrust): no divergence, the aircraft
    stays trimmed (pitch rate, altitude and speed drifts bounded) and no false alarm."""
    from clearance.lpv.fit import sample_flight_points

    pts = sample_flight_points(plant, 96, seed=11)
    scen = [_scenario(flight={"vcas_kt": float(p[0]), "altitude_ft": float(p[1]),
                              "mass_kg": float(p[2]), "xcg_frac_mac": float(p[3])},
                      duration=60.0, seed=k) for k, p in enumerate(pts)]
    batch = ScenarioBatch.from_scenarios(scen)
    assert batch.maneuver.bp_t_s.shape[1] == 2  # no profile: the narrowest breakpoint arrays
    res = simulate(batch, plant, fdd, history=list(range(0, 96, 8)))
    assert not res.diverged.any()
    assert not res.alarm.any(), res.max_theta.max()
    for h in res.histories.values():
        assert np.max(np.abs(h.q_rad_s)) < 0.01
        assert np.ptp(h.h_m) < 30.0
        assert np.ptp(h.v_tas_ms) < 1.0


def test_trim_points_once_per_distinct_point(plant):
    """prepare() trims each distinct flight point once; bit for bit the full batch's trim,
    and an infeasible point is reported as the full batch's call reports it."""
    import dataclasses

    from clearance.errors import FlightPointError
    from clearance.models.aircraft import trim
    from clearance.simulation.engine import trim_points

    pts = [(300.0, 30000.0, 130000.0, 0.30), (250.0, 20000.0, 110000.0, 0.20),
           (320.0, 25000.0, 145000.0, 0.33)]
    rows = [pts[i % 3] for i in (0, 1, 1, 2, 0, 0, 2, 1)]
    scen = [parse_scenario({"flight": dict(zip(("vcas_kt", "altitude_ft", "mass_kg",
                                                 "xcg_frac_mac"), r)),
                            "run": {"duration_s": 1.0, "seed": i}}) for i, r in enumerate(rows)]
    b = ScenarioBatch.from_scenarios(scen)
    got = trim_points(plant.aircraft, plant.envelope, b)
    want = trim(plant.aircraft, plant.envelope, b.vcas_kt, b.altitude_ft, b.mass_kg,
                b.xcg_frac_mac)
    for name, g, w in zip(want._fields, got, want):
        assert np.asarray(g).tobytes() == np.asarray(w).tobytes(), name
    bad = dataclasses.replace(b, mass_kg=np.where(np.arange(8) == 5, 1e7, b.mass_kg))
    with pytest.raises(FlightPointError) as e1:
        trim(plant.aircraft, plant.envelope, bad.vcas_kt, bad.altitude_ft, bad.mass_kg,
             bad.xcg_frac_mac)
    with pytest.raises(FlightPointError) as e2:
        trim_points(plant.aircraft, plant.envelope, bad)
    assert str(e1.value) == str(e2.value)
