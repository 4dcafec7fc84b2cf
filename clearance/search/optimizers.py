"""Worst-case searches over a batch problem (docs/design.md §6).

Every method works on a *batch problem*: an object with

``n_var``, ``names``, ``xl``, ``xu`` (inclusive bounds), ``integrality`` (bool per variable),
``constraint(X) -> G`` (n,)   the envelope constraint, ``G <= 0`` feasible (no simulation),
``evaluate(X) -> F`` (n,)     the objective to *minimise* for a whole population X (n, n_var);
                               an infeasible point is not simulated and gets a penalty worse
                               than any feasible objective.

and evaluates each population (a DE generation, a GA generation, a poll set of the local
search, a chunk of a grid or a sample) in **one** call, i.e. one batched simulation.

Methods (``method`` key of a ``[search.NAME]`` table of a campaign):

``differential_evolution``
    :func:`scipy.optimize.differential_evolution` with ``vectorized=True`` (the objective gets
    x of shape (n_var, S)), ``integrality`` for the integer variables, a Latin-hypercube
    initial population of ``population`` members, ``generations`` generations, no polishing.
    The Mach limit is a ``NonlinearConstraint`` (scipy never evaluates an infeasible trial:
    feasibility comes first in its selection).  With ``refine`` = K > 0 the DE is followed by
    the compass search of ``multistart`` (below) from the K best distinct points it evaluated,
    ``refine_iterations`` poll iterations from the step ``refine_step``, except that a poll
    beyond the box polls the bound itself (if the point is not already on it): a DE converges
    into a basin but approaches the box's faces and corners, where the worst cases of a
    clearance often lie, only slowly (*A DE finished by a compass search* in the README).
``direct``
    :func:`scipy.optimize.direct` (DIRECT-L by default) on the continuous relaxation (integer
    variables rounded, see :meth:`SearchSpace.quantize`); the Mach limit as a penalty.  DIRECT
    is sequential by construction (scipy asks for one point at a time), so its "population" is
    one point: each request is one batched simulation of that point's noise seeds.
``pymoo_ga`` / ``pymoo_de``
    pymoo's GA or DE through a :class:`pymoo.core.problem.Problem` whose ``_evaluate`` gets the
    whole population and fills ``out["F"]`` and ``out["G"]`` (the envelope margin); integer
    variables rounded by a repair operator.
``multistart``
    ``starts`` scrambled-Sobol points, then a batched compass (pattern) search from the
    ``refine`` best: each iteration polls x ± step·(xu − xl)·e_j (± 1 for integers) for every
    variable and every start in one batch; a poll point outside the box is skipped, not
    clipped; the step halves when no poll improves.
``grid``
    Full factorial grid: ``levels`` values per real variable and every value of an integer
    variable, over the listed ``variables`` (default all), the others at the centre of their
    range (integers at their lowest value); infeasible grid points are recorded, not simulated.
``montecarlo``
    ``samples`` points from the ``sampler`` ``random`` (uniform), ``sobol`` (scrambled) or
    ``lhs`` (Latin hypercube), in chunks of ``batch``.

:func:`run_search` runs one of them; :data:`METHOD_OPTIONS` lists the options, their defaults
and bounds (validated by the campaign loader).
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from clearance.interrupts import deferred_signals

__all__ = [
    "METHODS",
    "METHOD_OPTIONS",
    "OPTIMIZERS",
    "POINTS_METHOD",
    "SAMPLERS",
    "FunctionProblem",
    "SearchOutcome",
    "expected_evaluations",
    "grid_points",
    "run_search",
]


@dataclasses.dataclass(frozen=True)
class Option:
    """One option of a method: default, type (int, float, bool, str, list), bounds/choices."""

    default: Any
    kind: type
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    help: str = ""


METHOD_OPTIONS: dict[str, dict[str, Option]] = {
    "differential_evolution": {
        "population": Option(16, int, 5, 100000, help="members of the population"),
        "generations": Option(10, int, 0, 100000, help="generations after the initial one"),
        "strategy": Option("best1bin", str, choices=("best1bin", "rand1bin", "currenttobest1bin",
                                                     "best2bin", "rand2bin", "randtobest1bin")),
        "mutation_min": Option(0.5, float, 0.0, 2.0, help="dithering range of F"),
        "mutation_max": Option(1.0, float, 0.0, 2.0),
        "recombination": Option(0.7, float, 0.0, 1.0, help="crossover probability CR"),
        "tol": Option(0.0, float, 0.0, 1.0, help="relative convergence tolerance (0: use the "
                                                  "whole budget)"),
        "refine": Option(0, int, 0, 10000, help="best distinct points refined by a compass "
                                                "search after the DE (0: none)"),
        "refine_iterations": Option(30, int, 0, 100000,
                                    help="poll iterations of that compass search"),
        "refine_step": Option(0.05, float, 1e-9, 1.0,
                              help="its initial step, fraction of each range"),
        "refine_min_step": Option(1e-3, float, 0.0, 1.0, help="stop refining below this step"),
    },
    "direct": {
        "evaluations": Option(200, int, 1, 10**7, help="maximum number of points"),
        "iterations": Option(1000, int, 1, 10**7),
        "locally_biased": Option(True, bool, help="DIRECT-L (true) or the original DIRECT"),
    },
    "pymoo_ga": {
        "population": Option(16, int, 2, 100000),
        "generations": Option(10, int, 0, 100000, help="generations after the initial one"),
    },
    "pymoo_de": {
        "population": Option(16, int, 4, 100000),
        "generations": Option(10, int, 0, 100000, help="generations after the initial one"),
        "variant": Option("DE/rand/1/bin", str, choices=("DE/rand/1/bin", "DE/best/1/bin",
                                                         "DE/rand/1/exp", "DE/best/1/exp")),
        "CR": Option(0.7, float, 0.0, 1.0),
        "F": Option(0.5, float, 0.0, 2.0),
    },
    "multistart": {
        "starts": Option(32, int, 1, 10**7, help="Sobol starting points"),
        "refine": Option(4, int, 1, 10000, help="best points refined by the local search"),
        "iterations": Option(10, int, 0, 100000, help="poll iterations of the local search"),
        "step": Option(0.1, float, 1e-9, 1.0, help="initial step, fraction of each range"),
        "min_step": Option(1e-3, float, 0.0, 1.0, help="stop refining below this step"),
    },
    "grid": {
        "levels": Option(3, int, 1, 10000, help="values per real variable"),
        "variables": Option([], list, help="variables gridded (default: all)"),
        "batch": Option(256, int, 1, 10**7, help="points per simulation batch"),
        "max_points": Option(200000, int, 1, 10**9),
    },
    "montecarlo": {
        "samples": Option(256, int, 1, 10**9),
        "sampler": Option("random", str, choices=("random", "sobol", "lhs")),
        "batch": Option(256, int, 1, 10**7, help="points per simulation batch"),
    },
}
METHODS = tuple(METHOD_OPTIONS)
#: Methods that optimise (as opposed to the samplers, which they should never lose against).
OPTIMIZERS = ("differential_evolution", "direct", "pymoo_ga", "pymoo_de", "multistart")
SAMPLERS = ("grid", "montecarlo")
#: The method of a criterion's known worst cases (:mod:`clearance.campaign.known`): it
#: evaluates the given ``points`` (n, n_var) once, as one batch; not a ``[search]`` method.
POINTS_METHOD = "known"


def options_with_defaults(method: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """The options of a method with the defaults filled in (no validation)."""
    out = {k: o.default for k, o in METHOD_OPTIONS[method].items()}
    out.update(options)
    return out


@dataclasses.dataclass(frozen=True)
class SearchOutcome:
    """What a method returns: its best point and objective, the calls made, a message."""

    method: str
    x: np.ndarray | None
    f: float
    calls: int
    message: str


class FunctionProblem:
    """A batch problem from plain functions (synthetic criteria, tests).

    ``fun(X) -> F`` (n,) to minimise; ``con(X) -> G`` (n,) with ``G <= 0`` feasible (default:
    none); infeasible points get ``penalty + G`` without calling ``fun``.
    """

    def __init__(self, fun: Callable[[np.ndarray], np.ndarray], xl: Sequence[float],
                 xu: Sequence[float], integrality: Sequence[bool] | None = None,
                 con: Callable[[np.ndarray], np.ndarray] | None = None,
                 penalty: float = 1e6, names: Sequence[str] | None = None):
        self.fun, self.con = fun, con
        self.xl, self.xu = np.asarray(xl, float), np.asarray(xu, float)
        self.n_var = self.xl.size
        self.integrality = (np.zeros(self.n_var, bool) if integrality is None
                            else np.asarray(integrality, bool))
        self.names = list(names) if names is not None else [f"x{i}" for i in range(self.n_var)]
        self.penalty = float(penalty)
        self.calls = 0
        self.points: list[np.ndarray] = []

    def constraint(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, float))
        return np.zeros(X.shape[0]) if self.con is None else np.asarray(self.con(X), float)

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, float))
        self.calls += 1
        self.points.append(X.copy())
        g = self.constraint(X)
        F = np.full(X.shape[0], 0.0)
        ok = g <= 0.0
        if ok.any():
            F[ok] = np.asarray(self.fun(X[ok]), float)
        F[~ok] = self.penalty + g[~ok]
        return F


# ------------------------------------------------------------------------------- helpers


def _quantize(problem: Any, Y: np.ndarray) -> np.ndarray:
    """Relaxation -> problem points: integers rounded (hi + 0.5 counts as hi), all components
    inside the bounds (a round-off excess of the optimizer's scaling, < 1e-9 of the range, is
    put back on the bound; anything larger is an error)."""
    Y = np.array(np.atleast_2d(Y), float, copy=True)
    j = problem.integrality
    if j.any():
        Y[:, j] = np.minimum(np.floor(Y[:, j] + 0.5), problem.xu[j])
    tol = 1e-9 * np.maximum(problem.xu - problem.xl, 1e-300)
    lo_bad = Y < problem.xl - tol
    hi_bad = Y > problem.xu + tol
    if lo_bad.any() or hi_bad.any():
        raise ValueError("optimizer proposed a point outside the bounds")
    return np.minimum(np.maximum(Y, problem.xl), problem.xu)


def _relaxed(problem: Any) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = problem.xl.copy(), problem.xu.copy()
    j = problem.integrality
    lo[j] -= 0.5
    hi[j] += 0.5
    return lo, hi


def _from_unit(problem: Any, U: np.ndarray) -> np.ndarray:
    X = problem.xl + U * (problem.xu - problem.xl)
    j = problem.integrality
    if j.any():
        X[:, j] = np.minimum(problem.xl[j] + np.floor(U[:, j] * (problem.xu[j] - problem.xl[j]
                                                                   + 1)), problem.xu[j])
    return X


def _best(X: np.ndarray, F: np.ndarray, state: dict) -> None:
    if F.size:
        i = int(np.argmin(F))
        if state.get("f") is None or F[i] < state["f"]:
            state["f"], state["x"] = float(F[i]), X[i].copy()


# ------------------------------------------------------------------------------- methods


def _de(problem: Any, o: dict, seed: int) -> SearchOutcome:
    from scipy.optimize import NonlinearConstraint, differential_evolution
    from scipy.stats import qmc

    n, d = int(o["population"]), problem.n_var
    lo, hi = problem.xl, problem.xu
    with deferred_signals():  # the initial population is drawn before the interruptible loop
        U = qmc.LatinHypercube(d=d, rng=np.random.default_rng(seed)).random(n)
    init = lo + U * (hi - lo)
    state: dict = {"calls": 0}
    k_refine = int(o["refine"])
    seen: list[tuple[np.ndarray, np.ndarray]] = []  # the evaluated points, to refine from

    def func(x):  # x: (n_var, S)
        X = _quantize(problem, np.asarray(x).T)
        F = problem.evaluate(X)
        state["calls"] += 1
        _best(X, F, state)
        if k_refine > 0:
            seen.append((X, np.asarray(F, float).copy()))
        return F

    def cfun(x):
        x = np.asarray(x)
        if x.ndim == 1:
            return problem.constraint(_quantize(problem, x[None, :]))
        return problem.constraint(_quantize(problem, x.T))[None, :]

    con = NonlinearConstraint(cfun, -np.inf, 0.0)
    integ = problem.integrality if problem.integrality.any() else None
    res = differential_evolution(
        func, list(zip(lo, hi)), strategy=o["strategy"], maxiter=int(o["generations"]),
        popsize=1, tol=float(o["tol"]), atol=0.0,
        mutation=(float(o["mutation_min"]), float(o["mutation_max"])),
        recombination=float(o["recombination"]), rng=np.random.default_rng(seed),
        polish=False, init=init, updating="deferred", vectorized=True, constraints=con,
        integrality=integ)
    message = str(res.message)
    if k_refine > 0 and seen:
        X = np.concatenate([a for a, _ in seen])
        F = np.concatenate([b for _, b in seen])
        order = np.argsort(F, kind="stable")
        starts: list[int] = []
        for i in order:  # the K best distinct points, best first
            if not np.isfinite(F[i]):
                break
            if all(not np.array_equal(X[i], X[j]) for j in starts):
                starts.append(int(i))
            if len(starts) == k_refine:
                break
        if starts:
            state["calls"] += _compass(problem, X[starts].copy(), F[starts].copy(),
                                       int(o["refine_iterations"]), float(o["refine_step"]),
                                       float(o["refine_min_step"]), state, to_bounds=True)
            message += f"; {len(starts)} best refined by a compass search"
    return SearchOutcome("differential_evolution", state.get("x"), state.get("f", np.inf),
                         state["calls"], message)


def _compass(problem: Any, x: np.ndarray, f: np.ndarray, iterations: int, step0: float,
             min_step: float, state: dict, to_bounds: bool = False) -> int:
    """Batched compass (pattern) search from the rows of ``x`` (K, n_var) with objectives
    ``f`` (K,): each iteration polls x ± step·(xu − xl)·e_j (± 1 for integers) of every
    active start in one :meth:`evaluate` call, moves a start to its best improving poll and
    halves its step otherwise; a start stops below ``min_step``.  A poll outside the box is
    skipped, or with ``to_bounds`` replaced by the bound it crossed (skipped if the start is
    on it).  Returns the number of calls; ``state`` keeps the best point (:func:`_best`)."""
    k, d = x.shape
    span = problem.xu - problem.xl
    step = np.full(k, float(step0))
    ints = problem.integrality
    calls = 0
    for _ in range(int(iterations)):
        active = np.flatnonzero(step >= float(min_step))
        if active.size == 0:
            break
        polls, owner = [], []
        for i in active:
            for jv in range(d):
                if span[jv] <= 0:
                    continue
                delta = 1.0 if ints[jv] else step[i] * span[jv]
                for sgn in (1.0, -1.0):
                    y = x[i].copy()
                    y[jv] += sgn * delta
                    if to_bounds:
                        y[jv] = min(max(y[jv], problem.xl[jv]), problem.xu[jv])
                        if y[jv] == x[i, jv]:
                            continue
                    if problem.xl[jv] <= y[jv] <= problem.xu[jv]:
                        polls.append(y)
                        owner.append(i)
        if not polls:
            break
        P = np.array(polls)
        owner_a = np.array(owner)
        FP = problem.evaluate(P)
        calls += 1
        _best(P, FP, state)
        for i in active:
            mine = np.flatnonzero(owner_a == i)
            if mine.size == 0:
                step[i] = 0.0
                continue
            b = mine[np.argmin(FP[mine])]
            if FP[b] < f[i]:
                x[i], f[i] = P[b], FP[b]
            else:
                step[i] *= 0.5
    return calls


def _direct(problem: Any, o: dict, seed: int) -> SearchOutcome:
    from scipy.optimize import direct

    lo, hi = _relaxed(problem)
    state: dict = {"calls": 0}

    def func(y):
        X = _quantize(problem, y)
        F = problem.evaluate(X)
        state["calls"] += 1
        _best(X, F, state)
        return float(F[0])

    res = direct(func, list(zip(lo, hi)), maxfun=int(o["evaluations"]),
                 maxiter=int(o["iterations"]), locally_biased=bool(o["locally_biased"]),
                 eps=1e-4, vol_tol=1e-16, len_tol=1e-6)
    return SearchOutcome("direct", state.get("x"), state.get("f", np.inf), state["calls"],
                         str(res.message))


def _pymoo(problem: Any, o: dict, seed: int, which: str) -> SearchOutcome:
    from pymoo.core.problem import Problem
    from pymoo.core.repair import Repair
    from pymoo.optimize import minimize

    lo, hi = _relaxed(problem)
    # keep the relaxation strictly inside (lo - 0.5, hi + 0.5) for the integer parts, so that
    # rounding in the repair never leaves [lo, hi]
    j = problem.integrality
    lo[j] += 1e-9
    hi[j] -= 1e-9
    state: dict = {"calls": 0}

    class _Problem(Problem):
        def __init__(self):
            super().__init__(n_var=problem.n_var, n_obj=1, n_ieq_constr=1, xl=lo, xu=hi)

        def _evaluate(self, X, out, *args, **kwargs):
            Xq = _quantize(problem, X)
            G = problem.constraint(Xq)
            F = problem.evaluate(Xq)
            state["calls"] += 1
            feas = G <= 0
            _best(Xq[feas], F[feas], state)
            out["F"] = F[:, None]
            out["G"] = G[:, None]

    class _Round(Repair):
        def _do(self, prob, X, **kwargs):
            X = np.array(X, float, copy=True)
            if j.any():
                X[:, j] = np.round(X[:, j])
            return X

    pop = int(o["population"])
    if which == "ga":
        from pymoo.algorithms.soo.nonconvex.ga import GA

        algo = GA(pop_size=pop, repair=_Round(), eliminate_duplicates=True)
    else:
        from pymoo.algorithms.soo.nonconvex.de import DE

        algo = DE(pop_size=pop, variant=o["variant"], CR=float(o["CR"]), F=float(o["F"]),
                  repair=_Round())
    res = minimize(_Problem(), algo, ("n_gen", int(o["generations"]) + 1), seed=int(seed),
                   verbose=False, save_history=False)
    msg = "ok" if res.X is not None else "no feasible point found"
    return SearchOutcome(f"pymoo_{which}", state.get("x"), state.get("f", np.inf),
                         state["calls"], msg)


def _sobol_unit(d: int, n: int, seed: int) -> np.ndarray:
    from scipy.stats import qmc

    # scipy initialises the Sobol direction numbers in code that swallows a KeyboardInterrupt
    # (and then returns repeated points): the signals wait until the sample is drawn
    with deferred_signals(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # balance properties of non-power-of-2 sample sizes
        return qmc.Sobol(d=d, scramble=True, rng=np.random.default_rng(seed)).random(n)


def _multistart(problem: Any, o: dict, seed: int) -> SearchOutcome:
    d = problem.n_var
    X0 = _from_unit(problem, _sobol_unit(d, int(o["starts"]), seed))
    F0 = problem.evaluate(X0)
    calls = 1
    state: dict = {}
    _best(X0, F0, state)
    k = min(int(o["refine"]), X0.shape[0])
    order = np.argsort(F0, kind="stable")[:k]
    calls += _compass(problem, X0[order].copy(), F0[order].copy(), int(o["iterations"]),
                      float(o["step"]), float(o["min_step"]), state)
    return SearchOutcome("multistart", state.get("x"), state.get("f", np.inf), calls,
                         f"{k} starts refined")


def grid_points(problem: Any, levels: int, variables: Sequence[str] = ()) -> np.ndarray:
    """The full factorial grid of :func:`run_search` method ``grid`` (see module docstring)."""
    names = list(problem.names)
    chosen = list(variables) if variables else names
    unknown = [v for v in chosen if v not in names]
    if unknown:
        raise ValueError(f"grid variables {unknown} are not variables of the space "
                         f"({', '.join(names)})")
    axes = []
    for j, name in enumerate(names):
        lo, hi = problem.xl[j], problem.xu[j]
        if problem.integrality[j]:
            vals = np.arange(lo, hi + 1.0) if name in chosen else np.array([lo])
        elif name in chosen:
            vals = np.linspace(lo, hi, levels) if levels > 1 else np.array([0.5 * (lo + hi)])
        else:
            vals = np.array([0.5 * (lo + hi)])
        axes.append(vals)
    return np.array(list(itertools.product(*axes)), float).reshape(-1, len(names))


def grid_size(problem: Any, levels: int, variables: Sequence[str] = ()) -> int:
    chosen = list(variables) if variables else list(problem.names)
    n = 1
    for j, name in enumerate(problem.names):
        if name not in chosen:
            continue
        n *= int(problem.xu[j] - problem.xl[j] + 1) if problem.integrality[j] else levels
    return n


def _grid(problem: Any, o: dict, seed: int) -> SearchOutcome:
    n = grid_size(problem, int(o["levels"]), o["variables"])
    if n > int(o["max_points"]):
        raise ValueError(f"the grid has {n} points, more than max_points = {o['max_points']}; "
                         "reduce levels or list fewer variables")
    G = grid_points(problem, int(o["levels"]), o["variables"])
    state: dict = {}
    calls = 0
    b = int(o["batch"])
    for a in range(0, G.shape[0], b):
        F = problem.evaluate(G[a:a + b])
        calls += 1
        _best(G[a:a + b], F, state)
    return SearchOutcome("grid", state.get("x"), state.get("f", np.inf), calls,
                         f"{G.shape[0]} grid points")


def sample_unit(sampler: str, d: int, n: int, seed: int, offset: int = 0) -> np.ndarray:
    """``n`` points of the unit cube, the ``offset``-th block of the sampler's stream."""
    if sampler == "sobol":
        U = _sobol_unit(d, offset + n, seed)
        return U[offset:]
    if sampler == "lhs":
        from scipy.stats import qmc

        ss = np.random.SeedSequence([int(seed), int(offset)])
        with deferred_signals():
            return qmc.LatinHypercube(d=d, rng=np.random.default_rng(ss)).random(n)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(offset)]))
    return rng.random((n, d))


