"""The clearance's Table 1 -- ``campaigns/cruise-clearance.toml`` at its full budgets -- against
the golden file ``tests/golden/table1_cruise.json``, and the README's Table 1 against the same
file.

The tests marked ``cruise`` need ``results/cruise-clearance.h5``, a complete run of the current
campaign file (about 7 min on 2 cores): ``.ci/run`` runs that campaign beside the default
tests and then ``python -m pytest -m cruise -q``.  Without that file they fail (they do not
skip: a missing clearance is not a pass).  The default run (``-m "not slow and not cruise"``)
checks the golden file itself and that the README shows its numbers.

The tolerances are those of :func:`clearance.report.table.compare_golden` (ϑ_det to 2 samples
over t_detec, t_id - t_f to 0.02 s, bounds to 5 %, rows, identification and each row's
verdict exact).  The golden file is regenerated only on purpose::

    clearance table --results results/cruise-clearance.h5 --record-violations \\
        --write-golden tests/golden/table1_cruise.json
"""

from __future__ import annotations

import hashlib
import re

import pytest

from clearance.report.table import (
    CRUISE_GOLDEN_COMMAND,
    PAPER_TABLE1,
    check_requirements,
    compare_golden,
    load_golden,
    table_of,
)
from tests.conftest import CRUISE, CRUISE_GOLDEN, CRUISE_RESULTS, ROOT

README = ROOT / "README.md"


@pytest.fixture(scope="module")
def golden() -> dict:
    return load_golden(CRUISE_GOLDEN)


def _sha(path) -> str:
    return hashlib.sha256(path.read_text(encoding="utf-8").encode("utf-8")).hexdigest()


def test_cruise_golden_is_the_current_campaign(golden):
    """The golden file was written from the current campaign file, with its violations."""
    assert golden["campaign"] == "cruise-clearance"
    assert golden["campaign_toml_sha256"] == _sha(CRUISE), (
        "campaigns/cruise-clearance.toml changed since tests/golden/table1_cruise.json was "
        f"written: run the campaign, check the table and regenerate it: {CRUISE_GOLDEN_COMMAND}")
    assert golden["regenerate"] == CRUISE_GOLDEN_COMMAND
    paper = {(r["type"], r["frequency_hz"]) for r in golden["rows"]
             if (r["type"], r["frequency_hz"]) in PAPER_TABLE1}
    assert paper == set(PAPER_TABLE1)  # the six Table 1 cases, plus the band rows
    assert golden["bounds"]["J_d"] > golden["bounds"]["J_f"]
    # a row below its kind's A_req(f) ("a_req_mm") is reported, not required
    violated = {r["case"] for r in golden["rows"]
                if (not r["identified"] or r["theta_det"] > 1.0) and r.get("a_req_mm") is None}
    # every violated row is listed among the recorded violations, and nothing else
    rows_listed = [v for v in golden["violations"] if "Hz:" in v]
    assert len(rows_listed) == len(violated)
    # and a row is "not required" exactly when its case lies below its kind's A_req(f)
    from clearance.campaign import load_campaign

    cases = {cc.case.name: cc.case for cc in load_campaign(CRUISE).criteria
             if cc.case is not None}
    for r in golden["rows"]:
        c = cases[r["case"]]
        assert (r.get("a_req_mm") is None) == c.required, r
        if not c.required:
            assert c.amplitude_mm[1] < r["a_req_mm"] == pytest.approx(c.below_a_req_mm)


def _readme_table() -> list[list[str]]:
    """The rows of the README's Table 1 block (between its begin/end markers)."""
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- table1-cruise:begin -->(.*?)<!-- table1-cruise:end -->", text, re.S)
    assert m, "README.md has no <!-- table1-cruise:begin --> ... end block"
    rows = []
    for line in m.group(1).splitlines():
        if line.startswith("| Liquid") or line.startswith("| Solid"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def test_readme_table1_is_the_golden(golden):
    """README's Table 1 shows the golden file's rows: ϑ_det to its 3 printed decimals, t_id -
    t_f to 2, the verdict and the identification (the README must show the clearance's
    table, not another)."""
    readme = _readme_table()
    assert len(readme) == len(golden["rows"])
    for cells, g in zip(readme, golden["rows"]):
        assert cells[0].lower() == g["type"]
        assert float(cells[1].split()[0]) == pytest.approx(g["frequency_hz"], rel=1e-5)
        if g["identified"]:
            assert float(cells[5].split()[0]) == pytest.approx(g["t_id_minus_tf_s"], abs=0.005)
        else:
            assert cells[5] == "MISSED"
        assert float(cells[8]) == pytest.approx(g["theta_det"], abs=0.0005)
        late = not g["identified"] or g["theta_det"] > 1.0
        if g.get("a_req_mm") is None:
            assert ("NO" in cells[10]) == late
        else:  # below A_req(f): reported, not required
            assert cells[10] == ("yes" if not late else
                                 f"no (below A_req = {g['a_req_mm']:.3g} mm: not required)")


@pytest.mark.cruise
def test_cruise_clearance_matches_golden(golden):
    """CI's full cruise clearance reproduces the golden Table 1 and bounds."""
    assert CRUISE_RESULTS.exists(), (
        f"{CRUISE_RESULTS} is missing: run `clearance run campaigns/cruise-clearance.toml -o "
        "results/cruise-clearance.h5` first (.ci/run does)")
    t = table_of(CRUISE_RESULTS)
    assert t["info"].get("status") == "complete"
    assert t["campaign_toml"] == CRUISE.read_text(encoding="utf-8"), (
        "results/cruise-clearance.h5 was not written by the current campaign file")
    problems = compare_golden(t["rows"], golden, t["info"])
    assert not problems, ("Table 1 of the cruise clearance differs from "
                          "tests/golden/table1_cruise.json:\n" + "\n".join(problems)
                          + f"\n(regenerate only on purpose: {CRUISE_GOLDEN_COMMAND})")
    assert len(check_requirements(t["info"], t["rows"])) == len(golden["violations"])
