"""Tuning campaigns end to end: an optimistic library caught by the verification, the
iteration that follows, resume, inspect --json, export-fdd, and the compiled library
evaluation against its numpy oracle."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance import campaign as C
from clearance.cli import main
from clearance.fdd.params import load_fdd
from clearance.results import inspect_results
from clearance.tuning import campaign as TC
from clearance.tuning.campaign import load_tuning_campaign, run_tuning
from clearance.tuning.library import evaluate_tunings
from clearance.tuning.nsga import decode

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from test_campaign import TINY  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

TUNING = """
[search.grow]
method = "differential_evolution"
population = 6
generations = 1

[tuning]
population = 8
generations = 4
grow_every = {grow_every}
grow_search = "grow"
grow_points = 1
max_iterations = {max_iterations}
keep_tolerance = 0.01
paper = {paper}

[tuning.library]
samples = {{ J_f = {n_f}, J_d = 2, theta_det = 2 }}
"""


def tiny_tuning(tmp_path: Path, name: str = "tt.toml", grow_every: int = 0,
                max_iterations: int = 3, paper: str = "false", n_f: int = 1,
                baseline: int = 0) -> Path:
    text = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16)
    text = text.replace('name = "tiny"', 'name = "tiny-tuning"')
    text += TUNING.format(grow_every=grow_every, max_iterations=max_iterations, paper=paper,
                          n_f=n_f)
    if baseline:  # the [baseline] stage, with this many points per criterion
        text += f"\n[baseline]\npoints = {baseline}\n"
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _run(camp: Path, out: Path, log: Path | None = None, **kw):
    with open(log if log is not None else os.devnull, "w") as f:
        return run_tuning(load_tuning_campaign(camp), out, quiet=True, stream=f, **kw)


def interrupted_in_second_verification(camp: Path, out: Path, monkeypatch) -> int:
    """Run ``camp`` into ``out`` and stop it with a Ctrl-C (KeyboardInterrupt) where the
    second verification (iteration 1) starts its J_d criterion; returns the interrupts
    raised (1)."""
    orig = C.run_criterion
    calls = {"n": 0}

    def stop(rf, campaign, cc, *a, **k):
        if campaign.name.endswith("iteration-1") and cc.name == "J_d":
            calls["n"] += 1
            raise KeyboardInterrupt
        return orig(rf, campaign, cc, *a, **k)

    monkeypatch.setattr(C, "run_criterion", stop)
    with pytest.raises(KeyboardInterrupt):
        _run(camp, out)
    monkeypatch.setattr(C, "run_criterion", orig)
    return calls["n"]


@pytest.fixture(scope="module")
def optimistic(tmp_path_factory):
    """A tuning whose library holds one fault-free scenario (the J_f worst case withheld)
    and no growth: the verification must find worse bounds and the campaign iterate."""
    d = tmp_path_factory.mktemp("optimistic")
    camp = tiny_tuning(d, paper="true")
    out = d / "tt.h5"
    log = d / "log.txt"
    info = _run(camp, out, log)
    return camp, out, info, log.read_text()


def test_verification_catches_optimistic_library(optimistic):
    camp, out, info, log = optimistic
    t = info["tuning"]
    h0 = t["history"][0]
    # the library of iteration 0 was optimistic about J_f, and the campaign said so
    assert "J_f" in h0["fails"]
    assert h0["verification"]["J_f"] > h0["library"]["J_f"]
    assert "the library was OPTIMISTIC" in log and "tuning again" in log
    # ... and iterated: the verification's worst J_f scenario joined the library
    assert t["iterations"] >= 2 and len(t["history"]) == t["iterations"]
    with h5py.File(out, "r") as f:
        x_worst = f["tuning/iterations/0/verification/stages/J_f/worst"].attrs["x"]
        lib_x = f["tuning/library/verify-0/x"][()]
        crit = f["tuning/library/verify-0/criterion"][()]
        ch0 = json.loads(f["tuning/iterations/0"].attrs["chosen_json"])
        size1 = f["tuning/iterations/1"].attrs["library_size_start"]
        size0 = f["tuning/iterations/0"].attrs["library_size"]
    j_f = [cc.name for cc in load_tuning_campaign(camp).campaign.criteria].index("J_f")
    rows = lib_x[crit == j_f][:, :len(x_worst)]
    assert any(np.array_equal(r, x_worst) for r in rows)
    assert size1 > size0
    # the iteration-0 design on the grown library (at its iteration-0 scale of (α, β)) now
    # sees the worst case the verification found: no longer optimistic
    tc = load_tuning_campaign(camp)
    lib = _library(out, tc)
    x = np.array([[ch0["w"], ch0["log10_gamma"]]])
    ev = evaluate_tunings(lib, decode(x), tc.campaign.fdd, kappa=tc.campaign.kappa,
                          n_cases=len(tc.case_names))
    c0 = ch0["alpha"] / decode(x)[0, 0]
    assert ev.J_f[0] * c0 >= h0["verification"]["J_f"] * (1 - 1e-9)
    # the reported bounds are never the optimistic ones
    last = t["history"][-1]
    assert t["J_f"] >= last["verification"]["J_f"] and t["J_f"] >= last["library"]["J_f"]
    assert t["J_d"] <= last["verification"]["J_d"] and t["J_d"] <= last["library"]["J_d"]
    if t["verified"]:
        assert not last["fails"]


def _library(path: Path, tc):
    """The final library of a results file, rebuilt from its stored scenarios."""
    from clearance.io.storage import open_results

    with open_results(path, "r", kind="campaign") as rf:
        run = TC.TuningRun(rf, tc, None, lambda m: None, None)
        lib = None
        for p in rf.read_attrs("tuning/library")["parts"]:
            crit = np.asarray(rf.read_array(f"tuning/library/{p}", "criterion"))
            X = np.asarray(rf.read_array(f"tuning/library/{p}", "x"))
            ns = np.asarray(rf.read_array(f"tuning/library/{p}", "n_seeds"))
            if len(crit) == 0:
                continue
            b, case, role = run._expand(crit, X, ns)
            part, _, _ = run._simulate(b, case, role)
            lib = part if lib is None else type(part).concatenate([lib, part])
    return lib


def test_inspect_json_tuning_object(optimistic, capsys):
    _, out, _, _ = optimistic
    assert main(["inspect", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    t = info["tuning"]
    for d in (t, t["paper_design"]):
        for k in ("alpha", "beta", "gamma", "J_th", "gap_normalized", "verified",
                  "iterations", "library_size"):
            assert k in d, k
        assert isinstance(d["verified"], bool)
        assert d["gap_normalized"] == pytest.approx((d["J_d"] - d["J_f"]) / d["J_d"])
    assert t["paper_design"]["alpha"] == 0.85 and t["paper_design"]["J_th"] == 0.7
    assert t["J_th"] == pytest.approx(0.7)  # threshold_scale
    assert info["campaign_type"] == "tuning" and info["J_f"] is not None
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "tuned" in text and "paper" in text


def test_export_fdd(optimistic, tmp_path, capsys):
    _, out, info, _ = optimistic
    t = info["tuning"]
    dst = tmp_path / "fdd-tuned.toml"
    args = ["export-fdd", str(out), "-o", str(dst)]
    if not t["verified"]:
        assert main(args) == 2 and "NOT VERIFIED" in capsys.readouterr().err
        args.append("--allow-unverified")
    assert main(args) == 0
    f = load_fdd(dst)
    assert (f.alpha, f.beta, f.gamma_per_s, f.threshold) == (t["alpha"], t["beta"],
                                                              t["gamma"], t["J_th"])
    base = load_fdd()
    assert (f.a_per_s, f.k0_per_s, f.a_id_mm, f.window) == (base.a_per_s, base.k0_per_s,
                                                           base.a_id_mm, base.window)
    assert "Written by: clearance export-fdd" in dst.read_text()


def test_export_scenario_of_a_tuning_file_replays(optimistic, tmp_path, capsys):
    """export-scenario reads the final design's verification (and, with paper/, the paper
    design's); the exported worst case replays to its stored value."""
    _, out, info, _ = optimistic
    with h5py.File(out, "r") as f:
        its = sorted(int(i) for i in f["tuning/iterations"])
        want = f[f"tuning/iterations/{its[-1]}/verification/stages/J_f/worst"].attrs["value"]
        want_p = f["tuning/paper/verification/stages/J_f/worst"].attrs["value"]
    for which, value in (("J_f", want), ("paper/J_f", want_p)):
        dst = tmp_path / f"{which.replace('/', '_')}.toml"
        assert main(["export-scenario", str(out), which, "-o", str(dst)]) == 0
        capsys.readouterr()
        args = ["simulate", str(dst), "--backend", "kernel", "--json"]
        fdd = dst.with_name(dst.stem + ".fdd.toml")
        if fdd.exists():
            args += ["--fdd", str(fdd)]
        assert main(args) == 0
        assert json.loads(capsys.readouterr().out)["max_theta"] == value
    assert main(["export-scenario", str(out), "paper/J_x", "-o", str(tmp_path / "x.toml")]) == 2
    assert "did you mean 'paper/J_f'" in capsys.readouterr().err


