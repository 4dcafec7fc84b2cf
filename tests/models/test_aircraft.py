"""RCAM-based aircraft model: configuration, trim over Pi, envelope, control law, numba."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from scipy.stats import qmc

from clearance.errors import ConfigError, FlightPointError
from clearance.models.aircraft import (
    FCS_STATE_SIZE,
    AircraftParams,
    G,
    airframe_derivs,
    check_flight_point,
    envelope_margin,
    fcs_initial_state,
    fcs_step,
    hinge_condition,
    load_aircraft,
    load_envelope,
    thrust_limits,
    trim,
)
from clearance.models.atmosphere import isa, tas_to_cas
from clearance.models.turbulence import dryden_coefficients, dryden_step

P = load_aircraft()
ENV = load_envelope()
DT = 0.01
K_ACT = 14.0  # first-order actuator standing in for the real one [1/s]


def sobol_points(n: int, seed: int) -> np.ndarray:
    """Sobol sample of the box, keeping the points inside Pi (below the Mach limit)."""
    lo = np.array([ENV.vcas_min_kt, ENV.altitude_min_ft, ENV.mass_min_kg, ENV.xcg_min_frac_mac])
    hi = np.array([ENV.vcas_max_kt, ENV.altitude_max_ft, ENV.mass_max_kg, ENV.xcg_max_frac_mac])
    x = lo + qmc.Sobol(4, seed=seed).random(n) * (hi - lo)
    return x[envelope_margin(ENV, *x.T) <= 0.0]


def corner_points() -> np.ndarray:
    """Box corners below the Mach limit and points on the Mach limit (the hard cases)."""
    pts = []
    for v in (ENV.vcas_min_kt, ENV.vcas_max_kt):
        for a in (ENV.altitude_min_ft, ENV.altitude_max_ft):
            for m in (ENV.mass_min_kg, ENV.mass_max_kg):
                for x in (ENV.xcg_min_frac_mac, ENV.xcg_max_frac_mac):
                    pts.append((v, a, m, x))
    pts = np.array(pts)
    pts = pts[envelope_margin(ENV, *pts.T) <= 0.0]
    vs = np.linspace(ENV.vcas_min_kt, ENV.vcas_max_kt, 14001)
    extra = []
    for a in (30000.0, 34000.0, ENV.altitude_max_ft):
        v_lim = vs[envelope_margin(ENV, vs, a, ENV.mass_min_kg, ENV.xcg_min_frac_mac) <= 0].max()
        for m in (ENV.mass_min_kg, ENV.mass_max_kg):
            for x in (ENV.xcg_min_frac_mac, ENV.xcg_max_frac_mac):
                extra.append((v_lim, a, m, x))
    return np.vstack([pts, np.array(extra)])


# --------------------------------------------------------------------------------------------
# configuration
# --------------------------------------------------------------------------------------------


def test_load_defaults_are_rcam():
    assert isinstance(P, AircraftParams)
    assert P.mass_ref_kg == 120000.0 and P.mac_m == 6.6 and P.wing_area_m2 == 260.0
    assert P.tail_area_m2 == 64.0 and P.tail_arm_m == 24.8 and P.iyy_per_mass_m2 == 64.0
    assert np.degrees(P.alpha_l0_rad) == pytest.approx(-11.5)
    assert np.degrees(P.de_min_rad) == pytest.approx(-25.0)
    assert np.degrees(P.de_max_rad) == pytest.approx(10.0)
    assert all(isinstance(v, float) for v in P)
    assert ENV.mach_max == 0.82


def test_unknown_keys_raise(tmp_path):
    from clearance.config import default_config_path

    text = default_config_path("aircraft.toml").read_text()
    bad = tmp_path / "aircraft.toml"
    bad.write_text(text.replace("[geometry]\n", "[geometry]\nwing_span_m = 44.8\n"))
    with pytest.raises(ConfigError, match="wing_span_m"):
        load_aircraft(bad)
    bad.write_text(text + "\n[gear]\nx = 1.0\n")
    with pytest.raises(ConfigError, match="gear"):
        load_aircraft(bad)
    env_text = default_config_path("envelope.toml").read_text()
    bad_env = tmp_path / "envelope.toml"
    bad_env.write_text(env_text.replace("mach_max", "mach_mo"))
    with pytest.raises(ConfigError, match="mach_mo"):
        load_envelope(bad_env)


def test_every_toml_number_has_a_comment():
    from clearance.config import default_config_path

    for name in ("aircraft.toml", "envelope.toml"):
        for line in default_config_path(name).read_text().splitlines():
            s = line.strip()
            if "=" in s and not s.startswith("#"):
                assert "#" in s, f"{name}: no origin comment on {s!r}"


# --------------------------------------------------------------------------------------------
# airframe
# --------------------------------------------------------------------------------------------


def _derivs_at(tp, **kw):
    z = np.zeros_like(tp.v_tas_ms)
    args = dict(
        V=tp.v_tas_ms, alpha=tp.alpha_rad, q=z, theta=tp.theta_rad, h=tp.h_m, de=tp.de_rad,
        thrust=tp.thrust_n, mass=tp.mass_kg, xcg=tp.xcg_frac_mac, ug=z, wg=z, phi=z,
    )  # fmt: skip
    args.update(kw)
    return airframe_derivs(P, **args)


def test_sign_conventions():
    tp = trim(P, ENV, 280.0, 25000.0, 120000.0, 0.25)
    d0 = _derivs_at(tp)
    # trailing-edge-down elevator: nose-down pitch acceleration
    assert _derivs_at(tp, de=tp.de_rad + 0.01)[2] < d0[2]
    # updraft raises the aerodynamic angle of attack: more lift, more load factor
    assert _derivs_at(tp, wg=np.array([2.0]))[5] > d0[5]
    # headwind gust raises airspeed: more drag -> deceleration; more lift
    up = _derivs_at(tp, ug=np.array([2.0]))
    assert up[0] < d0[0] and up[5] > d0[5]
    # more thrust: acceleration and (thrust below the CG) nose-up
    dt_ = _derivs_at(tp, thrust=tp.thrust_n + 1e4)
    assert dt_[0] > d0[0] and dt_[2] > d0[2]
    # aft CG: nose-up moment from the lift ahead of it
    assert _derivs_at(tp, xcg=np.array([0.30]))[2] > d0[2]
    # level flight: nz = cos(theta) (specific force along body -z)
    assert d0[5] == pytest.approx(np.cos(tp.theta_rad), abs=1e-12)
    # steady coordinated turn: theta_dot = q cos(phi) - g/V sin(phi)^2 cos(theta)
    phi = np.radians(30.0)
    qt = G / tp.v_tas_ms * np.sin(phi) ** 2 * np.cos(tp.theta_rad) / np.cos(phi)
    assert _derivs_at(tp, q=qt, phi=np.array([phi]))[3] == pytest.approx(0.0, abs=1e-15)


def test_hinge_condition_at_trim():
    tp = trim(P, ENV, [220.0, 330.0], [12000.0, 20000.0], [110000.0, 140000.0], [0.2, 0.3])
    z = np.zeros(2)
    qbar, a_t = hinge_condition(P, tp.v_tas_ms, tp.alpha_rad, z, tp.h_m, z, z)
    assert np.allclose(qbar, tp.qbar_pa, rtol=1e-14)
    eps = P.downwash_gradient * (tp.alpha_rad - P.alpha_l0_rad)
    assert np.allclose(a_t, tp.alpha_rad - eps, rtol=0, atol=1e-15)
    # pitch rate adds 1.3 q lt / V, an updraft raises it
    q = np.full(2, 0.05)
    _, a_q = hinge_condition(P, tp.v_tas_ms, tp.alpha_rad, q, tp.h_m, z, z)
    assert np.allclose(a_q - a_t, 1.3 * 0.05 * P.tail_arm_m / tp.v_tas_ms)
    _, a_w = hinge_condition(P, tp.v_tas_ms, tp.alpha_rad, z, tp.h_m, z, z + 3.0)
    assert np.all(a_w > a_t)


# --------------------------------------------------------------------------------------------
# trim and envelope
# --------------------------------------------------------------------------------------------


def test_trim_over_sobol_sample_of_pi():
    """Residual derivatives at trim are below 1e-9 (forces / weight, moment / (qbar S cbar))."""
    pts = np.vstack([sobol_points(1024, seed=7), corner_points()])
    tp = trim(P, ENV, *pts.T)
    assert tp.v_tas_ms.shape == (len(pts),)
    dV, dalpha, dq, dtheta, dh, nz = _derivs_at(tp)
    qsc = tp.qbar_pa * P.wing_area_m2 * P.mac_m
    iyy = P.iyy_per_mass_m2 * tp.mass_kg
    assert np.max(np.abs(dV) / G) < 1e-9
    assert np.max(np.abs(dalpha) * tp.v_tas_ms / G) < 1e-9
    assert np.max(np.abs(dq) * iyy / qsc) < 1e-9
    assert np.max(np.abs(dtheta)) == 0.0
    assert np.max(np.abs(dh)) < 1e-9
    # the trim lies inside the physical limits
    t_min, t_max = thrust_limits(P, tp.h_m)
    assert np.all((tp.thrust_n > t_min) & (tp.thrust_n < t_max))
    assert np.all((tp.de_rad > P.de_min_rad) & (tp.de_rad < P.de_max_rad))
    assert np.all(tp.alpha_rad < P.alpha_stall_rad - P.alpha_margin_rad)
    assert np.all(tp.mach <= ENV.mach_max * (1 + 1e-9))
    assert np.allclose(tas_to_cas(tp.v_tas_ms, tp.h_m), tp.vcas_ms, rtol=1e-12)


def test_points_outside_pi_are_rejected():
    good = (280.0, 25000.0, 120000.0, 0.25)
    with pytest.raises(FlightPointError, match=r"flight point 0 .*outside the envelope: vcas"):
        trim(P, ENV, 345.0, 25000.0, 120000.0, 0.25)
    with pytest.raises(FlightPointError, match=r"outside the envelope: altitude"):
        trim(P, ENV, 280.0, 40000.0, 120000.0, 0.25)
    with pytest.raises(FlightPointError, match=r"outside the envelope: mass"):
        trim(P, ENV, 280.0, 25000.0, 90000.0, 0.25)
    with pytest.raises(FlightPointError, match=r"outside the envelope: xcg"):
        trim(P, ENV, 280.0, 25000.0, 120000.0, 0.40)
    # 340 kt at 39 000 ft is inside the box but above M_MO
    v = [good[0], good[0], 340.0]
    with pytest.raises(FlightPointError, match=r"flight point 2 .*Mach limit") as exc:
        trim(P, ENV, v, [25000.0, 25000.0, 39000.0], 120000.0, 0.25)
    assert "\n" not in str(exc.value)
    with pytest.raises(FlightPointError, match=r"1 more"):
        check_flight_point(ENV, [345.0, 350.0], 25000.0, 120000.0, 0.25)
    check_flight_point(ENV, *good)  # no error


def test_trim_infeasibility_reasons():
    pt = (300.0, 20000.0, 140000.0, 0.2)
    with pytest.raises(FlightPointError, match="stall margin"):
        trim(P._replace(alpha_stall_rad=0.0, alpha_margin_rad=0.3), ENV, *pt)
    with pytest.raises(FlightPointError, match="elevator .* beyond its stops"):
        trim(P._replace(de_min_rad=-0.01), ENV, *pt)
    with pytest.raises(FlightPointError, match="thrust .* beyond the maximum"):
        trim(P._replace(throttle_max_rad=0.02), ENV, *pt)


def test_envelope_margin():
    inside = sobol_points(256, seed=3)
    assert np.all(envelope_margin(ENV, *inside.T) <= 0.0)
    outside = np.array(
        [
            [199.0, 20000.0, 120000.0, 0.25],
            [341.0, 20000.0, 120000.0, 0.25],
            [250.0, 9000.0, 120000.0, 0.25],
            [250.0, 20000.0, 151000.0, 0.25],
            [250.0, 20000.0, 120000.0, 0.14],
            [340.0, 39000.0, 120000.0, 0.25],  # Mach limit only
        ]
    )
    m = envelope_margin(ENV, *outside.T)
    assert np.all(m > 0.0)
    for p in outside:
        with pytest.raises(FlightPointError):
            check_flight_point(ENV, *p)
    # continuity: the margin of a point just inside is just below zero
    assert -1e-3 < envelope_margin(ENV, 339.99, 20000.0, 120000.0, 0.25)[0] <= 0.0


# --------------------------------------------------------------------------------------------
# closed loop
# --------------------------------------------------------------------------------------------


def simulate(tp, n_steps, stick=0.0, fpa_mode=0.0, gamma_cmd=0.0, phi=0.0, dvcas=0.0,
             x0_offset=(0.0, 0.0, 0.0, 0.0), record_every=100):  # fmt: skip
    """Closed loop: RK2 (Heun) at DT, FCS sampled each step, first-order actuator (14 1/s)."""
    B = tp.v_tas_ms.size
    z = np.zeros(B)
    V = tp.v_tas_ms + x0_offset[0]
    alpha = tp.alpha_rad + x0_offset[1]
    q = z + x0_offset[2]
    theta = tp.theta_rad + x0_offset[3]
    h = tp.h_m.copy()
    act = tp.de_rad.copy()
    fcs = fcs_initial_state(P, tp)
    thrust = tp.thrust_n.copy()
    args = (tp.mass_kg, tp.xcg_frac_mac, z, z, z + phi)
    hist = []
    for n in range(n_steps):
        s_now = stick(n * DT) if callable(stick) else stick
        k1 = airframe_derivs(P, V, alpha, q, theta, h, act, thrust, *args)
        nz = k1[5]
        vcas = tas_to_cas(V, h)
        fcs, de_cmd, thrust = fcs_step(
            P, fcs, tp.de_rad, tp.thrust_n, tp.vcas_ms, tp.qbar_pa, V, alpha, q, theta, h, nz,
            vcas, z + s_now, z + fpa_mode, z + gamma_cmd, z + phi, z + dvcas, DT,
        )  # fmt: skip
        s0 = (V, alpha, q, theta, h, act)
        d1 = k1[:5] + (K_ACT * (de_cmd - act),)
        sp = tuple(s + DT * d for s, d in zip(s0, d1))
        k2 = airframe_derivs(P, *sp, thrust, *args)
        d2 = k2[:5] + (K_ACT * (de_cmd - sp[5]),)
        V, alpha, q, theta, h, act = (s + 0.5 * DT * (a + b) for s, a, b in zip(s0, d1, d2))
        if n % record_every == 0 or n == n_steps - 1:
            hist.append((n * DT, V, alpha, q, theta, h, nz, de_cmd, thrust, vcas))
    return hist


def test_closed_loop_level_flight_stable_over_pi():
    """60 s of level flight from a disturbed trim: no divergence, back near trim."""
    tp = trim(P, ENV, *np.vstack([sobol_points(32, seed=11), corner_points()[::3]]).T)
    hist = simulate(tp, 6000, x0_offset=(2.0, 0.01, 0.02, 0.0))
    arr = {k: np.array([h[i] for h in hist]) for i, k in enumerate(
        ("t", "V", "alpha", "q", "theta", "h", "nz", "de", "thrust", "vcas"))}  # fmt: skip
    for k, v in arr.items():
        assert np.all(np.isfinite(v)), k
    # bounded everywhere along the way
    assert np.max(np.abs(arr["alpha"] - tp.alpha_rad)) < np.radians(2.0)
    assert np.max(np.abs(arr["nz"] - np.cos(arr["theta"]))) < 0.5
    assert np.max(np.abs(arr["vcas"] - tp.vcas_ms)) < 5.0
    # at the end: back at the trim speed, steady, near the trim attitude
    assert np.max(np.abs(arr["vcas"][-1] - tp.vcas_ms)) < 0.3
    assert np.max(np.abs(arr["q"][-10:])) < np.radians(0.02)
    assert np.max(np.abs(arr["nz"][-1] - np.cos(arr["theta"][-1]))) < 2e-3
    assert np.max(np.abs(arr["alpha"][-1] - tp.alpha_rad)) < np.radians(0.3)
    assert np.max(np.abs(arr["theta"][-1] - tp.theta_rad)) < np.radians(1.5)
    assert np.max(np.abs(arr["de"][-1] - tp.de_rad)) < np.radians(0.5)


def test_pull_up_reaches_commanded_load_factor():
    """Stick step 0.4 (=> +0.6 g): Delta nz (above the attitude-compensated 1 g) within 10 %."""
    tp = trim(P, ENV, *np.vstack([sobol_points(16, seed=5), corner_points()[::4]]).T)
    stick = 0.4
    hist = simulate(tp, 800, stick=lambda t: stick if t >= 1.0 else 0.0, record_every=10)
    t = np.array([h[0] for h in hist])
    dnz = np.array([h[6] - np.cos(h[4]) for h in hist])
    target = stick * P.fcs_stick_pull_g
    late = (t >= 6.0) & (t <= 8.0)
    assert np.all(np.abs(dnz[late] / target - 1.0) < 0.10)
    # elevator rate stays moderate (prefiltered demand): below 20 deg/s
    de = np.array([h[7] for h in hist])
    assert np.max(np.abs(np.diff(de, axis=0))) / (10 * DT) < np.radians(20.0)


def test_flight_path_mode_and_turn_and_speed_change():
    tp = trim(P, ENV, [230.0, 300.0, 260.0], [15000.0, 24000.0, 36000.0],
              [110000.0, 145000.0, 130000.0], [0.2, 0.33, 0.25])  # fmt: skip
    # flight-path-angle capture (+2 deg), stick ignored
    hist = simulate(tp, 4000, stick=1.0, fpa_mode=1.0, gamma_cmd=np.radians(2.0))
    _, V, alpha, q, theta, h, *_ = hist[-1]
    assert np.all(np.abs(np.degrees(theta - alpha) - 2.0) < 0.1)
    # 30 deg coordinated turn: nz -> about 1/cos(phi), altitude held to a few m/s
    phi = np.radians(30.0)
    hist = simulate(tp, 3000, phi=phi)
    t0, _, _, _, _, h0, *_ = hist[5]
    t1, _, _, _, th1, h1, nz1, *_ = hist[-1]
    assert np.all(np.abs(nz1 - np.cos(th1) / np.cos(phi)) < 0.02)
    assert np.all(np.abs(h1 - h0) / (t1 - t0) < 3.0)
    # speed target offset +5 m/s reached within 1 m/s after 60 s
    hist = simulate(tp, 6000, dvcas=5.0)
    assert np.all(np.abs(hist[-1][9] - tp.vcas_ms - 5.0) < 1.0)


def test_commands_respect_limits():
    tp = trim(P, ENV, [210.0, 330.0], [38000.0, 12000.0], [150000.0, 100000.0], [0.35, 0.15])
    state = fcs_initial_state(P, tp)
    assert len(state) == FCS_STATE_SIZE
    z = np.zeros(2)
    for nz in (-5.0, 8.0):  # absurd measured load factors saturate the elevator
        st = state
        for _ in range(500):
            st, de, thr = fcs_step(
                P, st, tp.de_rad, tp.thrust_n, tp.vcas_ms, tp.qbar_pa, tp.v_tas_ms,
                tp.alpha_rad, z, tp.theta_rad, tp.h_m, z + nz, tp.vcas_ms - 20.0, z, z, z, z, z,
                DT,
            )  # fmt: skip
            assert np.all((de >= P.de_min_rad) & (de <= P.de_max_rad))
            t_min, t_max = thrust_limits(P, tp.h_m)
            assert np.all((thr >= t_min - 1e-6) & (thr <= t_max + 1e-6))
        # anti-windup: the command comes off the stop at once when the error vanishes
        st2, de2, _ = fcs_step(
            P, st, tp.de_rad, tp.thrust_n, tp.vcas_ms, tp.qbar_pa, tp.v_tas_ms, tp.alpha_rad, z,
            tp.theta_rad, tp.h_m, np.cos(tp.theta_rad), tp.vcas_ms, z, z, z, z, z, DT,
        )  # fmt: skip
        assert np.all((de2 > P.de_min_rad) & (de2 < P.de_max_rad))
        # the integrator stopped where the command reached the stop (it did not wind up)
        assert np.all(np.abs(st[1]) <= P.de_max_rad - P.de_min_rad)


# --------------------------------------------------------------------------------------------
# numba
# --------------------------------------------------------------------------------------------


def test_numba_scalar_kernels_match_numpy():
    """airframe_derivs, fcs_step and dryden_step compiled on scalars == numpy on arrays."""
    d_nb = numba.njit(airframe_derivs)
    f_nb = numba.njit(fcs_step)
    w_nb = numba.njit(dryden_step)
    rng = np.random.default_rng(2)
    tp = trim(P, ENV, *sobol_points(8, seed=2).T)
    B = tp.v_tas_ms.size
    V = tp.v_tas_ms + rng.normal(0, 3, B)
    alpha = tp.alpha_rad + rng.normal(0, 0.02, B)
    q = rng.normal(0, 0.05, B)
    theta = tp.theta_rad + rng.normal(0, 0.05, B)
    de = tp.de_rad + rng.normal(0, 0.02, B)
    ug, wg, phi = rng.normal(0, 2, B), rng.normal(0, 2, B), rng.uniform(-0.6, 0.6, B)
    ref = airframe_derivs(P, V, alpha, q, theta, tp.h_m, de, tp.thrust_n, tp.mass_kg,
                          tp.xcg_frac_mac, ug, wg, phi)  # fmt: skip
    state = tuple(s + rng.normal(0, 0.01, B) for s in fcs_initial_state(P, tp))
    stick, mode = rng.uniform(-1, 1, B), (rng.uniform(size=B) > 0.5) * 1.0
    gcmd, dv = rng.uniform(-0.05, 0.05, B), rng.uniform(-5, 5, B)
    vcas = tas_to_cas(V, tp.h_m)
    fref = fcs_step(P, state, tp.de_rad, tp.thrust_n, tp.vcas_ms, tp.qbar_pa, V, alpha, q, theta,
                    tp.h_m, ref[5], vcas, stick, mode, gcmd, phi, dv, DT)  # fmt: skip
    coeffs = dryden_coefficients(tp.v_tas_ms, tp.h_m, np.arange(B) % 4, DT)
    wstate = tuple(rng.normal(0, 1, B) for _ in range(3))
    nu, nw = rng.normal(size=B), rng.normal(size=B)
    wref = dryden_step(wstate, coeffs, nu, nw)
    for i in range(B):
        got = d_nb(P, V[i], alpha[i], q[i], theta[i], tp.h_m[i], de[i], tp.thrust_n[i],
                   tp.mass_kg[i], tp.xcg_frac_mac[i], ug[i], wg[i], phi[i])  # fmt: skip
        np.testing.assert_allclose(got, [r[i] for r in ref], rtol=1e-12, atol=1e-13)
        st_i = tuple(float(s[i]) for s in state)
        new, dc, thr = f_nb(P, st_i, tp.de_rad[i], tp.thrust_n[i], tp.vcas_ms[i], tp.qbar_pa[i],
                            V[i], alpha[i], q[i], theta[i], tp.h_m[i], ref[5][i], vcas[i],
                            stick[i], mode[i], gcmd[i], phi[i], dv[i], DT)  # fmt: skip
        np.testing.assert_allclose(new, [s[i] for s in fref[0]], rtol=1e-12, atol=1e-12)
        assert dc == pytest.approx(fref[1][i], rel=1e-12, abs=1e-14)
        assert thr == pytest.approx(fref[2][i], rel=1e-12)
        c_i = tuple(float(c[i]) for c in coeffs[:8])
        ws, u_i, w_i = w_nb(tuple(float(s[i]) for s in wstate), c_i, nu[i], nw[i])
        np.testing.assert_allclose(ws, [s[i] for s in wref[0]], rtol=1e-14)
        assert (u_i, w_i) == pytest.approx((wref[1][i], wref[2][i]), rel=1e-14)
    # isa is compiled inside too (used by the airframe): sanity
    assert isa(0.0)[2] == pytest.approx(1.225, rel=1e-6)
