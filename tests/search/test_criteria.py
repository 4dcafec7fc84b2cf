"""The criteria as batch functions: values, penalties (never NaN), noise reduction, signs;
and on the simulator: the worst over the noise seeds, one batch per population, a scenario
space whose worst case is known."""

from __future__ import annotations

import types

import numpy as np
import pytest

from clearance.search.criteria import (
    Criterion,
    CriterionEvaluator,
    detection_time_values,
    detection_values,
    false_alarm_values,
)
from clearance.search.optimizers import METHODS, run_search
from clearance.search.parallel import BatchRunner
from clearance.search.space import FaultCase, SearchSpace
from clearance.search.stage import RecordedProblem
from tests.search.helpers import faulty_spec

NAN, INF = np.nan, np.inf


def _res(**kw):
    base = dict(max_theta=np.array([0.3, 0.5, INF, 0.2]),
                max_theta_window=np.array([1.2, NAN, 0.9, 2.0]),
                theta_det=np.array([0.6, INF, INF, 0.4]),
                diverged=np.array([False, False, True, False]))
    base.update(kw)
    return types.SimpleNamespace(**base)


def test_value_functions_never_nan():
    r = _res()
    np.testing.assert_array_equal(false_alarm_values(r, 1e3), [0.3, 0.5, 1e3, 0.2])
    np.testing.assert_array_equal(detection_values(r), [1.2, 0.0, 0.0, 2.0])
    np.testing.assert_array_equal(detection_time_values(r, 10.0), [0.6, 10.0, 10.0, 0.4])
    for f in (false_alarm_values(r), detection_values(r), detection_time_values(r)):
        assert np.all(np.isfinite(f))


def test_false_identification_is_a_violation_never_a_negative_theta():
    """t_id < t_f gives (t_id - t_f)/t_detec < 0: counted as the missed penalty (a violation),
    so that a bound can never look better than it is."""
    r = _res(theta_det=np.array([-0.4, 0.0, 0.7, -1e-9]),
             diverged=np.zeros(4, bool))
    np.testing.assert_array_equal(detection_time_values(r, 10.0), [10.0, 0.0, 0.7, 10.0])


def test_reduce_and_signs(space, fspace):
    jf = Criterion("J_f", "false_alarm", space, (1, 2))
    jd = Criterion("J_d", "detection", fspace, (1, 2))
    sv = np.array([[0.2, 0.4], [0.7, 0.1]])
    v, i = jf.reduce(sv)
    np.testing.assert_array_equal(v, [0.4, 0.7])
    np.testing.assert_array_equal(i, [1, 0])
    v, i = jd.reduce(sv)
    np.testing.assert_array_equal(v, [0.2, 0.1])
    assert jf.sense == 1 and jd.sense == -1
    np.testing.assert_array_equal(jf.objective([0.4]), [-0.4])
    np.testing.assert_array_equal(jd.objective([0.4]), [0.4])
    assert jf.worse(0.5, 0.4) and jd.worse(0.3, 0.4)
    with pytest.raises(ValueError):
        Criterion("x", "detection", space, (1,))  # a detection criterion needs faults


def test_evaluator_one_batch_worst_seed(plant, fdd, space):
    calls = []

    class Spy:
        def __init__(self):
            self.inner = BatchRunner(plant, backend="serial")

        def __call__(self, batch, f):
            calls.append(batch.size)
            return self.inner(batch, f)

    crit = Criterion("J_f", "false_alarm", space, (101, 202, 303))
    ev = CriterionEvaluator(crit, plant, fdd, Spy())
    X = space.from_unit(np.random.default_rng(0).random((40, space.n_var)))
    X = X[space.margin(X) <= 0][:8]
    out = ev(X)
    assert calls == [3 * len(X)]  # population x noise seeds in one simulation
    # each seed on its own gives the same per-seed values: deterministic, batch-independent
    for s, seed in enumerate(crit.noise_seeds):
        one = CriterionEvaluator(Criterion("J_f", "false_alarm", space, (seed,)), plant, fdd,
                                 BatchRunner(plant))(X)
        np.testing.assert_array_equal(one.values, out.seed_values[:, s])
    np.testing.assert_array_equal(out.values, out.seed_values.max(axis=1))
    assert np.all(out.values > 0.1) and np.all(out.values < 1.0)


def _amplitude_space(plant):
    """J_d over a liquid 7 Hz OFC of 1..3 mm at a fixed flight point, vcas free: the detection
    bound is reached at the smallest amplitude (θ grows with the OFC)."""
    fixed = {"vcas_kt": (260.0, 300.0), "altitude_ft": (30000.0, 30000.0),
             "mass_kg": (120000.0, 120000.0), "xcg_frac_mac": (0.25, 0.25)}
    zero = {k: (0.0, 0.0) for k in fixed}
    spec = faulty_spec(flight=fixed, errors=zero, maneuvers=("level",),
                       faults=(FaultCase("liquid", (7.0, 7.0), (1.0, 3.0)),),
                       phase_deg=(0.0, 0.0), onset_s=(1.0, 1.0))
    return SearchSpace(spec, plant.envelope)


class _Rows:
    """A tiny stand-in for a results file (RecordedProblem records into it)."""

    path = "<memory>"

    def __init__(self):
        self.data, self.attrs = {}, {}

    def has(self, p):
        return p in self.data

    def write_attrs(self, g, a):
        self.attrs.setdefault(g, {}).update(a)

    def read_attrs(self, g):
        return self.attrs.get(g, {})

    def flush(self):
        pass

    def append_rows(self, g, name, rows):
        key = f"{g}/{name}"
        self.data[key] = rows if key not in self.data else np.concatenate([self.data[key], rows])
        return len(self.data[key])

    def read_array(self, g, name):
        return self.data[f"{g}/{name}"]

    def write_array(self, g, name, a, replace=False):
        self.data[f"{g}/{name}"] = a


