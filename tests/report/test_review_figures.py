"""The plots clearance reviewers read: the worst-case time histories at the campaign's J_th
(window, deadline, the θ sample that is the criterion, labels that do not collide, no empty
DFT panel), the search figures, and the identified against the true frequency in Table 1."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

import clearance
from clearance.plot import _label_levels, history_marks
from clearance.report import figures as figures_mod
from clearance.report.search_figures import (
    mach_limit_line,
    search_data,
    top_fraction,
    worst_at_campaign_threshold,
)
from clearance.report.table import frequency_error_cell, identified_cell, table_rows


def _summary(**kw):
    s = {"t_fault_s": None, "t_detect_s": None, "t_identify_s": None, "t_detec_s": None,
         "frequency_hz": None, "frequency_correct": None}
    s.update(kw)
    return s


def test_marks_of_a_detection_run_are_its_criterion():
    t = np.arange(0, 1000) * 0.01
    theta = np.sin(t) ** 2
    theta[700] = 5.0  # the run's max, outside the window
    theta[450] = 2.0  # the max inside [t_f, t_f + t_detec] = [4, 6]
    s = _summary(t_fault_s=4.0, t_detect_s=4.2, t_identify_s=5.5, t_detec_s=2.0,
                 frequency_hz=1.875, frequency_correct=True)
    mk = history_marks(t, theta, np.ones((t.size, 6)), s, 0.8, "detection")
    assert mk["window"] == (4.0, 6.0) and mk["deadline"] == 6.0
    assert mk["point"]["t"] == pytest.approx(4.5) and mk["point"]["theta"] == 2.0
    assert mk["threshold"] == 0.8 and mk["dft_panel"]
    assert mk["true_hz"] == pytest.approx(1.5) and mk["identified_hz"] == 1.875
    fa = history_marks(t, theta, np.zeros((t.size, 6)), _summary(), 0.8, "false_alarm")
    assert fa["point"]["theta"] == 5.0 and fa["window"] is None and fa["deadline"] is None
    assert not fa["dft_panel"]  # fault free, never detected, the bank never ran
    th = history_marks(t, theta, None, s, 0.8, "detection_time")
    assert th["point"] is None and th["window"] == (4.0, 6.0)
    with pytest.raises(ValueError):
        history_marks(t, theta, None, s, 0.8, "nonsense")


def test_labels_that_would_overlap_get_rows_of_their_own():
    # t_f and t_d 0.07 s apart on a 12 s axis, each label 10 % of the width: two rows
    rows = _label_levels([7.11, 7.18, 7.97, 9.11], [0.1, 0.1, 0.1, 0.13], 0.0, 12.0)
    assert rows[0] != rows[1]
    assert rows[3] != rows[2] or (9.11 - 7.97) / 12.0 > 0.1 + 0.01
    # far apart: one row
    assert _label_levels([1.0, 6.0], [0.1, 0.1], 0.0, 12.0) == [0, 0]


def test_worst_case_plots_use_the_campaigns_threshold(quick_results, tmp_path, monkeypatch):
    """The J_f and J_d plots are drawn at the results file's J_th (not the FDD file's), from
    a replay with it that gives the stored value; the ϑ_det plots at the J_th they ran with."""
    from clearance.report.data import collect_from

    handed = {}

    def spy(channels, summary, threshold, grid_hz, grid_thr, title, path, criterion=None):
        handed[str(path.name)] = {"threshold": threshold, "summary": summary,
                                  "criterion": criterion, "theta": np.asarray(channels["theta"])}
        path.write_bytes(b"png")
        return path

    monkeypatch.setattr(figures_mod, "history_figure", spy)
    with clearance.open_results(quick_results) as r:
        data = collect_from(r)
        j_th = r.bounds.J_th
        fdd_thr = r.campaign().fdd.threshold
        stored_theta = np.asarray(data.worst["J_d"].channels["theta"])
        worst, _notes = worst_at_campaign_threshold(r, data.worst, data.criterion_attrs, j_th)
        data = dataclasses.replace(data, worst=worst, search={})
        figures_mod.make_figures(data, tmp_path, lambda _m: None)
    assert j_th is not None and abs(j_th - fdd_thr) > 1e-6  # the test means something
    for name in ("J_f", "J_d"):
        h = handed[f"worst_{name}.png"]
        assert h["threshold"] == j_th
        assert h["summary"]["threshold"] == j_th  # the run drawn was made with it
        assert data.worst[name].replayed_from == fdd_thr
    assert handed["worst_J_f.png"]["criterion"] == "false_alarm"
    assert handed["worst_J_d.png"]["criterion"] == "detection"
    # θ does not depend on J_th: the replay's θ is the stored one, and its window max the value
    np.testing.assert_array_equal(handed["worst_J_d.png"]["theta"], stored_theta)
    jd = handed["worst_J_d.png"]["summary"]
    assert jd["max_theta_window"] == pytest.approx(float(data.worst["J_d"].attrs["value"]))
    for name, h in handed.items():
        if name.startswith("worst_theta_det"):
            assert h["threshold"] == pytest.approx(j_th) and h["criterion"] == "detection_time"


def test_worst_case_marks_match_the_stored_criterion(quick_results):
    """The circled θ sample of the J_d plot is the stored J_d; of the J_f plot the stored J_f."""
    from clearance.report.data import collect_from

    with clearance.open_results(quick_results) as r:
        data = collect_from(r)
    for name, kind in (("J_f", "false_alarm"), ("J_d", "detection")):
        w = data.worst[name]
        ch = w.channels
        mk = history_marks(ch["t_s"], ch["theta"], ch["abs_y"], w.summary, 0.8, kind)
        assert mk["point"]["theta"] == pytest.approx(float(w.attrs["value"]), rel=1e-12)
    assert not history_marks(data.worst["J_f"].channels["t_s"],
                             data.worst["J_f"].channels["theta"],
                             data.worst["J_f"].channels["abs_y"],
                             data.worst["J_f"].summary, 0.8)["dft_panel"]


def test_search_data_and_the_mach_line(quick_results):
    with clearance.open_results(quick_results) as r:
        sd = search_data(r)
        ev = r.evaluations("J_f")
        env = r.campaign().plant.envelope
    assert {"J_f", "J_d"} <= set(sd) and any(k.startswith("theta_det/") for k in sd)
    d = sd["J_f"]
    assert d.sense == "max" and sd["J_d"].sense == "min"
    assert len(d.value) == len(ev) and d.not_simulated == ev.not_simulated
    assert np.nanmax(d.value) == pytest.approx(max(row["value"] for row in ev.rows))
    # every evaluated point lies at or below the Mach limit line
    vmax = mach_limit_line(env, d.altitude_ft)
    assert np.all(d.vcas_kt <= vmax * (1 + 1e-6))
    # the line is the M_MO speed: Mach of (V_cas(h), h) is M_MO
    from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, cas_to_tas, isa

    h = np.array([25000.0, 39000.0]) * FT_TO_M
    mach = cas_to_tas(mach_limit_line(env, h / FT_TO_M) * KT_TO_MS, h) / isa(h)[3]
    np.testing.assert_allclose(mach, env.mach_max, rtol=1e-9)
    top = top_fraction(d.value, "max")
    assert top.size == max(5, int(np.ceil(0.01 * np.isfinite(d.value).sum())))
    assert d.value[top[0]] == np.nanmax(d.value)
    assert sd["J_d"].value[top_fraction(sd["J_d"].value, "min")[0]] == \
        np.nanmin(sd["J_d"].value)


def test_report_has_the_review_figures(quick_report):
    """The report of the quick campaign draws the search figures and the new marks; Table 1
    names the identified bin in HTML, Markdown and JSON."""
    from pathlib import Path

    figs = {Path(f).name: Path(f) for f in quick_report["figures"]}
    for name in ("search_J_f.png", "search_J_d.png", "search_theta_det_solid-1.5.png",
                 "worst_J_f.png", "worst_J_d.png", "table1.png"):
        assert name in figs and figs[name].stat().st_size > 10_000, name
    html = Path(quick_report["html"]).read_text(encoding="utf-8")
    assert "Where the searches of J_f went" in html and "identified bin (ours)" in html
    md = Path(quick_report["markdown"]).read_text(encoding="utf-8")
    assert "identified bin (ours)" in md
    rep = json.loads(Path(quick_report["json"]).read_text(encoding="utf-8"))
    rows = rep["table1"]
    assert all("identified_hz" in r and "right_bin" in r for r in rows)
    worst = rep["worst"]
    for r in rows:
        s = worst[f"theta_det/{r['case']}"]["summary"]
        assert r["identified_hz"] == s["frequency_hz"] and r["right_bin"] == s["frequency_correct"]


def test_table_cells_and_rows():
    info = {"theta_det": [
        {"case": "solid-0.5", "type": "solid", "frequency_hz": 0.5, "t_detec_s": 6.0,
         "t_id_minus_tf_s": 1.67, "theta_det": 0.28, "identified": True,
         "identified_hz": 0.9375, "amplitude_mm": 1.0},
        {"case": "liquid-7", "type": "liquid", "frequency_hz": 7.0, "t_detec_s": 3 / 7,
         "t_id_minus_tf_s": None, "theta_det": 10.0, "identified": False,
         "identified_hz": None, "amplitude_mm": 2.0}],
        "frequency_error": [{"case": "solid-0.5", "frequency_error": 1.0, "identified": True,
                             "identified_hz": 0.9375, "frequency_hz": 0.5}]}
    rows = table_rows(info, {"theta_det/solid-0.5": {"frequency_correct": False}})
    assert rows[0].right_bin is False and identified_cell(rows[0]) == "0.9375 Hz (WRONG bin)"
    assert identified_cell(rows[1]) == "MISSED" and rows[1].right_bin is None
    assert frequency_error_cell(rows[0]) == "WRONG bin: 0.9375 Hz for 0.5 Hz"
    assert frequency_error_cell(rows[1]) == "—"


def test_search_figures_resolution_is_the_reports():
    from clearance.report import search_figures

    assert search_figures.DPI == figures_mod.DPI
