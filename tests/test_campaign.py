"""Campaigns end to end: run, inspect, export and replay; kill and resume; backends; errors
that leave every existing file intact."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.campaign import inspect_results, load_campaign, run_campaign
from clearance.cli import main
from clearance.config import tomllib

ROOT = Path(__file__).resolve().parents[1]

TINY = """
[campaign]
name = "tiny"
seed = 7
noise_seeds = 2
noise_quantile = 0.5
noise_confidence = 0.7
kappa = 0.5

[parallel]
backend = "{backend}"
n_jobs = 2
min_chunk = 8

[envelope]
vcas_kt = [250.0, 340.0]
altitude_ft = [25000.0, 39000.0]
mass_kg = [100000.0, 150000.0]
xcg_frac_mac = [0.15, 0.35]

[maneuvers]
start_s = [0.5, 1.0]
pitch_doublet = {{ amplitude = [0.0, 0.5], half_period_s = [0.5, 1.0] }}

[[faults]]
kind = "liquid"
frequency_hz = 1.5
amplitude_mm = 1.0

[[faults]]
kind = "solid"
frequency_hz = 7.0
amplitude_mm = 2.0

[false_alarm]
duration_s = 3.0
maneuvers = ["level", "pitch_doublet"]
wind = "moderate"
searches = ["de", "grid", "mc"]
validation = {validation}

[detection]
maneuvers = ["level"]
onset_s = [1.0, 1.5]
searches = ["de"]
validation = 16

[detection_time]
cases = ["liquid-1.5"]
onset_s = [1.0, 1.5]
searches = ["ga"]
validation = 8

[search.de]
method = "differential_evolution"
population = 8
generations = 2

[search.grid]
method = "grid"
levels = 2
variables = ["flight.vcas_kt", "maneuver.kind", "wind.intensity"]
batch = 4

[search.mc]
method = "montecarlo"
sampler = "sobol"
samples = {mc}
batch = {mc_batch}

[search.ga]
method = "pymoo_ga"
population = 8
generations = 2
"""


def tiny(tmp_path: Path, name: str = "tiny.toml", backend: str = "serial", mc: int = 24,
         mc_batch: int = 8, validation: int = 16, extra: str = "") -> Path:
    p = tmp_path / name
    p.write_text(TINY.format(backend=backend, mc=mc, mc_batch=mc_batch, validation=validation)
                 + extra, encoding="utf-8")
    return p


def _cli(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _same_rows(a: np.ndarray, b: np.ndarray, what: str) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape, what
    for f in a.dtype.names:  # field by field: NaN (points outside Π) equals NaN
        np.testing.assert_array_equal(a[f], b[f], err_msg=f"{what}: {f}")


def _evaluations(path: Path) -> dict[str, np.ndarray]:
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and name.endswith("/evaluations"):
                n = int(obj.parent.attrs["n_committed"])
                out[name] = obj[:n]
        f.visititems(visit)
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One finished tiny campaign (serial backend), shared by the read-only tests."""
    d = tmp_path_factory.mktemp("finished")
    camp = tiny(d)
    out = d / "tiny.h5"
    info = run_campaign(load_campaign(camp), out, quiet=True, stream=open(os.devnull, "w"))
    return camp, out, info


