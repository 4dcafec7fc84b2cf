"""``clearance report`` of a tuning results file: the clearance sections come from the
verification of the final design (not from the file root, where a tuning file has no
``/stages``), the paper design's verification stands beside it, the iterations are listed,
and an interrupted tuning file renders with what is missing."""

from __future__ import annotations

import base64
import dataclasses
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.cli import main
from clearance.io.storage import open_results
from clearance.io.view import SubTree
from clearance.report import build_report
from tests.report.test_report import _decode, _parse

CASE = "liquid-1.5"
FIGURES = {
    "worst_J_f.png",
    "worst_J_d.png",
    f"worst_theta_det_{CASE}.png",
    "table1.png",
    "montecarlo.png",
    "convergence.png",
    "pareto.png",
    "baseline.png",
}


def _final(path: Path) -> tuple[int, str]:
    """The last tuning iteration of a file and the group of its verification."""
    with h5py.File(path, "r") as f:
        it = max(int(k) for k in f["tuning/iterations"])
    return it, f"tuning/iterations/{it}/verification"


def _text(path: str | Path) -> str:
    return " ".join(_parse(path).text)


def test_tuning_report_has_the_clearance_sections_and_figures(tuning_report):
    r = tuning_report
    page = _parse(r["html"])
    assert {
        "verdict",
        "provenance",
        "stages",
        "tuning",
        "bounds",
        "table1",
        "montecarlo",
        "convergence",
        "baseline",
    } <= set(page.sections)
    out = Path(r["html"]).parent
    files = {im["data-file"] for im in page.images}
    assert FIGURES <= files
    assert FIGURES <= {Path(f).name for f in r["figures"]}
    for im in page.images:
        img = _decode(im["src"])
        assert img.format == "PNG" and img.size[0] >= 600 and img.size[1] >= 300
        # the PNG next to the page is the embedded one
        assert (out / im["data-file"]).read_bytes() == base64.b64decode(im["src"].split(",", 1)[1])
    assert not r["missing"], r["missing"]
    assert not r["notes"], r["notes"]


def test_tuning_report_shows_the_final_verification(tuning_results, tuning_report):
    it, vg = _final(tuning_results)
    with h5py.File(tuning_results, "r") as f:
        assert "stages" not in f  # a tuning file has no clearance at its root
        res = dict(f[f"{vg}/results"].attrs)
        theta = float(f[f"{vg}/results/theta_det/{CASE}"].attrs["theta_det"])
        worst_jf = float(f[f"{vg}/stages/J_f/worst"].attrs["value"])
        n_val = int(f[f"{vg}/stages/J_f"].attrs["validation_n"])
        verified = bool(f[f"tuning/iterations/{it}"].attrs["verified"])
        root_fdd = f.attrs["fdd_toml"]
        ver_fdd = f[vg].attrs["fdd_toml"]
    rep = json.loads(Path(tuning_report["json"]).read_text(encoding="utf-8"))
    v = rep["verification"]
    assert v["prefix"] == vg and v["iteration"] == it and v["verified"] is verified
    assert v["J_f"] == pytest.approx(float(res["J_f"]), rel=1e-12)
    assert v["J_d"] == pytest.approx(float(res["J_d"]), rel=1e-12)
    assert v["threshold"] == pytest.approx(float(res["threshold"]), rel=1e-12)
    assert rep["worst"]["J_f"]["attrs"]["value"] == pytest.approx(worst_jf, rel=1e-12)
    (row,) = rep["table1"]
    assert row["case"] == CASE and row["theta_det"] == pytest.approx(theta, abs=1e-12)
    # the verdicts are those of the verification clearance
    assert [x["status"] for x in rep["verdicts"]][:2] == [
        "PASS" if float(res["J_f"]) < float(res["threshold"]) else "FAIL",
        "PASS" if float(res["J_d"]) > float(res["threshold"]) else "FAIL",
    ]
    assert rep["results"]["campaign_type"] == "tuning"  # still what `inspect` shows
    text = _text(tuning_report["html"])
    assert f"iteration {it} ({vg})" in text
    assert ("VERIFIED, the fresh clearance" if verified else "NOT VERIFIED") in text
    assert f"n = {n_val} samples" in text  # the Monte Carlo validation of the verification
    # the baseline re-simulated the verification's scenarios with the tuned design's FDD:
    # the DFT monitor's values reproduce the stored ones
    assert ver_fdd != root_fdd
    bl = rep["baseline"]
    assert bl["replay_max_diff"] <= 1e-12
    assert [c["case"] for c in bl["cases"]] == [CASE]
    assert bl["cases"][0]["dft_theta_det_campaign"] == pytest.approx(theta, abs=1e-12)
    # the tuned design's FDD text is among the stored configurations
    assert f"iterations/{it}/verification/fdd_toml" in text


