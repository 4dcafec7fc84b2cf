"""SimulationResult's identification flags: false identification (t_id < t_f, never a negative
ϑ in the summary) and frequency_correct (the identified bin contains the true frequency)."""

from __future__ import annotations

import numpy as np
import pytest

from clearance.fdd.dft import dft_grid
from clearance.fdd.params import load_fdd
from clearance.search.criteria import detection_time_values
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.result import SimulationResult
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

NAN = np.nan


def _result(**kw) -> SimulationResult:
    g = dft_grid(0.15, 10.0, 0.01, 0.8)
    b = len(kw["id_bin"])
    base = dict(
        alarm=np.ones(b, bool), t_detect_s=np.full(b, 1.0), identified=kw["id_bin"] >= 0,
        t_identify_s=np.full(b, 6.0), frequency_hz=np.full(b, NAN), max_theta=np.ones(b),
        max_theta_window=np.ones(b), t_fault_s=np.full(b, 5.0), diverged=np.zeros(b, bool),
        diverged_step=np.full(b, -1), threshold=0.7, grid_hz=g.freq_hz,
        grid_threshold_mm=g.threshold_mm, duration_s=np.full(b, 20.0), ts_s=0.01,
    )
    base.update(kw)
    if "t_detec_s" not in base:
        base["t_detec_s"] = 3.0 / base["fault_frequency_hz"]
    if "theta_det" not in base:
        base["theta_det"] = (base["t_identify_s"] - base["t_fault_s"]) / base["t_detec_s"]
    return SimulationResult(**base)


@pytest.mark.parametrize("with_edges", [True, False])
def test_frequency_correct_uses_the_grid_edges(with_edges: bool) -> None:
    g = dft_grid(0.15, 10.0, 0.01, 0.8)
    f = np.array([0.5, 0.5, 2.5, 2.5, 2.5, 7.0, 0.1, 1.5])
    b = np.array([4, 0, 1, 2, 3, 0, 5, -1])
    kw = dict(grid_lower_hz=g.lower_hz, grid_upper_hz=g.upper_hz) if with_edges else {}
    res = _result(id_bin=b, fault_frequency_hz=f, **kw)
    if not with_edges:  # derived from t_detec = 3/f and the eq. 19 grid
        res = _result(id_bin=b, fault_frequency_hz=None, t_detec_s=3.0 / f)
    # 2.5 Hz is the edge of the 3.75 and 1.875 Hz bins; 0.1 Hz is below the grid
    assert res.frequency_correct.tolist() == [True, False, True, True, False, True, False,
                                              False]


def test_false_identification_summary_and_criterion() -> None:
    g = dft_grid(0.15, 10.0, 0.01, 0.8)
    res = _result(id_bin=np.array([2, 2, -1]), fault_frequency_hz=np.full(3, 1.5),
                  t_identify_s=np.array([4.0, 6.0, NAN]), grid_lower_hz=g.lower_hz,
                  grid_upper_hz=g.upper_hz)
    assert res.theta_det[0] < 0  # what eq. 21 gives for t_id < t_f
    assert res.false_identification.tolist() == [True, False, False]
    assert res.frequency_correct.tolist() == [False, True, False]
    s0, s1 = res.summary(0), res.summary(1)
    assert s0["false_identification"] and s0["identification_missed"]
    assert s0["normalized_detection_time"] == pytest.approx((20.0 - 5.0) / 2.0)
    assert s0["frequency_correct"] is False
    assert not s1["false_identification"] and s1["frequency_correct"] is True
    assert s1["normalized_detection_time"] == pytest.approx(0.5)
    np.testing.assert_array_equal(detection_time_values(res, 10.0), [10.0, 0.5, 10.0])


def test_simulated_false_identification_and_frequency() -> None:
    """A monitor tuned far too sensitive (J_th 0, A_id 1e-4 mm) identifies noise before a
    late OFC onset: a false identification, never a negative ϑ; the shipped one names a
    liquid 0.5 Hz OFC's bin."""
    d = {"flight": {"vcas_kt": 290.0, "altitude_ft": 30000.0, "mass_kg": 125000.0,
                    "xcg_frac_mac": 0.25},
         "maneuver": {"kind": "level"}, "wind": {"kind": "none"},
         "fault": {"kind": "liquid", "amplitude_mm": 1.0, "frequency_hz": 0.5,
                   "onset_s": 8.0},
         "run": {"duration_s": 16.0, "seed": 1}}
    batch = ScenarioBatch.from_scenarios([parse_scenario(d, source="t")])
    plant = load_plant()
    fdd = load_fdd()
    bad = simulate(batch, plant, fdd._replace(threshold=0.0, a_id_mm=1e-4))
    s = bad.summary(0)
    assert s["identified"] and s["t_identify_s"] < 8.0
    assert s["false_identification"] and s["identification_missed"]
    assert s["normalized_detection_time"] > 0 and s["frequency_correct"] is False
    good = simulate(batch, plant, fdd).summary(0)
    assert good["identified"] and not good["false_identification"]
    assert good["frequency_correct"] is True and good["frequency_hz"] == 0.46875
