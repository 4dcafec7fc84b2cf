"""Recorded stick traces (``profile`` manoeuvres with thousands of breakpoints).

The stick is interpolated with a per-scenario cursor (O(1) amortised per step) in the numpy
path, the solve_ivp reference and the compiled kernel, with the same arithmetic, so the stick
is the same on every backend bit for bit, and nothing is truncated (the batch arrays are as
wide as its widest profile).
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.errors import ConfigError, MissingKeyError, RangeError
from clearance.simulation.engine import _finish, prepare, simulate
from clearance.simulation.maneuvers import pad_breakpoints, profile_segment, profile_value
from clearance.simulation.reference import simulate_reference
from clearance.simulation.scenario import ScenarioBatch, load_scenario, parse_scenario

N_BP = 3200
DURATION = 12.0


def trace(n: int = N_BP, seed: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A pilot-like trace: irregular 1-6 ms sampling (denser than Ts), two tones + noise."""
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.001, 0.006, n - 1))])
    v = 0.3 * np.sin(2 * np.pi * 0.4 * t) + 0.1 * np.sin(2 * np.pi * 1.3 * t)
    v = np.clip(v + 0.02 * rng.standard_normal(n), -1.0, 1.0)
    return np.round(t, 6), v


def scenario(t, v, fault=None, duration=DURATION, start=0.0):
    d = {"flight": {"vcas_kt": 280.0, "altitude_ft": 25000.0, "mass_kg": 120000.0,
                    "xcg_frac_mac": 0.25},
         "maneuver": {"kind": "profile", "start_s": start, "t_s": list(map(float, t)),
                      "stick": list(map(float, v))},
         "fault": fault or {"kind": "none"},
         "wind": {"kind": "dryden", "intensity": "light", "seed": 2},
         "run": {"duration_s": duration, "seed": 9}}
    return parse_scenario(d)


def spec(t_rel, t, v):
    """The documented interpolation, scalar by scalar (profile_segment on the right segment)."""
    out = np.empty(len(t_rel))
    for k, x in enumerate(t_rel):
        j = int(np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2))
        out[k] = profile_segment(t[j], t[j + 1], v[j], v[j + 1], x)
    return out




def test_cursor_equals_spec_and_interp():
    t, v = trace()
    bt, bv = pad_breakpoints(t[None], N_BP + 5), pad_breakpoints(v[None], N_BP + 5)
    cur = np.zeros(1, np.int64)
    grid = np.arange(-50, int(t[-1] * 100) + 80) * 0.01
    got = np.array([profile_value(np.array([x]), bt, bv, cur)[0] for x in grid])
    np.testing.assert_array_equal(got, spec(grid, t, v))
    np.testing.assert_allclose(got, np.interp(grid, t, v), rtol=0, atol=1e-15)
    assert cur[0] == N_BP + 5 - 2  # walked to the padding, never past it


def test_cursor_batch_with_different_starts():
    """Rows of different lengths (padded) and times: each row its own cursor."""
    t1, v1 = trace(3000, 1)
    t2, v2 = trace(40, 2)
    bt = np.vstack([t1, pad_breakpoints(t2[None], 3000)[0]])
    bv = np.vstack([v1, pad_breakpoints(v2[None], 3000)[0]])
    cur = np.zeros(2, np.int64)
    for x in np.arange(0, 1500) * 0.01:
        got = profile_value(np.array([x, x - 3.0]), bt, bv, cur)
        assert got[0] == spec([x], t1, v1)[0]
        assert got[1] == spec([x - 3.0], t2, v2)[0]


