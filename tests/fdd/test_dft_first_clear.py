"""The first-window deferral's clear-dominance exemption (``dft_first_clear``; item 9 of
:mod:`clearance.fdd.dft`) on the case that made it necessary.

The cruise clearance with A_id = 0.7 mm (2026-12-25) found a solid 3.145 Hz, 1.51 mm OFC in
moderate turbulence whose 3.75 Hz bin passes the amplitude test 5.3-fold in its first full
window, but whose gate reads 3.02 Hz there, within the deferral's 25 % above the 2.5 Hz edge:
the deferral waited for the 1.875 Hz bin's first full window and named it 1.04 s after the
onset, later than its three periods (0.954 s).  ``tests/data/solid-3.145Hz-deferred.toml`` is
that worst case as ``clearance export-scenario`` wrote it; it must be late without the
exemption (so the test can fail) and in time with it, in the kernel, the numpy bank and the
independent replay.
"""

from __future__ import annotations

import pytest

from clearance.fdd.dft import dft_grid_from_params
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch, load_scenario
from tests.conftest import CLEARED_J_TH, ROOT
from tests.helpers import assert_banks_agree, load_script

replay_mod = load_script("identification_replay")

#: The clearance's threshold J_th (configs/fdd.toml, [cleared]).
J_TH = CLEARED_J_TH

#: The worst case as ``clearance export-scenario`` wrote it.
CASE = ROOT / "tests" / "data" / "solid-3.145Hz-deferred.toml"


@pytest.fixture(scope="module")
def case_runs(plant):
    batch = ScenarioBatch.from_scenarios([load_scenario(CASE)])
    fdd = load_fdd()._replace(threshold=J_TH)
    assert fdd.dft_first_clear == 1.5 and fdd.dft_first_deferral == 0.25
    runs = {}
    for kappa in (0.0, 1.5):
        f = fdd._replace(dft_first_clear=kappa)
        runs[kappa] = (f, simulate(batch, plant, f), replay_mod.record(batch, plant, f))
    return batch, runs


def test_the_exemption_names_the_case_in_time(case_runs):
    _, runs = case_runs
    _, held, _ = runs[0.0]
    _, shipped, _ = runs[1.5]
    # without it: the clearance's value, named in the right (3.75 Hz) bin but late
    assert held.theta_det[0] == pytest.approx(1.090, abs=0.001)
    assert held.frequency_correct[0] and int(held.id_bin[0]) == 1
    # with it: the third full window (0.84 s after the onset; in the first two the candidate
    # is 1.42 and 0.90 times the lower bins' partial magnitude on r_id, 1.31 and 1.42 on y,
    # in the third 1.38 and 3.30), the same bin
    assert shipped.theta_det[0] == pytest.approx(0.881, abs=0.001)
    assert shipped.frequency_correct[0] and int(shipped.id_bin[0]) == 1
    assert shipped.t_detect_s[0] == held.t_detect_s[0]  # the decision is not touched


@pytest.mark.parametrize("kappa", [0.0, 1.5])
def test_numpy_bank_and_replay_equal_the_kernel(case_runs, plant, kappa):
    batch, runs = case_runs
    f, res, tr = runs[kappa]
    assert_banks_agree(batch, plant, f, res, tr, replay_mod.SHIPPED._replace(first_clear=kappa))


def test_the_grid_drops_the_factor_without_a_deferral():
    f = load_fdd()
    assert dft_grid_from_params(f).first_clear == 1.5
    assert dft_grid_from_params(f._replace(dft_first_deferral=0.0)).first_clear == 0.0
    assert dft_grid_from_params(f._replace(dft_dominance=0.0, dft_dominance_confirmed=0.0,
                                           dft_rod_veto=0.0)).first_clear == 0.0
