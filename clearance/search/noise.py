"""Per-run statistics of a bound over fresh wind and noise realisations.

A criterion's bound is a worst case over (Π, U, D) of a noise quantile (order statistic of
S draws, :mod:`clearance.search.criteria`).  Two independent checks say what it means for a
single flight:

* **Class Monte Carlo** (:func:`run_statistics`): the validation sample of the criterion
  (uniform points of the class, each with a fresh turbulence realisation and S fresh noise
  realisations -- never the searches' seeds) gives ``N = n S`` independent runs.  For J_f:
  the number of runs whose max θ reaches J_th (false alarms), the estimated false-alarm
  probability per run with its two-sided 95 % Clopper-Pearson interval, and the fraction of
  runs above J_f itself.  For J_d: the runs whose max θ in the detection window stays below
  J_th (missed detections) and the fraction below J_d.  The bound compared is the one of the
  searches alone (the validation sample is itself part of the final bound).
* **Noise check at the worst case** (:func:`noise_check`): the worst point of (Π, U, D) is
  simulated again with M fresh noise realisations; the fraction of runs more critical than
  the bound estimates ``1 - F(bound)`` of the noise distribution there.  The bound claims to
  lie above the q-quantile with confidence c, so the fraction must not exceed ``1 - q`` beyond
  its interval (``consistent`` is False when the interval's lower end is above ``1 - q``).

Clopper-Pearson interval for k successes in N trials at level 1 - a:
``[B(a/2; k, N - k + 1), B(1 - a/2; k + 1, N - k)]`` with B the beta quantile (0 and 1 at
the ends), exact coverage >= 1 - a.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["clopper_pearson", "noise_check", "run_statistics"]


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided Clopper-Pearson interval of a binomial proportion (module docstring)."""
    from scipy.stats import beta

    k, n = int(k), int(n)
    if n <= 0:
        return (0.0, 1.0)
    a = 1.0 - float(level)
    lo = 0.0 if k == 0 else float(beta.ppf(a / 2.0, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a / 2.0, k + 1, n - k))
    return lo, hi


def _frac(k: int, n: int) -> dict[str, Any]:
    lo, hi = clopper_pearson(k, n)
    return {"count": int(k), "runs": int(n), "fraction": (k / n) if n else None,
            "ci95": [lo, hi]}


def run_statistics(seed_values: np.ndarray, bound: float, threshold: float,
                   sense: int) -> dict[str, Any]:
    """Per-run statistics of the validation runs of a criterion (module docstring).

    Parameters
    ----------
    seed_values : ndarray (n, S)
        The value of every run (max θ for J_f, max θ in the window for J_d).
    bound, threshold : float
        The criterion's bound (J_f or J_d) and the decision threshold J_th.
    sense : int
        +1 for J_f (larger is worse), -1 for J_d.

    Returns
    -------
    dict with ``runs``, ``beyond_threshold`` (false alarms or missed detections: count,
    fraction, ci95), ``beyond_bound`` (runs more critical than the bound: count, fraction,
    ci95), ``worst_run``.
    """
    v = np.asarray(seed_values, float).reshape(-1)
    v = v[np.isfinite(v)]
    n = int(v.size)
    if sense > 0:
        k_thr, k_b = int((v >= threshold).sum()), int((v > bound).sum())
        worst = float(v.max()) if n else None
    else:
        k_thr, k_b = int((v < threshold).sum()), int((v < bound).sum())
        worst = float(v.min()) if n else None
    return {"runs": n, "threshold": float(threshold), "bound": float(bound),
            "beyond_threshold": _frac(k_thr, n), "beyond_bound": _frac(k_b, n),
            "worst_run": worst}


def noise_check(criterion: Any, x: np.ndarray, bound: float, n_draws: int, seed: int,
                runner: Any, fdd: Any) -> dict[str, Any]:
    """Re-simulate the worst point ``x`` with ``n_draws`` fresh noise seeds (module docstring).

    Parameters
    ----------
    criterion : Criterion
    x : ndarray (n_var,)
        The worst case of the criterion.
    bound : float
        Its bound.
    n_draws, seed : int
        Number of fresh noise realisations and the seed they derive from (never a search's).
    runner : callable (batch, fdd) -> SimulationResult
    fdd : FddParams

    Returns
    -------
    dict with ``draws``, ``quantile``, ``confidence``, ``beyond_bound`` (count, fraction,
    ci95), ``expected_at_most`` (1 - q), ``consistent``, ``values_quantiles`` (5, 50, 95, 100 %).
    """
    from clearance.search.criteria import noise_seed_set

    seeds = noise_seed_set(np.random.SeedSequence([int(seed), 0x6E6F697365]), int(n_draws))
    batch = criterion.batch(np.asarray(x, float)[None, :], np.asarray(seeds, np.int64)[None, :])
    vals = criterion.scenario_values(runner(batch, fdd))
    k = int((vals > bound).sum()) if criterion.sense > 0 else int((vals < bound).sum())
    out = _frac(k, int(vals.size))
    q = criterion.quantile
    expected = (1.0 - q) if q is not None else None
    return {"draws": int(vals.size), "quantile": q, "confidence": criterion.confidence,
            "rank": int(criterion.rank), "beyond_bound": out, "expected_at_most": expected,
            "consistent": bool(expected is None or out["ci95"][0] <= expected),
            "values_quantiles": [float(np.quantile(vals, p)) for p in (0.05, 0.5, 0.95, 1.0)]}
