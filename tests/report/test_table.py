"""Table 1 of the quick campaign against the golden file ``tests/golden/table1_quick.json``.

The golden file holds the rows computed by the code from the quick campaign and the
tolerances it is compared with (argued in :mod:`clearance.report.table`): exact row set,
types, frequencies and identification; t_detec to 1e-9 s; t_id − t_f to 2 samples (0.02 s);
ϑ_det to 2 samples over t_detec (0.047 at 7 Hz, 0.010 at 1.5 Hz, 0.0033 at 0.5 Hz); J_f,
J_d, J_th to 5 %.  It is regenerated only by the explicit command

    clearance table --results results/quick.h5 --write-golden tests/golden/table1_quick.json

never by these tests.  Besides matching it, the table must satisfy the requirements: no
ϑ_det > 1, J_d > J_f, no missing row.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import shutil

import pytest

from clearance.cli import main
from clearance.report.table import (
    PAPER_TABLE1,
    Table1Row,
    check_requirements,
    compare_golden,
    load_golden,
    markdown_table,
    table_rows,
)
from clearance.results import inspect_results, resolve_results
from tests.conftest import GOLDEN, QUICK


@pytest.fixture(scope="module")
def golden() -> dict:
    return load_golden(GOLDEN)


@pytest.fixture(scope="module")
def table(quick_results):
    info = inspect_results(quick_results)
    return info, table_rows(info)


def test_golden_file_is_sane(golden):
    """The golden file itself: six rows of the paper's cases, all within the requirement."""
    assert {(r["type"], r["frequency_hz"]) for r in golden["rows"]} == set(PAPER_TABLE1)
    assert all(r["identified"] and r["theta_det"] <= 1.0 for r in golden["rows"])
    assert golden["bounds"]["J_d"] > golden["bounds"]["J_f"]
    assert golden["tolerances"]["samples"] == 2 and golden["tolerances"]["ts_s"] == 0.01
    assert "--write-golden" in golden["regenerate"]


def test_table_matches_golden(table, golden):
    info, rows = table
    sha = hashlib.sha256(QUICK.read_text(encoding="utf-8").encode("utf-8")).hexdigest()
    assert sha == golden["campaign_toml_sha256"], (
        "campaigns/quick.toml changed since the golden file was written; check the new table "
        f"and regenerate it on purpose: {golden['regenerate']}")
    problems = compare_golden(rows, golden, info)
    assert not problems, "Table 1 differs from tests/golden/table1_quick.json:\n" + "\n".join(
        problems) + f"\n(regenerate only on purpose: {golden['regenerate']})"


def test_table_meets_requirements(table):
    info, rows = table
    assert len(rows) == 6
    assert not check_requirements(info, rows)
    assert all(r.theta_det <= 1.0 and r.identified for r in rows)
    assert info["J_d"] > info["J_f"]


def test_tampered_golden_fails(table, golden):
    info, rows = table
    # beyond the tolerance: 7 Hz, 3 samples over t_detec (tolerance 2 samples)
    bad = copy.deepcopy(golden)
    r7 = next(r for r in bad["rows"] if r["frequency_hz"] == 7.0)
    r7["theta_det"] += 3 * 0.01 / r7["t_detec_s"]
    assert any("theta_det" in p for p in compare_golden(rows, bad, info))
    # within it: one sample
    ok = copy.deepcopy(golden)
    r7 = next(r for r in ok["rows"] if r["frequency_hz"] == 7.0)
    r7["theta_det"] += 1 * 0.01 / r7["t_detec_s"]
    assert not compare_golden(rows, ok, info)
    # a row the code no longer produces, an identification flag, t_id - t_f, a bound
    for mutate, what in [
        (lambda g: g["rows"].pop(0), "not in the golden file"),
        (lambda g: g["rows"][1].update(identified=False), "identified"),
        (lambda g: g["rows"][2].update(t_id_minus_tf_s=g["rows"][2]["t_id_minus_tf_s"] + 0.05),
         "t_id - t_f"),
        (lambda g: g["bounds"].update(J_f=g["bounds"]["J_f"] * 1.2), "J_f"),
    ]:
        g = copy.deepcopy(golden)
        mutate(g)
        problems = compare_golden(rows, g, info)
        assert problems and any(what in p for p in problems), (what, problems)
    # a row missing from ours, and an extra one
    assert any("missing" in p for p in compare_golden(rows[1:], golden, info))
    assert any("not in the golden" in p for p in
               compare_golden(rows + [dataclasses.replace(rows[0], frequency_hz=3.0,
                                                          case="liquid-3")], golden, info))
    # a row is its case: the same case at another frequency is a difference, not a new row
    moved = [dataclasses.replace(rows[0], frequency_hz=0.6)] + list(rows[1:])
    assert any("frequency" in p for p in compare_golden(moved, golden, info))
    # a verdict that flips is a difference even within the tolerance
    flip = copy.deepcopy(golden)
    r = flip["rows"][0]
    r["theta_det"] = 1.0 + 1e-6 if r["theta_det"] <= 1.0 else 1.0
    row0 = dataclasses.replace(rows[0], theta_det=r["theta_det"] + (-2e-6 if r["theta_det"] > 1
                                                                     else 2e-6))
    assert any("requirement" in p for p in compare_golden([row0] + list(rows[1:]), flip, info))