def test_unverified_is_reported_and_refused(tmp_path, capsys):
    """One verification only: an optimistic library cannot be repaired, the campaign says so,
    reports the fresh (worse) bounds and export-fdd refuses the design."""
    camp = tiny_tuning(tmp_path, max_iterations=1)
    out = tmp_path / "u.h5"
    info = _run(camp, out)
    t = info["tuning"]
    assert t["verified"] is False and t["iterations"] == 1
    assert any("NOT VERIFIED" in w for w in info["warnings"])
    h = t["history"][0]
    assert t["J_f"] == max(h["verification"]["J_f"], h["library"]["J_f"])
    assert main(["export-fdd", str(out), "-o", str(tmp_path / "x.toml")]) == 2
    assert "NOT VERIFIED" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_resume_after_interrupt(tmp_path, monkeypatch):
    """Stop a run inside the second verification, resume it: the same generations, library
    and stage evaluations as an uninterrupted run, and the same chosen design."""
    camp = tiny_tuning(tmp_path, grow_every=2)
    ref = tmp_path / "ref.h5"
    info_ref = _run(camp, ref)
    assert info_ref["tuning"]["iterations"] >= 2
    out = tmp_path / "cut.h5"
    assert interrupted_in_second_verification(camp, out, monkeypatch) == 1
    assert inspect_results(out)["status"] == "running"
    info = _run(camp, out, resume=True)
    a, b = _datasets(ref), _datasets(out)
    assert set(a) == set(b)
    for k in a:
        if a[k].dtype.names:  # field by field: NaN equals NaN
            for f in a[k].dtype.names:
                np.testing.assert_array_equal(a[k][f], b[k][f], err_msg=f"{k}: {f}")
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    ta, tb = dict(info_ref["tuning"]), dict(info["tuning"])
    ta.pop("speedup"), tb.pop("speedup")
    assert ta == tb


