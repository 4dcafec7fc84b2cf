"""The wind model: start in equilibrium with the initial wind, CS-25.341 discrete gusts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clearance.errors import RangeError, UnknownKeyError
from clearance.fdd.params import load_fdd
from clearance.models.aircraft import airframe_derivs
from clearance.models.atmosphere import FT_TO_M, isa
from clearance.models.turbulence import (
    discrete_gust,
    gust_design_velocity,
    gust_reference_velocity,
)
from clearance.simulation.engine import prepare, simulate
from clearance.simulation.scenario import ScenarioBatch, parse_scenario


def _scen(wind, vcas=300.0, alt=30000.0, dur=20.0, seed=1):
    return parse_scenario({"flight": {"vcas_kt": vcas, "altitude_ft": alt, "mass_kg": 120000.0,
                                      "xcg_frac_mac": 0.25},
                           "wind": wind, "run": {"duration_s": dur, "seed": seed}})



def test_initial_state_is_an_equilibrium_with_the_initial_wind(plant):
    """At t = 0 the state derivatives vanish for the wind frozen at its initial value:
    severe turbulence (stationary filter start) and a gust already acting, at several points."""
    scen = [_scen({"kind": "dryden", "intensity": "severe", "seed": s}, vcas=v, alt=a)
            for s, (v, a) in enumerate([(300.0, 30000.0), (250.0, 25000.0), (220.0, 12000.0),
                                        (330.0, 20000.0)] * 4)]
    scen.append(_scen({"kind": "dryden+gust", "intensity": "severe", "seed": 3, "onset_s": 0.0,
                       "length_m": 9.0, "vertical": 0.0, "longitudinal": 1.0}))
    b = ScenarioBatch.from_scenarios(scen)
    S = prepare(b, plant, load_fdd())
    tp = S.tp
    ug0 = S.dry0[0] + discrete_gust(0.0, S.gust_onset, S.gust_rate, S.gust_amp_u)
    wg0 = (S.dry_c[6] * S.dry0[1] + S.dry_c[7] * S.dry0[2]
           + discrete_gust(0.0, S.gust_onset, S.gust_rate, S.gust_amp_w))
    assert np.abs(wg0).max() > 2.0 and np.abs(ug0).max() > 2.0  # a real initial wind
    zero = np.zeros(b.size)
    d = airframe_derivs(plant.aircraft, S.v0, S.alpha0, zero, tp.theta_rad, tp.h_m, tp.de_rad,
                        tp.thrust_n, b.mass_kg, b.xcg_frac_mac, ug0, wg0, zero)
    # forces over weight and angular acceleration: round-off, like the still-air trim
    assert np.abs(d[0]).max() / 9.81 < 1e-9 and np.abs(d[1] * S.v0).max() / 9.81 < 1e-9
    assert np.abs(d[2]).max() < 1e-9
    # the same state in still air is *not* an equilibrium: the test can fail
    d0 = airframe_derivs(plant.aircraft, S.v0, S.alpha0, zero, tp.theta_rad, tp.h_m, tp.de_rad,
                         tp.thrust_n, b.mass_kg, b.xcg_frac_mac, zero, zero, zero)
    assert np.abs(d0[2]).max() > 1e-3


def test_no_transient_at_the_start_of_severe_turbulence(plant):
    """2 000 runs in severe turbulence: the largest theta of the first second is no larger
    than that of a second in the middle of the run (the stationary turbulence starts with a
    gust step of up to ~4 sigma if the aircraft is trimmed in still air)."""
    n = 2000
    rng = np.random.default_rng(5)
    scen = [_scen({"kind": "dryden", "intensity": "severe", "seed": int(s)},
                  vcas=float(v), alt=float(a), dur=12.0, seed=int(s))
            for s, v, a in zip(rng.integers(0, 2**31, n), rng.uniform(250, 300, n),
                               rng.uniform(25000, 30000, n))]
    b = ScenarioBatch.from_scenarios(scen)
    fdd = load_fdd()
    out = {}
    for t0 in (0.0, 10.0):
        f = b.fault._replace(kind=np.ones(n, np.int64), amplitude_mm=np.zeros(n),
                             frequency_hz=np.full(n, 3.0), onset_s=np.full(n, t0))
        r = simulate(dataclasses.replace(b, fault=f), plant, fdd)
        out[t0] = r.max_theta_window  # max theta over [t0, t0 + 1 s] (a zero-amplitude OFC)
    assert not r.alarm.any()
    assert out[0.0].max() <= out[10.0].max()
    assert np.mean(out[0.0]) <= np.mean(out[10.0])


def test_cs25_design_gust_velocity():
    # CS-25.341(a)(5): U_ref 17.07 m/s EAS at sea level, 13.41 at 15 000 ft, 6.36 at 60 000 ft
    assert gust_reference_velocity(0.0) == pytest.approx(17.07, rel=1e-12)
    h = 15000.0 * FT_TO_M
    rho = isa(h)[2]
    want = 13.41 * np.sqrt(isa(0.0)[2] / rho)
    assert gust_reference_velocity(h) == pytest.approx(want, rel=1e-12)
    h2 = 37500.0 * FT_TO_M  # halfway between 15 000 and 60 000 ft
    assert gust_reference_velocity(h2) == pytest.approx(
        0.5 * (13.41 + 6.36) * np.sqrt(isa(0.0)[2] / isa(h2)[2]), rel=1e-12)
    # U_ds = U_ref F_g (H / 107)^(1/6)
    assert gust_design_velocity(0.0, 107.0, 1.0) == pytest.approx(17.07)
    assert gust_design_velocity(0.0, 9.0, 0.5) == pytest.approx(17.07 * 0.5 * (9 / 107) ** (1 / 6))


def test_one_minus_cosine_shape():
    # U = (U_ds/2)(1 - cos(pi s / H)), s = V (t - t_g) in [0, 2H]
    V, H, A, tg = 230.0, 50.0, 12.0, 1.0
    rate = V / (2 * H)
    t = np.linspace(0.0, 2.0, 2001)
    s = V * (t - tg)
    want = np.where((s >= 0) & (s <= 2 * H), 0.5 * A * (1 - np.cos(np.pi * s / H)), 0.0)
    np.testing.assert_allclose(discrete_gust(t, tg, rate, A), want, atol=1e-12)
    assert discrete_gust(tg + H / V, tg, rate, A) == pytest.approx(A)


def test_gust_is_seen_by_the_aircraft_and_backends_agree(plant):
    scen = [_scen({"kind": "gust", "onset_s": 3.0, "length_m": 60.0, "vertical": -1.0,
                   "longitudinal": 0.5}),
            _scen({"kind": "dryden+gust", "intensity": "moderate", "seed": 9, "onset_s": 2.0,
                   "length_m": 20.0, "vertical": 1.0}, vcas=250.0, alt=25000.0)]
    b = ScenarioBatch.from_scenarios(scen)
    fdd = load_fdd()
    rk = simulate(b, plant, fdd, history=[0, 1], backend="kernel")
    rn = simulate(b, plant, fdd, history=[0, 1], backend="numpy")
    np.testing.assert_allclose(rk.max_theta, rn.max_theta, rtol=1e-9)
    h = rk.histories[0]
    S = prepare(b, plant, fdd)
    u_ds = gust_design_velocity(S.tp.h_m[0], 60.0, 1.0)
    assert np.min(h.wg_ms) == pytest.approx(-u_ds, rel=1e-3)  # the full design gust
    assert np.max(h.ug_ms) == pytest.approx(0.5 * u_ds, rel=1e-3)
    assert np.all(h.wg_ms[h.t_s < 3.0] == 0.0)
    np.testing.assert_allclose(rk.histories[1].wg_ms, rn.histories[1].wg_ms, atol=1e-9)


@pytest.mark.parametrize("wind,key", [
    ({"kind": "gust", "onset_s": 1.0, "length_m": 8.0}, "wind.length_m"),
    ({"kind": "gust", "onset_s": 1.0, "length_m": 200.0}, "wind.length_m"),
    ({"kind": "gust", "onset_s": 1.0, "vertical": 1.5}, "wind.vertical"),
    ({"kind": "gust", "onset_s": 1.0, "vertical": 0.0}, "wind.vertical"),
    ({"kind": "gust", "onset_s": 30.0}, "wind.onset_s"),
    ({"kind": "gust", "onset_s": 1.0, "alleviation": 0.0}, "wind.alleviation"),
    ({"kind": "dryden+gust", "onset_s": 1.0}, "wind.intensity"),
])
def test_bad_gust_keys_name_the_key(wind, key):
    with pytest.raises((RangeError, Exception)) as e:
        _scen(wind)
    assert key in str(e.value)


def test_unknown_gust_key_did_you_mean():
    with pytest.raises(UnknownKeyError) as e:
        _scen({"kind": "gust", "onset_s": 1.0, "lenght_m": 50.0})
    assert "length_m" in str(e.value)
