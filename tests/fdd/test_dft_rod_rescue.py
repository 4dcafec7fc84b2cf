"""The rod's gate in the selective rule's decision (item 10 of :mod:`clearance.fdd.dft`): the
rod rescue (``dft_rod_rescue``) and the first-window deferral on y's gate
(``dft_first_deferral_rod``).

The case: the cruise clearance of 2026-12-25 (commit 3aca2c7) found the solid band's bound at
a solid 1.196 Hz, 1.49 mm OFC, 4 % below the 1.25 Hz edge, in moderate turbulence.  The
0.9375 Hz bin's gate on r_id read 1.32 Hz in its window ending 1.99 s after the alarm (above
the bin, misfit 1 - rho^2 = 0.017) and the right frequency only in the window ending 3.19 s
after it, so the rule named it late (theta_det 1.343); y's gate read 1.196 Hz in both, misfit
below 0.001.  ``tests/data/solid-1.196Hz-gate.toml`` is that worst case as ``clearance
export-scenario`` wrote it: late without the rescue (so the test can fail), in time with it, in
the same bin, in the kernel, the numpy bank and the independent replay
(``scripts/identification_replay.py``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clearance.errors import ClearanceError
from clearance.fdd.dft import dft_grid_from_params
from clearance.fdd.params import fdd_from_table, load_fdd, record_to_dict
from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch, load_scenario
from tests.conftest import CLEARED_J_TH, ROOT
from tests.helpers import assert_banks_agree, load_script

replay_mod = load_script("identification_replay")
edge_mod = load_script("edge_identification_study")

#: The clearance's threshold J_th (configs/fdd.toml, [cleared]).
J_TH = CLEARED_J_TH

#: The worst case as ``clearance export-scenario`` wrote it.
CASE = ROOT / "tests" / "data" / "solid-1.196Hz-gate.toml"

#: Item 10 off, the rescue alone, the deferral on y alone, both (shipped).
VARIANTS = {
    "off": dict(dft_rod_rescue=0.0, dft_first_deferral_rod=0.0),
    "rescue": dict(dft_rod_rescue=0.25, dft_first_deferral_rod=0.0),
    "shipped": dict(dft_rod_rescue=0.25, dft_first_deferral_rod=0.1),
}
RULES = {
    "off": replay_mod.SHIPPED._replace(rescue_k=0.0, first_deferral_y=0.0),
    "rescue": replay_mod.SHIPPED._replace(first_deferral_y=0.0),
    "shipped": replay_mod.SHIPPED,
}


def test_the_shipped_file_has_item_10():
    p = load_fdd()
    assert {k: getattr(p, k) for k in VARIANTS["shipped"]} == VARIANTS["shipped"]
    g = dft_grid_from_params(p)
    assert g.rod_rescue == 0.25 and g.first_deferral_rod == 0.1


@pytest.fixture(scope="module")
def case_runs(plant):
    batch = ScenarioBatch.from_scenarios([load_scenario(CASE)])
    fdd = load_fdd()._replace(threshold=J_TH)
    runs = {}
    for name, kw in VARIANTS.items():
        f = fdd._replace(**kw)
        runs[name] = (f, simulate(batch, plant, f), replay_mod.record(batch, plant, f))
    return batch, runs


def test_the_rescue_names_the_case_in_time(case_runs):
    _, runs = case_runs
    _, off, _ = runs["off"]
    _, shipped, _ = runs["shipped"]
    # without item 10: the clearance's value, the right (0.9375 Hz) bin, late
    assert off.theta_det[0] == pytest.approx(1.343, abs=0.001)
    assert off.frequency_correct[0] and int(off.id_bin[0]) == 3
    # with it: the window ending 1.99 s after the alarm, passed on y's gate
    assert shipped.theta_det[0] == pytest.approx(0.865, abs=0.001)
    assert shipped.frequency_correct[0] and int(shipped.id_bin[0]) == 3
    assert shipped.t_detect_s[0] == off.t_detect_s[0]  # the decision is not touched


@pytest.mark.parametrize("name", list(VARIANTS))
def test_numpy_bank_and_replay_equal_the_kernel(case_runs, plant, name):
    batch, runs = case_runs
    f, res, tr = runs[name]
    assert_banks_agree(batch, plant, f, res, tr, RULES[name])


@pytest.fixture(scope="module")
def closed_loop(plant):
    """80 closed-loop runs per kind of OFCs within 5 % of an inner bin edge at 1-1.2 A_req(f)
    (``scripts/edge_identification_study.py``'s draws, where item 10 acts), recorded under
    each variant (the kernel's decisions and the signals the replay needs)."""
    fdd = load_fdd()._replace(threshold=J_TH)
    edges = np.asarray(dft_grid_from_params(fdd).lower_hz[:-1], float)
    out = {}
    for kind, seed in (("solid", 5), ("liquid", 6)):
        batch, _, _ = edge_mod._batch(kind, 80, seed, 0.05, 0.2, edges)
        batch = dataclasses.replace(batch, stop_at_identification=np.zeros(batch.size, bool))
        for name, kw in VARIANTS.items():
            out[kind, name] = replay_mod.record(batch, plant, fdd._replace(**kw))
    return fdd, out


@pytest.mark.parametrize("kind", ["solid", "liquid"])
@pytest.mark.parametrize("name", ["rescue", "shipped"])
def test_kernel_equals_the_replay_on_closed_loop_runs(closed_loop, kind, name):
    fdd, out = closed_loop
    tr = out[kind, name]
    f = fdd._replace(**VARIANTS[name])
    step, b = replay_mod.replay_overlapping(tr, dft_grid_from_params(f), RULES[name])
    np.testing.assert_array_equal(b, tr["id_bin"])
    np.testing.assert_array_equal(step, tr["id_step"])


def test_item_10_decides_something_on_solid_runs(closed_loop):
    """So the equality above is not vacuous: each part changes some solid run's step."""
    _, out = closed_loop
    for a, b in (("off", "rescue"), ("rescue", "shipped")):
        assert (out["solid", a]["id_step"] != out["solid", b]["id_step"]).any(), (a, b)


@pytest.mark.parametrize("edit, key", [
    ({"dft_rod_rescue": 1.5}, "fdd.dft_rod_rescue"),
    ({"dft_rod_rescue": -0.1}, "fdd.dft_rod_rescue"),
    ({"dft_rod_veto": 0.0, "dft_first_deferral_rod": 0.0}, "fdd.dft_rod_rescue"),
    ({"dft_first_deferral_rod": 0.3}, "fdd.dft_first_deferral_rod"),
    ({"dft_first_deferral": 0.0, "dft_first_clear": 0.0}, "fdd.dft_first_deferral_rod"),
])
def test_bad_item_10_settings_name_the_key(edit, key):
    table = {**record_to_dict(load_fdd()), **edit}
    with pytest.raises(ClearanceError, match=rf"\[{key}\]") as e:
        fdd_from_table(table, source="f.toml", prefix="fdd.")
    assert "f.toml" in str(e.value)
