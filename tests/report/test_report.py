"""``clearance report``: every section and figure of the quick campaign's report, images that
decode, escaping of texts from the file, optional sections (LPV fit, tuning), and the report of
an interrupted campaign (it says what is missing instead of failing)."""

from __future__ import annotations

import base64
import io
import json
import shutil
from html.parser import HTMLParser
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image

from clearance.campaign import SMOKE_NOTE
from clearance.campaign.baseline import select_points, store_baseline
from clearance.cli import main
from clearance.report import build_report

FULL_SECTIONS = {"verdict", "provenance", "stages", "lpv", "bounds", "table1", "montecarlo",
                 "convergence", "baseline"}
CASES = ["liquid-0.5", "solid-0.5", "liquid-1.5", "solid-1.5", "liquid-7", "solid-7"]


class _Page(HTMLParser):
    """Sections (id), images (src, data-file) and the text of a report page."""

    def __init__(self):
        super().__init__()
        self.sections: list[str] = []
        self.images: list[dict[str, str]] = []
        self.scripts = 0
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.sections.append(a.get("id"))
        elif tag == "img":
            self.images.append(a)
        elif tag == "script":
            self.scripts += 1

    def handle_data(self, data):
        self.text.append(data)


def _parse(path: str | Path) -> _Page:
    p = _Page()
    p.feed(Path(path).read_text(encoding="utf-8"))
    return p


def _decode(src: str) -> Image.Image:
    prefix = "data:image/png;base64,"
    assert src.startswith(prefix)
    img = Image.open(io.BytesIO(base64.b64decode(src[len(prefix):])))
    img.load()
    return img


def test_quick_report_has_every_section_and_figure(quick_report):
    r = quick_report
    page = _parse(r["html"])
    assert set(page.sections) == FULL_SECTIONS
    assert page.scripts == 0
    out = Path(r["html"]).parent
    expected = ({"worst_J_f.png", "worst_J_d.png", "table1.png", "montecarlo.png",
                 "convergence.png", "baseline.png"}
                | {f"worst_theta_det_{c}.png" for c in CASES}
                | {"search_J_f.png", "search_J_d.png"}
                | {f"search_theta_det_{c}.png" for c in CASES})
    files = {im["data-file"] for im in page.images}
    assert files == expected
    for im in page.images:
        img = _decode(im["src"])
        assert img.format == "PNG" and img.size[0] >= 600 and img.size[1] >= 300
        # the same figure is saved next to the HTML
        assert (out / im["data-file"]).read_bytes() == base64.b64decode(
            im["src"].split(",", 1)[1])
    assert {Path(f).name for f in r["figures"]} == expected
    assert [v["status"] for v in r["verdicts"]] == ["PASS", "PASS", "PASS"]
    assert not r["missing"] and r["notes"] == [SMOKE_NOTE]  # quick.toml: smoke_test = true


def test_quick_report_contents(quick_report):
    page = _parse(quick_report["html"])
    text = " ".join(page.text)
    for needle in ["J_f (eq. 15)", "J_d (eq. 16)", "J_th", "t_id − t_f paper", "ϑ_det paper",
                   "0 exceedances", "3/n", "8M = 8 × 6 = 48", "smallest amplitude DFT",
                   "campaign seed", "package", "run time", "no false alarm",
                   "no missed detection", "ϑ_det ≤ 1", "campaign_toml", "fdd_toml"]:
        assert needle in text, needle
    md = Path(quick_report["markdown"]).read_text(encoding="utf-8")
    for needle in ["## Verdict", "## Table 1", "## Monte Carlo validation", "## Baseline",
                   "| Liquid | 7 Hz |", "(table1.png)"]:
        assert needle in md, needle
    rep = json.loads(Path(quick_report["json"]).read_text(encoding="utf-8"))
    bl = rep["baseline"]
    assert bl["flops"] == {"dft_bins": 6, "dft": 48, "baseline": 96, "baseline_bands": 6}
    # the DFT monitor's values recomputed from the re-simulated runs are the stored ones
    assert bl["replay_max_diff"] <= 1e-12
    assert bl["false_alarm"]["dft_alarms"] == 0
    assert [c["case"] for c in bl["cases"]] == CASES
    for c in bl["cases"]:
        # the campaign's worst case is among the re-simulated points
        assert c["dft_theta_det"] == pytest.approx(c["dft_theta_det_campaign"], abs=1e-12)
        # identified within t_detec at its amplitude, so detectable at or below it
        assert c["dft_min_amplitude_mm"] is not None
        assert c["dft_min_amplitude_mm"] <= c["amplitude_mm"] * (1 + 1e-9)
        assert c["baseline_min_amplitude_mm"] is None or c["baseline_min_amplitude_mm"] > 0


