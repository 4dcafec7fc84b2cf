"""The compiled kernel against the reference paths; determinism and batch independence."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clearance.simulation.engine import _finish, prepare, simulate
from clearance.simulation.reference import simulate_reference
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

FLIGHTS = [
    {"vcas_kt": 300.0, "altitude_ft": 30000.0, "mass_kg": 130000.0, "xcg_frac_mac": 0.30},
    {"vcas_kt": 230.0, "altitude_ft": 12000.0, "mass_kg": 105000.0, "xcg_frac_mac": 0.18},
    {"vcas_kt": 330.0, "altitude_ft": 20000.0, "mass_kg": 145000.0, "xcg_frac_mac": 0.34},
]
MANEUVERS = [
    {"kind": "level"},
    {"kind": "pitch_doublet", "start_s": 0.5, "amplitude": 0.4, "half_period_s": 1.0},
    {"kind": "pull_up", "start_s": 0.5, "amplitude": 0.5, "duration_s": 1.5},
    {"kind": "push_over", "start_s": 0.5, "amplitude": 0.4, "duration_s": 1.5},
    {"kind": "fpa_capture", "start_s": 0.5, "gamma_deg": 3.0},
    {"kind": "speed_change", "start_s": 0.5, "delta_vcas_kt": 15.0, "rate_kt_per_s": 3.0},
    {"kind": "turn", "start_s": 0.5, "bank_deg": 30.0, "duration_s": 3.0},
    {"kind": "profile", "t_s": [0.0, 1.0, 2.0, 3.0], "stick": [0.0, 0.6, -0.4, 0.0]},
]
FAULTS = [
    {"kind": "none"},
    {"kind": "liquid", "amplitude_mm": 2.0, "frequency_hz": 1.5, "onset_s": 1.5},
    {"kind": "solid", "amplitude_mm": 1.5, "frequency_hz": 7.0, "onset_s": 2.0},
    {"kind": "liquid", "amplitude_mm": 1.2, "frequency_hz": 0.5, "onset_s": 1.0,
     "phase_deg": 90.0},
]
WINDS = [{"kind": "none"}, {"kind": "dryden", "intensity": "light", "seed": 3},
         {"kind": "dryden", "intensity": "severe", "seed": 8}]


def mixed(n: int, duration: float = 6.0) -> list:
    out = []
    for i in range(n):
        d = {
            "flight": FLIGHTS[i % len(FLIGHTS)],
            "maneuver": MANEUVERS[i % len(MANEUVERS)],
            "fault": FAULTS[i % len(FAULTS)],
            "wind": WINDS[i % len(WINDS)],
            "errors": {"vcas_kt": 2.0 * (i % 3 - 1), "altitude_ft": 50.0 * (i % 2)},
            "run": {"duration_s": duration, "seed": 100 + i},
        }
        out.append(parse_scenario(d, source=f"mixed[{i}]"))
    return out




@pytest.fixture(scope="module")
def batch():
    return ScenarioBatch.from_scenarios(mixed(24))


ARRAYS = ("alarm", "t_detect_s", "identified", "t_identify_s", "id_bin", "frequency_hz",
          "max_theta", "max_theta_window", "theta_det", "diverged", "diverged_step")
DECISIONS = ("alarm", "identified", "id_bin", "diverged")


def _bytes(res, idx=None):
    return {k: np.asarray(getattr(res, k) if idx is None else getattr(res, k)[idx]).tobytes()
            for k in ARRAYS}


def test_kernel_equals_numpy_path(plant, fdd, batch):
    """Same equations, two executions: differences are transcendental-function round-off
    (numpy's SIMD libm vs glibc, ~1 ulp) carried through stable closed-loop dynamics; we
    require 1e-9 relative on θ (measured: ~1e-14) and identical decisions and event steps."""
    k = simulate(batch, plant, fdd, backend="kernel")
    n = simulate(batch, plant, fdd, backend="numpy")
    for name in DECISIONS:
        np.testing.assert_array_equal(getattr(k, name), getattr(n, name), err_msg=name)
    for name in ("t_detect_s", "t_identify_s"):
        np.testing.assert_array_equal(getattr(k, name), getattr(n, name), err_msg=name)
    np.testing.assert_allclose(k.max_theta, n.max_theta, rtol=1e-9)
    np.testing.assert_allclose(k.max_theta_window, n.max_theta_window, rtol=1e-9)
    assert k.alarm.any() and (~k.alarm).any() and k.identified.any()


def test_kernel_equals_solve_ivp_reference(plant, fdd):
    """Against per-scenario solve_ivp (RK45, rtol 1e-8) + Python FDD, same random numbers.

    The kernel's own errors are discretisation errors: explicit-midpoint actuator
    sub-steps (≤ 3e-4 mm on a saturated 50 mm slew, tests/models/test_actuator.py), Heun on
    the airframe (O(Ts²) ≈ 1e-4 relative for the 1–3 rad/s short period) and the hinge load
    held over 10 ms.  Residual errors of ~1e-4 mm against a θ of order 0.3–5 give θ errors
    of a few 1e-4 relative; we allow 3e-3 relative and one sample on the event times.
    """
    scen = ScenarioBatch.from_scenarios(mixed(10, duration=5.0))
    k = simulate(scen, plant, fdd)
    raw = simulate_reference(scen, plant, fdd)
    ref = _finish(scen, fdd, prepare(scen, plant, fdd), raw, np.zeros(0, np.int64))
    for name in DECISIONS:
        np.testing.assert_array_equal(getattr(k, name), getattr(ref, name), err_msg=name)
    np.testing.assert_allclose(k.max_theta, ref.max_theta, rtol=3e-3)
    for name in ("t_detect_s", "t_identify_s"):
        a, b = getattr(k, name), getattr(ref, name)
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        assert np.nanmax(np.abs(a - b), initial=0.0) <= 0.0100001, name


def test_determinism_bitwise(plant, fdd, batch):
    r1 = simulate(batch, plant, fdd, history=[3])
    r2 = simulate(batch, plant, fdd, history=[3])
    assert _bytes(r1) == _bytes(r2)
    for f in dataclasses.fields(r1.histories[3]):
        assert getattr(r1.histories[3], f.name).tobytes() == \
            getattr(r2.histories[3], f.name).tobytes()


def test_balanced_blocks_and_their_results(plant, fdd, batch):
    """A batch of fewer than two blocks per thread is split into balanced blocks (a multiple
    of the SIMD quantum, never larger than the block asked for), and the results do not
    change: the batch on 2 threads (balanced blocks), on 1 thread (one block) and in blocks of
    5 are bit for bit the same."""
    from clearance.simulation.kernel_driver import BLOCK_QUANTUM, balanced_block

    assert balanced_block(96, 64, 2) == 48  # 48 + 48 instead of 64 + 32
    assert balanced_block(130, 64, 2) == 64  # 65 per thread: not above the block asked for
    assert balanced_block(60, 64, 2) == 32
    assert balanced_block(256, 64, 2) == 64  # four blocks: as asked
    assert balanced_block(4096, 64, 2) == 64
    assert balanced_block(96, 64, 1) == 64  # one thread: as asked
    assert balanced_block(10, 3, 4) == 3  # never more than asked
    for B in range(1, 300, 7):
        for nt in (2, 3, 4):
            blk = balanced_block(B, 64, nt)
            assert 1 <= blk <= 64 and (blk == 64 or blk % BLOCK_QUANTUM == 0)
    two = simulate(batch, plant, fdd, threads=2)
    one = simulate(batch, plant, fdd, threads=1)
    five = simulate(batch, plant, fdd, threads=2, block=5)
    assert _bytes(two) == _bytes(one) == _bytes(five)


def test_batch_position_size_block_and_threads(plant, fdd, batch):
    """A scenario's result is bit-identical whatever batch it is in, its position, the batch
    size, the block size and the number of threads."""
    full = simulate(batch, plant, fdd)
    ref = _bytes(full)
    B = batch.size
    perm = np.random.default_rng(5).permutation(B)
    shuffled = simulate(batch.take(perm), plant, fdd, block=7)
    big = simulate(batch.take(np.r_[np.arange(B), np.arange(B)[::-1], np.arange(B)]), plant,
                   fdd, block=64, threads=2)
    one_thread = simulate(batch, plant, fdd, threads=1, block=3)
    for i in range(B):
        want = {k: np.asarray(getattr(full, k)[i]).tobytes() for k in ARRAYS}
        pos = int(np.flatnonzero(perm == i)[0])
        assert _bytes(shuffled, pos) == want
        assert _bytes(big, i) == want and _bytes(big, 2 * B - 1 - i) == want
        assert _bytes(one_thread, i) == want
    for i in (0, 5, 11):
        alone = simulate(batch.take([i]), plant, fdd)
        assert _bytes(alone, 0) == {k: np.asarray(getattr(full, k)[i]).tobytes()
                                    for k in ARRAYS}
    assert ref == _bytes(full)


def test_divergence_flagged_and_isolated(plant, fdd, batch):
    """A NaN injected into one scenario is reported with its step; the others are unchanged
    and the diverged one is never a fake 'no alarm'."""
    f = batch.fault
    amp = f.amplitude_mm.copy()
    kind = f.kind.copy()
    onset = f.onset_s.copy()
    j = 4  # a fault-free scenario of the mixed batch
    assert kind[j] == 0
    kind[j], amp[j], onset[j] = 1, np.nan, 2.0
    bad = dataclasses.replace(batch, fault=f._replace(kind=kind, amplitude_mm=amp,
                                                      onset_s=onset))
    for backend in ("kernel", "numpy"):
        clean = simulate(batch, plant, fdd, backend=backend)
        res = simulate(bad, plant, fdd, backend=backend)
        assert res.diverged[j] and res.diverged_step[j] == 201, backend
        assert res.alarm[j] and np.isinf(res.max_theta[j])
        assert res.summary(j)["diverged"] and res.summary(j)["diverged_at_s"] == \
            pytest.approx(2.01)
        others = np.arange(batch.size) != j
        for k in ARRAYS:
            np.testing.assert_array_equal(np.asarray(getattr(res, k))[others],
                                          np.asarray(getattr(clean, k))[others], err_msg=k)


def test_residual_library_recording(plant, fdd):
    """record_residuals keeps r(t) of every scenario: equal to the recorded history, to the
    numpy path (round-off), and zero after each scenario's end."""
    scen = mixed(8)
    scen[3] = parse_scenario({**scen[3].to_dict(), "run": {"duration_s": 3.0, "seed": 1}})
    b = ScenarioBatch.from_scenarios(scen)
    k = simulate(b, plant, fdd, record_residuals=True, history=[2, 3])
    n = simulate(b, plant, fdd, backend="numpy", record_residuals=True)
    assert k.residuals.shape == (8, 601)
    np.testing.assert_array_equal(k.residuals[2], k.histories[2].r_mm)
    np.testing.assert_array_equal(k.residuals[3, :301], k.histories[3].r_mm)
    assert not k.residuals[3, 301:].any()
    np.testing.assert_allclose(k.residuals, n.residuals, rtol=0, atol=1e-11)
    assert simulate(b, plant, fdd).residuals is None


def test_rod_recording(plant, fdd):
    """record_rod keeps the measured rod position y(t) beside r and r_id: the recorded
    history's y (step 0 included), the numpy path's (round-off), zero after each scenario's
    end; it changes neither r, r_id nor a decision; and it needs record_residuals."""
    from clearance.errors import SimulationError

    scen = mixed(6)
    scen[3] = parse_scenario({**scen[3].to_dict(), "run": {"duration_s": 3.0, "seed": 1}})
    b = ScenarioBatch.from_scenarios(scen)
    k = simulate(b, plant, fdd, record_residuals=True, record_rod=True, history=[2, 3])
    n = simulate(b, plant, fdd, backend="numpy", record_residuals=True, record_rod=True)
    plain = simulate(b, plant, fdd, record_residuals=True)
    assert k.rod_measured.shape == (6, 601) and plain.rod_measured is None
    np.testing.assert_array_equal(k.rod_measured[2], k.histories[2].y_mm)
    np.testing.assert_array_equal(k.rod_measured[3, :301], k.histories[3].y_mm)
    assert not k.rod_measured[3, 301:].any() and k.rod_measured[3, :301].all()
    np.testing.assert_allclose(k.rod_measured, n.rod_measured, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(k.residuals, plain.residuals)
    np.testing.assert_array_equal(k.residuals_id, plain.residuals_id)
    np.testing.assert_array_equal(k.id_bin, plain.id_bin)
    with pytest.raises(SimulationError, match="record_residuals"):
        simulate(b, plant, fdd, record_rod=True)


def test_open_loop_kernel_equals_numpy_path(plant, fdd, batch):
    """Open-loop mode (actuator and FDD, u = x_trim + gain·stick, the load condition at trim
    with the gusts): kernel and numpy path agree as in closed loop (1e-9 on θ, identical
    decisions and event steps); the rod command follows the stick exactly; the aircraft
    stays at trim; and a scenario's result does not depend on its batch."""
    from clearance.simulation.engine import OPEN_LOOP_GAIN_MM

    hist = [1, 7, 9]
    k = simulate(batch, plant, fdd, mode="open_loop", history=hist)
    n = simulate(batch, plant, fdd, mode="open_loop", backend="numpy", history=hist)
    for name in DECISIONS:
        np.testing.assert_array_equal(getattr(k, name), getattr(n, name), err_msg=name)
    for name in ("t_detect_s", "t_identify_s"):
        np.testing.assert_array_equal(getattr(k, name), getattr(n, name), err_msg=name)
    np.testing.assert_allclose(k.max_theta, n.max_theta, rtol=1e-9)
    assert k.alarm.any() and (~k.alarm).any() and k.identified.any()
    for i in hist:
        h = k.histories[i]
        T = len(h.t_s) - 1
        x0 = h.x_mm[0]
        want = np.clip(x0 + OPEN_LOOP_GAIN_MM * h.stick[:T], plant.actuator.rod_min_mm,
                       plant.actuator.rod_max_mm)
        np.testing.assert_array_equal(h.u_mm[:T], want)
        assert np.ptp(h.v_tas_ms) == 0.0 and np.ptp(h.h_m) == 0.0
        np.testing.assert_allclose(h.r_mm, n.histories[i].r_mm, rtol=1e-9, atol=1e-12)
    # batch independence: the reversed batch gives the same bytes per scenario
    idx = np.arange(batch.size)[::-1]
    kr = simulate(batch.take(idx), plant, fdd, mode="open_loop")
    for name in ARRAYS:
        np.testing.assert_array_equal(np.asarray(getattr(kr, name))[::-1],
                                      np.asarray(getattr(k, name)), err_msg=name)
    # the open loop differs from the closed loop (the aircraft is not flown)
    c = simulate(batch, plant, fdd)
    assert not np.array_equal(c.max_theta, k.max_theta)


@pytest.mark.parametrize("rule", ["paper", "selective"])
def test_identification_rules_kernel_equals_numpy(plant, fdd, batch, rule):
    """Both identification rules (the selective one with a low A_id: identifications in
    several bins, also from turbulence and manoeuvres): the kernel's decisions are the numpy
    path's."""
    p = fdd._replace(identification=rule, a_id_mm=0.3 if rule == "selective" else fdd.a_id_mm)
    k = simulate(batch, plant, p, backend="kernel")
    n = simulate(batch, plant, p, backend="numpy")
    for name in DECISIONS + ("t_identify_s",):
        np.testing.assert_array_equal(getattr(k, name), getattr(n, name), err_msg=name)
    np.testing.assert_array_equal(k.frequency_correct, n.frequency_correct)
    assert k.identified.any()
    assert rule == "paper" or len(set(k.id_bin[k.identified].tolist())) >= 2