def test_run_inspect(finished, capsys):
    camp, out, info = finished
    assert info["status"] == "complete"
    code, text, _ = _cli(["inspect", out, "--json"], capsys)
    assert code == 0
    js = json.loads(text)
    for k in ("stages", "J_f", "J_d", "gap", "threshold", "evaluations", "montecarlo",
              "theta_det"):
        assert k in js, k
    assert set(js["stages"].values()) == {"complete"}
    assert "J_f/de" in js["stages"] and "theta_det/liquid-1.5/worst" in js["stages"]
    assert js["gap"] == pytest.approx(js["J_d"] - js["J_f"])
    assert js["threshold"] == pytest.approx(js["J_f"] + 0.5 * js["gap"])
    assert js["montecarlo"]["n"] == 16 and js["montecarlo"]["exceedances"] >= 0
    assert js["evaluations"]["J_f"] > 0
    row = js["theta_det"][0]
    assert {"type", "frequency_hz", "t_detec_s", "t_id_minus_tf_s", "theta_det"} <= set(row)
    assert row["type"] == "liquid" and row["frequency_hz"] == 1.5 and row["t_detec_s"] == 2.0
    assert np.isfinite(row["theta_det"])
    # every evaluated point is kept, with its generation, value and seeds
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "clearance-results" and f.attrs["schema_version"] == 1
        assert "[false_alarm]" in f.attrs["campaign_toml"] and f.attrs["host"]
        assert "[fdd]" in f.attrs["fdd_toml"] and "[plant]" in f.attrs["plant_toml_plant"]
        ev = f["stages/J_f/de/evaluations"][()]
        assert ev["x"].shape[1] == len(f["stages/J_f"].attrs["variables"])
        assert np.isfinite(ev["value"][ev["feasible"] == 1]).all()
        assert f["stages/J_f/de/history"].shape[0] == 3  # initial + 2 generations
        assert f["stages/J_f/worst/history/theta"].ndim == 1
    code, text, _ = _cli(["inspect", out], capsys)
    assert code == 0 and "J_f =" in text and "theta_det" in text


@pytest.mark.parametrize("which", ["J_f", "J_d", "theta_det/liquid-1.5"])
def test_export_and_replay(finished, tmp_path, capsys, which):
    _, out, info = finished
    s = tmp_path / "wc.toml"
    code, text, err = _cli(["export-scenario", out, which, "-o", s], capsys)
    assert code == 0, err
    args = ["simulate", s, "--backend", "kernel", "--json"]
    fdd_file = tmp_path / "wc.fdd.toml"
    if which.startswith("theta_det"):
        assert fdd_file.exists()  # the run's threshold J_th, not the FDD file's
        args += ["--fdd", fdd_file]
    code, text, err = _cli(args, capsys)
    assert code == 0, err
    sim = json.loads(text)
    with h5py.File(out, "r") as f:
        stored = float(f[f"stages/{which}/worst"].attrs["value"])
    got = {"J_f": sim["max_theta"], "J_d": sim["max_theta_window"],
           "theta_det/liquid-1.5": sim["normalized_detection_time"]}[which]
    assert got == stored  # bit for bit
    want = {"J_f": info["J_f"], "J_d": info["J_d"],
            "theta_det/liquid-1.5": info["theta_det"][0]["theta_det"]}[which]
    assert stored == want


def _copy(src: Path, dst: Path) -> bytes:
    data = src.read_bytes()
    dst.write_bytes(data)
    return data


def test_bad_files_clear_errors_nothing_damaged(finished, tmp_path, capsys):
    camp, good, _ = finished
    files = {}
    p = tmp_path / "corrupt.h5"
    p.write_bytes(b"this is not an HDF5 file\n" * 100)
    files["corrupt"] = (p, "not an HDF5 file")
    p = tmp_path / "truncated.h5"
    data = good.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    files["truncated"] = (p, "truncated or corrupt")
    p = tmp_path / "schema.h5"
    _copy(good, p)
    with h5py.File(p, "r+") as f:
        f.attrs["schema_version"] = np.int64(99)
    files["schema"] = (p, "schema version 99")
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f["x"] = np.arange(3)
    files["foreign"] = (p, "not a clearance results file")
    for label, (path, msg) in files.items():
        before = path.read_bytes()
        for args in (["run", camp, "-o", path, "--resume"], ["run", camp, "-o", path],
                     ["inspect", path, "--json"], ["inspect", path],
                     ["export-scenario", path, "J_f", "-o", tmp_path / "x.toml"]):
            code, out, err = _cli(args, capsys)
            assert code == 2, (label, args, err)
            assert err.startswith("clearance: error: ") and len(err.strip().splitlines()) == 1
            assert msg in err or "exists" in err, (label, args, err)
            assert path.read_bytes() == before, (label, args)
    # a finished file is never overwritten without --overwrite (and resuming it is a no-op)
    p = tmp_path / "done.h5"
    before = _copy(good, p)
    code, _, err = _cli(["run", camp, "-o", p, "--quiet"], capsys)
    assert code == 2 and "--overwrite" in err and p.read_bytes() == before
    code, _, err = _cli(["run", camp, "-o", p, "--resume", "--quiet"], capsys)
    assert code == 0 and "nothing to resume" in err and p.read_bytes() == before
    # another campaign cannot resume it
    other = tiny(tmp_path, "other.toml", mc=32)
    code, _, err = _cli(["run", other, "-o", p, "--resume", "--quiet"], capsys)
    assert code == 2 and "another campaign" in err and p.read_bytes() == before


