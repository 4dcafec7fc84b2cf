"""The frequency error's edge tolerance and the Table 1 points below A_req(f) (issue 12).

* ``SimulationResult.frequency_offset``: how far the true OFC frequency lies outside the
  named bin, against the analytic distance to the bin's nearer edge and against
  :func:`clearance.fdd.dft.bin_of_frequency` (the independent definition of
  ``frequency_correct``: offset <= 2 % there).
* ``frequency_error_values`` with and without ``edge_tolerance``.
* ``[frequency_error] edge_tolerance`` and the below-A_req marking of a campaign's points.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from clearance.campaign.spec import parse_campaign
from clearance.config import load_toml
from clearance.errors import ConfigError
from clearance.fdd.dft import GATE_MARGIN, bin_of_frequency, dft_grid_from_params
from clearance.report.table import Table1Row, check_requirements
from clearance.search.criteria import frequency_error_values
from clearance.simulation.result import SimulationResult
from tests.conftest import CRUISE


def _result(grid, f_hz, id_bin, *, identified=None, t_id=None, diverged=None):
    """A SimulationResult of B faulty runs named in ``id_bin`` at t_id (default 5 s, onset
    2 s), on the bin edges of ``grid``."""
    f = np.asarray(f_hz, float)
    b = np.asarray(id_bin, np.int64)
    n = f.size
    ident = np.ones(n, bool) if identified is None else np.asarray(identified, bool)
    tid = np.full(n, 5.0) if t_id is None else np.asarray(t_id, float)
    tid = np.where(ident, tid, np.nan)
    z = np.zeros(n)
    return SimulationResult(
        alarm=np.ones(n, bool), t_detect_s=np.full(n, 2.5), identified=ident,
        t_identify_s=tid, id_bin=np.where(ident, b, -1),
        frequency_hz=np.where(ident, np.asarray(grid.freq_hz)[b], np.nan),
        max_theta=z + 1.0, max_theta_window=z + 1.0, t_fault_s=np.full(n, 2.0),
        t_detec_s=3.0 / f, theta_det=(tid - 2.0) * f / 3.0,
        diverged=np.zeros(n, bool) if diverged is None else np.asarray(diverged, bool),
        diverged_step=np.full(n, -1), threshold=0.7, grid_hz=np.asarray(grid.freq_hz),
        grid_threshold_mm=np.asarray(grid.threshold_mm), duration_s=np.full(n, 20.0),
        ts_s=0.01, fault_frequency_hz=f, grid_lower_hz=np.asarray(grid.lower_hz),
        grid_upper_hz=np.asarray(grid.upper_hz))


@pytest.fixture(scope="module")
def grid(fdd):
    return dft_grid_from_params(fdd)


def test_offset_is_the_distance_to_the_named_bins_nearer_edge(grid) -> None:
    up, lo = np.asarray(grid.upper_hz), np.asarray(grid.lower_hz)
    # the bin of [2.5, 5] Hz and the top bin [5, 10] Hz
    b35 = int(np.flatnonzero(np.isclose(up, 5.0))[0])
    b75 = int(np.flatnonzero(np.isclose(up, 10.0))[0])
    r = _result(grid, [3.0, 5.103, 2.63, 4.9, 5.0], [b35, b35, b75, b75, b75])
    off = r.frequency_offset
    assert off[0] == 0.0  # inside its bin
    assert off[1] == pytest.approx(5.103 / 5.0 - 1.0, rel=1e-12)  # 2.06 % above the edge
    assert off[2] == pytest.approx(1.0 - 2.63 / 5.0, rel=1e-12)  # named an octave away
    assert off[3] == pytest.approx(1.0 - 4.9 / 5.0, rel=1e-12)
    assert off[4] == 0.0  # on the edge: in both bins
    assert lo[b75] == pytest.approx(5.0)


def test_offset_is_nan_without_an_identification_after_the_onset(grid) -> None:
    r = _result(grid, [1.5, 1.5, 1.5], [3, 3, 3], identified=[True, False, True],
                t_id=[5.0, 5.0, 1.0])  # a miss; a false identification (t_id < t_f)
    off = r.frequency_offset
    assert np.isfinite(off[0]) and np.isnan(off[1]) and np.isnan(off[2])
    v = frequency_error_values(r, 0.05)
    assert list(v[1:]) == [1.0, 1.0]


def test_offset_agrees_with_bin_of_frequency(grid) -> None:
    """``frequency_correct`` (bin_of_frequency's 2 % margins) is offset <= 2 %: the same
    verdict on random frequencies and named bins, away from the margin's rounding."""
    rng = np.random.default_rng(5)
    n = 20000
    f = np.exp(rng.uniform(np.log(grid.covered_min_hz), np.log(grid.upper_hz[0]), n))
    b = rng.integers(0, len(grid.freq_hz), n)
    r = _result(grid, f, b)
    off = r.frequency_offset
    lo_b, hi_b = bin_of_frequency(grid, f)
    ref = (b == lo_b) | (b == hi_b)
    keep = np.abs(off - GATE_MARGIN) > 1e-9
    assert np.array_equal((off <= GATE_MARGIN)[keep], ref[keep])
    assert np.array_equal(r.frequency_correct[keep], ref[keep])
    # without a tolerance the criterion is the simulator's frequency_correct
    assert np.array_equal(frequency_error_values(r), np.where(r.frequency_correct, 0.0, 1.0))


def test_edge_tolerance_accepts_the_neighbour_bin_only_next_to_the_edge(grid) -> None:
    up = np.asarray(grid.upper_hz)
    b35 = int(np.flatnonzero(np.isclose(up, 5.0))[0])
    b75 = b35 - 1
    r = _result(grid, [5.103, 5.3, 2.63, 3.0, 3.0], [b35, b35, b75, b35, b35],
                diverged=[False, False, False, False, True])
    assert list(frequency_error_values(r)) == [1.0, 1.0, 1.0, 0.0, 1.0]
    assert list(frequency_error_values(r, 0.05)) == [0.0, 1.0, 1.0, 0.0, 1.0]
    assert list(frequency_error_values(r, 0.0)) == [1.0, 1.0, 1.0, 0.0, 1.0]


@pytest.fixture(scope="module")
def cruise_data():
    return load_toml(CRUISE)


def _parse(data):
    return parse_campaign(data, source="c.toml", base_dir=CRUISE.parent)


def test_campaign_edge_tolerance_reaches_the_criteria(cruise_data) -> None:
    d = copy.deepcopy(cruise_data)
    d["frequency_error"]["edge_tolerance"] = 0.07
    camp = _parse(d)
    tols = {cc.criterion.edge_tolerance for cc in camp.criteria
            if cc.criterion.kind == "frequency_error"}
    assert tols == {0.07}
    assert all(cc.criterion.edge_tolerance is None for cc in camp.criteria
               if cc.criterion.kind != "frequency_error")


@pytest.mark.parametrize("bad", [-0.01, 0.3, "5 %", True])
def test_campaign_edge_tolerance_bad_values(cruise_data, bad) -> None:
    d = copy.deepcopy(cruise_data)
    d["frequency_error"]["edge_tolerance"] = bad
    with pytest.raises(ConfigError) as e:
        _parse(d)
    assert "frequency_error.edge_tolerance" in str(e.value) and "c.toml" in str(e.value)


def test_points_below_a_req_are_not_required(cruise_data) -> None:
    camp = _parse(copy.deepcopy(cruise_data))
    cases = {cc.case.name: cc.case for cc in camp.criteria if cc.case is not None}
    # the solid band's A_req at 1.5 Hz is 1.5-1.55 mm: the paper's 1 mm point lies below
    s15 = cases["solid-1.5"]
    assert not s15.required
    band = cases["solid-0.15625-10"]
    assert s15.below_a_req_mm == pytest.approx(float(band.a_req(np.array([1.5]))[0]))
    # at 0.5 Hz the solid A_req is 1 mm (the point meets it); every liquid point is required
    # (A_req >= 1.05 mm at 0.5 and 1.5 Hz would mark them: they are checked the same way)
    liquid_req = {n: float(cases["liquid-0.15625-10"].a_req(np.array([c.frequency_hz[0]]))[0])
                  for n, c in cases.items() if n.startswith("liquid-") and not c.band}
    for n, c in cases.items():
        if c.band:
            assert c.required
        elif n.startswith("liquid-"):
            assert c.required == (c.amplitude_mm[1] >= liquid_req[n]), n
    assert cases["solid-0.5"].required and cases["solid-7"].required


def test_check_requirements_skips_points_below_a_req() -> None:
    base = dict(type="solid", frequency_hz=1.5, t_detec_s=2.0, t_id_minus_tf_s=2.4,
                theta_det=1.2, paper_theta_det=None, paper_t_detec_s=None,
                paper_t_id_minus_tf_s=None, case="solid-1.5", amplitude_mm=1.0,
                identified=True, identified_hz=1.875)
    info = {"J_f": 0.2, "J_d": 1.2, "stages": {}}
    assert check_requirements(info, [Table1Row(**base)])
    assert check_requirements(info, [Table1Row(**base, a_req_mm=1.54)]) == []
    row = Table1Row(**base, a_req_mm=1.54)
    assert Table1Row.from_dict(row.to_dict()) == row


def _fe_data(rows, stats):
    from types import SimpleNamespace

    from clearance.campaign.inspection import FrequencyErrorRow

    fe = tuple(FrequencyErrorRow(**r) for r in rows)
    crits = {f"frequency_error/{r.case}": SimpleNamespace(run_statistics=stats.get(r.case))
             for r in fe}
    return SimpleNamespace(info=SimpleNamespace(frequency_error=fe, criteria=crits))


def _fe_row(case, value, required=True, off=None):
    return dict(case=case, type="solid", frequency_hz=5.103, amplitude_mm=1.78,
                frequency_error=value, identified=True, identified_hz=3.75,
                violation=bool(value) and required, frequency_offset=off,
                edge_tolerance=0.1, required=required)


def _st(k, n):
    return {"runs": n, "beyond_threshold": {"count": k, "ci95": [0.0, 1.0]}}


def test_frequency_verdict() -> None:
    from clearance.report.verdicts import frequency_verdict

    ok = frequency_verdict(_fe_data([_fe_row("solid-band", 0.0, off=0.0206)],
                                    {"solid-band": _st(8, 10000)}))
    assert ok.status == "PASS" and "8 of 10000" in ok.text and "10 %" in ok.text
    bad = frequency_verdict(_fe_data([_fe_row("solid-band", 1.0, off=0.47)],
                                     {"solid-band": _st(0, 10000)}))
    assert bad.status == "FAIL" and "47 % outside" in bad.text
    share = frequency_verdict(_fe_data([_fe_row("solid-band", 0.0)],
                                       {"solid-band": _st(11, 10000)}))
    assert share.status == "FAIL" and "0.11 %" in share.text
    # a point below A_req(f) named wrong is reported, never a FAIL
    below = frequency_verdict(_fe_data([_fe_row("solid-1.5", 1.0, required=False)], {}))
    assert below.status == "PASS"
    assert frequency_verdict(_fe_data([], {})) is None