def _datasets(path: Path) -> dict[str, np.ndarray]:
    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and not name.endswith("/history") and \
                    "/history/" not in name and obj.dtype.kind != "O":
                v = obj[()]
                if name.endswith("/evaluations"):
                    v = v[:int(obj.parent.attrs["n_committed"])]
                out[name] = v
        f.visititems(visit)
    return out


def test_cli_run_dispatches_tuning(tmp_path, capsys):
    camp = tiny_tuning(tmp_path, max_iterations=1)
    out = tmp_path / "c.h5"
    assert main(["run", str(camp), "-o", str(out), "--quiet", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["tuning"]["iterations"] == 1
    assert main(["run", str(camp), "-o", str(out), "--quiet"]) == 2  # finished: refused
    assert "finished run" in capsys.readouterr().err


def test_bad_tuning_tables(tmp_path, capsys):
    camp = tiny_tuning(tmp_path)
    text = camp.read_text()
    for bad, needle in ((text.replace("population = 8\n", "populaton = 8\n"), "populaton"),
                        (text.replace('grow_search = "grow"', 'grow_search = "grw"'), "grw"),
                        (text.replace("max_iterations = 3", "max_iterations = 0"),
                         "max_iterations")):
        p = tmp_path / "bad.toml"
        p.write_text(bad)
        assert main(["run", str(p), "-o", str(tmp_path / "b.h5"), "--quiet"]) == 2
        assert needle in capsys.readouterr().err
        assert not (tmp_path / "b.h5").exists()


def test_shipped_tuning_campaigns_parse():
    for name in ("quick-tuning", "cruise-tuning"):
        tc = load_tuning_campaign(ROOT / "campaigns" / f"{name}.toml")
        assert tc.tuning.paper == TC.PAPER_DESIGN
        assert {cc.criterion.kind for cc in tc.campaign.criteria} == {
            "false_alarm", "detection", "detection_time"}
        # the six Table 1 points; the cruise tuning also the liquid and solid OFC bands
        assert len(tc.case_names) == (6 if name == "quick-tuning" else 8)
        bands = [c for c in tc.case_names if c.endswith("-0.15625-10")]
        assert bands == ([] if name == "quick-tuning" else ["liquid-0.15625-10",
                                                             "solid-0.15625-10"])


def test_compare_skips_unachievable_cases_and_reports_them():
    """A fault case that no front design meets (excluded from the choice) is not an
    optimistic library, but its violation is reported; the other cases still compare."""
    from types import SimpleNamespace

    run = object.__new__(TC.TuningRun)
    run.cfg = SimpleNamespace(tolerance=1e-9)
    run.tc = SimpleNamespace(case_names=("liquid-1.5", "solid-1.5"))
    run.required = np.array([True, True])
    pred = {"J_f": 0.2, "J_d": 1.2, "theta_det": [0.5, 2.5], "excluded_cases": [1]}
    ver = {"J_f": 0.2, "J_d": 1.2, "theta_det": {"liquid-1.5": 0.5, "solid-1.5": 10.0}}
    assert run.compare(pred, ver) == []
    (msg,) = run.unachievable(pred, ver)
    assert "theta_det/solid-1.5" in msg and "VIOLATED" in msg and "10" in msg
    # without the exclusion the same numbers are an optimistic library
    assert run.compare({**pred, "excluded_cases": []}, ver) == ["theta_det/solid-1.5"]
    # an included case that got worse still fails, J_f / J_d too
    worse = {**ver, "J_f": 0.21, "theta_det": {"liquid-1.5": 0.6, "solid-1.5": 10.0}}
    assert run.compare(pred, worse) == ["J_f", "theta_det/liquid-1.5"]
    # a case that is not a requirement (below A_req(f)) is neither compared nor a violation
    run.required = np.array([True, False])
    assert run.compare({**pred, "excluded_cases": []}, ver) == []
    assert run.unachievable(pred, ver) == []


def test_frequency_error_is_not_a_tuning_criterion(tmp_path):
    """A tuning campaign with [frequency_error]: a one-line error naming the table."""
    from clearance.errors import ConfigError

    text = (ROOT / "campaigns" / "quick-tuning.toml").read_text(encoding="utf-8")
    text += ('\n[frequency_error]\nonset_s = [1.0, 1.5]\nsearches = ["ga"]\n')
    p = tmp_path / "qt.toml"
    p.write_text(text.replace('"../configs/', f'"{ROOT}/configs/'), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[frequency_error\]"):
        load_tuning_campaign(p)


def test_tuning_campaign_marks_the_points_below_a_req():
    """The cruise tuning's cases: the Table 1 points below their kind's A_req(f) are not
    requirements of the tuning either (the clearance's rule, FaultCase.required)."""
    from clearance.tuning.spec import load_tuning_campaign
    from tests.conftest import ROOT

    tc = load_tuning_campaign(ROOT / "campaigns" / "cruise-tuning.toml")
    req = dict(zip(tc.case_names, tc.required_mask.tolist()))
    cases = {cc.case.name: cc.case for cc in tc.campaign.criteria if cc.case is not None}
    assert req == {n: cases[n].required for n in tc.case_names}
    assert any(req.values())