@pytest.mark.parametrize("method", METHODS)
def test_simulated_known_worst_case(method, plant, fdd):
    sp = _amplitude_space(plant)
    assert sp.names == ["flight.vcas_kt", "fault.amplitude"]
    crit = Criterion("J_d", "detection", sp, (7,))
    ev = CriterionEvaluator(crit, plant, fdd, BatchRunner(plant))
    budget = {"differential_evolution": {"population": 10, "generations": 6},
              "direct": {"evaluations": 40},
              "pymoo_ga": {"population": 10, "generations": 6},
              "pymoo_de": {"population": 10, "generations": 6},
              "multistart": {"starts": 8, "refine": 2, "iterations": 5, "step": 0.2},
              "grid": {"levels": 5},
              "montecarlo": {"samples": 60}}[method]
    rec = RecordedProblem(crit, ev, _Rows(), "s")
    out = run_search(method, rec, budget, seed=1)
    amp = float(sp.decode(out.x[None, :]).fault.amplitude_mm[0])
    assert amp <= 1.0 + (0.1 if method != "montecarlo" else 0.2), (method, amp)
    # the value at the worst point is θ of a 1 mm OFC: well below that of a 3 mm one
    x3 = out.x.copy()
    x3[1] = 1.0
    v3 = ev(x3[None, :]).values[0]
    assert crit.value_of(out.f) < 0.6 * v3


def test_untrimmable_points_are_not_simulated(plant, fdd, space, monkeypatch):
    """A point inside Π that the trim refuses is marked, penalised and never stops a run."""
    from clearance.errors import FlightPointError
    from clearance.search import criteria as C

    X = space.from_unit(np.random.default_rng(2).random((30, space.n_var)))
    X = X[space.margin(X) <= 0][:5]
    bad_mass = X[1, space.names.index("flight.mass_kg")]
    inner = BatchRunner(plant)

    def runner(batch, f):
        if np.any(batch.mass_kg == bad_mass):
            raise FlightPointError("cannot trim")
        return inner(batch, f)

    monkeypatch.setattr(C, "trimmable", lambda b, p: b.mass_kg != bad_mass)
    crit = Criterion("J_f", "false_alarm", space, (1, 2))
    rec = RecordedProblem(crit, CriterionEvaluator(crit, plant, fdd, runner), _Rows(), "s")
    F = rec.evaluate(X)
    rows = rec.rf.data["s/evaluations"]
    assert rows["feasible"].tolist() == [1, 0, 1, 1, 1]
    assert rows["worst_seed"][1] == -2 and np.isnan(rows["value"][1])
    assert F[1] > F[[0, 2, 3, 4]].max()  # worse than every simulated point
    assert np.all(np.isfinite(rows["value"][[0, 2, 3, 4]]))


# ------------------------------------------------------------------ fresh turbulence draws


def test_fresh_wind_redraws_the_realisation_of_every_draw(space, plant, fdd):
    """With ``fresh_wind`` each noise draw runs in its own turbulence realisation: the seed is
    a function of the draw's noise seed alone (replays need nothing else), in range, distinct
    between draws, and independent of the candidate's ``wind.seed``; everything else of the
    run is the plain criterion's.  ``scenario`` gives the same run as ``batch``."""
    import dataclasses

    from clearance.search.criteria import fresh_wind_seed
    from clearance.simulation.engine import simulate
    from clearance.simulation.scenario import ScenarioBatch

    plain = Criterion("J_f", "false_alarm", space, tuple(range(11, 75)))
    fresh = dataclasses.replace(plain, fresh_wind=True)
    rng = np.random.default_rng(5)
    X = space.from_unit(rng.random((64, space.n_var)))
    X = X[space.margin(X) <= 0][:3]  # inside the Mach limit
    j = list(space.names).index("wind.seed")
    X[:, j] = [0, 0, 7]
    bp, bf = plain.batch(X), fresh.batch(X)
    assert bp.size == bf.size == 3 * 64
    np.testing.assert_array_equal(bp.noise_seed, bf.noise_seed)
    np.testing.assert_array_equal(bp.wind_seed, np.repeat(X[:, j], 64))
    ws = bf.wind_seed.reshape(3, 64)
    np.testing.assert_array_equal(ws.ravel(), fresh_wind_seed(bf.noise_seed, 2**31 - 1))
    assert ws.min() >= 0 and ws.max() <= 2**31 - 1
    assert all(len(set(r)) == 64 for r in ws)  # every draw its own realisation
    # two candidates with the same wind.seed still get different realisations
    assert not set(ws[0]) & set(ws[1])
    # nothing but the wind seed differs
    for f in ("vcas_kt", "altitude_ft", "mass_kg", "wind_intensity"):
        np.testing.assert_array_equal(getattr(bp, f), getattr(bf, f))
    # the exported scenario is the run, bit for bit
    ns = int(bf.noise_seed[5])
    one = ScenarioBatch.from_scenarios([fresh.scenario(X[0], ns)])
    assert int(one.wind_seed[0]) == int(bf.wind_seed[5])
    a = simulate(one, plant, fdd)
    b = simulate(fresh.batch(X[:1], [[ns]]), plant, fdd)
    assert float(a.max_theta[0]) == float(b.max_theta[0])