def test_tuning_report_has_the_paper_design_beside(tuning_results, tuning_report):
    pg = "tuning/paper/verification"
    with h5py.File(tuning_results, "r") as f:
        p_theta = float(f[f"{pg}/results/theta_det/{CASE}"].attrs["theta_det"])
        p_res = dict(f[f"{pg}/results"].attrs)
    rep = json.loads(Path(tuning_report["json"]).read_text(encoding="utf-8"))
    (row,) = rep["table1"]
    assert row["paper_design_theta_det"] == pytest.approx(p_theta, abs=1e-12)
    assert row["paper_theta_det"] == 0.68  # the paper's own Table 1 column is kept
    pv = rep["paper_verification"]
    assert pv["status"] == "complete" and pv["design"]["alpha"] == 0.85
    for k in ("J_f", "J_d", "threshold"):
        assert pv[k] == pytest.approx(float(p_res[k]), rel=1e-12)
    assert pv["gap"] == pytest.approx(float(p_res["J_d"]) - float(p_res["J_f"]), rel=1e-9)
    page = _parse(tuning_report["html"])
    text = " ".join(page.text)
    assert "ϑ_det paper design (our plant)" in text and "ϑ_det paper" in text
    assert "paper design (our plant, verification)" in text
    assert f"{p_theta:.3f}" in text and f"{float(p_res['J_f']):.6g}" in text
    md = Path(tuning_report["markdown"]).read_text(encoding="utf-8")
    assert "| ϑ_det paper design (our plant) | ϑ_det paper |" in md
    line = next(ln for ln in md.splitlines() if ln.startswith("| Liquid | 1.5 Hz |"))
    assert f"| {row['theta_det']:.3f} | {p_theta:.3f} | 0.68 |" in line
    assert f"| J_d | {rep['verification']['J_d']:.6g} | {float(p_res['J_d']):.6g} |" in md


def test_tuning_report_lists_the_iterations(tuning_results, tuning_report):
    with h5py.File(tuning_results, "r") as f:
        its = sorted(int(k) for k in f["tuning/iterations"])
        att = {i: dict(f[f"tuning/iterations/{i}"].attrs) for i in its}
    rep = json.loads(Path(tuning_report["json"]).read_text(encoding="utf-8"))
    got = rep["iterations"]
    assert [h["iteration"] for h in got] == its
    # the tiny library (one fault-free scenario) is optimistic at first
    assert att[its[0]]["verified"] == False  # noqa: E712 (numpy bool)
    for h in got:
        a = att[h["iteration"]]
        ch, ver = json.loads(a["chosen_json"]), json.loads(a["verification_json"])
        assert h["alpha"] == pytest.approx(ch["alpha"]) and h["J_th"] == ch["threshold"]
        assert h["library"]["J_f"] == pytest.approx(ch["J_f"])
        assert h["verification"]["J_f"] == pytest.approx(ver["J_f"])
        assert h["verified"] is bool(a["verified"])
        assert h["result"].startswith("verified" if a["verified"] else "OPTIMISTIC")
    text = _text(tuning_report["html"])
    assert "Iterations (tune on the library, verify by a fresh clearance)" in text
    assert "OPTIMISTIC (J_f" in text
    md = Path(tuning_report["markdown"]).read_text(encoding="utf-8")
    assert "## Tuning" in md
    rows = [
        ln for ln in md.splitlines() if ln.startswith("| ") and ln.split("|")[1].strip().isdigit()
    ]
    assert len(rows) == len(its)


