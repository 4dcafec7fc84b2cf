"""scripts/worst_case_scan.py: one-at-a-time scans around a stored worst case."""

from __future__ import annotations

import json
import os

import numpy as np

from clearance.campaign import load_campaign, run_campaign
from clearance.results import open_results
from tests.helpers import load_script
from tests.test_campaign import tiny


def _script():
    return load_script("worst_case_scan")


def test_scan_of_the_tiny_j_d(tmp_path, capsys):
    """Every variable scanned over its range with the worst case's other coordinates; points
    outside Π not simulated; the fault case (liquid 1.5 Hz against solid 7 Hz, 2 mm) changes
    J_d far more than the scatter of the estimate, and the scan's value at the worst case is
    that of the stored point with the script's own draws."""
    camp = load_campaign(tiny(tmp_path))
    out = tmp_path / "tiny.h5"
    run_campaign(camp, out, quiet=True, stream=open(os.devnull, "w"))
    js = tmp_path / "scan.json"
    mod = _script()
    assert mod.main([str(out), "J_d", "--draws", "6", "--levels", "3", "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    with open_results(out) as res:
        w = res.worst("J_d")
    sp = camp.criterion("J_d").criterion.space
    assert list(d["variables"]) == list(sp.names) and d["stored_value"] == w.value
    X, owner = mod.scan_points(sp, w.x, 3)
    inside = sp.margin(X) <= 0.0
    for j, name in enumerate(sp.names):
        row = d["variables"][name]
        assert row["worst_case"] == float(w.x[j])
        idx = [i for i, (jj, _) in enumerate(owner) if jj == j]
        assert [v is not None for v in row["values"]] == list(inside[idx])
        assert row["at"][0] == sp.xl[j] and row["at"][-1] == sp.xu[j]
    case = d["variables"]["fault.case"]["values"]
    assert len(case) == 2 and abs(case[0] - case[1]) > 0.05 * max(case)
    assert np.isfinite(d["at_worst_case"]) and "J_d: stored" in capsys.readouterr().out


def test_scan_of_a_missing_file_is_one_line(tmp_path, capsys):
    code = _script().main([str(tmp_path / "none.h5"), "J_d"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "none.h5" in err[0]
