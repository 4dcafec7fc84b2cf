"""The typed results reader (clearance.open_results) against the raw stored groups."""

from __future__ import annotations

import numpy as np
import pytest

import clearance
from clearance.errors import ConfigError, StorageError
from clearance.io import layout
from clearance.io.storage import open_results as open_raw
from clearance.results import Results, inspect_results


def test_bounds_and_status_are_the_stored_results(quick_results):
    with open_raw(quick_results, "r", allow_incomplete=True) as rf:
        res = rf.read_attrs(layout.RESULTS)
        jf = rf.read_attrs(layout.criterion_group("J_f"))
    with clearance.open_results(quick_results) as r:
        assert isinstance(r, Results)
        assert r.status == "complete"
        b = r.bounds
        assert (b.J_f, b.J_d, b.J_th, b.kappa) == (res["J_f"], res["J_d"], res["threshold"],
                                                   res["kappa"])
        assert b.gap == res["gap"]
        assert b.J_f_noise.quantile == jf["noise_quantile"]
        assert b.J_f_noise.confidence == jf["noise_confidence"]
        assert b.J_f_noise.seeds == len(jf["noise_seeds"])
        assert r.info == inspect_results(quick_results)


def test_stages_carry_method_budget_value_and_integrity(quick_results):
    with clearance.open_results(quick_results) as r:
        stages = r.stages
        info = r.info
    planned = [s for s in info["stages"] if not s.endswith("/worst")]
    assert set(stages) <= set(planned) and stages
    for key, st in stages.items():
        d = info["criteria"][st.criterion]["stages"][st.name]
        assert (st.method, st.value, st.evaluations) == (d["method"], d["worst"],
                                                         d["evaluations"])
        assert st.status == "complete"
        assert st.integrity == (), (key, st.integrity)
        if st.method != "validation":
            assert st.budget, key  # the method's stored options
    de = stages["J_f/de"]
    assert set(de.budget) >= {"population", "generations"}


def test_theta_det_rows_are_the_inspect_rows(quick_results):
    with clearance.open_results(quick_results) as r:
        rows = r.theta_det
        ref = r.info["theta_det"]
    assert [t.case for t in rows] == [d["case"] for d in ref]
    assert [t.theta_det for t in rows] == [d["theta_det"] for d in ref]


def test_worst_case_replays_bit_for_bit(quick_results):
    with clearance.open_results(quick_results) as r:
        wc = r.worst("theta_det/liquid-0.5")
        value, res = wc.replay()
    assert value == wc.value
    assert wc.scenario.fault["kind"] == "liquid"
    assert wc.scenario.fault["frequency_hz"] == 0.5
    assert res.theta_det.shape == (1,)


def test_unknown_criterion_is_one_line_with_a_suggestion(quick_results):
    with clearance.open_results(quick_results) as r:
        with pytest.raises(ConfigError, match="did you mean"):
            r.worst("J_ff")
        with pytest.raises(ConfigError, match="no stage"):
            r.evaluations("J_f", "nope")


def test_evaluations_are_decoded_and_match_the_stored_rows(quick_results):
    with clearance.open_results(quick_results) as r:
        ev = r.evaluations("J_f", "de")
        raw = r.file.read_array(layout.stage_group("J_f", "de"), layout.EVALUATIONS)
    sim = raw["simulated"] == 1
    assert len(ev) == int(sim.sum())
    a = ev.array
    assert a.dtype.names == ev.columns
    np.testing.assert_array_equal(a["value"], raw["value"][sim])
    assert set(a["maneuver_kind"]) <= {"level", "pitch_doublet", "pull_up", "push_over",
                                       "fpa_capture", "speed_change", "turn"}
    assert set(a["wind_intensity"]) <= {"none", "light", "moderate", "severe"}
    vcas = a["flight_vcas_kt"]
    assert np.all((vcas > 100) & (vcas < 400))  # knots, not the unit interval
    pd = pytest.importorskip("pandas")
    df = ev.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == list(ev.columns)
    assert len(df) == len(ev)


def test_tuning_file_reads_its_final_verification(tuning_results):
    with clearance.open_results(tuning_results) as r:
        assert r.is_tuning
        assert "tuning" in r.info
        b = r.bounds
        assert b.J_f is not None and b.J_th is not None
        wc = r.worst("J_f")
        value, _ = wc.replay()
        assert value == wc.value
        pw = r.worst("paper/J_f")
        pv, _ = pw.replay()
        assert pv == pw.value
        stages = r.stages
        assert stages and all(st.integrity == () for st in stages.values())
        name = next(iter(stages))
        ev = r.evaluations(stages[name].criterion, stages[name].name)
        assert len(ev) + ev.not_simulated == stages[name].evaluations
        assert [t.case for t in r.theta_det] == [d["case"] for d in r.clearance_info["theta_det"]]


def test_not_a_results_file_is_one_line(tmp_path):
    p = tmp_path / "x.h5"
    p.write_bytes(b"not hdf5")
    with pytest.raises(StorageError):
        clearance.open_results(p)
