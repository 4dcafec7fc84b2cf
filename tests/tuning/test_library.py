"""Residual library and NSGA-II tuning: exactness, scale invariance, known optima."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch
from clearance.tuning.library import ResidualLibrary, build_library, evaluate_tunings
from clearance.tuning.nsga import decode, encode, tune

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "simulation"))
from test_kernel import mixed  # noqa: E402


@pytest.fixture(scope="module")
def lib_and_batch(plant, fdd):
    b = ScenarioBatch.from_scenarios(mixed(24, duration=8.0))
    case = np.where(b.fault.kind == 0, -1, 0)
    return build_library(b, case, plant, fdd), b, case


def test_library_equals_full_simulation(plant, fdd, lib_and_batch):
    """θ from the library = θ of the simulator (same recursion; measured equal to the last
    digit, required to 1e-12 relative), and the identification times are identical."""
    lib, b, case = lib_and_batch
    X = np.array([[fdd.alpha, fdd.beta, fdd.gamma_per_s], [0.3, 1.9, 0.4]])
    ev = evaluate_tunings(lib, X, fdd, kappa=0.5)
    ff = case < 0
    for p in range(2):
        f2 = fdd._replace(alpha=X[p, 0], beta=X[p, 1], gamma_per_s=X[p, 2],
                          threshold=float(ev.threshold[p]))
        res = simulate(b, plant, f2)
        assert ev.J_f[p] == pytest.approx(res.max_theta[ff].max(), rel=1e-12)
        assert ev.J_d[p] == pytest.approx(np.nanmin(res.max_theta_window[~ff]), rel=1e-12)
        tid = res.t_identify_s[~ff]
        assert np.isfinite(tid).all()
        want = np.max((tid - res.t_fault_s[~ff]) / res.t_detec_s[~ff])
        assert ev.theta_det_worst[p] == pytest.approx(want, rel=1e-12)


def test_gap_invariant_to_scaling(fdd, lib_and_batch):
    lib = lib_and_batch[0]
    base = np.array([0.85, 0.8, 0.08])
    X = np.vstack([base * [c, c, 1.0] for c in (0.1, 1.0, 7.3)])
    ev = evaluate_tunings(lib, X, fdd, kappa=0.4)
    np.testing.assert_allclose(ev.gap_normalized, ev.gap_normalized[0], rtol=1e-12)
    np.testing.assert_allclose(ev.J_f / X[:, 0], ev.J_f[0] / X[0, 0], rtol=1e-12)
    np.testing.assert_array_equal(ev.theta_det_worst, ev.theta_det_worst[0])


def test_encode_decode_round_trip():
    t = decode(encode(0.85, 0.8, 0.08)[None, :])[0]
    assert t[0] / t[1] == pytest.approx(0.85 / 0.8)
    assert t[2] == pytest.approx(0.08)


def _constructed(kind: str, ts=0.01) -> ResidualLibrary:
    """Residual libraries whose best evaluation is known analytically.

    'spiky_noise': fault-free residuals are rare large spikes (3 mm), the faulty ones a
    persistent 1 mm level over a 6 s window: the instantaneous term can never separate
    them (a spike beats the level), the integral can ⇒ the best design has w = α/(α+β) → 0
    (with an interior γ: too long a memory accumulates the spikes).
    'slow_drift': fault-free residuals are a long 0.2 mm level (60 s), the faulty ones a
    1 mm burst over a 0.3 s window: integration only accumulates the drift ⇒ w → 1.
    """
    T = 6000 if kind == "spiky_noise" else 6000
    rng = np.random.default_rng(1)
    ff, fa = [], []
    for _ in range(6):
        r = np.zeros(T + 1)
        if kind == "spiky_noise":
            idx = rng.choice(np.arange(100, T), 5, replace=False)
            r[idx] = 3.0
        else:
            r[1:] = 0.2
        ff.append(r)
    n_f = []
    for _ in range(6):
        r = np.zeros(T + 1)
        if kind == "spiky_noise":
            r[1000:1601] = 1.0
            n_f.append(1000)
        else:
            r[1000:1031] = 1.0
            n_f.append(1000)
        fa.append(r)
    win = 600 if kind == "spiky_noise" else 30
    L = 12
    return ResidualLibrary.from_dense(
        np.array(ff + fa), n_steps=np.full(L, T),
        n_f=np.array([10**12] * 6 + n_f), win_steps=np.array([0] * 6 + [win] * 6),
        t_detec_s=np.array([np.nan] * 6 + [win * ts] * 6), case=np.array([-1] * 6 + [0] * 6),
        ts_s=ts)


@pytest.mark.parametrize("kind", ["spiky_noise", "slow_drift"])
def test_search_finds_known_best(fdd, kind):
    """NSGA-II reaches the best normalised gap of a dense grid over (w, log10 γ) (the
    independent reference) to 1 % and lands on the analytically right side of w."""
    lib = _constructed(kind)
    r = tune(lib, fdd, n_cases=1, pop_size=16, generations=15, seed=3)
    k = int(np.argmin(r.front_F[:, 0]))  # the largest-gap design of the front
    w = r.front_X[k, 0]
    ws, gs = np.meshgrid(np.linspace(0, 1, 41), np.linspace(-2, np.log10(2.0), 41))
    grid = np.column_stack([ws.ravel(), gs.ravel()])
    best_grid = evaluate_tunings(lib, decode(grid), fdd).gap_normalized.max()
    assert -r.front_F[k, 0] >= best_grid - 0.01 * abs(best_grid)
    if kind == "spiky_noise":
        assert w < 0.05, r.front_X
    else:
        assert w > 0.95, r.front_X