def test_no_truncation_in_a_wide_batch(plant, fdd):
    """The issue's case: a 3000+ breakpoint trace with a short profile and a level flight in
    one batch.  The stick keeps following the trace after the 32nd breakpoint (3.1 s) on
    both fast paths, bit for bit the same, and equal to the documented interpolation."""
    t, v = trace()
    short = scenario([0.0, 1.0, 2.0], [0.0, 0.2, 0.0])
    level = parse_scenario({**short.to_dict(), "maneuver": {"kind": "level"}})
    b = ScenarioBatch.from_scenarios([short, scenario(t, v), level])
    assert b.maneuver.bp_t_s.shape == (3, N_BP)
    k = simulate(b, plant, fdd, history=[0, 1, 2])
    n = simulate(b, plant, fdd, history=[0, 1, 2], backend="numpy")
    ts = k.histories[1].t_s[:-1]  # stick: sample n is the input of step n
    want = spec(ts, t, v)
    for res in (k, n):
        np.testing.assert_array_equal(res.histories[1].stick[:-1], want)
        assert not res.histories[2].stick.any()
    late = ts > 3.2
    assert np.ptp(k.histories[1].stick[:-1][late]) > 0.5  # the stick does not freeze
    np.testing.assert_allclose(k.histories[1].u_mm, n.histories[1].u_mm, rtol=0, atol=1e-9)


def test_open_loop_rod_command_follows_the_trace(plant, fdd):
    """Open loop: u = x_trim + gain·stick exactly, on both fast paths (start shifted)."""
    t, v = trace()
    b = ScenarioBatch.from_scenarios([scenario(t, v, start=1.5)])
    k = simulate(b, plant, fdd, history=[0], mode="open_loop")
    n = simulate(b, plant, fdd, history=[0], mode="open_loop", backend="numpy")
    # stick is an input channel: sample n is the input of step n, the last one repeats
    want = spec(k.histories[0].t_s[:-1] - 1.5, t, v)
    np.testing.assert_array_equal(k.histories[0].stick[:-1], want)
    np.testing.assert_array_equal(n.histories[0].stick[:-1], want)
    np.testing.assert_array_equal(k.histories[0].u_mm, n.histories[0].u_mm)


def test_kernel_numpy_reference_agree_on_a_long_trace(plant, fdd):
    """Closed loop with a liquid OFC under a 3200-breakpoint trace: kernel = numpy (1e-9 on
    θ, identical decisions and event steps) = solve_ivp reference (3e-3 on θ, one sample on
    the event times, as tests/simulation/test_kernel.py argues)."""
    t, v = trace()
    fault = {"kind": "liquid", "amplitude_mm": 1.5, "frequency_hz": 1.0, "onset_s": 5.0}
    b = ScenarioBatch.from_scenarios([scenario(t, v, fault), scenario(t, v)])
    k = simulate(b, plant, fdd)
    n = simulate(b, plant, fdd, backend="numpy")
    ref = _finish(b, fdd, prepare(b, plant, fdd), simulate_reference(b, plant, fdd),
                  np.zeros(0, np.int64))
    for name in ("alarm", "identified", "id_bin", "t_detect_s", "t_identify_s"):
        np.testing.assert_array_equal(getattr(k, name), getattr(n, name), err_msg=name)
    np.testing.assert_allclose(k.max_theta, n.max_theta, rtol=1e-9)
    for name in ("alarm", "identified", "id_bin"):
        np.testing.assert_array_equal(getattr(k, name), getattr(ref, name), err_msg=name)
    np.testing.assert_allclose(k.max_theta, ref.max_theta, rtol=3e-3)
    for name in ("t_detect_s", "t_identify_s"):
        a, c = getattr(k, name), getattr(ref, name)
        assert np.array_equal(np.isnan(a), np.isnan(c)), name
        assert np.nanmax(np.abs(a - c), initial=0.0) <= 0.0100001, name
    assert k.alarm[0] and k.identified[0]


