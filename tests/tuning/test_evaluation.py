"""The compiled library evaluation against its numpy oracle and the simulator; roles; fixed
thresholds; library growth inside the NSGA-II search."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch
from clearance.tuning.library import (
    ROLE_J_D,
    ROLE_J_F,
    ROLE_THETA,
    ResidualLibrary,
    build_library,
    evaluate_tunings,
    evaluate_tunings_reference,
)
from clearance.tuning.nsga import tune

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "simulation"))
from test_kernel import mixed  # noqa: E402


@pytest.fixture(scope="module")
def setup():
    plant, fdd = load_plant(), load_fdd()
    b = ScenarioBatch.from_scenarios(mixed(24, duration=8.0))
    case = np.where(b.fault.kind == 0, -1, 0)
    return plant, fdd, b, build_library(b, case, plant, fdd)


TUNINGS = np.array([[0.85, 0.8, 0.08], [0.3, 1.9, 0.4], [0.0, 2.0, 5.0], [1.0, 0.0, 1.0],
                    [0.05, 12.0, 6.0]])


def test_compiled_passes_equal_numpy_oracle(setup):
    """J_f, J_d and the first threshold crossing of the compiled passes equal those of
    library_theta (lfilter): maxima to 1e-12, crossings step for step."""
    _, fdd, _, lib = setup
    ev = evaluate_tunings(lib, TUNINGS, fdd, kappa=0.3)
    jf, jd, starts = evaluate_tunings_reference(lib, TUNINGS, fdd, kappa=0.3)
    np.testing.assert_allclose(ev.J_f, jf, rtol=1e-12)
    np.testing.assert_allclose(ev.J_d, jd, rtol=1e-12)
    faulty = lib.case >= 0
    t_ref = np.where(starts >= 0, (starts - lib.n_f) * lib.ts_s, np.inf)[:, faulty].max(axis=1)
    np.testing.assert_allclose(ev.td_worst, t_ref, rtol=1e-12)


def test_fixed_threshold_equals_simulation(setup):
    """With a given J_th (the paper's 0.7) the decisions, and hence ϑ_det, equal the
    simulator's at that threshold."""
    plant, fdd, b, lib = setup
    X = TUNINGS[:2]
    ev = evaluate_tunings(lib, X, fdd, thresholds=np.array([0.7, 0.9]))
    ff = lib.case < 0
    for p, thr in enumerate((0.7, 0.9)):
        res = simulate(b, plant, fdd._replace(alpha=X[p, 0], beta=X[p, 1],
                                              gamma_per_s=X[p, 2], threshold=thr))
        tid = res.t_identify_s[~ff]
        want = np.max(np.where(np.isfinite(tid), (tid - res.t_fault_s[~ff])
                               / res.t_detec_s[~ff], 10.0))
        assert ev.theta_det_worst[p] == pytest.approx(want, rel=1e-12)
        assert ev.threshold[p] == thr


def test_roles_select_the_criteria(setup):
    """A scenario counts only for its role: J_d scenarios are not ϑ_det scenarios and vice
    versa; a fault-free scenario marked J_f counts for J_f."""
    _, fdd, _, lib = setup
    faulty = np.flatnonzero(lib.case >= 0)
    role = np.where(lib.case < 0, ROLE_J_F, ROLE_THETA)
    role[faulty[: len(faulty) // 2]] = ROLE_J_D
    lr = dataclasses.replace(lib, role=role)
    ev = evaluate_tunings(lr, TUNINGS, fdd)
    d_only = lib.take(np.concatenate([np.flatnonzero(lib.case < 0), faulty[: len(faulty) // 2]]))
    t_only = lib.take(np.concatenate([np.flatnonzero(lib.case < 0), faulty[len(faulty) // 2:]]))
    ev_d = evaluate_tunings(d_only, TUNINGS, fdd)
    np.testing.assert_array_equal(ev.J_f, ev_d.J_f)
    np.testing.assert_array_equal(ev.J_d, ev_d.J_d)
    ev_t = evaluate_tunings(t_only, TUNINGS, fdd, thresholds=ev.threshold)
    np.testing.assert_array_equal(ev.theta_det, ev_t.theta_det)
    both = ResidualLibrary.concatenate([lr, lr.take(np.arange(3))])
    assert both.size == lib.size + 3 and both.role is not None


def test_growth_reevaluates_the_population(setup):
    """Every grow_every generations the grow callback gets front designs; the population is
    re-evaluated on the grown library and the final front is evaluated on it."""
    _, fdd, _, lib = setup
    calls = []
    spike = lib.take(np.flatnonzero(lib.case < 0)[:1])
    spike = dataclasses.replace(spike, values=spike.values * 5.0)

    def grow(designs, gen):
        calls.append((gen, len(designs)))
        assert all({"alpha", "beta", "gamma_per_s", "threshold"} <= set(d) for d in designs)
        return ResidualLibrary.concatenate([lib, spike]) if gen == 2 else None

    seen = []
    r = tune(lib, fdd, n_cases=1, pop_size=8, generations=5, seed=1, grow_every=2, grow=grow,
             grow_designs=2, on_generation=lambda g, X, F, G, ev, lb: seen.append(lb.size))
    assert [c[0] for c in calls] == [2, 4] and all(c[1] <= 2 for c in calls)
    assert r.grown_at == (2,) and r.library.size == lib.size + 1
    assert seen == [lib.size] * 2 + [lib.size + 1] * 3
    ev = evaluate_tunings(r.library, np.array([[r.chosen["alpha"], r.chosen["beta"],
                                                r.chosen["gamma_per_s"]]]), fdd)
    assert ev.J_f[0] == pytest.approx(r.chosen["J_f"], rel=1e-12)


def _ev(gap_n, theta):
    from clearance.tuning.library import TuningEvaluation

    gap_n, theta = np.asarray(gap_n, float), np.asarray(theta, float)
    jd = np.ones_like(gap_n)
    jf = jd * (1 - gap_n)
    z = np.zeros_like(gap_n)
    return TuningEvaluation(J_f=jf, J_d=jd, gap=jd - jf, gap_normalized=gap_n,
                            threshold=jf + 0.5 * (jd - jf), theta_det=theta[:, None],
                            theta_det_worst=theta, td_worst=z, worst_f=z.astype(int),
                            worst_d=z.astype(int), tdn_worst=z)


@pytest.mark.parametrize("theta, want, words", [
    ([0.5, 0.85, 0.95], 1, "theta_det <= 0.9"),             # the largest gap within theta_max
    ([0.95, 0.97, 0.99], 2, "no design meets theta_det <= 0.9: largest"),  # then within 1
    ([1.2, 1.1, 1.1], 2, "fault cases [0] excluded"),       # a case no design meets
])
def test_choice_rule(theta, want, words):
    from clearance.tuning.nsga import choose

    X = np.array([[0.2, -1.0], [0.5, -0.5], [0.8, 0.0]])
    d, rule = choose(X, _ev([0.5, 0.6, 0.7], theta), 0.7, theta_max=0.9)
    assert d["index"] == want and words in rule, rule
    assert d["threshold"] == pytest.approx(0.7)
    assert d["alpha"] / d["beta"] == pytest.approx(X[want, 0] / (1 - X[want, 0]))


def test_choice_ignores_a_case_no_design_meets():
    """ϑ_det of a case that no front design meets (here case 1) does not steer the choice;
    the other case does, and the excluded case is named."""
    from clearance.tuning.nsga import choose

    X = np.array([[0.2, -1.0], [0.5, -0.5], [0.8, 0.0]])
    ev = _ev([0.5, 0.6, 0.7], [0.5, 0.8, 0.95])
    th = np.column_stack([[0.5, 0.8, 0.95], [2.0, 1.5, 3.0]])
    ev = dataclasses.replace(ev, theta_det=th, theta_det_worst=th.max(axis=1))
    d, rule = choose(X, ev, 0.7, theta_max=0.9)
    assert d["index"] == 1 and d["excluded_cases"] == [1] and "[1] excluded" in rule
    th[2, 0] = 1.5  # now case 0 too is only met by designs 0 and 1; design 2 falls out
    ev = dataclasses.replace(ev, theta_det=th, theta_det_worst=th.max(axis=1))
    assert choose(X, ev, 0.7, theta_max=0.9)[0]["index"] == 1


def test_choice_ignores_a_case_that_is_not_required():
    """A fault case that is not a requirement (a Table 1 point below A_req(f)) does not steer
    the choice even when a design meets it, and it is not named as excluded; the library's
    theta_det_worst and wrong-bin counts leave it out too."""
    from clearance.tuning.nsga import _stack, _take, choose

    X = np.array([[0.2, -1.0], [0.5, -0.5], [0.8, 0.0]])
    th = np.column_stack([[0.5, 0.8, 0.85], [0.9, 1.5, 3.0]])
    ev = dataclasses.replace(_ev([0.5, 0.6, 0.7], th.max(axis=1)), theta_det=th)
    # required: case 1 (met by design 0 only) decides
    assert choose(X, ev, 0.7, theta_max=0.9)[0]["index"] == 0
    ev_r = dataclasses.replace(ev, required=np.array([True, False]))
    d, rule = choose(X, ev_r, 0.7, theta_max=0.9)
    assert d["index"] == 2 and d["excluded_cases"] == [1] and "excluded" not in rule
    # the per-case mask survives taking and stacking designs
    part = _stack([_take(ev_r, [0]), _take(ev_r, [2])])
    assert part.required.tolist() == [True, False] and part.J_f.shape == (2,)


def test_evaluation_leaves_out_cases_that_are_not_required(setup):
    _, fdd, _, lib = setup
    C = int(lib.case.max()) + 1
    ev = evaluate_tunings(lib, TUNINGS, fdd, kappa=0.3)
    off = evaluate_tunings(lib, TUNINGS, fdd, kappa=0.3, required=np.zeros(C, bool))
    np.testing.assert_array_equal(off.theta_det, ev.theta_det)  # every case still evaluated
    assert np.all(off.theta_det_worst == 0.0) and np.all(off.wrong_bins == 0)
    on = evaluate_tunings(lib, TUNINGS, fdd, kappa=0.3, required=np.ones(C, bool))
    np.testing.assert_array_equal(on.theta_det_worst, ev.theta_det_worst)
    np.testing.assert_array_equal(on.wrong_bins, ev.wrong_bins)
    with pytest.raises(ValueError, match="required"):
        evaluate_tunings(lib, TUNINGS, fdd, kappa=0.3, required=np.ones(C + 1, bool))
