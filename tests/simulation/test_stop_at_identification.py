"""Runs that end at their identification (``stop_at_identification``): what the ϑ_det and
frequency-error criteria run.  Their values must be those of the whole runs; the runs must
really be shorter; the three execution paths, batch positions and block sizes agree."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clearance.errors import ConfigError, SimulationError
from clearance.simulation.engine import _finish, prepare, simulate
from clearance.simulation.reference import simulate_reference
from clearance.simulation.scenario import ScenarioBatch, parse_scenario
from tests.simulation.test_kernel import mixed

#: what eq. (21) and the frequency error read: complete at the identification
DECISION = ("alarm", "t_detect_s", "identified", "t_identify_s", "id_bin", "frequency_hz",
            "theta_det", "frequency_correct", "false_identification")


def _stopping(batch: ScenarioBatch, every: int = 1) -> ScenarioBatch:
    stop = np.zeros(batch.size, bool)
    stop[::every] = True
    return dataclasses.replace(batch, stop_at_identification=stop)


@pytest.fixture(scope="module")
def long_batch():
    """The mixed batch of test_kernel (fault-free and faulty, manoeuvres, turbulence), 10 s
    runs: the faulty ones identified well before their end."""
    return ScenarioBatch.from_scenarios(mixed(24, duration=10.0))


def test_decisions_equal_whole_runs_and_runs_end(plant, fdd, long_batch):
    """Every value of eq. (21) and the frequency error is the whole run's, bit for bit; an
    identified run (after its onset) ends at t_id, all others run to their end; the fault-free
    runs are untouched (max θ too)."""
    whole = simulate(long_batch, plant, fdd)
    stop = simulate(_stopping(long_batch), plant, fdd)
    for k in DECISION:
        np.testing.assert_array_equal(np.asarray(getattr(stop, k)),
                                      np.asarray(getattr(whole, k)), err_msg=k)
    ended = stop.identified & ~stop.false_identification
    assert ended.sum() >= 4
    np.testing.assert_array_equal(stop.duration_s[ended], stop.t_identify_s[ended])
    assert (stop.duration_s[ended] < whole.duration_s[ended]).all()
    np.testing.assert_array_equal(stop.duration_s[~ended], whole.duration_s[~ended])
    free = ~np.isfinite(whole.t_fault_s)
    np.testing.assert_array_equal(stop.max_theta[free], whole.max_theta[free])
    # the summary's ϑ is the whole run's
    for i in np.flatnonzero(ended):
        assert stop.summary(i)["normalized_detection_time"] == \
            whole.summary(i)["normalized_detection_time"]


def test_history_ends_at_identification(plant, fdd, long_batch):
    """A recorded history of a stopped run covers [0, t_id] and equals the whole run's
    there."""
    whole = simulate(long_batch, plant, fdd, history=range(long_batch.size))
    stop = simulate(_stopping(long_batch), plant, fdd, history=range(long_batch.size))
    i = int(np.flatnonzero(stop.identified & ~stop.false_identification)[0])
    h, w = stop.histories[i], whole.histories[i]
    n = len(h.t_s)
    assert h.t_s[-1] == pytest.approx(stop.t_identify_s[i]) and n < len(w.t_s)
    np.testing.assert_array_equal(h.r_mm, w.r_mm[:n])
    np.testing.assert_array_equal(h.theta, w.theta[:n])


def test_kernel_numpy_and_reference_agree(plant, fdd, long_batch):
    """The kernel, the numpy path and the scalar solve_ivp reference end the same runs at the
    same step (the reference within its usual one-sample event tolerance, here exact on
    the decisions)."""
    b = _stopping(long_batch.take(np.arange(12)))
    k = simulate(b, plant, fdd)
    n = simulate(b, plant, fdd, backend="numpy")
    for name in DECISION + ("duration_s", "diverged"):
        np.testing.assert_array_equal(np.asarray(getattr(k, name)),
                                      np.asarray(getattr(n, name)), err_msg=name)
    np.testing.assert_allclose(k.max_theta, n.max_theta, rtol=1e-9)
    raw = simulate_reference(b, plant, fdd)
    ref = _finish(b, fdd, prepare(b, plant, fdd), raw, np.zeros(0, np.int64))
    for name in ("identified", "id_bin", "alarm"):
        np.testing.assert_array_equal(getattr(k, name), getattr(ref, name), err_msg=name)
    assert np.nanmax(np.abs(k.duration_s - ref.duration_s)) <= 0.0100001


def test_independent_of_batch_and_block(plant, fdd, long_batch):
    """Stopping and whole runs mixed in one batch: each scenario's result is bit-identical
    whatever its neighbours, its position and the block size (a block ends early only when
    all its runs have ended)."""
    b = _stopping(long_batch, every=2)
    ref = simulate(b, plant, fdd)
    perm = np.random.default_rng(3).permutation(b.size)
    for res, idx in ((simulate(b.take(perm), plant, fdd, block=5), perm),
                     (simulate(b.take(perm), plant, fdd, block=64, threads=1), perm)):
        for name in DECISION + ("duration_s", "max_theta", "max_theta_window"):
            np.testing.assert_array_equal(np.asarray(getattr(res, name)),
                                          np.asarray(getattr(ref, name))[idx], err_msg=name)


def test_false_identification_runs_on(plant, fdd):
    """An identification before the onset (a false one) does not end the run: its summary
    still gives the run length, never a negative ϑ."""
    s = mixed(2, duration=10.0)[1]  # a liquid 1.5 Hz OFC at 1.5 s
    d = s.to_dict()
    d["fault"] = {**d["fault"], "onset_s": 9.0}
    d["run"] = {**d["run"], "stop_at_identification": True}
    low = fdd._replace(a_id_mm=0.05, threshold=0.01)  # identifies turbulence/noise early
    b = ScenarioBatch.from_scenarios([parse_scenario(d)])
    res = simulate(b, plant, low)
    assert res.false_identification[0]
    assert res.duration_s[0] == pytest.approx(10.0)
    assert res.summary(0)["normalized_detection_time"] > 0


def test_scenario_key_and_errors(plant, fdd):
    """``[run] stop_at_identification`` parses, round-trips through to_dict and must be a
    boolean; residual recording refuses stopping runs."""
    d = mixed(2, duration=6.0)[1].to_dict()
    d["run"] = {**d["run"], "stop_at_identification": True}
    s = parse_scenario(d)
    assert parse_scenario(s.to_dict()).run.get("stop_at_identification") is True
    assert ScenarioBatch.from_scenarios([s]).stop_at_identification.tolist() == [True]
    d["run"]["stop_at_identification"] = "yes"
    with pytest.raises(ConfigError, match="run.stop_at_identification"):
        parse_scenario(d, source="s.toml")
    b = ScenarioBatch.from_scenarios([s])
    with pytest.raises(SimulationError, match="whole runs"):
        simulate(b, plant, fdd, record_residuals=True)
    assert not simulate(b.whole_runs(), plant, fdd, record_residuals=True).diverged[0]


def test_bench_figure(plant, fdd):
    """``clearance bench``'s stop-at-identification figure: the faulty runs of the bench
    batch, the same decisions, a speed-up measured (not asserted: speed is not a unit
    test)."""
    from clearance.bench import _stop_at_identification, bench_batch

    out = _stop_at_identification(bench_batch(16, 12.0), plant, fdd, 1)
    assert out["stop_at_identification_runs"] == 8  # half the bench batch is faulty
    assert out["stop_at_identification_decisions_equal"] is True
    assert out["stop_at_identification_identified"] > 0.5
    assert out["stop_at_identification_speedup"] > 0.0


def test_lanes_leave_the_block_mixed_lengths(plant, fdd):
    """Runs of different lengths, some stopping at their identification, some recorded: the
    kernel moves ended runs out of its blocks; every scenario's result is still the numpy
    path's (decisions, event steps, lengths; θ to 1e-9) and bit-identical across block sizes,
    threads and positions, with and without recorded histories."""
    scen = mixed(20, duration=10.0)
    out = []
    for i, s in enumerate(scen):
        d = s.to_dict()
        d["run"] = {**d["run"], "duration_s": 3.0 + (i * 7) % 8,
                    "stop_at_identification": i % 3 != 0}
        for k in ("onset_s",):
            if k in d["fault"]:
                d["fault"][k] = min(d["fault"][k], 1.0)
        if "start_s" in d["maneuver"]:
            d["maneuver"]["start_s"] = min(d["maneuver"]["start_s"], 1.0)
        out.append(parse_scenario(d))
    b = ScenarioBatch.from_scenarios(out)
    k = simulate(b, plant, fdd, block=8)
    n = simulate(b, plant, fdd, backend="numpy")
    for name in DECISION + ("duration_s", "diverged"):
        np.testing.assert_array_equal(np.asarray(getattr(k, name)),
                                      np.asarray(getattr(n, name)), err_msg=name)
    np.testing.assert_allclose(k.max_theta, n.max_theta, rtol=1e-9)
    assert (k.duration_s < 10.0).sum() >= 10 and k.identified.sum() >= 4
    perm = np.random.default_rng(7).permutation(b.size)
    for res in (simulate(b.take(perm), plant, fdd, block=3, threads=1),
                simulate(b.take(perm), plant, fdd, block=64, history=[0, 5]),
                simulate(b.take(perm), plant, fdd, block=5, threads=2)):
        for name in DECISION + ("duration_s", "max_theta", "max_theta_window"):
            np.testing.assert_array_equal(np.asarray(getattr(res, name)),
                                          np.asarray(getattr(k, name))[perm], err_msg=name)
    h = simulate(b, plant, fdd, history=[4])
    assert len(h.histories[4].t_s) == round(h.duration_s[4] / h.ts_s) + 1
