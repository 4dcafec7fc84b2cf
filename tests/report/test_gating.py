"""Gating (issue 13): ``--strict`` exits 1 on a FAIL verdict or a recorded warning, the
``--json`` outputs carry the verdicts, ``clearance report --junit`` writes one JUnit test case
per requirement; ``clearance verify`` passes on the quick campaign's and a tuning file."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET

import pytest

from clearance.campaign import load_campaign, run_campaign
from clearance.campaign.inspection import ClearanceInspection
from clearance.cli import main
from clearance.report.gating import EVIDENCE, gate, junit_xml
from clearance.verify import verify_results
from tests.test_campaign import tiny


@pytest.fixture(scope="module")
def bad_design(tmp_path_factory):
    """The tiny campaign with a fixed threshold J_th = 0.05, below any J_f: a FAIL."""
    d = tmp_path_factory.mktemp("bad")
    camp = tiny(d)
    camp.write_text(camp.read_text(encoding="utf-8").replace(
        "kappa = 0.5", "kappa = 0.5\nthreshold = 0.05"), encoding="utf-8")
    return camp, d / "bad.h5"


def test_strict_run_exits_1_on_a_bad_design(bad_design, capsys):
    camp, out = bad_design
    code = main(["run", str(camp), "-o", str(out), "--quiet", "--strict"])
    err = capsys.readouterr().err
    assert code == 1
    assert "clearance: strict: FAIL: no false alarm: J_f =" in err
    assert main(["inspect", str(out)]) == 0  # without --strict: a report, not a gate
    capsys.readouterr()
    assert main(["inspect", str(out), "--strict", "--json"]) == 1
    js = json.loads(capsys.readouterr().out)
    v = {r["requirement"]: r["status"] for r in js["verdicts"]}
    assert v["no false alarm"] == "FAIL" and js["strict"]["ok"] is False


def test_junit_one_case_per_requirement(bad_design, tmp_path, capsys):
    _, out = bad_design
    if not out.exists():
        run_campaign(load_campaign(bad_design[0]), out, quiet=True,
                     stream=open(os.devnull, "w"))
    junit = tmp_path / "junit.xml"
    code = main(["report", str(out), "-o", str(tmp_path / "rep"), "--no-baseline", "--quiet",
                 "--junit", str(junit), "--strict"])
    assert code == 1
    capsys.readouterr()
    root = ET.parse(junit).getroot()
    suite = root.find("testsuite")
    cases = {c.get("name"): c for c in suite.findall("testcase")}
    assert set(cases) == {"no false alarm", "no missed detection", "ϑ_det ≤ 1", EVIDENCE}
    assert cases["no false alarm"].find("failure") is not None
    g = gate(out)
    n_fail = sum(1 for r in g["verdicts"] if r["status"] == "FAIL") + (not not g["warnings"])
    assert int(suite.get("failures")) == n_fail == len(suite.findall("testcase/failure"))
    for r in g["verdicts"]:  # each case says what the report says
        assert r["text"] in cases[r["requirement"]].find("system-out").text


def test_quick_campaign_gate_and_verify(quick_results, capsys):
    g = gate(quick_results)
    assert [r["requirement"] for r in g["verdicts"]] == ["no false alarm",
                                                         "no missed detection", "ϑ_det ≤ 1"]
    code = main(["inspect", str(quick_results), "--strict"])
    assert code == (0 if g["ok"] else 1)
    xml = junit_xml(g)
    assert ET.fromstring(xml.split("\n", 1)[1]).find("testsuite").get("tests") == "4"
    out = verify_results(quick_results, sample=4, seed=0)
    assert out["ok"], out["first_mismatch"]


def test_tuning_file_verifies(tuning_results, tmp_path):
    out = verify_results(tuning_results, sample=4, seed=0)
    assert out["ok"], out["first_mismatch"]
    assert any(c["check"].startswith("paper design verification") for c in out["checks"])
    # a verification stage with a row cut off is found (this tiny campaign grows nothing)
    import shutil

    import h5py

    bad = tmp_path / "verification.h5"
    shutil.copy(tuning_results, bad)
    with h5py.File(bad, "r+") as f:
        groups: list[str] = []
        f.visititems(lambda n, o: groups.append(n) if n.endswith("/evaluations") and (
            "/verification/" in n) else None)
        g = f[groups[0]].parent
        g.attrs["n_committed"] = int(g.attrs["n_committed"]) - 1
    res = verify_results(bad, sample=0, seed=0)
    assert not res["ok"] and "stage integrity" in res["first_mismatch"], res


def test_report_shows_the_independent_searches(quick_report):
    from clearance.report.html import _md, re_search_rows
    from clearance.results import inspect_results

    md = open(quick_report["markdown"], encoding="utf-8").read()
    assert "## Independent searches" in md
    info = json.loads(open(quick_report["json"], encoding="utf-8").read())["results"]
    rows = re_search_rows(ClearanceInspection.from_dict(info).criteria)
    assert [r[1] for r in rows if r[0] == "J_f"] == ["de"]  # one row per stage, named once
    stages = [r[1] for r in rows]
    assert "de.r2" in stages and "ga.r2" in stages
    for r in rows:  # every row of the table, as the summary writes it
        assert "| " + " | ".join(_md(c) for c in r) + " |" in md.splitlines(), r
    assert inspect_results(info["file"])["criteria"]["J_f"]["re_search"]["n"] == 2
    html = open(quick_report["html"], encoding="utf-8").read()
    assert "Independent searches of each bound" in html
