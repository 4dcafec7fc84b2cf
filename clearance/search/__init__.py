"""Worst-case search for the clearance criteria (docs/design.md §5, §6).

* :mod:`clearance.search.space` -- the search vector of a criterion and its scenarios;
* :mod:`clearance.search.criteria` -- J_f, J_d and ϑ_det as batch functions;
* :mod:`clearance.search.optimizers` -- differential evolution, DIRECT, pymoo GA/DE,
  multi-start with local refinement, gridding, Monte Carlo / Sobol sampling;
* :mod:`clearance.search.validation` -- independent Monte Carlo check of a bound;
* :mod:`clearance.search.stage` -- a search stage recorded incrementally in a results file;
* :mod:`clearance.search.parallel` -- batches across cores (joblib) or a Dask cluster.

Campaigns (what to search, with which budgets) are in :mod:`clearance.campaign`.
"""

from clearance.search.criteria import Criterion, CriterionEvaluator
from clearance.search.optimizers import METHODS, FunctionProblem, run_search
from clearance.search.space import FaultCase, SearchSpace, SpaceSpec

__all__ = [
    "METHODS",
    "Criterion",
    "CriterionEvaluator",
    "FaultCase",
    "FunctionProblem",
    "SearchSpace",
    "SpaceSpec",
    "run_search",
]
