"""``clearance compare A.h5 B.h5``: the quick campaign with the paper's design (A) against the
same campaign with the shipped tuned design (B): deltas, Table 1, verdicts, the JSON, the
HTML page with the overlaid Monte Carlo histograms, and bad input as one line, exit 2."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import clearance
from clearance.cli import main
from clearance.report.compare import compare_results, format_compare

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tuned_results(tmp_path_factory) -> Path:
    """campaigns/quick.toml with the shipped FDD file (the tuned design) instead of the
    paper's: another design, hence other bounds, J_th and ϑ_det."""
    from clearance.campaign import load_campaign, run_campaign

    d = tmp_path_factory.mktemp("compare")
    text = (ROOT / "campaigns" / "quick.toml").read_text(encoding="utf-8")
    assert 'fdd = "../configs/fdd-paper.toml"' in text
    text = text.replace('fdd = "../configs/fdd-paper.toml"',
                        f'fdd = "{(ROOT / "configs" / "fdd.toml").as_posix()}"')
    text = text.replace('name = "quick"', 'name = "quick-tuned"', 1)
    camp = d / "quick-tuned.toml"
    camp.write_text(text, encoding="utf-8")
    out = d / "quick-tuned.h5"
    with open(os.devnull, "w") as devnull:
        run_campaign(load_campaign(camp), out, quiet=True, stream=devnull)
    return out


def test_deltas_are_computed_right(quick_results, tuned_results):
    c = compare_results(quick_results, tuned_results)
    with clearance.open_results(quick_results) as ra, clearance.open_results(tuned_results) as rb:
        ba, bb = ra.bounds, rb.bounds
        ta = {t.case: t for t in ra.theta_det}
        tb = {t.case: t for t in rb.theta_det}
    got = {b["key"]: b for b in c["bounds"]}
    for key, a, b in (("J_f", ba.J_f, bb.J_f), ("J_d", ba.J_d, bb.J_d), ("gap", ba.gap, bb.gap),
                      ("threshold", ba.J_th, bb.J_th)):
        assert got[key]["a"] == a and got[key]["b"] == b
        assert got[key]["delta"] == pytest.approx(b - a, abs=0, rel=1e-15)
        assert got[key]["relative"] == pytest.approx((b - a) / abs(a), rel=1e-12)
    assert got["threshold"]["delta"] != 0.0  # another design: the test compares something
    assert c["differs"] == {"campaign": True, "fdd": True, "plant": False}
    assert [r["case"] for r in c["table1"]] == list(ta)
    for r in c["table1"]:
        assert r["a"]["theta_det"] == ta[r["case"]].theta_det
        assert r["b"]["theta_det"] == tb[r["case"]].theta_det
        assert r["delta_theta_det"] == pytest.approx(
            tb[r["case"]].theta_det - ta[r["case"]].theta_det, rel=1e-12, abs=1e-15)
        assert r["a"]["identified_hz"] == ta[r["case"]].identified_hz
        assert r["a"]["right_bin"] in (True, False)
    reqs = {v["requirement"]: v for v in c["verdicts"]}
    assert set(reqs) == {"no false alarm", "no missed detection", "ϑ_det ≤ 1"}
    for v in reqs.values():
        assert v["changed"] == (v["a"] != v["b"])
    assert set(c["validation"]) >= {"J_f", "J_d"}
    for name, v in c["validation"].items():
        va, vb, *_ = c["_samples"][name]
        assert v["a"]["n"] == np.isfinite(va).sum() and v["b"]["max"] == np.nanmax(vb)
    text = format_compare(c)
    assert "J_th" in text and f"{got['J_f']['delta']:+.4g}" in text


def test_cli_text_json_and_html(quick_results, tuned_results, tmp_path, capsys):
    assert main(["compare", str(quick_results), str(tuned_results)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("A: ") and "B − A" in out and "identified bin A" in out
    html_dir = tmp_path / "cmp"
    assert main(["compare", str(quick_results), str(tuned_results), "--json",
                 "--html", str(html_dir)]) == 0
    d = json.loads(capsys.readouterr().out)
    assert {"files", "bounds", "table1", "verdicts", "validation"} <= set(d)
    assert "_samples" not in d
    png = html_dir / "compare_montecarlo.png"
    page = (html_dir / "compare.html").read_text(encoding="utf-8")
    assert png.stat().st_size > 10_000 and "data:image/png;base64," in page
    assert json.loads((html_dir / "compare.json").read_text(encoding="utf-8"))["bounds"] == \
        d["bounds"]
    # a file against itself: every delta 0, nothing changed
    same = compare_results(quick_results, quick_results)
    assert all(b["delta"] == 0.0 for b in same["bounds"] if b["a"] is not None)
    assert not any(v["changed"] for v in same["verdicts"])
    assert not any(same["differs"].values())


@pytest.mark.parametrize("which", ["missing", "not_hdf5", "directory", "not_a_campaign"])
def test_bad_input_is_one_line_naming_the_file(quick_results, tmp_path, capsys, which):
    bad = {"missing": tmp_path / "none.h5", "directory": tmp_path}
    if which == "not_hdf5":
        bad[which] = tmp_path / "text.h5"
        bad[which].write_text("not a results file\n", encoding="utf-8")
    if which == "not_a_campaign":  # an HDF5 file, but no campaign's results
        import h5py

        bad[which] = tmp_path / "other.h5"
        with h5py.File(bad[which], "w") as f:
            f.attrs["kind"] = "lpv-fit"
            f.create_dataset("x", data=np.zeros(3))
    assert main(["compare", str(quick_results), str(bad[which])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("clearance: error: ")
    assert str(bad[which]) in err
    assert main(["compare", str(bad[which]), str(quick_results)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_a_tuning_file_compares_through_its_final_verification(quick_results, tuning_results):
    """A tuning campaign's file is compared through the verification clearance of its final
    design, as its report shows it."""
    c = compare_results(quick_results, tuning_results)
    assert c["files"][1]["tuning"] and not c["files"][0]["tuning"]
    with clearance.open_results(tuning_results) as r:
        b = r.bounds
    got = {x["key"]: x for x in c["bounds"]}
    assert got["J_f"]["b"] == b.J_f and got["threshold"]["b"] == b.J_th
    assert "J_f" in c["common_criteria"]
