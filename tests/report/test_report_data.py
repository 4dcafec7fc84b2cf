"""The report's typed data (:mod:`clearance.report.data`): frozen records read from the
results file, the sections the pages read by attribute, and ``report.json`` written from
them."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from clearance.campaign.inspection import ClearanceInspection, TuningInspection
from clearance.config import jsonable
from clearance.report.data import (
    ConvergenceStage,
    CriterionAttrs,
    Iteration,
    LpvFit,
    ReportData,
    RunAttributes,
    Source,
    TuningData,
    WorstCaseData,
    collect,
)
from clearance.results import inspect_results


@pytest.fixture(scope="module")
def quick_data(quick_results) -> ReportData:
    return collect(quick_results)


def test_collect_gives_frozen_typed_sections(quick_data, quick_results):
    d = quick_data
    assert isinstance(d.info, ClearanceInspection) and d.inspection is d.info
    assert isinstance(d.root, RunAttributes) and d.root.campaign_name == "quick"
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.notes = ("changed",)  # type: ignore[misc]
    # the file's record is what clearance inspect --json prints
    assert d.to_json()["results"] == inspect_results(quick_results)
    assert d.source is None and d.iterations == () and d.paper_verification is None
    assert {"J_f", "J_d"} <= set(d.worst)
    for name, w in d.worst.items():
        assert isinstance(w, WorstCaseData) and isinstance(d.criterion_attrs[name],
                                                           CriterionAttrs)
        n = len(w.channels["t_s"])
        assert n > 0 and all(len(v) == n for v in w.channels.values())
        assert w.drawn_threshold is None and w.replayed_from is None  # not replayed yet
    assert d.kind_of("J_f") == "false_alarm" and d.kind_of("J_d") == "detection"
    assert d.kind_of("no such criterion") is None


def test_convergence_is_the_best_so_far(quick_data):
    """Each stage's best value is monotone in the evaluations: sup criteria rise, the inf
    criterion J_d falls."""
    assert quick_data.convergence
    for name, stages in quick_data.convergence.items():
        for s in stages:
            assert isinstance(s, ConvergenceStage)
            assert s.evaluations.shape == s.best.shape and np.all(np.diff(s.evaluations) >= 0)
            step = np.diff(s.best)
            if quick_data.kind_of(name) == "detection":
                assert np.all(step <= 0), (name, s.stage)
            else:
                assert np.all(step >= 0), (name, s.stage)


def test_report_json_is_written_from_the_data(quick_report, quick_data):
    rep = json.loads(open(quick_report["json"], encoding="utf-8").read())
    assert rep["table1"] == jsonable([r.to_dict() for r in quick_data.rows])
    assert set(rep["worst"]) == set(quick_data.worst)
    for name, w in quick_data.worst.items():
        assert rep["worst"][name]["attrs"] == jsonable(dict(w.attrs))
    assert [f["file"] for f in rep["figures"]] == [p.rsplit("/", 1)[-1]
                                                  for p in quick_report["figures"]]


def test_lpv_fit_json_leaves_out_the_groups_the_file_lacks():
    fit = LpvFit(file="lpv.h5", method="output-error", command="clearance fit-lpv",
                 models={"fit": {"rms_mm": 0.01}}, created_utc="t", package_version="v")
    assert list(fit.to_json()) == ["file", "method", "command", "models", "created_utc",
                                   "package_version"]
    with_fit = dataclasses.replace(fit, fit={"status": "Solve_Succeeded"})
    assert with_fit.to_json()["fit"] == {"status": "Solve_Succeeded"}
    assert "summary" not in with_fit.to_json() and "coefficients" not in with_fit.to_json()


def test_tuning_file_shows_the_final_verification(tuning_results):
    """A tuning file's report shows its final design's verification clearance, with the
    file's provenance and warnings; report.json adds which one it is and every iteration."""
    from clearance.campaign.reader import inspect_record
    from clearance.io.storage import open_results
    from clearance.io.view import SubTree

    d = collect(tuning_results)
    assert isinstance(d.inspection, TuningInspection)
    assert isinstance(d.source, Source) and d.source.iteration is not None
    assert isinstance(d.tuning, TuningData) and d.tuning.front.shape[1] == 2
    assert d.iterations and all(isinstance(h, Iteration) for h in d.iterations)
    with open_results(tuning_results, "r") as rf:
        ver = inspect_record(SubTree(rf, d.source.prefix, merged_root=True), tuning_results)
    assert d.info.bounds == ver.bounds and d.info.stages == ver.stages
    assert d.info.provenance.file == d.inspection.provenance.file
    assert d.info.provenance.status == d.inspection.provenance.status
    assert d.info.warnings == d.inspection.warnings
    js = d.to_json()
    assert js["verification"]["prefix"] == d.source.prefix
    assert js["verification"]["J_f"] == ver.bounds.J_f
    assert [h["iteration"] for h in js["iterations"]] == [h.iteration for h in d.iterations]
    assert set(js["iterations"][0]) >= {"library", "verification", "result"}