def _montecarlo(problem: Any, o: dict, seed: int) -> SearchOutcome:
    n, b = int(o["samples"]), int(o["batch"])
    if o["sampler"] == "random":
        U = np.random.default_rng(seed).random((n, problem.n_var))
    elif o["sampler"] == "sobol":
        U = _sobol_unit(problem.n_var, n, seed)
    else:
        from scipy.stats import qmc

        with deferred_signals():
            U = qmc.LatinHypercube(d=problem.n_var, rng=np.random.default_rng(seed)).random(n)
    X = _from_unit(problem, U)  # the whole sample is drawn before the interruptible loop
    state: dict = {}
    calls = 0
    for a in range(0, n, b):
        F = problem.evaluate(X[a:a + b])
        calls += 1
        _best(X[a:a + b], F, state)
    return SearchOutcome("montecarlo", state.get("x"), state.get("f", np.inf), calls,
                         f"{n} {o['sampler']} samples")


def _points(problem: Any, o: dict) -> SearchOutcome:
    """The given points ``o["points"]`` (n, n_var), evaluated in one batch."""
    X = np.asarray(o.get("points", []), float).reshape(-1, problem.n_var)
    state: dict = {}
    if X.shape[0]:
        _best(X, problem.evaluate(X), state)
    return SearchOutcome(POINTS_METHOD, state.get("x"), state.get("f", np.inf),
                         1 if X.shape[0] else 0, f"{X.shape[0]} known points")


