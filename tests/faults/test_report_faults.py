"""Reports of hostile or unlucky files (issue 17, items 12 and 14): free text from a results
file never becomes Markdown/HTML markup in ``summary.md``, and diverged runs are reported as
such on both sides of the baseline comparison, never as "no alarm" or "detected"."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.campaign import baseline as baseline_mod
from clearance.report import build_report

HOSTILE = "<script>alert(1)</script> [click](javascript:alert(2)) `x` | y"


def test_summary_md_escapes_free_text(finished, tmp_path):
    _, good = finished
    p = tmp_path / "hostile.h5"
    shutil.copy(good, p)
    with h5py.File(p, "r+") as f:
        f.attrs["campaign_name"] = HOSTILE
        f["results"].attrs["warnings"] = np.array([HOSTILE, "<img src=x onerror=alert(3)>"],
                                                  dtype=h5py.string_dtype("utf-8"))
    r = build_report(p, tmp_path / "rep", baseline=False)
    md = Path(r["markdown"]).read_text(encoding="utf-8")
    # outside code spans (where a viewer interprets nothing) no markup survives
    bare = re.sub(r"(?<!\\)`[^`\n]*(?<!\\)`", "", md)
    assert "<script>" not in bare and "<img" not in bare
    assert not re.search(r"(?<!\\)\]\(javascript:", md)  # no link: the ] is escaped
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in md
    assert "\\[click\\]" in md and "\\`x\\`" in md and "\\| y" in md
    html = Path(r["html"]).read_text(encoding="utf-8")
    assert "<script>alert" not in html and "<img src=x" not in html


def _diverging(monkeypatch, every: int):
    """The baseline's re-simulations report every ``every``-th run diverged (its outputs
    void), as the kernel flags a run whose state became non-finite."""
    real = baseline_mod._simulate

    def sim(batch, plant, fdd):
        res = real(batch, plant, fdd)
        div = (np.arange(batch.size) % every) == 0
        nan = np.where(div, np.nan, 1.0)
        return dataclasses.replace(
            res, diverged=div, diverged_step=np.where(div, 5, -1),
            max_theta=res.max_theta * nan, max_theta_window=res.max_theta_window * nan,
            identified=res.identified & ~div)

    monkeypatch.setattr(baseline_mod, "_simulate", sim)


def test_every_run_diverged_is_reported_as_such(finished, tmp_path, monkeypatch):
    """The issue's case: every re-simulated run diverged -- before, the baseline showed e.g.
    "smallest amplitude 0.874 mm" and counted the runs as no alarm / detected."""
    _, good = finished
    _diverging(monkeypatch, every=1)
    res = tmp_path / "diverged.h5"
    shutil.copy(good, res)
    baseline_mod.store_baseline(res, points=8)  # the campaign layer's, stored in the file
    r = build_report(res, tmp_path / "rep")
    bl = json.loads(Path(r["json"]).read_text(encoding="utf-8"))["baseline"]
    fa, de = bl["false_alarm"], bl["detection"]
    assert fa["diverged"] == fa["n_scenarios"] > 0
    assert fa["baseline_alarms"] == 0 and fa["dft_alarms"] == 0
    assert fa["baseline_margin"] is None and fa["dft_max_theta"] is None
    assert de["diverged"] == de["n_scenarios"] and de["baseline_missed"] == 0
    assert de["baseline_min_margin"] is None
    for c in bl["cases"]:
        assert c["diverged"] == c["n_scenarios"]
        assert c["baseline_theta_det"] is None and c["dft_theta_det"] is None
        assert c["baseline_min_amplitude_mm"] is None and c["dft_min_amplitude_mm"] is None
        assert c["baseline_min_amplitude_bound"] == "diverged"
    md = Path(r["markdown"]).read_text(encoding="utf-8")
    line = next(ln for ln in md.splitlines() if ln.startswith("| liquid-1.5 |"))
    assert line.count("DIVERGED") == 4, line
    assert "runs DIVERGED (left out on both sides)" in md
    html = Path(r["html"]).read_text(encoding="utf-8")
    assert "every run DIVERGED" in html and "all runs DIVERGED" in html


def test_some_runs_diverged_are_left_out_on_both_sides(finished, tmp_path, monkeypatch):
    _, good = finished
    from clearance.io.storage import open_results

    with open_results(good, "r", kind="campaign") as rf:
        clean = baseline_mod.baseline_clearance(rf, points=8, amplitudes=False)
    _diverging(monkeypatch, every=2)
    with open_results(good, "r", kind="campaign") as rf:
        half = baseline_mod.baseline_clearance(rf, points=8, amplitudes=False)
    fa0, fa = clean["false_alarm"], half["false_alarm"]
    assert fa0["diverged"] == 0 and fa["diverged"] == (fa["n_scenarios"] + 1) // 2
    assert fa["baseline_alarms"] <= fa0["baseline_alarms"]
    assert fa["baseline_margin"] <= fa0["baseline_margin"]
    assert any("DIVERGED" in n for n in half["notes"])
    assert half["diverged"] > 0


@pytest.mark.parametrize("bound", ["diverged"])
def test_markdown_of_a_diverged_amplitude(bound):
    from clearance.report.html import _all_diverged

    assert _all_diverged({"diverged": 4, "n_scenarios": 4})
    assert not _all_diverged({"diverged": 0, "n_scenarios": 4})
    assert not _all_diverged({"diverged": 3, "n_scenarios": 4})
