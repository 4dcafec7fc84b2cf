"""Damaged and hostile input files: every one is a single line ``clearance: error: FILE: ...``
with exit code 2, never a traceback, and no output file is created or changed (issue 17,
items 1-4, 6, 7 and 16)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from clearance.campaign import SCHEDULER_ENV, load_campaign, resolve_parallel
from clearance.io.storage import create_results
from tests.faults.helpers import CONFIGS, ROOT, SCENARIO, assert_one_line, cli, copy_plant
from tests.test_campaign import tiny

DEEP = "x = " + "[" * 5000 + "]" * 5000 + "\n"


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _bad_utf8(src: Path, dst: Path) -> Path:
    """A copy of ``src`` with an invalid UTF-8 byte in a comment on its first line."""
    dst.write_bytes(b"# caf\xe9 (latin-1, not UTF-8)\n" + src.read_bytes())
    return dst


# ------------------------------------------------------------------------------ encodings


@pytest.mark.parametrize("which", ["scenario", "fdd", "actuator", "plant", "campaign"])
def test_invalid_utf8_is_one_line(which, tmp_path, capsys):
    out = tmp_path / "r.h5"
    if which == "scenario":
        bad = _bad_utf8(SCENARIO, tmp_path / "s.toml")
        args = ["simulate", bad]
    elif which == "fdd":
        bad = _bad_utf8(CONFIGS / "fdd.toml", tmp_path / "fdd.toml")
        args = ["simulate", SCENARIO, "--fdd", bad]
    elif which in ("actuator", "plant"):
        plant = copy_plant(tmp_path / "plant")
        bad = plant.parent / f"{which}.toml"
        _bad_utf8(CONFIGS / f"{which}.toml", bad)
        args = ["simulate", SCENARIO, "--plant", plant]
    else:
        bad = _bad_utf8(tiny(tmp_path), tmp_path / "camp.toml")
        args = ["run", bad, "-o", out]
    code, _, err = cli(args, capsys)
    assert_one_line(code, err, str(bad), "not UTF-8", "line 1")
    assert not out.exists()


@pytest.mark.parametrize("cmd", ["simulate", "run", "fdd"])
def test_deeply_nested_toml_is_one_line(cmd, tmp_path, capsys):
    bad = tmp_path / "deep.toml"
    bad.write_text(DEEP, encoding="utf-8")
    args = {"simulate": ["simulate", bad], "run": ["run", bad, "-o", tmp_path / "r.h5"],
            "fdd": ["simulate", SCENARIO, "--fdd", bad]}[cmd]
    code, _, err = cli(args, capsys)
    assert_one_line(code, err, str(bad), "nested too deeply")


# ------------------------------------------------------------------------------ shapes


@pytest.mark.parametrize("part, text, needles", [
    ("actuator", "actuator = 3\n", ["[actuator]", "expected a table"]),
    ("plant", "plant = 3\n", ["[plant]", "expected a table"]),
    ("plant-sensor-dir", None, ["is a directory"]),
    ("plant-sensor-int", None, ["[plant.sensor]", "expected a file name"]),
    ("envelope", "vcas_min_kt = [1, 2]", ["[envelope.vcas_min_kt]", "expected a number"]),
])
def test_wrong_shapes_are_one_line(part, text, needles, tmp_path, capsys):
    plant = copy_plant(tmp_path / "plant")
    if part == "plant-sensor-dir":
        t = plant.read_text(encoding="utf-8")
        plant.write_text(t.replace('sensor = "sensor.toml"', 'sensor = "."'), encoding="utf-8")
        assert 'sensor = "."' in plant.read_text(encoding="utf-8")
    elif part == "plant-sensor-int":
        t = plant.read_text(encoding="utf-8")
        plant.write_text(t.replace('sensor = "sensor.toml"', "sensor = 3"), encoding="utf-8")
    elif part == "envelope":  # one value of the wrong shape in an otherwise good file
        f = plant.parent / "envelope.toml"
        lines = [text if ln.split("=")[0].strip() == "vcas_min_kt" else ln
                 for ln in f.read_text(encoding="utf-8").splitlines()]
        f.write_text("\n".join(lines) + "\n", encoding="utf-8")
    else:
        (plant.parent / f"{part}.toml").write_text(text, encoding="utf-8")
    code, _, err = cli(["simulate", SCENARIO, "--plant", plant], capsys)
    assert_one_line(code, err, *needles)


# ------------------------------------------------------------------------ inputs that do nothing


def _fdd(tmp_path: Path, **repl: str) -> Path:
    t = (CONFIGS / "fdd.toml").read_text(encoding="utf-8").splitlines()
    out = []
    for line in t:
        key = line.split("=")[0].strip()
        out.append(f"{key} = {repl[key]}" if key in repl else line)
    p = tmp_path / "fdd.toml"
    p.write_text("\n".join(out) + "\n", encoding="utf-8")
    return p


def test_fdd_alpha_beta_zero_refused(tmp_path, capsys):
    p = _fdd(tmp_path, alpha="0.0", beta="0.0")
    code, _, err = cli(["simulate", SCENARIO, "--fdd", p], capsys)
    assert_one_line(code, err, f"{p}: [fdd.alpha]", "never alarm", "expected alpha + beta > 0")


def test_fdd_threshold_zero_refused(tmp_path, capsys):
    p = _fdd(tmp_path, threshold="0.0")
    code, _, err = cli(["simulate", SCENARIO, "--fdd", p], capsys)
    assert_one_line(code, err, f"{p}: [fdd.threshold]", "every run alarms", "expected J_th > 0")


def test_one_weight_zero_still_accepted(tmp_path, capsys):
    """alpha = 0 alone (theta from beta's integral term) is a working detector."""
    p = _fdd(tmp_path, alpha="0.0")
    code, out, err = cli(["simulate", SCENARIO, "--fdd", p, "--json"], capsys)
    assert code == 0, err


def test_maneuver_start_after_end_refused(tmp_path, capsys):
    t = SCENARIO.read_text(encoding="utf-8").replace(
        'kind = "level"', 'kind = "pitch_doublet"\namplitude = 0.3\nstart_s = 25.0')
    p = tmp_path / "late.toml"
    p.write_text(t, encoding="utf-8")
    code, _, err = cli(["simulate", p], capsys)
    assert_one_line(code, err, f"{p}: [maneuver.start_s]", "before run.duration_s")
    # at the very end too (it would start on the last step at the earliest)
    p.write_text(t.replace("start_s = 25.0", "start_s = 20.0"), encoding="utf-8")
    code, _, err = cli(["simulate", p], capsys)
    assert_one_line(code, err, "[maneuver.start_s]")


def test_level_flight_default_start_is_not_an_error(tmp_path, capsys):
    """A level flight has no manoeuvre to start: its default start_s (1 s) is never refused,
    even for a run shorter than that."""
    t = SCENARIO.read_text(encoding="utf-8").replace("duration_s = 20.0", "duration_s = 0.8")
    t = t.replace("onset_s = 5.0", "onset_s = 0.2")
    p = tmp_path / "short.toml"
    p.write_text(t, encoding="utf-8")
    code, _, err = cli(["simulate", p, "--json"], capsys)
    assert code == 0, err


# ------------------------------------------------------------------------------ envelope


@pytest.mark.parametrize("repl, key", [
    (("vcas_kt = 290.0", "vcas_kt = 400.0"), "flight.vcas_kt"),
    (("mass_kg = 125000.0", "mass_kg = 50000.0"), "flight.mass_kg"),
    (("altitude_ft = 30000.0", "altitude_ft = 39000.0"), "flight.vcas_kt"),  # Mach limit
])
def test_envelope_errors_name_file_and_key(repl, key, tmp_path, capsys):
    t = SCENARIO.read_text(encoding="utf-8").replace(*repl)
    if repl[0].startswith("altitude"):
        t = t.replace("vcas_kt = 290.0", "vcas_kt = 335.0")
    p = tmp_path / "out.toml"
    p.write_text(t, encoding="utf-8")
    code, _, err = cli(["simulate", p], capsys)
    assert_one_line(code, err, f"{p}: [{key}]", "envelope")


# ------------------------------------------------------------------------------ campaigns


def test_campaign_name_with_newline_refused(tmp_path, capsys, monkeypatch):
    camp = tiny(tmp_path)
    camp.write_text(camp.read_text(encoding="utf-8").replace('name = "tiny"',
                                                             'name = "tiny\\n"'),
                    encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    code, _, err = cli(["run", camp], capsys)
    assert_one_line(code, err, f"{camp}: [campaign.name]")
    assert not (tmp_path / "results").exists()


def _finished_file(path: Path) -> str:
    rf = create_results(path, "campaign")
    rf.write_attrs("/", {"note": "a finished run"})
    rf.mark_complete()
    return _digest(path)


def test_config_error_found_late_leaves_the_output_untouched(tmp_path, capsys):
    """backend = "dask" without a scheduler: refused before the output is opened, so a
    finished file survives --overwrite and no empty unfinished file blocks the next run."""
    camp = tiny(tmp_path, backend="dask")
    out = tmp_path / "done.h5"
    before = _finished_file(out)
    code, _, err = cli(["run", camp, "-o", out, "--overwrite"], capsys)
    assert_one_line(code, err, f"{camp}: [parallel.backend]", "scheduler")
    assert _digest(out) == before
    new = tmp_path / "new.h5"
    code, _, err = cli(["run", camp, "-o", new], capsys)
    assert_one_line(code, err, "[parallel.backend]")
    assert not new.exists() and not Path(str(new) + ".lock").exists()


def test_scheduler_never_taken_from_the_campaign_file(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    camp = tiny(tmp_path)
    t = camp.read_text(encoding="utf-8").replace(
        'min_chunk = 8', 'min_chunk = 8\nscheduler = "tcp://198.51.100.7:8786"')
    camp.write_text(t, encoding="utf-8")
    out = tmp_path / "done.h5"
    before = _finished_file(out)
    code, _, err = cli(["run", camp, "-o", out, "--overwrite"], capsys)
    assert_one_line(code, err, f"{camp}: [parallel.scheduler]", "--scheduler",
                    "--allow-scheduler-from-file")
    assert _digest(out) == before
    c = load_campaign(camp)
    # the explicit permission, the command line and the environment are the ways to set it
    assert resolve_parallel(c, allow_scheduler_from_file=True) == ("dask",
                                                                  "tcp://198.51.100.7:8786")
    assert resolve_parallel(c, "tcp://127.0.0.1:8786") == ("dask", "tcp://127.0.0.1:8786")
    monkeypatch.setenv(SCHEDULER_ENV, "tcp://10.0.0.1:8786")
    assert resolve_parallel(c) == ("dask", "tcp://10.0.0.1:8786")


def test_shipped_campaigns_still_load():
    for p in sorted((ROOT / "campaigns").glob("*.toml")):
        if "[tuning]" in p.read_text(encoding="utf-8"):
            continue
        c = load_campaign(p)
        assert resolve_parallel(c)[0] in ("serial", "threads", "loky")  # no scheduler needed


def test_tuning_campaign_scheduler_from_file_refused(tmp_path, capsys, monkeypatch):
    """A tuning campaign goes through the same check, before its output is touched."""
    from tests.tuning.test_tuning_campaign import tiny_tuning

    monkeypatch.delenv(SCHEDULER_ENV, raising=False)
    camp = tiny_tuning(tmp_path)
    camp.write_text(camp.read_text(encoding="utf-8").replace(
        "min_chunk = 8", 'min_chunk = 8\nscheduler = "tcp://198.51.100.7:8786"'),
        encoding="utf-8")
    out = tmp_path / "tt.h5"
    code, _, err = cli(["run", camp, "-o", out], capsys)
    assert_one_line(code, err, f"{camp}: [parallel.scheduler]")
    assert not out.exists() and not Path(str(out) + ".lock").exists()