def test_requirement_violations_are_reported(table):
    info, rows = table
    slow = list(rows)
    slow[4] = dataclasses.replace(slow[4], theta_det=1.2)
    assert any("> 1" in p for p in check_requirements(info, slow))
    missed = list(rows)
    missed[0] = dataclasses.replace(missed[0], identified=False)
    assert any("NOT IDENTIFIED" in p for p in check_requirements(info, missed))
    neg = dict(info, J_d=info["J_f"] * 0.9)
    assert any("negative detection gap" in p for p in check_requirements(neg, rows))
    assert any("missing" in p for p in check_requirements(info, rows[:-1]))


def test_cli_json_and_markdown(quick_results, golden, tmp_path, capsys):
    assert main(["table", "--results", str(quick_results), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    keys = {"type", "frequency_hz", "t_detec_s", "t_id_minus_tf_s", "theta_det",
            "paper_theta_det"}
    assert all(keys <= set(r) for r in rows) and len(rows) == 6
    assert not compare_golden([Table1Row.from_dict(r) for r in rows], golden)
    for r in rows:
        assert r["paper_theta_det"] == PAPER_TABLE1[(r["type"], r["frequency_hz"])]["theta_det"]
    md = tmp_path / "t1.md"
    assert main(["table", "--results", str(quick_results), "-o", str(md)]) == 0
    text = md.read_text(encoding="utf-8")
    assert text.count("\n| Liquid |") == 3 and text.count("\n| Solid |") == 3
    assert "0.82" in text and "Varga" in text  # the paper's values and the citation
    assert "SMOKE TEST, NOT A CLEARANCE" in text  # the quick campaign's table says what it is
    assert text == markdown_table([Table1Row.from_dict(r) for r in rows],
                                  inspect_results(quick_results))


def test_write_golden_only_on_request(quick_results, golden, tmp_path, capsys):
    before = GOLDEN.read_bytes()
    g = tmp_path / "g.json"
    assert main(["table", "--results", str(quick_results), "--write-golden", str(g)]) == 0
    capsys.readouterr()
    new = load_golden(g)
    assert new["tolerances"] == golden["tolerances"]
    info = inspect_results(quick_results)
    assert not compare_golden(table_rows(info), new, info)
    assert GOLDEN.read_bytes() == before  # the tests never touch the committed golden file


def test_table_reuses_a_complete_results_file(quick_results, tmp_path, monkeypatch):
    """``clearance table --campaign`` reuses results/<name>.h5 when it is complete."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results").mkdir()
    dst = tmp_path / "results" / "quick.h5"
    shutil.copy(quick_results, dst)
    mtime = dst.stat().st_mtime_ns
    import io

    out = resolve_results(QUICK, None, quiet=True, stream=io.StringIO())
    assert out.resolve() == dst.resolve() and dst.stat().st_mtime_ns == mtime


def test_missing_results_file_is_one_line_error(tmp_path, capsys):
    assert main(["table", "--results", str(tmp_path / "none.h5")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("clearance: error:") and err.count("\n") == 1