def test_campaign_errors_exit_2(tmp_path, capsys, finished):
    bad = tiny(tmp_path, "typo.toml").read_text().replace("noise_seeds", "noise_sedes")
    (tmp_path / "typo.toml").write_text(bad)
    code, _, err = _cli(["run", tmp_path / "typo.toml", "-o", tmp_path / "t.h5"], capsys)
    assert code == 2 and "noise_sedes" in err and "did you mean 'noise_seeds'" in err
    assert not (tmp_path / "t.h5").exists()
    # an existing results file named by -o is not touched by a broken campaign
    keep = tmp_path / "keep.h5"
    before = _copy(finished[1], keep)
    for flags in ([], ["--overwrite"], ["--resume"]):
        code, _, err = _cli(["run", tmp_path / "typo.toml", "-o", keep, *flags], capsys)
        assert code == 2 and keep.read_bytes() == before
    # every parameter of theta_det fixed: an empty search space
    fixed = tiny(tmp_path, "fixed.toml").read_text()
    fixed = (fixed.replace('vcas_kt = [250.0, 340.0]', 'vcas_kt = 280.0')
             .replace('altitude_ft = [25000.0, 39000.0]', 'altitude_ft = 30000.0')
             .replace('mass_kg = [100000.0, 150000.0]', 'mass_kg = 120000.0')
             .replace('xcg_frac_mac = [0.15, 0.35]', 'xcg_frac_mac = 0.25\nerrors = false')
             .replace('cases = ["liquid-1.5"]\nonset_s = [1.0, 1.5]',
                      'cases = ["liquid-1.5"]\nonset_s = 1.0\nphase_deg = 0.0')
             .replace('"flight.vcas_kt", "maneuver.kind"', '"maneuver.kind"'))
    (tmp_path / "fixed.toml").write_text(fixed)
    code, _, err = _cli(["run", tmp_path / "fixed.toml", "-o", tmp_path / "f.h5"], capsys)
    assert code == 2 and "empty search space" in err, err
    for text, needle in (
        (TINY.replace("[search.ga]", "[search.ga]\npopulaton = 3"), "did you mean 'population'"),
        (TINY.replace('method = "pymoo_ga"', 'method = "pymoo_gaa"'), "did you mean 'pymoo_ga'"),
        (TINY.replace('wind = "moderate"', 'wind = "strong"'), "unknown wind class"),
        (TINY.replace('searches = ["ga"]', 'searches = ["gaa"]'), "did you mean 'ga'"),
        (TINY.replace("vcas_kt = [250.0, 340.0]", "vcas_kt = [150.0, 340.0]"), "out of range"),
    ):
        q = tmp_path / "e.toml"
        q.write_text(text.format(backend="serial", mc=8, mc_batch=8, validation=8))
        code, _, err = _cli(["run", q, "-o", tmp_path / "e.h5"], capsys)
        assert code == 2 and needle in err, (needle, err)
        assert not (tmp_path / "e.h5").exists()


def _run_subprocess(camp: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "clearance.cli", "run", str(camp), "-o",
                             str(out), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env, cwd=str(camp.parent), text=True)


