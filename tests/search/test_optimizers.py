"""Every search method finds a known worst case (synthetic criteria), evaluates whole
populations per call, respects the constraint and is deterministic for a seed."""

from __future__ import annotations

import numpy as np
import pytest

from clearance.search.optimizers import (
    METHODS,
    FunctionProblem,
    expected_evaluations,
    grid_points,
    run_search,
)

# mixed-integer bowl: minimum F = 0 at (3, 2, k = 3), inside the constraint x0 + x1 <= 9
XL, XU, INT = [0.0, -5.0, 0.0], [10.0, 5.0, 4.0], [False, False, True]
OPT = np.array([3.0, 2.0, 3.0])


def bowl(X):
    return (X[:, 0] - 3.0) ** 2 + (X[:, 1] - 2.0) ** 2 + 0.5 * (X[:, 2] - 3.0) ** 2


def cut(X):  # "Mach limit": the corner x0 + x1 > 9 is outside the envelope
    return (X[:, 0] + X[:, 1] - 9.0) / 10.0


def linear(X):  # minimum -9.5 on the constraint, at x0 = 10, x1 = -1 (k free: 0 preferred)
    return -X[:, 0] - 0.5 * X[:, 1] + 0.01 * X[:, 2]


BUDGETS = {
    "differential_evolution": {"population": 30, "generations": 60},
    "direct": {"evaluations": 600},
    "pymoo_ga": {"population": 30, "generations": 60},
    "pymoo_de": {"population": 30, "generations": 60},
    "multistart": {"starts": 32, "refine": 4, "iterations": 40, "step": 0.1, "min_step": 1e-4},
    "grid": {"levels": 11},
    "montecarlo": {"samples": 4000, "sampler": "sobol"},
}
TOL = {"grid": 1e-12, "montecarlo": 0.5}


@pytest.mark.parametrize("method", METHODS)
def test_finds_known_worst_case(method):
    p = FunctionProblem(bowl, XL, XU, INT, con=cut)
    out = run_search(method, p, BUDGETS[method], seed=3)
    assert out.x is not None
    assert out.f <= TOL.get(method, 0.02), (method, out.x, out.f)
    if method != "montecarlo":
        assert out.x[2] == 3.0
        np.testing.assert_allclose(out.x[:2], OPT[:2], atol=0.5 if method == "montecarlo" else 0.15)
    # integers are integers, every point inside the box
    P = np.vstack(p.points)
    assert np.array_equal(P[:, 2], np.round(P[:, 2]))
    assert np.all(P >= np.array(XL)) and np.all(P <= np.array(XU))


@pytest.mark.parametrize("method", [m for m in METHODS if m not in ("grid", "montecarlo")])
def test_worst_case_on_the_constraint(method):
    p = FunctionProblem(linear, XL, XU, INT, con=cut)
    budget = dict(BUDGETS[method])
    if method == "direct":
        budget["evaluations"] = 2000
    out = run_search(method, p, budget, seed=5)
    assert cut(out.x[None, :])[0] <= 0.0  # an infeasible point never wins
    assert out.f <= -9.5 + 0.1, (method, out.x, out.f)


def test_populations_are_batched():
    for method in ("differential_evolution", "pymoo_ga", "pymoo_de", "grid", "montecarlo",
                   "multistart"):
        p = FunctionProblem(bowl, XL, XU, INT)
        opts = {"differential_evolution": {"population": 20, "generations": 3},
                "pymoo_ga": {"population": 20, "generations": 3},
                "pymoo_de": {"population": 20, "generations": 3},
                "grid": {"levels": 4, "batch": 50},
                "montecarlo": {"samples": 100, "batch": 50},
                "multistart": {"starts": 20, "refine": 2, "iterations": 3}}[method]
        run_search(method, p, opts, seed=0)
        sizes = [len(x) for x in p.points]
        assert p.calls == len(sizes) and min(sizes) > 1, (method, sizes)
        assert sum(sizes) <= expected_evaluations(method, opts, p), method
        if method in ("differential_evolution", "pymoo_ga", "pymoo_de"):
            assert sizes == [20] * 4, (method, sizes)


def test_same_seed_same_path():
    for method in ("differential_evolution", "direct", "pymoo_ga", "multistart", "montecarlo"):
        runs = []
        for _ in range(2):
            p = FunctionProblem(bowl, XL, XU, INT, con=cut)
            run_search(method, p, {k: v for k, v in BUDGETS[method].items()
                                   if k not in ("generations", "evaluations", "iterations")},
                       seed=11)
            runs.append(np.vstack(p.points))
        np.testing.assert_array_equal(runs[0], runs[1], err_msg=method)


def test_grid_points_and_fixed_centre():
    p = FunctionProblem(bowl, XL, XU, INT, names=["a", "b", "k"])
    G = grid_points(p, 3, ["a", "k"])
    assert G.shape == (3 * 5, 3)
    np.testing.assert_array_equal(np.unique(G[:, 1]), [0.0])  # b at the centre of [-5, 5]
    np.testing.assert_array_equal(np.unique(G[:, 0]), [0.0, 5.0, 10.0])
    with pytest.raises(ValueError, match="not variables"):
        grid_points(p, 3, ["nope"])


def corner(X):  # minimum -d at the corner x = 1 of [0, 1]^d, a 10 % bump away from it
    return -X.sum(axis=1) + 0.1 * np.exp(-((X - 0.7) ** 2).sum(axis=1) / 0.01)


def test_de_refine_reaches_the_corner_the_de_approaches():
    """``refine``: the DE's best point finished by a compass search that polls the bound
    itself.  On a criterion whose worst case is the box's corner the DE alone ends short of
    it (each of 8 variables a little inside), the refined search ends on it exactly; the
    points stay in the box, the calls add at most ``refine_iterations`` batches of
    2·refine·n_var polls, and the same seed gives the same path."""
    d = 8
    base = {"population": 16, "generations": 15}
    p0 = FunctionProblem(corner, [0.0] * d, [1.0] * d)
    plain = run_search("differential_evolution", p0, base, seed=4)
    assert plain.f > -d + 1e-3  # the DE alone is not on the corner
    opts = {**base, "refine": 2, "refine_iterations": 40, "refine_step": 0.05}
    paths = []
    for _ in range(2):
        p = FunctionProblem(corner, [0.0] * d, [1.0] * d)
        out = run_search("differential_evolution", p, opts, seed=4)
        paths.append(np.vstack(p.points))
    np.testing.assert_array_equal(paths[0], paths[1])
    np.testing.assert_array_equal(out.x, np.ones(d))
    assert out.f == -d
    P = paths[0]
    assert (P >= 0.0).all() and (P <= 1.0).all()
    sizes = [len(x) for x in p.points]
    assert sizes[:16] == [16] * 16 and len(sizes) <= 16 + 40
    assert max(sizes[16:]) <= 2 * 2 * d and out.calls == len(sizes)
    assert P.shape[0] <= expected_evaluations("differential_evolution", opts, p)
    # the first 16 batches are the plain DE's, point for point
    np.testing.assert_array_equal(P[:16 * 16], np.vstack(p0.points))