def run_search(method: str, problem: Any, options: Mapping[str, Any] | None = None,
               seed: int = 0) -> SearchOutcome:
    """Run one search method on a batch problem (see the module docstring).

    Parameters
    ----------
    method
        One of :data:`METHODS`.
    problem
        A batch problem.
    options
        The method's options (:data:`METHOD_OPTIONS`; missing ones take their default).
    seed
        Seed of the method's random numbers (the same seed gives the same path).
    """
    if method == POINTS_METHOD:
        return _points(problem, dict(options or {}))
    if method not in METHOD_OPTIONS:
        raise ValueError(f"unknown search method {method!r}")
    o = options_with_defaults(method, options or {})
    if problem.n_var == 0:
        raise ValueError("empty search space")
    if method == "differential_evolution":
        return _de(problem, o, seed)
    if method == "direct":
        return _direct(problem, o, seed)
    if method == "pymoo_ga":
        return _pymoo(problem, o, seed, "ga")
    if method == "pymoo_de":
        return _pymoo(problem, o, seed, "de")
    if method == "multistart":
        return _multistart(problem, o, seed)
    if method == "grid":
        return _grid(problem, o, seed)
    return _montecarlo(problem, o, seed)


def expected_evaluations(method: str, options: Mapping[str, Any], problem: Any) -> int:
    """Number of points a method will evaluate (an upper bound; for the progress display)."""
    if method == POINTS_METHOD:
        return len(options.get("points", []))
    o = options_with_defaults(method, options)
    d = problem.n_var
    if method == "differential_evolution":
        return int(o["population"]) * (int(o["generations"]) + 1) + int(
            o["refine_iterations"]) * int(o["refine"]) * 2 * d
    if method == "direct":
        return int(o["evaluations"])
    if method in ("pymoo_ga", "pymoo_de"):
        return int(o["population"]) * (int(o["generations"]) + 1)
    if method == "multistart":
        return int(o["starts"]) + int(o["iterations"]) * int(o["refine"]) * 2 * d
    if method == "grid":
        return grid_size(problem, int(o["levels"]), o["variables"])
    return int(o["samples"])