def test_kill_and_resume(tmp_path):
    """SIGKILL a real run in the middle of a stage, resume it, and compare with an
    uninterrupted run: the same evaluated points and the same bounds."""
    camp = tiny(tmp_path, mc=2000, mc_batch=8, validation=64)
    ref = tmp_path / "ref.h5"
    run_campaign(load_campaign(camp), ref, quiet=True, stream=open(os.devnull, "w"))
    out = tmp_path / "killed.h5"
    proc = _run_subprocess(camp, out)
    # wait until the Monte Carlo stage of J_f has begun, then kill without warning
    t0 = time.time()
    seen = ""
    while "J_f/mc" not in seen:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            pytest.fail(f"the run ended before it could be killed:\n{seen}")
        seen += line
        assert time.time() - t0 < 120
    time.sleep(0.4)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    info = inspect_results(out)
    assert info["status"] == "running"
    assert info["stages"]["J_f/de"] == "complete"
    assert info["stages"]["J_d/de"] == "missing"
    partial_mc = info["stages"]["J_f/mc"]
    n_mc = info["criteria"]["J_f"]["stages"].get("mc", {}).get("evaluations", 0)
    # resume in a new process
    proc = _run_subprocess(camp, out, "--resume", "--quiet")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "resuming" in err
    a, b = _evaluations(ref), _evaluations(out)
    assert set(a) == set(b)
    for k in a:
        _same_rows(a[k], b[k], k)
    ia, ib = inspect_results(ref), inspect_results(out)
    for k in ("J_f", "J_d", "gap", "threshold", "theta_det", "evaluations", "montecarlo"):
        assert ia[k] == ib[k], k
    print(f"killed in stage J_f/mc ({partial_mc}, {n_mc} of 2000 points stored)")


def test_loky_and_dask_identical(tmp_path, finished):
    """The same campaign in-process (numba threads: serial and threads), on 2 loky processes
    and on a local Dask cluster of 2 processes: every evaluated point and value bit for bit
    the same."""
    distributed = pytest.importorskip("distributed")
    camp_l = tiny(tmp_path, "loky.toml", backend="loky")
    out_l = tmp_path / "loky.h5"
    run_campaign(load_campaign(camp_l), out_l, quiet=True, stream=open(os.devnull, "w"))
    out_d = tmp_path / "dask.h5"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        info_d = run_campaign(load_campaign(camp_l), out_d, scheduler=cluster.scheduler_address,
                              quiet=True, stream=open(os.devnull, "w"))
    assert info_d["parallel_backend"] == "dask"
    info_l = inspect_results(out_l)
    assert info_l["parallel_backend"] == "loky"
    camp_t = tiny(tmp_path, "threads.toml", backend="threads")
    out_t = tmp_path / "threads.h5"
    run_campaign(load_campaign(camp_t), out_t, quiet=True, stream=open(os.devnull, "w"))
    info_t = inspect_results(out_t)
    assert info_t["parallel_backend"] == "threads"
    a, b, c = _evaluations(out_l), _evaluations(out_d), _evaluations(finished[1])
    t = _evaluations(out_t)
    assert set(a) == set(b) == set(c) == set(t) and a
    for k in a:
        _same_rows(a[k], b[k], k)
        _same_rows(a[k], c[k], k)
        _same_rows(a[k], t[k], k)
    for k in ("J_f", "J_d", "theta_det", "montecarlo"):
        assert info_l[k] == info_d[k] == info_t[k] == finished[2][k]


