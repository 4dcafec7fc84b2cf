"""The residual library replays the DFT bank on the identification residual r_id, as the
simulator feeds it (clearance.tuning.library's module docstring).

Reference: the simulator itself (kernel backend) on the same scenarios.  Tolerance: 1e-12
relative, the rounding of the two ways of computing (t_id - t_f)/t_detec from the same step
counts (the simulator rounds times to 1e-9 s); one sample is 1/(100 t_detec) >= 5e-4.  The
test can fail: replayed on the decision residual r (what the library did before), the
saturating solid OFCs below are identified at other steps.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch, load_scenario, parse_scenario
from clearance.tuning.library import (
    ROLE_J_D,
    ROLE_THETA,
    LibraryBuilder,
    ResidualLibrary,
    build_library,
    evaluate_tunings,
    needs_id,
)

DATA = Path(__file__).resolve().parents[1] / "data"


def _solid(f_hz: float, amp_mm: float, seed: int, wind: str = "moderate") -> dict:
    """A level-cruise OFC of the cruise band's class (the shipped clearance's solid band worst
    case, 1.29 Hz and 1.51 mm, has this shape)."""
    return {"flight": {"vcas_kt": 251.8, "altitude_ft": 25934.0, "mass_kg": 114758.0,
                       "xcg_frac_mac": 0.3036},
            "maneuver": {"kind": "level", "start_s": 1.0},
            "wind": {"kind": "dryden", "intensity": wind, "seed": seed},
            "fault": {"kind": "solid", "amplitude_mm": amp_mm, "frequency_hz": f_hz,
                      "phase_deg": 319.0, "onset_s": 2.9},
            "run": {"duration_s": 2.9 + 5 * 3.0 / f_hz + 0.5, "seed": seed + 17}}


def _batch() -> ScenarioBatch:
    scen = [load_scenario(DATA / "solid-gate-opening.toml")]
    for k, (f, a) in enumerate([(1.2936, 1.511), (0.5, 1.0), (1.5, 1.0), (0.3, 2.5),
                                (7.0, 2.0)]):
        scen.append(parse_scenario(_solid(f, a, 1759128501 + k), source=f"solid[{k}]"))
    liquid = _solid(1.5, 1.2, 99)
    liquid["fault"]["kind"] = "liquid"
    scen.append(parse_scenario(liquid, source="liquid"))
    return ScenarioBatch.from_scenarios(scen)


def test_library_theta_det_is_the_simulators(plant, fdd) -> None:
    batch = _batch()
    case = np.arange(batch.size)
    sim = simulate(batch, plant, fdd)
    lib = build_library(batch, case, plant, fdd)
    assert lib.has_id().all()  # every faulty ROLE_ANY scenario keeps its r_id
    X = np.array([[fdd.alpha, fdd.beta, fdd.gamma_per_s]])
    ev = evaluate_tunings(lib, X, fdd, thresholds=np.array([fdd.threshold]),
                          n_cases=batch.size)
    want = np.where(np.isfinite(sim.theta_det), sim.theta_det, 10.0)
    np.testing.assert_allclose(ev.theta_det[0], want, rtol=1e-12, atol=0)
    # replayed on r instead (no r_id): another identification for the saturating OFCs
    on_r = dataclasses.replace(lib, id_offsets=None)
    ev_r = evaluate_tunings(on_r, X, fdd, thresholds=np.array([fdd.threshold]),
                            n_cases=batch.size)
    assert (np.abs(ev_r.theta_det[0] - want) > 1e-6).any()


def test_library_with_staggered_windows_is_the_simulator(plant, fdd) -> None:
    """The same with the bank's staggered windows, the rod veto and the first-window
    deferral (``dft_hop`` = 4; the library's bank is the kernel's, with its columns)."""
    fdd = fdd._replace(dft_hop=4, dft_rod_veto=0.25, dft_first_deferral=0.25)
    batch = _batch()
    sim = simulate(batch, plant, fdd)
    lib = build_library(batch, np.arange(batch.size), plant, fdd)
    X = np.array([[fdd.alpha, fdd.beta, fdd.gamma_per_s]])
    ev = evaluate_tunings(lib, X, fdd, thresholds=np.array([fdd.threshold]),
                          n_cases=batch.size)
    want = np.where(np.isfinite(sim.theta_det), sim.theta_det, 10.0)
    np.testing.assert_allclose(ev.theta_det[0], want, rtol=1e-12, atol=0)
    plain = simulate(batch, plant, fdd._replace(dft_hop=1, dft_first_deferral=0.0))
    assert (np.abs(np.where(np.isfinite(plain.theta_det), plain.theta_det, 10.0) - want)
            > 1e-6).any()


def test_ragged_layout_keeps_r_and_r_id_apart() -> None:
    """r and r_id of each ϑ_det scenario back to back; concatenate/take keep both views."""
    rng = np.random.default_rng(3)
    n = np.array([4, 2, 5, 3])
    case = np.array([-1, 0, 1, 0])
    role = np.array([0, ROLE_J_D, ROLE_THETA, 0])
    r = rng.normal(size=(4, 6))
    rid = rng.normal(size=(4, 6))
    np.testing.assert_array_equal(needs_id(case, role), [0, 0, 1, 1])
    b = LibraryBuilder(0.01)
    b.add_dense(r, n, n, n, np.ones(4), case, role, residuals_id=rid)
    lib = b.build()
    assert lib.nbytes == 8 * (5 + 3 + 2 * 6 + 2 * 4)
    for lb in (lib, ResidualLibrary.concatenate([lib.take(np.array([2, 0])), lib])):
        for l in range(lb.size):
            src = [2, 0, 0, 1, 2, 3][l] if lb is not lib else l
            np.testing.assert_array_equal(lb.residual(l), r[src, :n[src] + 1])
            got = lb.residual_id(l)
            if needs_id(case, role)[src]:
                np.testing.assert_array_equal(got, rid[src, :n[src] + 1])
                assert lb.identification_offsets()[l] == lb.id_offsets[l]
            else:
                assert got is None
                assert lb.identification_offsets()[l] == lb.offsets[l]
