"""Saturation-aware residual generation (clearance.fdd.residual.residual_step, the gate)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from clearance.fdd.params import load_fdd
from clearance.fdd.residual import residual_constants, residual_step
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