def test_quick_campaign_optimizer_vs_samplers(tmp_path):
    """J_f of the quick campaign: the optimizer against the grid and the Sobol sample of the
    same budget.  The test says which won; a lost optimizer must be reported loudly."""
    text = (ROOT / "campaigns" / "quick.toml").read_text()
    data = tomllib.loads(text)
    for k in ("detection", "detection_time"):
        data.pop(k)
    from clearance.campaign import parse_campaign

    camp = parse_campaign(data, text=text, source="quick.toml (J_f only)",
                          base_dir=ROOT / "campaigns")
    cc = camp.criterion("J_f")
    budgets = {s.name: s for s in cc.searches}
    de = budgets["de"].options
    assert budgets["sobol"].options["samples"] == de["population"] * (de["generations"] + 1)
    msgs = tmp_path / "log.txt"
    with open(msgs, "w") as log:
        info = run_campaign(camp, tmp_path / "q.h5", quiet=True, stream=log)
    st = info["criteria"]["J_f"]["stages"]
    opt = st["de"]["worst"]
    sampled = {s: st[s]["worst"] for s in st if st[s]["method"] in ("grid", "montecarlo")}
    assert set(sampled) == {"grid", "sobol", "sobol.r2"}  # campaign.repeats = 2
    log_text = msgs.read_text()
    lines = [f"J_f of the quick campaign: differential_evolution {opt:.6g} "
             f"({st['de']['evaluations']} points)"]
    for s, v in sampled.items():
        won = opt >= v - 1e-9 * max(1.0, abs(v))
        lines.append(f"  vs {st[s]['method']} '{s}' {v:.6g} ({st[s]['evaluations']} points): "
                     f"{'optimizer' if won else s} won")
        reported = f"differential_evolution (stage de, {opt:.6g}) was BEATEN by" in log_text \
            and f"(stage {s}, {v:.6g})" in log_text
        assert reported == (not won), (s, log_text)  # a lost optimizer is reported, loudly
        assert (f"BEATEN by {st[s]['method']} (stage {s}," in " ".join(info["warnings"])) \
            == (not won)
    print("\n".join(lines))


@pytest.mark.slow
def test_quick_campaign_cli_under_two_minutes(tmp_path, capsys):
    t = time.time()
    code, _, err = _cli(["run", ROOT / "campaigns" / "quick.toml", "-o", tmp_path / "q.h5",
                         "--quiet"], capsys)
    assert code == 0, err
    assert time.time() - t < 120
    info = inspect_results(tmp_path / "q.h5")
    assert len(info["theta_det"]) == 6 and info["gap"] is not None


FREQ_ERR = """
[frequency_error]
cases = ["liquid-1.5", "solid-7"]
onset_s = [1.0, 1.5]
searches = ["ga"]
validation = 8
"""


def test_frequency_error_criterion(tmp_path, capsys):
    """[frequency_error]: per case the worst frequency error (0: named in the bin of the OFC's
    frequency, 1: not), searched like the other criteria with the campaign's J_th; reported by
    inspect; a bad key is one line naming it, exit 2."""
    camp = tiny(tmp_path, extra=FREQ_ERR)
    out = tmp_path / "fe.h5"
    info = run_campaign(load_campaign(camp), out, quiet=True, stream=open(os.devnull, "w"))
    rows = {r["case"]: r for r in info["frequency_error"]}
    assert set(rows) == {"liquid-1.5", "solid-7"}
    for name, r in rows.items():
        c = info["criteria"][f"frequency_error/{name}"]
        assert c["kind"] == "frequency_error" and c["value"] in (0.0, 1.0)
        assert r["frequency_error"] == c["value"] and r["violation"] == (c["value"] > 0)
        assert info["validation"][f"frequency_error/{name}"]["n"] == 8
    with h5py.File(out, "r") as f:
        w = json.loads(f["stages/frequency_error/solid-7/worst"].attrs["summary_json"])
        assert "frequency_correct" in w and "false_identification" in w
        assert (w["frequency_correct"] is True) == (rows["solid-7"]["frequency_error"] == 0.0)
    code, text, _ = _cli(["inspect", out], capsys)
    assert code == 0 and "frequency error of the worst case" in text
    bad = tiny(tmp_path, "bad.toml", extra=FREQ_ERR.replace("validation = 8", "nope = 1"))
    code, _, err = _cli(["run", bad, "-o", tmp_path / "bad.h5"], capsys)
    assert code == 2 and "[frequency_error.nope]" in err and len(err.strip().splitlines()) == 1


BAND = """
[[faults]]
kind = "solid"
frequency_hz = {fr}
amplitude_mm = [0.0, 3.0]
a_req = {{ frequency_hz = {hz}, amplitude_mm = {mm} }}
"""