def test_reference_path_stick_follows_the_whole_trace(plant, fdd, monkeypatch):
    """The solve_ivp reference reads the stick with its own cursor: record what it gets."""
    import clearance.simulation.reference as R

    seen = []
    real = R.profile_value

    def spy(t_rel, bt, bv, cur):
        out = real(t_rel, bt, bv, cur)
        seen.append((float(np.asarray(t_rel)), float(out[0]), bt.shape[1]))
        return out

    monkeypatch.setattr(R, "profile_value", spy)
    t, v = trace()
    b = ScenarioBatch.from_scenarios([scenario(t, v, duration=6.0, start=0.5)])
    R.simulate_reference(b, plant, fdd)
    tr, got, width = (np.array(c) for c in zip(*seen))
    assert (width == N_BP).all() and len(tr) == 600
    np.testing.assert_array_equal(got, spec(tr, t, v))
    assert np.ptp(got[tr > 3.2]) > 0.5


# ------------------------------------------------------------------------ trace files


def test_trace_file_relative_to_the_scenario(tmp_path):
    t, v = trace(3000)
    (tmp_path / "traces").mkdir()
    rows = "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(t, v))
    (tmp_path / "traces" / "pilot.csv").write_text(f"# recorded\nt_s, stick\n{rows}\n")
    (tmp_path / "s.toml").write_text(
        "[flight]\nvcas_kt = 280.0\naltitude_ft = 25000.0\nmass_kg = 120000.0\n"
        "xcg_frac_mac = 0.25\n[maneuver]\nkind = \"profile\"\nfile = \"traces/pilot.csv\"\n"
        "[run]\nduration_s = 10.0\n")
    s = load_scenario(tmp_path / "s.toml")
    assert s.maneuver["t_s"] == list(t) and s.maneuver["stick"] == list(v)
    assert "file" not in s.maneuver  # written back inline: self-contained
    from clearance.config import tomllib
    assert parse_scenario(tomllib.loads(s.to_toml())) == s


@pytest.mark.parametrize("body, match", [
    ("t_s,stick\n0,0\n1,x\n", "line 3: expected a number, got 'x'"),
    ("time,stick\n0,0\n1,0\n", "no column 't_s'"),
    ("t_s,stick\n0,0\n1\n", "line 3: 1 columns, expected 2"),
    ("t_s,stick\n0,0\n2,0\n1,0\n", "strictly increasing"),
    ("t_s,stick\n0,0\n1,1.5\n", "out of range"),
    ("t_s,stick\n0,0\n", "expected 2..1000000 breakpoints, got 1"),
    ("", "is empty"),
])
def test_trace_file_errors(tmp_path, body, match):
    (tmp_path / "tr.csv").write_text(body)
    d = scenario([0.0, 1.0], [0.0, 0.0]).to_dict()
    d["maneuver"] = {"kind": "profile", "file": "tr.csv"}
    with pytest.raises(ConfigError, match=match) as exc:
        parse_scenario(d, source=str(tmp_path / "s.toml"))
    assert "maneuver.file" in str(exc.value)


def test_trace_file_missing_or_mixed(tmp_path):
    d = scenario([0.0, 1.0], [0.0, 0.0]).to_dict()
    d["maneuver"] = {"kind": "profile", "file": "nope.csv"}
    with pytest.raises(ConfigError, match="cannot read the trace"):
        parse_scenario(d, source=str(tmp_path / "s.toml"))
    d["maneuver"] = {"kind": "profile", "file": "nope.csv", "t_s": [0.0, 1.0]}
    with pytest.raises(ConfigError, match="either file or t_s"):
        parse_scenario(d, source=str(tmp_path / "s.toml"))
    d["maneuver"] = {"kind": "profile", "t_s": [0.0, 1.0]}
    with pytest.raises(MissingKeyError, match="stick"):
        parse_scenario(d)


def test_many_inline_breakpoints_accepted_and_bounded():
    t, v = trace(5000)
    assert len(scenario(t, v).maneuver["t_s"]) == 5000
    with pytest.raises(RangeError, match="2..1000000"):
        scenario([0.0], [0.0])
