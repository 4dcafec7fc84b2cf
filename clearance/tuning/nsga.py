"""NSGA-II tuning of the residual evaluation on a residual library (paper §5, §7).

The procedure is described in ``docs/design.md`` §7.

Scale invariance: θ is linear in (α, β) jointly (eq. 12), so scaling both by c scales J_f,
J_d and J_th = J_f + κ(J_d − J_f) alike and leaves every decision unchanged.  The raw gap
J_d − J_f is therefore unbounded; the objective is the *normalised* gap
(J_d − J_f)/J_d ∈ (−∞, 1], invariant to that scaling.  The search variables are the
weight w = α/(α + β) ∈ [0, 1] and log10 γ; a design is reported with (α, β) scaled so that
its threshold equals ``threshold_scale`` (the paper's J_th = 0.7 by default), which makes
the numbers comparable with the paper's without changing any decision.

Objectives (minimised), chosen by name (:data:`OBJECTIVES`): ``gap`` −gap_normalized (always
first), ``theta_det`` the worst normalised identification time ϑ_det over the fault cases
(eq. 21), ``detection_time`` the worst normalised detection delay (t_d − t_f)/t_detec over the
faulty scenarios (eq. 17; both are ratios of times, so they too are invariant to the scale of
(α, β)), ``frequency_error`` the share of the library's ϑ_det scenarios the DFT bank names
wrongly (in a bin without the OFC frequency, or before the onset).  Constraint: J_f − J_d ≤ 0
(a positive gap).

Tuned DFT variables (``[tuning.variables]``, docs/tuning-variables.md): the DFT
identification's own parameters (:data:`~clearance.tuning.library.BANK_VARIABLES`, e.g. A_id)
are further search variables, columns 2, 3, ... of X in the order of the campaign file, each
searched linearly in its [lo, hi].  They act on the bank only.  With them, a second
constraint, ``frequency_error`` ≤ 0: a design whose library replay names any ϑ_det scenario
wrongly is infeasible.  Lowering A_id lowers every bin's threshold, so the bank's tests pass
no later and ϑ_det does not rise (tests/tuning/test_tuning_variables.py); without that
constraint the search would push A_id to its lower bound, where noise and leakage pass the
amplitude test of the wrong bins.

Library growth: with ``grow_every = k`` and a ``grow`` callback, every k generations the
designs of the current front are handed to ``grow`` (which runs worst-case searches for them
and returns the library with the new worst cases); the population is then re-evaluated on
the grown library and re-ranked, and the search goes on.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from clearance.fdd.params import FddParams
from clearance.tuning.library import ResidualLibrary, TuningEvaluation, evaluate_tunings

GAMMA_RANGE = (0.01, 2.0)  # [1/s]: time constants 0.5 s .. 100 s


def decode(X: np.ndarray) -> np.ndarray:
    """Search vectors (n, 2) = (w, log10 γ) → tunings (n, 3) = (α, β, γ) with α + β = 1."""
    X = np.atleast_2d(X)
    w = np.clip(X[:, 0], 0.0, 1.0)
    return np.column_stack([w, 1.0 - w, 10.0 ** X[:, 1]])


def encode(alpha: float, beta: float, gamma_per_s: float) -> np.ndarray:
    """Inverse of :func:`decode` (the scale of (α, β) is dropped)."""
    return np.array([alpha / (alpha + beta), np.log10(gamma_per_s)])


#: Objective names and their column of a :class:`TuningEvaluation` (minimised).
OBJECTIVES = ("gap", "theta_det", "detection_time", "frequency_error")

#: A tuned DFT variable: (FddParams field of BANK_VARIABLES, lo, hi).
Variable = tuple[str, float, float]


def decode_variables(X: np.ndarray, variables: Sequence[Variable]) -> dict[str, np.ndarray]:
    """The tuned DFT variables of search vectors X (n, 2 + k), {name: (n,) values}: column
    2 + j is variable j, clipped to its [lo, hi].  With both ``dft_dominance`` and
    ``dft_dominance_confirmed`` tuned, the confirmed factor is at most the dominance factor
    (the FDD file's rule, :func:`clearance.fdd.params.fdd_from_table`): min of the two."""
    X = np.atleast_2d(np.asarray(X, float))
    out = {name: np.clip(X[:, 2 + j], lo, hi) for j, (name, lo, hi) in enumerate(variables)}
    if "dft_dominance" in out and "dft_dominance_confirmed" in out:
        out["dft_dominance_confirmed"] = np.minimum(out["dft_dominance_confirmed"],
                                                    out["dft_dominance"])
    return out


def variable_start(fdd: FddParams, variables: Sequence[Variable]) -> np.ndarray:
    """(k,) the campaign FDD file's values of the tuned variables, clipped to their ranges
    (the variables of a seeded design that has none, e.g. the paper's)."""
    return np.array([min(max(float(getattr(fdd, n)), lo), hi) for n, lo, hi in variables])


def with_variables(X: np.ndarray, fdd: FddParams, variables: Sequence[Variable]) -> np.ndarray:
    """Search vectors X (n, 2) or (n, 2 + k): those of 2 columns get the start values of
    :func:`variable_start` appended."""
    X = np.atleast_2d(np.asarray(X, float))
    k = len(variables)
    if X.shape[1] == 2 + k:
        return X
    if X.shape[1] != 2:
        raise ValueError(f"search vectors of {X.shape[1]} columns, expected 2 or {2 + k}")
    return np.column_stack([X, np.tile(variable_start(fdd, variables), (X.shape[0], 1))])


def constraint_matrix(ev: TuningEvaluation, tuned: bool = False) -> np.ndarray:
    """G (P, 1) = J_f − J_d; with tuned DFT variables (P, 2), also the share of the
    ϑ_det scenarios named wrongly (feasible: every column ≤ 0)."""
    g = (ev.J_f - ev.J_d)[:, None]
    if not tuned:
        return g
    return np.column_stack([g[:, 0], np.asarray(ev.frequency_error, float)])


def objective_matrix(ev: TuningEvaluation, objectives: tuple[str, ...]) -> np.ndarray:
    """F (P, n_obj) of the named objectives (see the module docstring)."""
    cols = {"gap": lambda: -ev.gap_normalized, "theta_det": lambda: ev.theta_det_worst,
            "detection_time": lambda: ev.tdn_worst,
            "frequency_error": lambda: ev.frequency_error}
    bad = [o for o in objectives if o not in cols]
    if bad:
        raise ValueError(f"unknown objectives {bad} (expected some of {OBJECTIVES})")
    F = np.column_stack([np.asarray(cols[o](), float) for o in objectives])
    return np.where(np.isfinite(F), F, 1e9)


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`tune`: the Pareto front, the history and the chosen design."""

    front_X: np.ndarray  # (K, 2 + k) search vectors of the front (k tuned DFT variables)
    front_F: np.ndarray  # (K, n_obj) objectives (−gap_norm, ϑ_det worst, ...)
    history_F: list[np.ndarray]  # per generation, the population's objectives
    history_X: list[np.ndarray]
    chosen: dict  # alpha, beta, gamma_per_s, threshold, gap_normalized, theta_det_worst, J_f, J_d
    rule: str
    evaluations: int
    objectives: tuple[str, ...] = ("gap", "theta_det")
    library: ResidualLibrary | None = None  # the (grown) library the front is evaluated on
    front_ev: TuningEvaluation | None = None
    population_X: np.ndarray | None = None  # final population (a warm start for a re-tune)
    grown_at: tuple[int, ...] = ()  # generations after which the library grew
    eval_seconds: float = 0.0  # time spent evaluating tunings on the library
    variables: tuple[Variable, ...] = ()  # the tuned DFT variables (columns 2.. of X)


def make_problem(lib: ResidualLibrary, fdd: FddParams, kappa: float, n_cases: int,
                 objectives: tuple[str, ...] = ("gap", "theta_det"),
                 gamma_range: tuple[float, float] = GAMMA_RANGE,
                 variables: Sequence[Variable] = (), required: np.ndarray | None = None):
    """The pymoo Problem: ``_evaluate`` receives the whole population (n, 2 + k), k the
    tuned DFT ``variables`` (their columns of X, :func:`decode_variables`).

    ``problem.lib`` may be replaced (library growth); ``problem.last`` keeps the latest
    evaluation (X, TuningEvaluation) and ``problem.eval_seconds`` the time spent.
    """
    import time

    from pymoo.core.problem import Problem

    variables = tuple(variables)
    tuned = bool(variables)

    class TuningProblem(Problem):
        def __init__(self):
            super().__init__(n_var=2 + len(variables), n_obj=len(objectives),
                             n_ieq_constr=2 if tuned else 1,
                             xl=np.array([0.0, np.log10(gamma_range[0])]
                                         + [lo for _, lo, _ in variables]),
                             xu=np.array([1.0, np.log10(gamma_range[1])]
                                         + [hi for _, _, hi in variables]))
            self.n_evals = 0
            self.lib = lib
            self.last = None
            self.eval_seconds = 0.0
            self.cache: dict[bytes, TuningEvaluation] = {}  # on the current library

        def evaluate_pop(self, X: np.ndarray) -> TuningEvaluation:
            """Evaluation of the points X on the current library (cached)."""
            X = np.asarray(X, float)
            miss = [i for i in range(X.shape[0]) if X[i].tobytes() not in self.cache]
            if miss:
                out: dict = {}
                self._evaluate(X[miss], out)
            return _stack([self.cache[X[i].tobytes()] for i in range(X.shape[0])])

        def _evaluate(self, X, out, *args, **kwargs):
            t = time.perf_counter()
            ev = evaluate_tunings(self.lib, decode(X), fdd, kappa=kappa, n_cases=n_cases,
                                  variables=decode_variables(X, variables) if tuned else None,
                                  required=required)
            self.eval_seconds += time.perf_counter() - t
            self.n_evals += X.shape[0]
            self.last = (np.array(X, float), ev)
            for i in range(X.shape[0]):
                self.cache[np.asarray(X[i], float).tobytes()] = _take(ev, [i])
            out["F"] = objective_matrix(ev, objectives)
            out["G"] = constraint_matrix(ev, tuned)

    return TuningProblem()


def achievable_cases(ev: TuningEvaluation, limit: float = 1.0) -> np.ndarray:
    """(C,) bool: the fault cases whose ϑ_det at least one of the designs meets (≤
    ``limit``, the requirement of eq. 21).  A case no design meets is a property of the rest
    of the chain (e.g. the DFT bank), not of (α, β, γ): the choice does not chase it (it is
    reported, never hidden)."""
    th = np.where(np.isfinite(ev.theta_det), ev.theta_det, np.inf)
    if th.size == 0:
        return np.zeros(th.shape[1] if th.ndim == 2 else 0, bool)
    ok = th.min(axis=0) <= limit
    req = getattr(ev, "required", None)
    # a case that is not a requirement (below A_req(f)) is never chased by the choice
    return ok if req is None else ok & np.asarray(req, bool)


def effective_theta(ev: TuningEvaluation, cases: np.ndarray | None = None) -> np.ndarray:
    """(P,) worst ϑ_det over the fault cases ``cases`` (all by default; 0 without cases)."""
    th = np.where(np.isfinite(ev.theta_det), ev.theta_det, -np.inf)
    if cases is not None:
        th = th[:, np.asarray(cases, bool)]
    if th.shape[1] == 0:
        return np.zeros(th.shape[0])
    out = th.max(axis=1)
    return np.where(np.isfinite(out), out, 0.0)


def rule_tier(ev: TuningEvaluation, theta_max: float = 1.0,
              cases: np.ndarray | None = None) -> np.ndarray:
    """Tier of each design under :func:`choose`: 0 meets ϑ_det ≤ ``theta_max`` (over the
    fault cases ``cases``, with a positive gap), 1 meets only the requirement ϑ_det ≤ 1,
    2 neither."""
    th = effective_theta(ev, cases)
    pos = ev.gap > 0
    return np.where(pos & (th <= theta_max), 0, np.where(pos & (th <= 1.0), 1, 2))


def choose(front_X: np.ndarray, ev: TuningEvaluation, threshold_scale: float, *,
           theta_max: float = 1.0, variables: Sequence[Variable] = ()) -> tuple[dict, str]:
    """The documented choice rule.  ϑ_det counts over the fault cases that at least one
    front design meets (:func:`achievable_cases`; the others are listed in the design's
    ``excluded_cases`` and the rule text).  Among the front designs with a positive gap and
    ϑ_det ≤ ``theta_max``, the largest normalised gap (ties: the smaller ϑ_det); if none
    meets ``theta_max``, the same with the requirement ϑ_det ≤ 1 (eq. 21); if none meets
    that either, the largest gap among the designs of the smallest ϑ_det.  (α, β) are then
    scaled so that J_th = ``threshold_scale``.  (With tuned DFT ``variables`` the front holds
    only designs that name no ϑ_det scenario wrongly, when there are any: the constraint of
    :func:`constraint_matrix`.)"""
    cases = achievable_cases(ev)
    th = effective_theta(ev, cases)
    tier = rule_tier(ev, theta_max, cases)
    t = int(tier.min())
    if t < 2:
        idx = np.flatnonzero(tier == t)
        order = np.lexsort((th[idx], -ev.gap_normalized[idx]))
        k = int(idx[order[0]])
        lim = theta_max if t == 0 else 1.0
        rule = f"largest normalised gap among designs with theta_det <= {lim:g}"
        if t == 1:
            rule = f"no design meets theta_det <= {theta_max:g}: {rule}"
    else:
        best = np.flatnonzero(th <= th.min())
        k = int(best[np.argmax(ev.gap_normalized[best])])
        rule = (f"no design meets theta_det <= {max(theta_max, 1.0):g}: the largest normalised "
                "gap among the designs of the smallest theta_det")
    excluded = [int(c) for c in np.flatnonzero(~cases)]
    req = getattr(ev, "required", None)
    unmet = [c for c in excluded if req is None or bool(req[c])]
    if unmet:
        rule += (f" (fault cases {unmet} excluded: no front design meets theta_det <= 1 "
                 "there)")
    d = design(front_X, ev, k, threshold_scale, variables)
    d["excluded_cases"] = excluded
    return d, rule


def design(front_X: np.ndarray, ev: TuningEvaluation, k: int, threshold_scale: float,
           variables: Sequence[Variable] = ()) -> dict:
    """Design ``k`` of a front with (α, β) scaled so that its J_th = ``threshold_scale``
    (J_f, J_d and J_th scale alike; nothing else changes).  With tuned DFT ``variables``, also
    ``variables`` ({name: value}, the values evaluated: :func:`decode_variables`), and the
    library's ``wrong_bins`` and ``frequency_error`` of the design."""
    t = decode(front_X[k:k + 1])[0]
    c = threshold_scale / ev.threshold[k] if ev.threshold[k] > 0 else 1.0
    d = {
        "alpha": float(c * t[0]), "beta": float(c * t[1]), "gamma_per_s": float(t[2]),
        "threshold": float(c * ev.threshold[k]), "J_f": float(c * ev.J_f[k]),
        "J_d": float(c * ev.J_d[k]), "gap_normalized": float(ev.gap_normalized[k]),
        "theta_det_worst": float(ev.theta_det_worst[k]), "td_worst_s": float(ev.td_worst[k]),
        "tdn_worst": float(ev.tdn_worst[k]) if ev.tdn_worst is not None else None,
        "theta_det": [float(v) for v in ev.theta_det[k]],
        "w": float(front_X[k, 0]), "log10_gamma": float(front_X[k, 1]), "index": int(k),
    }
    if variables:
        d["variables"] = {n: float(v[0])
                          for n, v in decode_variables(front_X[k:k + 1], variables).items()}
        d["wrong_bins"] = int(ev.wrong_bins[k])
        d["frequency_error"] = float(ev.frequency_error[k])
    return d


def pick_designs(front_X: np.ndarray, ev: TuningEvaluation, n: int, threshold_scale: float,
                 *, theta_max: float = 1.0, variables: Sequence[Variable] = ()) -> list[dict]:
    """``n`` designs of a front for the worst-case searches that grow the library: the one
    :func:`choose` picks, then designs spread evenly along the front in the order of their
    normalised gap."""
    first, _ = choose(front_X, ev, threshold_scale, theta_max=theta_max, variables=variables)
    out = [first]
    order = np.argsort(-ev.gap_normalized, kind="stable")
    if n > 1 and order.size > 1:
        for q in np.linspace(0, order.size - 1, n):
            k = int(order[int(round(q))])
            if all(d["index"] != k for d in out) and len(out) < n:
                out.append(design(front_X, ev, k, threshold_scale, variables))
    return out[:n]


#: TuningEvaluation fields that are not per design (kept whole by _take and _stack).
_PER_CASE = ("required",)


def _take(ev: TuningEvaluation, idx) -> TuningEvaluation:
    return TuningEvaluation(**{f.name: (None if getattr(ev, f.name) is None
                                        else getattr(ev, f.name) if f.name in _PER_CASE
                                        else getattr(ev, f.name)[idx])
                               for f in dataclasses.fields(TuningEvaluation)})


def _stack(parts: list[TuningEvaluation]) -> TuningEvaluation:
    return TuningEvaluation(**{f.name: (None if getattr(parts[0], f.name) is None else
                                        getattr(parts[0], f.name) if f.name in _PER_CASE else
                                        np.concatenate([getattr(p, f.name) for p in parts]))
                               for f in dataclasses.fields(TuningEvaluation)})


def _front(X: np.ndarray, F: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated feasible points (every column of G ≤ 0; when none is
    feasible, the point of the least violation, pymoo's sum of the positive parts), unique in
    X."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    cv = np.maximum(G, 0.0).sum(axis=1)
    feas = np.flatnonzero(cv <= 0)
    if feas.size == 0:
        feas = np.array([int(np.argmin(cv))])
    nd = feas[NonDominatedSorting().do(F[feas], only_non_dominated_front=True)]
    _, first = np.unique(X[nd], axis=0, return_index=True)
    return np.sort(nd[first])


def _seeded_population(problem: Any, initial: np.ndarray, pop_size: int,
                       seed: int) -> np.ndarray:
    """The initial population (pop_size, n_var): the ``initial`` search vectors first (clipped
    to the bounds), the rest uniform (seeded)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    base = rng.uniform(problem.xl, problem.xu, (pop_size, problem.n_var))
    init = np.atleast_2d(np.asarray(initial, float))[:pop_size]
    base[: len(init)] = np.clip(init, problem.xl, problem.xu)
    return base


def _grow_library(algo: Any, problem: Any, new: ResidualLibrary | None) -> bool:
    """Swap the grown library ``new`` into the problem and re-evaluate and re-rank the
    population on it; False (nothing changed) when ``new`` is None."""
    if new is None:
        return False
    problem.lib = new
    problem.cache = {}
    algo.evaluator.eval(problem, algo.pop, skip_already_evaluated=False, algorithm=algo)
    algo.pop = algo.survival.do(problem, algo.pop, n_survive=len(algo.pop), algorithm=algo,
                                random_state=algo.random_state)
    algo._set_optimum()
    return True


def tune(lib: ResidualLibrary, fdd: FddParams, *, kappa: float = 0.5, n_cases: int,
         pop_size: int = 24, generations: int = 12, seed: int = 0,
         threshold_scale: float = 0.7, initial: np.ndarray | None = None,
         objectives: tuple[str, ...] = ("gap", "theta_det"), theta_max: float = 1.0,
         grow_every: int = 0, grow=None, grow_designs: int = 1,
         on_generation=None, gamma_range: tuple[float, float] = GAMMA_RANGE,
         variables: Sequence[Variable] = (),
         required: np.ndarray | None = None) -> TuningResult:
    """NSGA-II over (w, log10 γ) and the tuned DFT ``variables`` on the library; the chosen
    design per :func:`choose`.

    Parameters (besides the obvious)
    --------------------------------
    initial
        Search vectors (k, 2) or (k, 2 + len(variables)) put first in the initial population
        (the rest uniform); those without the variables get ``fdd``'s values
        (:func:`with_variables`).
    objectives
        Names from :data:`OBJECTIVES`; ``"gap"`` must be first.
    grow_every, grow, grow_designs
        Every ``grow_every`` generations (not after the last), ``grow(designs, generation)``
        gets ``grow_designs`` designs of the current front (:func:`pick_designs`) and
        returns the grown library (or None: unchanged).
    on_generation
        ``on_generation(generation, X, F, G, ev, lib)`` after every generation, with the
        population after survival and its evaluation on the current library.
    gamma_range
        Bounds of γ [1/s] (searched in log10).
    variables
        The tuned DFT variables, (name, lo, hi) of
        :data:`~clearance.tuning.library.BANK_VARIABLES` (columns 2, 3, ... of X); with any,
        the second constraint of :func:`constraint_matrix`.
    required
        (C,) bool: the fault cases that are requirements (``FaultCase.required``); the others
        are evaluated and reported but neither an objective nor part of the choice.  None:
        every case.
    """
    from pymoo.algorithms.moo.nsga2 import NSGA2

    variables = tuple(variables)
    tuned = bool(variables)

    objectives = tuple(objectives)
    if not objectives or objectives[0] != "gap":
        raise ValueError("the first objective must be 'gap'")
    problem = make_problem(lib, fdd, kappa, n_cases, objectives, gamma_range, variables,
                           required)
    kw = {}
    if initial is not None:  # seed the first population with known designs (e.g. the paper's)
        if tuned:
            initial = with_variables(initial, fdd, variables)
        kw["sampling"] = _seeded_population(problem, initial, pop_size, seed)
    algo = NSGA2(pop_size=pop_size, **kw)
    algo.setup(problem, termination=("n_gen", generations), seed=seed, verbose=False)
    hist_F, hist_X = [], []
    grown: list[int] = []
    gen = 0

    def pop_eval():
        X = np.array(algo.pop.get("X"), float)
        return X, problem.evaluate_pop(X)

    while algo.has_next():
        algo.next()
        gen += 1
        X, ev = pop_eval()
        F = objective_matrix(ev, objectives)
        G = constraint_matrix(ev, tuned)
        hist_F.append(F.copy())
        hist_X.append(np.array(X, float))
        if on_generation is not None:
            on_generation(gen, np.array(X, float), F, G, ev, problem.lib)
        if grow is not None and grow_every > 0 and gen % grow_every == 0 and gen < generations:
            front = _front(X, F, G)
            designs = pick_designs(X[front], _take(ev, front), grow_designs, threshold_scale,
                                   theta_max=theta_max, variables=variables)
            if _grow_library(algo, problem, grow(designs, gen)):
                grown.append(gen)
    X, ev = pop_eval()
    F = objective_matrix(ev, objectives)
    G = constraint_matrix(ev, tuned)
    fr = _front(X, F, G)
    fx = np.array(X[fr], float)
    fev = _take(ev, fr)
    fF = F[fr]
    chosen, rule = choose(fx, fev, threshold_scale, theta_max=theta_max, variables=variables)
    return TuningResult(front_X=fx, front_F=fF, history_F=hist_F, history_X=hist_X,
                        chosen=chosen, rule=rule, evaluations=problem.n_evals,
                        objectives=objectives, library=problem.lib, front_ev=fev,
                        population_X=np.array(X, float), grown_at=tuple(grown),
                        eval_seconds=problem.eval_seconds, variables=variables)