@pytest.mark.parametrize(("fr", "hz", "mm", "key"), [
    ("[0.15625, 10.0]", "[0.15625, 10.0]", "[1.0, -0.5]", "faults[2].a_req.amplitude_mm"),
    ("[0.15625, 10.0]", "[0.15625, 10.0]", "[1.0, 0.0]", "faults[2].a_req.amplitude_mm"),
    ("[0.15625, 10.0]", "[0.2, 10.0]", "[1.0, 2.0]", "faults[2].a_req.frequency_hz"),
    ("[0.15625, 10.0]", "[0.15625, 5.0]", "[1.0, 2.0]", "faults[2].a_req.frequency_hz"),
    ("[0.15625, 10.0]", "[0.15625, 10.0]", "[1.0]", "faults[2].a_req.amplitude_mm"),
    ("[0.15625, 10.0]", "[0.15625, 10.0]", "[1.0, 4.0]", "faults[2].amplitude_mm"),
    ("[0.1, 10.0]", "[0.1, 10.0]", "[1.0, 2.0]", "faults[2].frequency_hz"),
    ("[0.2, 12.0]", "[0.2, 12.0]", "[1.0, 2.0]", "faults[2].frequency_hz"),
])
def test_band_fault_errors_exit_2(tmp_path, capsys, fr, hz, mm, key):
    """A_req(f) not positive or not covering the range, an amplitude bound below it, a range
    outside the DFT grid's coverage [0.15625, 10] Hz: one line naming the key, exit 2."""
    bad = tiny(tmp_path, "band.toml", extra=BAND.format(fr=fr, hz=hz, mm=mm))
    code, _, err = _cli(["run", bad, "-o", tmp_path / "band.h5"], capsys)
    assert code == 2 and f"[{key}]" in err, err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "band.h5").exists()


def test_band_fault_case_is_a_theta_det_criterion(tmp_path):
    path = tiny(tmp_path, "band.toml", extra=BAND.format(
        fr="[0.15625, 10.0]", hz="[0.15625, 1.0, 10.0]", mm="[1.0, 0.8, 2.0]"))
    text = path.read_text().replace('cases = ["liquid-1.5"]',
                                    'cases = ["liquid-1.5", "solid-0.15625-10"]')
    path.write_text(text)
    camp = load_campaign(path)
    names = [cc.criterion.name for cc in camp.criteria]
    assert "theta_det/solid-0.15625-10" in names
    c = camp.criterion("theta_det/solid-0.15625-10").criterion
    assert {"fault.frequency", "fault.amplitude"} <= set(c.space.names)
    case = c.space.spec.faults[0]
    assert case.band and case.a_req_mm == (1.0, 0.8, 2.0)


def test_identification_validation_runs_are_counted_per_run(quick_results) -> None:
    """results/<theta_det/case> (and <frequency_error/case>) carry the per-run share of fresh
    validation runs that violate (ϑ > 1; a wrong bin), with its Clopper-Pearson interval,
    equal to the count over the stored validation runs."""
    from clearance.io import layout
    from clearance.io.storage import open_results as open_h5
    from clearance.search.noise import clopper_pearson
    from clearance.search.stage import stage_rows

    info = inspect_results(quick_results)
    names = [n for n in info["criteria"] if n.split("/")[0] in ("theta_det", "frequency_error")
             and "run_statistics" in info["criteria"][n]]
    assert len(names) >= 6
    with open_h5(quick_results, "r", allow_incomplete=True) as rf:
        for name in names:
            st = info["criteria"][name]["run_statistics"]
            rows = stage_rows(rf, layout.stage_group(name, layout.VALIDATION))
            v = rows["seed_values"][rows["feasible"] == 1].reshape(-1)
            v = v[np.isfinite(v)]
            fe = name.startswith("frequency_error/")
            assert st["violation_per_run"] == ("wrong bin" if fe else "theta_det > 1")
            assert st["runs"] == v.size > 0
            k = int((v > (0.5 if fe else 1.0)).sum())
            assert st["beyond_threshold"]["count"] == k
            assert st["beyond_threshold"]["ci95"] == pytest.approx(list(clopper_pearson(k, v.size)))
