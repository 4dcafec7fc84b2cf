"""Scenario files: parsing, round trip, and clear errors for bad input."""

from __future__ import annotations

import glob
import sys
from pathlib import Path

import numpy as np
import pytest

from clearance.config import load_toml
from clearance.errors import ConfigError, MissingKeyError, RangeError, UnknownKeyError
from clearance.simulation.maneuvers import MANEUVER_KINDS, PROFILE, profile_value
from clearance.simulation.scenario import ScenarioBatch, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = sorted(glob.glob(str(ROOT / "configs" / "scenarios" / "*.toml")))

BASE = {
    "flight": {"vcas_kt": 280.0, "altitude_ft": 30000.0, "mass_kg": 120000.0,
               "xcg_frac_mac": 0.25},
    "run": {"duration_s": 10.0, "seed": 1},
}


def _with(**tables):
    d = {k: dict(v) for k, v in BASE.items()}
    for k, v in tables.items():
        d[k] = v
    return d


@pytest.mark.parametrize("path", SHIPPED)
def test_shipped_scenarios_parse_and_round_trip(path):
    s = load_scenario(path)
    import tomllib

    again = parse_scenario(tomllib.loads(s.to_toml()), source="roundtrip")
    assert again == s
    assert again.to_toml() == s.to_toml()


def test_shipped_cover_fault_kinds():
    kinds = {load_scenario(p).fault["kind"] for p in SHIPPED}
    assert {"none", "liquid", "solid"} <= kinds


def test_unknown_key_did_you_mean():
    d = _with(fault={"kind": "liquid", "amplitude_mm": 1.0, "frequncy_hz": 1.0, "onset_s": 1})
    with pytest.raises(UnknownKeyError) as e:
        parse_scenario(d, source="s.toml")
    msg = str(e.value)
    assert "s.toml" in msg and "fault.frequncy_hz" in msg and "did you mean 'frequency_hz'" in msg


def test_unknown_table():
    with pytest.raises(UnknownKeyError, match="did you mean 'wind'"):
        parse_scenario(_with(wnd={"kind": "none"}))


def test_missing_key():
    d = _with()
    del d["flight"]["mass_kg"]
    with pytest.raises(MissingKeyError, match=r"flight\.mass_kg"):
        parse_scenario(d)


def test_value_out_of_range():
    with pytest.raises(RangeError, match=r"maneuver\.amplitude.*out of range"):
        parse_scenario(_with(maneuver={"kind": "pull_up", "amplitude": 1.5}))


def test_wrong_type():
    with pytest.raises(ConfigError, match=r"run\.duration_s.*expected a number"):
        parse_scenario(_with(run={"duration_s": "ten"}))


def test_unknown_maneuver_kind():
    with pytest.raises(ConfigError, match="did you mean 'pull_up'"):
        parse_scenario(_with(maneuver={"kind": "pullup", "amplitude": 0.5}))


def test_profile_unsorted():
    m = {"kind": "profile", "t_s": [0.0, 2.0, 1.0], "stick": [0.0, 0.5, 0.0]}
    with pytest.raises(ConfigError, match=r"strictly increasing.*t_s\[2\]"):
        parse_scenario(_with(maneuver=m))


def test_profile_length_mismatch():
    m = {"kind": "profile", "t_s": [0.0, 2.0], "stick": [0.0, 0.5, 0.0]}
    with pytest.raises(ConfigError, match="breakpoints"):
        parse_scenario(_with(maneuver=m))


def test_fault_onset_after_end():
    f = {"kind": "liquid", "amplitude_mm": 1.0, "frequency_hz": 1.0, "onset_s": 20.0}
    with pytest.raises(RangeError, match="onset_s"):
        parse_scenario(_with(fault=f))


def test_profile_interpolation_matches_numpy():
    t = [0.0, 1.0, 2.5, 4.0]
    v = [0.0, 0.5, -0.2, 0.1]
    s = parse_scenario(_with(maneuver={"kind": "profile", "t_s": t, "stick": v}))
    b = ScenarioBatch.from_scenarios([s])
    assert b.maneuver.kind[0] == PROFILE
    cur = np.zeros(1, np.int64)
    for tt in np.linspace(-1, 6, 71):
        got = profile_value(np.array([tt]), b.maneuver.bp_t_s, b.maneuver.bp_v, cur)[0]
        assert got == pytest.approx(np.interp(tt, t, v), abs=1e-12)


def test_batch_take_concatenate():
    ss = [load_scenario(p) for p in SHIPPED]
    b = ScenarioBatch.from_scenarios(ss)
    assert len(b) == len(ss)
    c = ScenarioBatch.concatenate([b.take([1]), b.take([0])])
    np.testing.assert_array_equal(c.vcas_kt, b.vcas_kt[[1, 0]])
    np.testing.assert_array_equal(c.maneuver.bp_t_s, b.maneuver.bp_t_s[[1, 0]])


def test_all_kinds_listed():
    assert len(MANEUVER_KINDS) == 8


def _cli(tmp_path, data_text):
    import subprocess

    f = tmp_path / "s.toml"
    f.write_text(data_text)
    return subprocess.run([sys.executable, "-m", "clearance.cli", "simulate", str(f), "--json"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)


BAD_CASES = {
    "unknown key": ("[flight]\nvcas_kt=280\naltitude_ft=30000\nmass_kg=120000\n"
                    "xcg_frac_mac=0.25\n[run]\nduration_s=5\nsed=1\n", "did you mean 'seed'"),
    "missing key": ("[flight]\nvcas_kt=280\naltitude_ft=30000\nmass_kg=120000\n"
                    "[run]\nduration_s=5\n", "flight.xcg_frac_mac"),
    "out of range": ("[flight]\nvcas_kt=280\naltitude_ft=30000\nmass_kg=120000\n"
                     "xcg_frac_mac=0.25\n[run]\nduration_s=-5\n", "run.duration_s"),
    "unsorted profile": ("[flight]\nvcas_kt=280\naltitude_ft=30000\nmass_kg=120000\n"
                         "xcg_frac_mac=0.25\n[maneuver]\nkind='profile'\nt_s=[0,3,2]\n"
                         "stick=[0,1,0]\n[run]\nduration_s=5\n", "strictly increasing"),
    "outside envelope": ("[flight]\nvcas_kt=420\naltitude_ft=30000\nmass_kg=120000\n"
                         "xcg_frac_mac=0.25\n[run]\nduration_s=5\n", "420"),
    "not toml": ("[flight\nvcas_kt=", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_cli_bad_input_one_line_exit_2(tmp_path, case):
    text, needle = BAD_CASES[case]
    p = _cli(tmp_path, text)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert lines[0].startswith("clearance: error:")
    assert needle in lines[0]
    assert "Traceback" not in p.stderr
    assert p.stdout == ""


def test_load_toml_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_toml(tmp_path / "nope.toml")