def test_select_points_keeps_the_worst_and_spreads_the_rest():
    dt = np.dtype([("x", "<f8", (2,)), ("value", "<f8"), ("objective", "<f8"),
                   ("feasible", "u1"), ("simulated", "u1")])
    r = np.zeros(40, dt)
    r["x"][:, 0] = np.arange(40)
    r["value"] = np.arange(40) / 10
    r["objective"] = -r["value"]
    r["feasible"] = 1
    r["simulated"] = 1
    r["feasible"][39] = 0  # outside the envelope: never chosen
    dup = r[:5].copy()  # repeated points count once
    X, v = select_points([r, dup, None], 10)
    assert X.shape == (10, 2) and len(np.unique(X[:, 0])) == 10
    assert list(v[:5]) == [3.8, 3.7, 3.6, 3.5, 3.4]
    assert v[-1] == 0.0  # the selection spreads down to the least critical point
    X, v = select_points([r], 1000)
    assert X.shape == (39, 2)


def _tamper(path: Path) -> None:
    with h5py.File(path, "r+") as f:
        f.attrs["campaign_source"] = "<script>alert('x')</script>campaigns/quick.toml"
        f["results"].attrs["warnings"] = np.array(["<b>bold</b> & <img src=x onerror=1>"],
                                                  dtype=h5py.string_dtype())


def _lpv_file(path: Path) -> None:
    from clearance.io.storage import create_results

    rf = create_results(path, "lpv-fit")
    rf.write_attrs("/", {"method": "output-error", "command": "clearance fit-lpv <test>"})
    for k, m in enumerate(["fit", "regression", "constant_gain"]):
        rf.write_attrs(f"validation/heldout/{m}", {"rms_mm": 1e-3 * 10**k, "max_mm": 1e-2 * 10**k,
                                                   "residual_rms_mm": 1.2e-3 * 10**k,
                                                   "residual_rms_noisy_mm": 0.04,
                                                   "gain_rms_per_s": 0.06 * 10**k})
    rf.write_attrs("fit", {"status": "Solve_Succeeded", "iterations": 6, "seconds": 1.0,
                           "objective_start_mm2": 2e-6, "objective_mm2": 1.6e-6})
    rf.mark_complete()
    rf.close()


def _tuning_group(path: Path) -> None:
    """A /tuning group as clearance.tuning.campaign writes it (front, summary, generations)."""
    from clearance.io.storage import open_results

    front = np.array([[-0.7, 0.9], [-0.6, 0.7], [-0.4, 0.62]])  # (-gap_norm, theta_det)
    gen = np.zeros(5, [("generation", "<i8"), ("gap_normalized", "<f8"),
                       ("theta_det_worst", "<f8")])
    gen["gap_normalized"] = [0.7, 0.6, 0.4, 0.3, np.nan]
    gen["theta_det_worst"] = [0.9, 0.7, 0.62, 0.8, 0.5]
    design = {"alpha": 0.8, "beta": 0.7, "gamma": 0.09, "J_th": 0.7, "J_f": 0.4, "J_d": 1.3,
              "gap_normalized": 0.7, "theta_det_worst": 0.9, "verified": True}
    summary = dict(design, rule="largest gap with ϑ_det ≤ 1 <i>",
                   paper_design=dict(design, alpha=0.85, beta=0.8, gamma=0.08,
                                     gap_normalized=0.6, theta_det_worst=0.7))
    with open_results(path, "a", allow_incomplete=True) as rf:
        rf.write_array("tuning", "front_F", front)
        rf.write_array("tuning/iterations/0", "generations", gen)
        rf.write_attrs("tuning", {"status": "complete", "objectives": ["gap", "theta_det"],
                                  "summary_json": json.dumps(summary)})


