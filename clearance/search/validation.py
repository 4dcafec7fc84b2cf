"""Validation of a worst-case bound by an independent Monte Carlo sample (docs/design.md §6).

After the searches of a criterion, ``n`` scenarios drawn uniformly (integers: equally likely
values) from the same space, with their own seed and only inside Π (points above the Mach
limit are redrawn, not simulated), are checked against the bound found by the searches.  The
report says n, the number of exceedances (samples more critical than the bound) and, when there
are none, the 95 % upper confidence bound 3/n on the probability of exceeding the bound
("rule of three": (1 − p)^n ≤ 0.05 ⇒ p ≤ −ln 0.05 / n ≈ 3/n).

:func:`compare_searches` reports, loudly, every optimizer that a sampler (grid, Monte Carlo,
the validation sample) beat.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from clearance.search.optimizers import OPTIMIZERS, SearchOutcome, sample_unit

__all__ = ["compare_searches", "exceedance_report", "run_validation", "tolerance"]


def exceedance_report(values: np.ndarray, bound: float, sense: int,
                      rel_tol: float = 0.0) -> dict[str, Any]:
    """Exceedances of ``values`` over ``bound`` (sense +1: larger is worse; -1: smaller),
    beyond the round-off :func:`tolerance` or ``rel_tol`` of the bound (re-evaluated values).

    Returns ``n``, ``exceedances``, ``worst`` (most critical sample), ``bound``,
    ``p95_upper`` (3/n without exceedance, else None) and a one-line ``text``.
    """
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if n == 0:
        return {"n": 0, "exceedances": 0, "worst": None, "bound": float(bound),
                "p95_upper": None, "text": "no validation sample"}
    tol = max(tolerance(bound), float(rel_tol) * abs(float(bound)))
    exc = int((v > bound + tol).sum()) if sense > 0 else int((v < bound - tol).sum())
    worst = float(v.max()) if sense > 0 else float(v.min())
    p95 = 3.0 / n if exc == 0 else None
    if exc == 0:
        text = (f"n = {n} samples, 0 exceedances of {bound:.6g} ⇒ P(exceedance) < 3/n = "
                f"{p95:.3g} at 95 %")
    else:
        text = (f"n = {n} samples, {exc} EXCEEDANCES of the search bound {bound:.6g} (worst "
                f"{worst:.6g}): the searches missed the worst case")
    return {"n": n, "exceedances": exc, "worst": worst, "bound": float(bound),
            "p95_upper": p95, "text": text}


def run_validation(problem: Any, n: int, seed: int, batch: int = 256) -> SearchOutcome:
    """Evaluate ``n`` uniformly drawn points of ``problem`` that lie inside Π (see the module
    docstring), in batches of at most ``batch``; deterministic for a given seed."""
    d = problem.n_var
    done, block, calls = 0, 0, 0
    best_x, best_f = None, np.inf
    chunk = max(1, int(batch))
    misses = 0
    while done < n:
        U = sample_unit("random", d, chunk, seed, offset=block)
        block += 1
        X = problem.xl + U * (problem.xu - problem.xl)
        j = problem.integrality
        if j.any():
            X[:, j] = np.minimum(problem.xl[j] + np.floor(U[:, j] * (problem.xu[j] - problem.xl[j]
                                                                       + 1)), problem.xu[j])
        X = X[problem.constraint(X) <= 0.0][: n - done]
        if X.shape[0] == 0:
            misses += 1
            if misses > 1000:
                raise ValueError("validation: no point of the space lies inside the envelope")
            continue
        F = problem.evaluate(X)
        calls += 1
        done += X.shape[0]
        i = int(np.argmin(F))
        if F[i] < best_f:
            best_x, best_f = X[i].copy(), float(F[i])
    return SearchOutcome("validation", best_x, best_f, calls, f"{n} Monte Carlo samples")


def tolerance(bound: float) -> float:
    """Round-off below which two values count as equal (1e-9 relative): ϑ values of points
    that differ only in t_f, for instance, agree to ~1e-16 but not bit for bit."""
    return 1e-9 * max(1.0, abs(float(bound)))


def compare_searches(name: str, sense: int, stages: Sequence[tuple[str, str, float | None]],
                     rel_tol: float = 0.0) -> list[str]:
    """Warnings for every optimizer beaten by a sampler (or by a criterion's known worst
    cases, method ``known``: :mod:`clearance.campaign.known`).

    ``stages``: (stage name, method, best value) with method ``validation`` for the validation
    sample.  An optimizer is beaten when a grid, Monte Carlo or validation stage found a value
    more critical than its own beyond the round-off :func:`tolerance`, or beyond ``rel_tol``
    of its value (re-evaluated values are estimates: the campaign's spread tolerance).
    """
    out = []
    samplers = [(s, m, v) for s, m, v in stages if m not in OPTIMIZERS and v is not None]
    for s, m, v in stages:
        if m not in OPTIMIZERS or v is None:
            continue
        for s2, m2, v2 in samplers:
            tol = max(tolerance(v), float(rel_tol) * abs(v))
            if (v2 > v + tol) if sense > 0 else (v2 < v - tol):
                by = (f"a known worst case (stage {s2}, {v2:.6g}: an earlier run's, "
                      "re-simulated; the search did not find it again)" if m2 == "known"
                      else f"{m2} (stage {s2}, {v2:.6g})")
                out.append(f"{name}: optimizer {m} (stage {s}, {v:.6g}) was BEATEN by {by}")
    return out