def test_clearance_view_of_a_verification(tuning_results):
    it, vg = _final(tuning_results)
    with open_results(tuning_results, "r", kind="campaign") as rf:
        root = rf.read_attrs("/")
        view = SubTree(rf, vg, merged_root=True)
        a = view.read_attrs("/")
        assert view.exists and a["status"] == "complete"
        assert a["fdd_toml"] == rf.read_attrs(vg)["fdd_toml"] != root["fdd_toml"]
        assert a["campaign_toml"] == root["campaign_toml"]  # the root's texts stay visible
        assert view.has("stages/J_f/worst") and not rf.has("stages/J_f/worst")
        assert view.read_attrs("stages/J_f")["value"] == rf.read_attrs(f"{vg}/stages/J_f")["value"]
        gone = SubTree(rf, "tuning/iterations/99/verification", merged_root=True)
        assert not gone.exists and gone.read_attrs("/")["status"] == "missing"
        assert list(gone.read_attrs("/")["stages"]) == list(root["stages"])


def _drop_verifications(path: Path) -> None:
    """What a tuning run stopped before its first verification leaves: iterations without
    verification, no paper verification, no final front nor summary, status running."""
    with h5py.File(path, "r+") as f:
        for it in list(f["tuning/iterations"]):
            g = f["tuning/iterations"][it]
            if "verification" in g:
                del g["verification"]
            for k in ("verified", "fails", "verification_json"):
                if k in g.attrs:
                    del g.attrs[k]
            g.attrs["status"] = "partial"
        del f["tuning/paper"]
        del f["tuning/front_F"]
        del f["tuning/front_X"]
        del f["tuning"].attrs["summary_json"]
        f["tuning"].attrs["status"] = "running"
        f.attrs["status"] = "running"


def test_report_of_a_tuning_file_without_verification(tuning_results, tmp_path):
    res = tmp_path / "stopped.h5"
    shutil.copy(tuning_results, res)
    _drop_verifications(res)
    last, _ = _final(res)
    r = build_report(res, tmp_path / "rep")
    page = _parse(r["html"])
    assert {"verdict", "stages", "tuning", "bounds", "table1"} <= set(page.sections)
    assert "montecarlo" not in page.sections and "baseline" not in page.sections
    text = " ".join(page.text)
    assert "No verification clearance is in the file yet" in text
    assert "Unfinished campaign" in text
    assert "not computed (stage missing)" in text
    assert "The worst case of J_f is not in the file (stage missing)." in text
    assert "is not in the file yet: its column in the bounds and Table 1 is empty" in text
    assert "the final Pareto front is not in the file yet" in text
    assert "no verification yet" in text  # the iterations table
    assert r["missing"][f"iterations/{last}/verification"] == "missing"
    assert r["missing"]["paper/verification"] == "missing"
    assert [v["status"] for v in r["verdicts"]] == ["NOT ASSESSED"] * 3
    assert any("baseline comparison not computed" in n for n in r["notes"])
    for im in page.images:
        _decode(im["src"])
    rep = json.loads(Path(r["json"]).read_text(encoding="utf-8"))
    assert rep["verification"]["iteration"] is None
    assert rep["paper_verification"]["status"] == "missing"
    assert len(rep["iterations"]) == last + 1
    md = Path(r["markdown"]).read_text(encoding="utf-8")
    assert "No verification clearance is in the file yet" in md
    assert f"`iterations/{last}/verification`: missing" in md
    assert "ϑ_det paper design (our plant)" in md  # the column is there, empty