def test_escaping_and_optional_sections(quick_results, tmp_path):
    res = tmp_path / "q.h5"
    shutil.copy(quick_results, res)
    _tamper(res)
    _tuning_group(res)
    lpv = tmp_path / "lpv.h5"
    _lpv_file(lpv)
    r = build_report(res, tmp_path / "rep", lpv=lpv, baseline=False)
    html_text = Path(r["html"]).read_text(encoding="utf-8")
    page = _parse(r["html"])
    assert page.scripts == 0 and "<script>" not in html_text and "<b>bold</b>" not in html_text
    assert "&lt;script&gt;" in html_text and "&lt;b&gt;bold&lt;/b&gt;" in html_text
    assert set(page.sections) == (FULL_SECTIONS - {"baseline"}) | {"tuning"}
    files = {im["data-file"] for im in page.images}
    assert {"pareto.png", "lpv.png"} <= files
    for im in page.images:
        _decode(im["src"])
    text = " ".join(page.text)
    assert "Held-out quality" in text and "paper's design" in text
    assert "&lt;i&gt;" in html_text  # the choice rule comes from the file: escaped


def _interrupt(path: Path) -> None:
    """What a run stopped during the ϑ_det stages leaves: the last case missing, one stage
    partial, /results without its final part (the ϑ_det rows, status), status running."""
    with h5py.File(path, "r+") as f:
        del f["stages/theta_det/solid-7"]
        del f["results/theta_det"]
        for k in ("status", "warnings"):
            del f["results"].attrs[k]
        g = f["stages/theta_det/liquid-7"]
        del g["worst"]
        g["validation"].attrs["status"] = "running"
        g["validation"].attrs["n_committed"] = 10
        del g["validation/history"]
        f.attrs["status"] = "running"


def test_report_of_an_interrupted_campaign(quick_results, tmp_path, capsys):
    res = tmp_path / "stopped.h5"
    shutil.copy(quick_results, res)
    _interrupt(res)
    store_baseline(res, points=8)  # the campaign layer's baseline of what the file holds
    out = tmp_path / "rep"
    code = main(["report", str(res), "-o", str(out), "--quiet"])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "unfinished stages" in cap.out
    page = _parse(out / "report.html")
    text = " ".join(page.text)
    assert "Unfinished campaign" in text
    for s in ["theta_det/solid-7/ga", "theta_det/solid-7/worst", "theta_det/liquid-7/worst"]:
        assert s in text
    assert "not computed (stage missing)" in text
    assert {"verdict", "stages", "bounds", "table1", "montecarlo", "convergence",
            "baseline"} <= set(page.sections)
    for im in page.images:
        _decode(im["src"])
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    v = {x["requirement"]: x["status"] for x in rep["verdicts"]}
    assert v["ϑ_det ≤ 1"] == "NOT ASSESSED" and v["no false alarm"] == "PASS"
    assert rep["missing"]["theta_det/solid-7/ga"] == "missing"
    assert rep["missing"]["theta_det/liquid-7/validation"] == "partial"
    assert [c["case"] for c in rep["baseline"]["cases"]] == CASES[:-1]
    md = (out / "summary.md").read_text(encoding="utf-8")
    assert "## Unfinished stages" in md and "theta_det/solid-7/ga" in md
    # the table of such a file reports the missing row (and does not fail)
    assert main(["table", "--results", str(res)]) == 0
    cap = capsys.readouterr()
    assert "solid-7" in cap.err and "missing" in cap.err


def test_report_errors_are_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none.h5"), "-o", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("clearance: error:") and err.count("\n") == 1
    lpv = tmp_path / "lpv.h5"
    _lpv_file(lpv)
    assert main(["report", str(lpv), "-o", str(tmp_path / "r")]) == 2  # not a campaign file
    assert "expected 'campaign'" in capsys.readouterr().err
