"""The typed ``inspect`` records (clearance/campaign/inspection.py): their ``to_dict()`` is the
JSON of ``clearance inspect --json`` (its keys, their order and the stored values), the
printed summary is built from them, and a dict reads back into the same record."""

from __future__ import annotations

import dataclasses
import json

import h5py
import pytest

from clearance.campaign.inspection import (
    ClearanceInspection,
    StageRecord,
    ThetaDetRow,
    TuningInspection,
)
from clearance.campaign.reader import format_summary
from clearance.cli import main
from clearance.results import format_results, inspect_results, inspect_typed

#: The keys of ``clearance inspect --json`` of a clearance file, in order: what every reader
#: of that JSON (report, table, gating, export) depends on.
CLEARANCE_KEYS = [
    "file", "status", "kind", "campaign", "schema_version", "package_version", "created_utc",
    "completed_utc", "elapsed_s", "host", "cpu_s", "cores", "core_utilisation", "seed",
    "smoke_test", "parallel_backend", "stages", "J_f", "J_d", "gap", "threshold",
    "threshold_mode", "kappa", "negative_gap", "evaluations", "montecarlo", "validation",
    "theta_det", "frequency_error", "criteria", "warnings",
]


@pytest.fixture(scope="module")
def quick(quick_results):
    return inspect_typed(quick_results)


def test_quick_record_is_typed(quick):
    assert isinstance(quick, ClearanceInspection)
    assert all(isinstance(s, StageRecord) for c in quick.criteria.values()
               for s in c.stages.values())
    assert len(quick.theta_det) == 6 and all(isinstance(r, ThetaDetRow) and r.derived
                                             for r in quick.theta_det)
    with pytest.raises(dataclasses.FrozenInstanceError):
        quick.bounds.J_f = 0.0  # type: ignore[misc]


def test_quick_json_keys_and_stored_values(quick, quick_results):
    d = quick.to_dict()
    assert list(d) == CLEARANCE_KEYS
    with h5py.File(quick_results, "r") as f:
        res = dict(f["results"].attrs)
        assert d["J_f"] == res["J_f"] and d["J_d"] == res["J_d"]
        assert d["threshold"] == res["threshold"] and d["gap"] == res["gap"]
        assert d["theta_det"] and all(
            r["theta_det"] == f[f"results/theta_det/{r['case']}"].attrs["theta_det"]
            for r in d["theta_det"])
        jf = f["stages/J_f"].attrs
        assert d["montecarlo"]["n"] == jf["validation_n"]
        assert d["montecarlo"]["exceedances"] == jf["validation_exceedances"]
        assert d["criteria"]["J_f"]["value"] == jf["value"]
        for name, c in d["criteria"].items():
            for s, st in c["stages"].items():
                a = f[f"stages/{name}/{s}"].attrs
                assert st["evaluations"] == a["n_committed"] and st["method"] == a["method"]
    assert list(d["criteria"]["J_f"]) == ["kind", "value", "re_search", "worst_stage",
                                          "search_bound", "stages", "variables", "noise",
                                          "noise_check", "run_statistics"]
    assert list(d["theta_det"][0]) == ["case", "type", "frequency_hz", "amplitude_mm",
                                       "t_detec_s", "t_id_minus_tf_s", "theta_det",
                                       "identified", "identified_hz", "missed_lower_bound",
                                       "n_missed", "horizon_t_detec"]


def test_quick_json_of_the_cli_is_the_records(quick, quick_results, capsys):
    assert main(["inspect", str(quick_results), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    # the record's keys first, in order, then what the gating adds (strict, verdicts)
    assert list(printed)[:len(CLEARANCE_KEYS)] == CLEARANCE_KEYS
    assert {k: printed[k] for k in CLEARANCE_KEYS} == json.loads(json.dumps(quick.to_dict()))
    assert json.loads(json.dumps(inspect_results(quick_results))) == json.loads(
        json.dumps(quick.to_dict()))


def test_round_trip_and_text(quick, tuning_results):
    d = quick.to_dict()
    again = ClearanceInspection.from_dict(d)
    assert again == quick and again.to_dict() == d
    assert format_summary(quick) == format_summary(d) == format_results(quick)
    t = inspect_typed(tuning_results)
    assert isinstance(t, TuningInspection) and t.clearance is not None
    td = t.to_dict()
    assert td == inspect_results(tuning_results)
    assert list(td)[:len(CLEARANCE_KEYS)] == CLEARANCE_KEYS  # the verification's keys first
    assert td["campaign_type"] == "tuning" and "tuning" in td
    assert TuningInspection.from_dict(td).to_dict() == td
    assert format_results(t) == format_results(td)


def test_theta_row_before_the_results_are_derived(quick):
    """A row read from the stored worst case (no results/<criterion> yet) has no derived
    keys, and reads back as such."""
    r = dataclasses.replace(quick.theta_det[0], derived=False)
    d = r.to_dict()
    assert "n_missed" not in d and "horizon_t_detec" not in d
    assert ThetaDetRow.from_dict(d) == dataclasses.replace(r, missed_lower_bound=None,
                                                           n_missed=0, horizon_t_detec=None)
