"""NSGA-II tuning of the residual evaluation on a residual library (paper §5, §7; DESIGN §7).

Scale invariance: θ is linear in (α, β) jointly (eq. 12), so scaling both by c scales J_f,
J_d and J_th = J_f + κ(J_d − J_f) alike and leaves every decision unchanged.  The raw gap
J_d − J_f is therefore unbounded; the objective is the *normalised* gap
(J_d − J_f)/J_d ∈ (−∞, 1], invariant to that scaling.  The search variables are the
weight w = α/(α + β) ∈ [0, 1] and log10 γ; a design is reported with (α, β) scaled so that
its threshold equals ``threshold_scale`` (the paper's J_th = 0.7 by default), which makes
the numbers comparable with the paper's without changing any decision.

Objectives (minimised): −gap_normalized and the worst normalised identification time
ϑ_det over the fault cases (eq. 21).  Constraint: J_f − J_d ≤ 0 (a positive gap).
"""

from __future__ import annotations

import dataclasses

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


@dataclasses.dataclass(frozen=True)
class TuningResult:
    """Outcome of :func:`tune`: the Pareto front, the history and the chosen design."""

    front_X: np.ndarray  # (K, 2) search vectors of the front
    front_F: np.ndarray  # (K, 2) objectives (−gap_norm, ϑ_det worst)
    history_F: list[np.ndarray]  # per generation, the population's objectives
    history_X: list[np.ndarray]
    chosen: dict  # alpha, beta, gamma_per_s, threshold, gap_normalized, theta_det_worst, J_f, J_d
    rule: str
    evaluations: int


def make_problem(lib: ResidualLibrary, fdd: FddParams, kappa: float, n_cases: int):
    """The pymoo Problem: ``_evaluate`` receives the whole population (n, 2)."""
    from pymoo.core.problem import Problem

    class TuningProblem(Problem):
        def __init__(self):
            super().__init__(n_var=2, n_obj=2, n_ieq_constr=1,
                             xl=np.array([0.0, np.log10(GAMMA_RANGE[0])]),
                             xu=np.array([1.0, np.log10(GAMMA_RANGE[1])]))
            self.n_evals = 0

        def _evaluate(self, X, out, *args, **kwargs):
            ev = evaluate_tunings(lib, decode(X), fdd, kappa=kappa, n_cases=n_cases)
            self.n_evals += X.shape[0]
            out["F"] = np.column_stack([-ev.gap_normalized, ev.theta_det_worst])
            out["G"] = (ev.J_f - ev.J_d)[:, None]

    return TuningProblem()


def choose(front_X: np.ndarray, ev: TuningEvaluation, threshold_scale: float
           ) -> tuple[dict, str]:
    """The documented choice rule: among front designs with ϑ_det ≤ 1 and a positive gap,
    the largest normalised gap (ties: the smaller ϑ_det); if none meets ϑ_det ≤ 1, the one
    with the smallest ϑ_det.  (α, β) are then scaled so that J_th = ``threshold_scale``."""
    ok = (ev.theta_det_worst <= 1.0) & (ev.gap > 0)
    if ok.any():
        idx = np.flatnonzero(ok)
        order = np.lexsort((ev.theta_det_worst[idx], -ev.gap_normalized[idx]))
        k = int(idx[order[0]])
        rule = "largest normalised gap among designs with theta_det <= 1"
    else:
        k = int(np.argmin(ev.theta_det_worst))
        rule = "no design meets theta_det <= 1: smallest theta_det"
    t = decode(front_X[k:k + 1])[0]
    c = threshold_scale / ev.threshold[k] if ev.threshold[k] > 0 else 1.0
    chosen = {
        "alpha": float(c * t[0]), "beta": float(c * t[1]), "gamma_per_s": float(t[2]),
        "threshold": float(c * ev.threshold[k]), "J_f": float(c * ev.J_f[k]),
        "J_d": float(c * ev.J_d[k]), "gap_normalized": float(ev.gap_normalized[k]),
        "theta_det_worst": float(ev.theta_det_worst[k]), "td_worst_s": float(ev.td_worst[k]),
        "index": k,
    }
    return chosen, rule


def tune(lib: ResidualLibrary, fdd: FddParams, *, kappa: float = 0.5, n_cases: int,
         pop_size: int = 24, generations: int = 12, seed: int = 0,
         threshold_scale: float = 0.7, initial: np.ndarray | None = None) -> TuningResult:
    """NSGA-II over (w, log10 γ) on the library; the chosen design per :func:`choose`."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    problem = make_problem(lib, fdd, kappa, n_cases)
    kw = {}
    if initial is not None:  # seed the first population with known designs (e.g. the paper's)
        rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
        base = rng.uniform(problem.xl, problem.xu, (pop_size, 2))
        init = np.atleast_2d(np.asarray(initial, float))[:pop_size]
        base[: len(init)] = np.clip(init, problem.xl, problem.xu)
        kw["sampling"] = base
    algo = NSGA2(pop_size=pop_size, **kw)
    hist_F, hist_X = [], []

    def cb(algorithm):
        hist_F.append(algorithm.pop.get("F").copy())
        hist_X.append(algorithm.pop.get("X").copy())

    res = minimize(problem, algo, ("n_gen", generations), seed=seed, callback=cb,
                   verbose=False)
    fx = np.atleast_2d(res.X) if res.X is not None else hist_X[-1]
    ev = evaluate_tunings(lib, decode(fx), fdd, kappa=kappa, n_cases=n_cases)
    fF = np.column_stack([-ev.gap_normalized, ev.theta_det_worst])
    chosen, rule = choose(fx, ev, threshold_scale)
    return TuningResult(front_X=fx, front_F=fF, history_F=hist_F, history_X=hist_X,
                        chosen=chosen, rule=rule, evaluations=problem.n_evals)
