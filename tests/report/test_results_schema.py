"""Self-describing results files (clearance.io.schema; here for the campaign fixtures of
tests/report/conftest.py): units and descriptions on every dataset, units of the
numeric attributes, decoded code names (what ``h5dump -A`` shows)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from clearance.io.schema import dataset_attrs, unit_of_name
from clearance.io.storage import create_results, open_results


def _check_file(path):
    """Every dataset has units and a description; every group's numeric attributes with a
    unit suffix are in its attribute_units; returns the number of datasets checked."""
    missing, n = [], 0

    def visit(name, obj):
        nonlocal n
        if isinstance(obj, h5py.Dataset):
            n += 1
            u, d = obj.attrs.get("units"), obj.attrs.get("description")
            if not u or not d or "?" in str(u):
                missing.append(name)
            if obj.dtype.names:
                fu = [str(x) for x in obj.attrs["field_units"]]
                assert len(fu) == len(obj.dtype.names), name
        if "attribute_units" in obj.attrs:
            au = json.loads(obj.attrs["attribute_units"])
            for k in obj.attrs:
                if k.endswith(("_s", "_hz", "_mm")) and np.asarray(obj.attrs[k]).dtype.kind in "if":
                    assert k in au, (name, k)

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    assert not missing, missing[:10]
    return n


def test_campaign_file_is_self_describing(quick_results):
    assert _check_file(quick_results) > 50
    with h5py.File(quick_results, "r") as f:
        ev = f["stages/J_f/de/evaluations"]
        assert list(ev.attrs["field_names"]) == list(ev.dtype.names)
        assert "x:" in ev.attrs["units"] and "variables" in ev.attrs["field_descriptions"][1]
        h = f["stages/J_d/worst/history"]
        assert h["r_mm"].attrs["units"] == "mm" and h["t_s"].attrs["units"] == "s"
        bins = h["abs_y"].attrs["bin_hz"]
        assert h["abs_y"].shape[1] == len(bins) and bins[0] == pytest.approx(7.5)
        assert json.loads(f["results"].attrs["attribute_units"])["J_f"] == "mm"
        au = json.loads(f["stages/theta_det/liquid-0.5"].attrs["attribute_units"])
        assert au["value"] == "1"  # normalised detection time, not θ
        assert json.loads(f["stages/J_f"].attrs["attribute_units"])["value"] == "mm"


def test_tuning_file_is_self_describing(tuning_results):
    _check_file(tuning_results)
    with h5py.File(tuning_results, "r") as f:
        tabs = []
        f.visititems(lambda n, o: tabs.append(o) if n.endswith("/scenarios") else None)
        assert tabs
        assert list(tabs[0].attrs["maneuver_kind_names"])[:2] == ["level", "pitch_doublet"]
        assert list(tabs[0].attrs["wind_intensity_names"]) == ["none", "light", "moderate",
                                                                "severe"]


def test_readers_do_not_see_schema_attributes(tmp_path):
    with create_results(tmp_path / "a.h5", "campaign", incremental=True) as rf:
        rf.write_attrs("g", {"elapsed_s": 1.5, "label": "x"})
        rf.write_array("g/history", "t_s", np.arange(3.0))
        assert rf.read_attrs("g") == {"elapsed_s": 1.5, "label": "x"}
        assert rf.read_attrs("g/history/t_s") == {}
        rf.mark_complete()
    with h5py.File(tmp_path / "a.h5", "r") as f:
        assert json.loads(f["g"].attrs["attribute_units"]) == {"elapsed_s": "s"}
        assert f["g/history/t_s"].attrs["units"] == "s"
    with open_results(tmp_path / "a.h5", "r") as rf:
        assert "attribute_units" not in rf.read_attrs("g")


def test_unknown_dataset_gets_nothing():
    assert dataset_attrs("/x/unknown_thing", np.dtype(float)) == {}
    assert unit_of_name("onset_s") == "s" and unit_of_name("label") is None
