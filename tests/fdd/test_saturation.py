"""Saturation-aware residual generation (clearance.fdd.residual.residual_step, the gate)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from clearance.fdd.params import load_fdd
from clearance.fdd.residual import residual_constants, residual_step, residual_step_pair
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, load_scenario

DATA = Path(__file__).resolve().parents[1] / "data"


def test_gate_lets_r_decay_freely_beyond_the_gate_and_is_inert_below():
    c0 = residual_constants(30.0, 14.0, 0.01)
    cg = residual_constants(30.0, 14.0, 0.01, saturation_gate_mm=5.0)
    r, y0, y1, k = 0.3, 1.0, 1.2, 14.0
    # below the gate: identical to the ungated generator, bit for bit
    assert residual_step(r, y0, y1, 1.0 + 4.99, k, cg) == residual_step(r, y0, y1, 5.99, k, c0)
    # at/beyond it: the equation error is not fed in, r_{n+1} = e_a r_n exactly
    for u in (6.0, -4.0, 100.0):
        assert residual_step(r, y0, y1, u, k, cg) == c0.e_a * r
    assert residual_constants(30.0, 14.0, 0.01).gate_mm == np.inf


@pytest.fixture(scope="module")
def saturating():
    plant = load_plant()
    fdd = load_fdd()
    assert fdd.saturation_gate_mm == 5.0
    scen = load_scenario(DATA / "saturating-pushover.toml")
    return plant, fdd, ScenarioBatch.from_scenarios([scen])


def test_saturating_manoeuvre_in_severe_turbulence_gives_no_alarm(saturating):
    plant, fdd, b = saturating
    res = simulate(b, plant, fdd, history=[0])
    h = res.histories[0]
    e = np.abs(h.u_mm - h.y_mm)
    # the current really saturates: |u - x| beyond i_max / Kp = 10 / 1.75 = 5.71 mm
    assert e.max() > 10.0 / 1.75
    assert not res.alarm[0] and res.max_theta[0] < 0.3
    # the test can fail: without the gate the same run false-alarms
    off = simulate(b, plant, fdd._replace(saturation_gate_mm=0.0))
    assert off.alarm[0] and off.max_theta[0] > fdd.threshold


@pytest.mark.parametrize("kind", ["liquid", "solid"])
def test_ofc_started_during_saturation_is_detected(saturating, kind):
    plant, fdd, b = saturating
    h = simulate(b, plant, fdd, history=[0]).histories[0]
    n0 = int(np.flatnonzero(np.abs(h.u_mm - h.y_mm) >= fdd.saturation_gate_mm)[0])
    t_f = float(h.t_s[n0])
    f = b.fault._replace(kind=np.array([1 if kind == "liquid" else 2]),
                         amplitude_mm=np.array([1.0]), frequency_hz=np.array([1.5]),
                         onset_s=np.array([t_f]))
    res = simulate(dataclasses.replace(b, fault=f), plant, fdd)
    # detected inside its window [t_f, t_f + 3/f] (the J_d criterion, eq. 16)
    assert res.alarm[0] and res.max_theta_window[0] >= fdd.threshold
    assert t_f <= res.t_detect_s[0] <= t_f + 3.0 / 1.5


def test_identification_residual_is_the_ungated_one():
    """residual_step_pair: r the gated generator, r_id the generator without the gate."""
    cg = residual_constants(30.0, 14.0, 0.01, saturation_gate_mm=5.0)
    c0 = residual_constants(30.0, 14.0, 0.01)
    rng = np.random.default_rng(2)
    r, y0, u, k = rng.normal(size=400), 4 * rng.normal(size=400), 4 * rng.normal(size=400), \
        rng.uniform(5.0, 20.0, 400)
    y1 = y0 + 0.1 * rng.normal(size=400)
    rr, rid = residual_step_pair(r, r, y0, y1, u, k, cg)
    np.testing.assert_array_equal(rid, residual_step(r, y0, y1, u, k, c0))
    # r: the ungated step while the gate is closed, free decay e_a r while it is open
    gated = np.abs(y0 - u) >= 5.0
    assert gated.any() and (~gated).any()
    np.testing.assert_array_equal(rr[~gated], rid[~gated])
    np.testing.assert_array_equal(rr[gated], cg.e_a * r[gated])


@pytest.mark.parametrize("backend", ["kernel", "numpy"])
def test_solid_ofc_opening_the_gate_is_named_right(backend):
    """The solid OFC of tests/data/solid-gate-opening.toml opens the gate for most of each
    period; the bank runs on the ungated residual and names its bin (0.234 Hz, the 0.168 Hz
    OFC's); fed the gated, chopped residual it named the 7.5 Hz bin 0.6 s after the alarm."""
    plant, fdd = load_plant(), load_fdd()
    b = ScenarioBatch.from_scenarios([load_scenario(DATA / "solid-gate-opening.toml")])
    res = simulate(b, plant, fdd, history=[0], backend=backend)
    h = res.histories[0]
    assert np.mean(np.abs(h.u_mm - h.y_mm) >= fdd.saturation_gate_mm) > 0.3
    assert res.alarm[0] and res.identified[0] and res.frequency_correct[0]
    assert res.frequency_hz[0] == pytest.approx(0.234375)