def test_report_of_a_tuning_file_with_an_unfinished_verification(tuning_results, tmp_path, capsys):
    res = tmp_path / "running.h5"
    shutil.copy(tuning_results, res)
    it, vg = _final(res)
    with h5py.File(res, "r+") as f:
        del f[f"{vg}/stages/theta_det"]
        del f[f"{vg}/results"]
        f[vg].attrs["status"] = "running"
        for k in ("verified", "fails", "verification_json"):
            del f[f"tuning/iterations/{it}"].attrs[k]
        f[f"tuning/iterations/{it}"].attrs["status"] = "partial"
        del f["tuning/paper"]
        del f["tuning"].attrs["summary_json"]
        f["tuning"].attrs["status"] = "running"
        f.attrs["status"] = "running"
        jf = float(f[f"{vg}/stages/J_f"].attrs["value"])
    out = tmp_path / "rep"
    code = main(["report", str(res), "-o", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "unfinished stages" in cap.out and f"iterations/{it}/verification" in cap.out
    page = _parse(out / "report.html")
    text = " ".join(page.text)
    assert f"iteration {it} ({vg}): the verification is running (not finished)" in text
    assert f"iterations/{it}/verification/theta_det/{CASE}/ga" in text
    assert f"{jf:.6g}" in text  # J_f of the unfinished verification
    assert "worst_J_f.png" in {im["data-file"] for im in page.images}
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert rep["missing"][f"iterations/{it}/verification/theta_det/{CASE}/ga"] == "missing"
    assert rep["iterations"][-1]["result"] == "verification running"
    v = {x["requirement"]: x["status"] for x in rep["verdicts"]}
    assert v["ϑ_det ≤ 1"] == "NOT ASSESSED"


def test_library_worse_than_verification_fails_the_verdict():
    """A case the verification found within 1 but the library (earlier verifications' worst
    cases) says is missed must not pass the ϑ_det verdict."""
    from clearance.campaign.inspection import ClearanceInspection
    from clearance.report.data import ReportData, TuningData
    from clearance.report.table import Table1Row
    from clearance.report.verdicts import library_worse, verdicts

    def row(case, theta):
        kind, f = case.split("-")
        return Table1Row(type=kind, frequency_hz=float(f), t_detec_s=3.0 / float(f),
                         t_id_minus_tf_s=theta * 3.0 / float(f), theta_det=theta,
                         paper_theta_det=None, paper_t_detec_s=None, paper_t_id_minus_tf_s=None,
                         case=case, amplitude_mm=None, identified=True, identified_hz=None)

    rows = [row("solid-1.5", 0.8), row("liquid-7", 0.6)]
    info = ClearanceInspection.from_dict(
        {"J_f": 0.1, "J_d": 1.2, "threshold": 0.7, "validation": {},
         "stages": {"theta_det/solid-1.5/de": "complete", "theta_det/liquid-7/de": "complete"}})
    chosen = {"library": {"theta_det": {"solid-1.5": 10.0, "liquid-7": 0.5}}}
    tuning = TuningData(front=np.zeros((0, 2)), chosen=chosen, paper=None,
                        population=np.zeros((0, 2)), rule=None, status="complete",
                        objectives=["gap", "theta_det"], evaluations=0, final_front=True,
                        front_iteration=None, final_summary=True, speedup=None)
    data = ReportData(inspection=info, info=info, rows=tuple(rows), tuning=tuning)
    assert library_worse(data) == [("solid-1.5", 10.0)]
    v = dataclasses.asdict({d.requirement: d for d in verdicts(data)}["ϑ_det ≤ 1"])
    assert v["status"] == "FAIL" and "NOT IDENTIFIED" in v["text"]
    chosen["library"]["theta_det"]["solid-1.5"] = 0.85
    assert {d.requirement: d for d in verdicts(data)}["ϑ_det ≤ 1"].status == "PASS"
