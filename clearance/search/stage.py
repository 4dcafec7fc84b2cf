"""A search stage recorded in a results file: every evaluated point, incrementally.

:class:`RecordedProblem` is the batch problem (see :mod:`clearance.search.optimizers`) that the
methods of a campaign see.  Each ``evaluate(X)`` call is one *generation*:

1. the envelope margin of every point (no simulation for a point outside Π: it gets the
   criterion's penalty objective);
2. the feasible points not seen before are simulated in one batch (× the noise seeds);
3. one row per point is appended to ``<group>/evaluations`` (a structured dataset, flushed),
   and the group attribute ``n_committed`` is updated.

Rows (:func:`row_dtype`): ``generation``, ``x`` (n_var,), ``value`` (the criterion value, worst
over the noise seeds; NaN only for a point outside Π, which is never simulated),
``objective`` (minimised), ``margin`` (envelope constraint, <= 0 inside), ``feasible``,
``simulated`` (0 for a repeated point, whose value is taken from the first occurrence),
``diverged`` (diverged runs among the noise seeds), ``worst_seed`` (index into the
criterion's noise seeds; -1 outside Π, -2 for a point inside Π that could not be trimmed),
``seed_values`` (value per noise seed).

Integrity (:func:`check_stage`): a stage is marked complete only if its rows are what its
method and budget imply -- every requested point committed, the number of points and of
generations its budget gives (exactly for the samplers, the validation and a re-evaluation --
method ``"reevaluation"``, whose options hold ``samples``, the points it took -- at most for
the optimizers), distinct points where the method draws them (a sampler, an initial
population, a re-evaluation), stored envelope margins equal to the margins recomputed from x,
and a share of points outside Π that the space explains (none in a validation sample or a
re-evaluation; for a uniform sampler within 6 σ of the share of an independent uniform
sample).  That a re-evaluation holds exactly the best candidates of its source stage is
checked by ``clearance verify`` (:mod:`clearance.verify`).  The check runs when the stage is written
(:meth:`RecordedProblem.finish` refuses to mark it complete) and again on ``--resume`` and in
``clearance verify``.  Appending a batch with its ``n_committed`` counter and writing the
summary run with SIGINT / SIGTERM deferred (:mod:`clearance.interrupts`).

Resume: given the rows of an interrupted run, the method is run again from the start with the
same seed; the first ``n_committed`` requested points must be exactly the stored ones (checked
byte for byte) and take their stored values without simulation, so the method follows the
same path and the stage ends with the same evaluated points and the same best.  Rows beyond
``n_committed`` (a batch whose append was cut by a kill) are dropped and recomputed.
"""

from __future__ import annotations

import json
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from clearance.errors import StorageError
from clearance.interrupts import deferred_signals
from clearance.search.criteria import Criterion

__all__ = ["RecordedProblem", "check_stage", "row_dtype", "stage_best", "stage_rows"]

STATUS_PARTIAL = "partial"
STATUS_COMPLETE = "complete"


def row_dtype(n_var: int, n_seeds: int) -> np.dtype:
    """Row of the ``evaluations`` dataset of a stage (see the module docstring)."""
    return np.dtype([
        ("generation", "<i8"), ("x", "<f8", (n_var,)), ("value", "<f8"), ("objective", "<f8"),
        ("margin", "<f8"), ("feasible", "u1"), ("simulated", "u1"), ("diverged", "<i8"),
        ("worst_seed", "<i8"), ("seed_values", "<f8", (n_seeds,)),
    ])


def stage_rows(rf: Any, group: str) -> np.ndarray | None:
    """The committed rows of a stage, or None when it has none."""
    if not rf.has(f"{group}/evaluations"):
        return None
    rows = rf.read_array(group, "evaluations")
    n = int(rf.read_attrs(group).get("n_committed", len(rows)))
    return rows[:n]


def stage_best(rows: np.ndarray, criterion: Criterion) -> int | None:
    """Index of the worst-case (best for the search) feasible row, first one on ties."""
    ok = np.flatnonzero(rows["feasible"] == 1)
    if ok.size == 0:
        return None
    return int(ok[np.argmin(rows["objective"][ok])])


class RecordedProblem:
    """Batch problem of one stage, recording into ``rf`` at ``group`` (see module docstring).

    Parameters
    ----------
    criterion, evaluator
        The criterion and its :class:`~clearance.search.criteria.CriterionEvaluator`.
    rf, group
        Open results file and the stage's group (e.g. ``stages/J_f/de``).
    attrs
        Attributes written when the stage starts (method, options, seed, ...).
    progress
        Object with ``update(n)`` (points done), or None.
    box
        ``(xl, xu)``, the search's own bounds inside the criterion's box (each (n_var,);
        a ``[search.NAME]`` table's ``bounds``), or None: the criterion's box.
    """

    def __init__(self, criterion: Criterion, evaluator: Any, rf: Any, group: str, *,
                 attrs: dict[str, Any] | None = None, progress: Any = None,
                 box: tuple[np.ndarray, np.ndarray] | None = None):
        self.criterion = criterion
        self.space = criterion.space
        self.evaluator = evaluator
        self.rf = rf
        self.group = group
        self.progress = progress
        sp = self.space
        self.n_var = sp.n_var
        self.names = list(sp.names)
        self.xl, self.xu, self.integrality = sp.xl, sp.xu, sp.integrality
        if box is not None:
            xl, xu = (np.asarray(b, float) for b in box)
            if not ((sp.xl <= xl) & (xl <= xu) & (xu <= sp.xu)).all():
                raise ValueError("a search's box must lie inside the criterion's")
            self.xl, self.xu = xl, xu
        self.dtype = row_dtype(sp.n_var, len(criterion.noise_seeds))
        self.calls = 0
        self.n_requested = 0
        self.n_simulated = 0
        self.cache: dict[bytes, np.void] = {}
        self.t0 = time.perf_counter()
        with deferred_signals():
            self._open(attrs)

    def _open(self, attrs: dict[str, Any] | None) -> None:
        rf, group, criterion = self.rf, self.group, self.criterion
        stored = None
        if rf.has(f"{group}/evaluations"):
            have = rf.read_attrs(group)
            if have.get("status") == STATUS_COMPLETE:
                raise StorageError(f"{rf.path}: stage {group} is complete already")
            n = int(have.get("n_committed", 0))
            rf.truncate_rows(group, "evaluations", n)
            stored = rf.read_array(group, "evaluations")[:n]
            if stored.dtype != self.dtype:
                raise StorageError(f"{rf.path}: stage {group} holds rows of another layout; "
                                   "it was written by another campaign")
        self.stored = stored if stored is not None else np.zeros(0, self.dtype)
        for r in self.stored:
            self.cache.setdefault(r["x"].tobytes(), r)
        a = {"status": STATUS_PARTIAL, "criterion": criterion.name,
             "variables": self.names or ["-"]}
        a.update(attrs or {})
        if not rf.has(f"{group}/evaluations"):
            a["n_committed"] = 0
        rf.write_attrs(group, a)
        rf.flush()

    # -- batch problem interface ---------------------------------------------------------

    def constraint(self, X: np.ndarray) -> np.ndarray:
        return self.space.margin(X)

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        X = self.space.check(np.atleast_2d(X))
        n = X.shape[0]
        G = self.space.margin(X)
        c = self.criterion
        gen = self.calls
        self.calls += 1
        rows = np.zeros(n, self.dtype)
        keys = [X[i].tobytes() for i in range(n)]
        n_stored = len(self.stored)
        for i in range(n):
            pos = self.n_requested + i
            if pos < n_stored and self.stored["x"][pos].tobytes() != keys[i]:
                raise StorageError(
                    f"{self.rf.path}: resuming stage {self.group}: point {pos} differs from the "
                    "stored one, the search did not replay the interrupted run (results of "
                    "another version?); start again with --overwrite")
        todo, seen = [], set()
        for i in range(n):
            if G[i] <= 0.0 and keys[i] not in self.cache and keys[i] not in seen:
                todo.append(i)
                seen.add(keys[i])
        if todo:
            ev = self.evaluator(X[todo])
            ok = ev.ok
            for k, i in enumerate(todo):
                r = np.zeros((), self.dtype)
                r["x"] = X[i]
                r["margin"] = G[i]
                if ok[k]:
                    r["value"] = ev.values[k]
                    r["objective"] = c.objective(ev.values[k])
                    r["feasible"] = 1
                    r["simulated"] = 1
                    r["diverged"] = ev.diverged[k]
                    r["worst_seed"] = ev.worst_seed[k]
                    r["seed_values"] = ev.seed_values[k]
                else:  # inside the box, but no trim: not simulated, penalised
                    r["value"] = np.nan
                    r["objective"] = c.infeasible_objective + 1e-6
                    r["feasible"] = 0
                    r["worst_seed"] = -2
                    r["seed_values"] = np.nan
                self.cache[keys[i]] = r
            self.n_simulated += int(ok.sum())
        first = set(todo)
        for i in range(n):
            if G[i] <= 0.0:
                rows[i] = self.cache[keys[i]]
                rows["simulated"][i] = 1 if i in first and rows["feasible"][i] else 0
            else:
                rows["x"][i] = X[i]
                rows["value"][i] = np.nan
                rows["objective"][i] = c.infeasible_objective + G[i]
                rows["feasible"][i] = 0
                rows["simulated"][i] = 0
                rows["worst_seed"][i] = -1
                rows["seed_values"][i] = np.nan
            rows["margin"][i] = G[i]
            rows["generation"][i] = gen
        # replayed rows keep their stored values (bit for bit the same objective)
        for i in range(n):
            pos = self.n_requested + i
            if pos < n_stored:
                rows[i] = self.stored[pos]
        new = np.arange(n) + self.n_requested >= n_stored
        if new.any():
            with deferred_signals():
                total = self.rf.append_rows(self.group, "evaluations", rows[new])
                self.rf.write_attrs(self.group, {"n_committed": int(total)})
                self.rf.flush()
        self.n_requested += n
        if self.progress is not None:
            self.progress.update(n)
        return rows["objective"].copy()

    # -- end of the stage ----------------------------------------------------------------

    def finish(self, outcome: Any = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write the convergence history and the stage's summary attributes (status complete);
        returns the summary.

        Raises
        ------
        StorageError
            When the stage's rows are not what its method and budget imply
            (:func:`check_stage`): the stage stays partial.
        """
        rows = stage_rows(self.rf, self.group)
        if rows is None:
            rows = np.zeros(0, self.dtype)
        have = self.rf.read_attrs(self.group)
        problems = []
        if len(rows) != self.n_requested:
            problems.append(f"{len(rows)} points committed, the method requested "
                            f"{self.n_requested}")
        if outcome is not None and int(getattr(outcome, "calls", -1)) != self.calls:
            problems.append(f"the method reports {outcome.calls} evaluation calls, the stage "
                            f"received {self.calls}")
        problems += check_stage(rows, str(have.get("method", "")), stage_options(have),
                                self.criterion.space)
        if problems:  # never marked complete; emptied, so that --resume computes it afresh
            with deferred_signals():
                self.rf.truncate_rows(self.group, "evaluations", 0)
                self.rf.write_attrs(self.group, {"status": STATUS_PARTIAL, "n_committed": 0})
                self.rf.flush()
            raise StorageError(f"{self.rf.path}: stage {self.group} is NOT complete: "
                               + "; ".join(problems) + " (its rows were dropped; --resume "
                               "runs it again)")
        hist = convergence_history(rows)
        self.rf.write_array(self.group, "history", hist, replace=True)
        best = stage_best(rows, self.criterion)
        summary: dict[str, Any] = {
            "status": STATUS_COMPLETE,
            "n_evaluations": int(len(rows)),
            "n_simulated": int(rows["simulated"].sum()) if len(rows) else 0,
            "n_infeasible": int((rows["feasible"] == 0).sum()) if len(rows) else 0,
            "n_diverged": int(rows["diverged"].sum()) if len(rows) else 0,
            "n_untrimmable": int((rows["worst_seed"] == -2).sum()) if len(rows) else 0,
            "n_generations": int(hist.shape[0]),
            **_missed_counts(rows, self.criterion),
            "elapsed_s": float(time.perf_counter() - self.t0),
        }
        if best is not None:
            r = rows[best]
            summary.update({"best_index": best, "best_value": float(r["value"]),
                            "best_objective": float(r["objective"]),
                            "best_x": np.asarray(r["x"], float),
                            "best_worst_seed": int(r["worst_seed"])})
        else:
            summary["best_index"] = -1
        if outcome is not None:
            summary["message"] = str(outcome.message)
        if extra:
            summary.update(extra)
        with deferred_signals():
            self.rf.write_attrs(self.group, summary)
            self.rf.flush()
        return summary


def _missed_counts(rows: np.ndarray, criterion: Criterion) -> dict[str, int]:
    """ϑ_det stages: candidates whose worst run was not identified within the run
    (``n_missed``, value = the penalty, diverged runs aside) and such runs among all noise
    seeds (``n_missed_runs``); other criteria: nothing."""
    if criterion.kind != "detection_time" or len(rows) == 0:
        return {}
    ok = (rows["feasible"] == 1) & (rows["simulated"] == 1)
    pen = float(criterion.missed_penalty)
    sv = np.asarray(rows["seed_values"], float).reshape(len(rows), -1)[ok]
    runs = int((sv == pen).sum()) - int(rows["diverged"][ok].sum())
    cand = int(((rows["value"][ok] == pen) & (rows["diverged"][ok] < sv.shape[1])).sum())
    return {"n_missed": cand, "n_missed_runs": max(runs, 0)}


def convergence_history(rows: np.ndarray) -> np.ndarray:
    """Best-so-far per generation: rows (generation, evaluations so far, best objective,
    best value) over the feasible points (NaN before the first feasible one)."""
    dt = np.dtype([("generation", "<i8"), ("evaluations", "<i8"), ("best_objective", "<f8"),
                   ("best_value", "<f8")])
    if len(rows) == 0:
        return np.zeros(0, dt)
    gens = np.unique(rows["generation"])
    out = np.zeros(gens.size, dt)
    best_f, best_v = np.inf, np.nan
    for k, g in enumerate(gens):
        sel = rows[rows["generation"] == g]
        ok = sel["feasible"] == 1
        if ok.any():
            i = int(np.argmin(np.where(ok, sel["objective"], np.inf)))
            if sel["objective"][i] < best_f:
                best_f, best_v = float(sel["objective"][i]), float(sel["value"][i])
        out[k] = (g, int((rows["generation"] <= g).sum()), best_f if np.isfinite(best_f)
                  else np.nan, best_v)
    return out


def options_json(options: dict[str, Any]) -> str:
    """Options of a stage as JSON text (stored as an attribute)."""
    return json.dumps(options, sort_keys=True)


# ----------------------------------------------------------------------------- integrity


def stage_options(attrs: dict[str, Any]) -> dict[str, Any]:
    """The method options of a stage from its attributes (``options_json``; a validation
    stage: ``samples``)."""
    if attrs.get("method") == "validation":
        return {"samples": int(attrs.get("samples", -1))}
    try:
        return dict(json.loads(attrs.get("options_json", "{}")))
    except (TypeError, ValueError):
        return {}


#: Samplers whose points are uniform in the box (their share outside Π is predictable).
_UNIFORM = ("montecarlo", "validation")


def search_bounds(space: Any, options: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The bounds ``(xl, xu)`` (each (n_var,)) a stage searched: the space's box, narrowed by
    the ``bounds`` of its options (variable -> ``[lo, hi]``, a ``[search.NAME]`` table's
    box of its own, as the campaign stores it in ``options_json``)."""
    xl, xu = np.array(space.xl, float), np.array(space.xu, float)
    for name, (lo, hi) in (options.get("bounds") or {}).items():
        j = list(space.names).index(name)
        xl[j], xu[j] = float(lo), float(hi)
    return xl, xu


def _envelope_share(space: Any, n: int = 4096, box: tuple[np.ndarray, np.ndarray] | None = None
                    ) -> float:
    """Share of uniformly drawn points of the box (``box``: the stage's own bounds, default
    the space's) outside Π (fixed seed: reproducible)."""
    from clearance.search.optimizers import _from_unit

    xl, xu = box if box is not None else (space.xl, space.xu)
    b = SimpleNamespace(xl=xl, xu=xu, integrality=space.integrality)
    U = np.random.default_rng(np.random.SeedSequence([13, space.n_var])).random((n, space.n_var))
    return float((space.margin(_from_unit(b, U)) > 0.0).mean())


#: Stage methods of the campaign layer (not optimizers): the uniform validation sample and
#: the re-evaluation of a stage's best candidates; both store ``samples``, their row count.
_OWN_METHODS = ("validation", "reevaluation", "known")


def _n_distinct(X: np.ndarray) -> int:
    return len({r.tobytes() for r in np.ascontiguousarray(X)})


def check_stage(rows: np.ndarray, method: str, options: dict[str, Any], space: Any
                ) -> list[str]:
    """What is wrong with the committed rows of a stage (empty: the stage is whole).

    Parameters
    ----------
    rows
        The committed rows (:func:`row_dtype`), shape (n,).
    method, options
        The stage's method (a :data:`~clearance.search.optimizers.METHODS` entry or
        ``"validation"``) and its options as stored.
    space
        The criterion's :class:`~clearance.search.space.SearchSpace`.

    Returns
    -------
    list of str
        One text per problem (see the module docstring for the checks).
    """
    from clearance.search.optimizers import METHOD_OPTIONS, grid_size, options_with_defaults

    out: list[str] = []
    n = int(len(rows))
    if n == 0:
        return ["no point evaluated"]
    if method not in _OWN_METHODS and method not in METHOD_OPTIONS:
        return [f"unknown method {method!r}"]
    o = options if method in _OWN_METHODS else options_with_defaults(method, options)
    gens = np.asarray(rows["generation"], np.int64)
    if gens[0] != 0 or np.any(np.diff(gens) < 0) or np.any(np.diff(gens) > 1):
        out.append("generations are not numbered 0, 1, 2, ... in order")
    X = np.ascontiguousarray(np.asarray(rows["x"], float).reshape(n, -1))
    if X.shape[1] != space.n_var:
        return out + [f"rows of {X.shape[1]} variables, the space has {space.n_var}"]
    G = space.margin(X)
    out += _point_problems(rows, X, G, space)
    box = search_bounds(space, options) if options.get("bounds") else None
    if box is not None:  # a search with a box of its own stores only points inside it
        outside = ((X < box[0]) | (X > box[1])).any(axis=1)
        if outside.any():
            out.append(f"row {int(np.flatnonzero(outside)[0])} lies outside the search's own "
                       "box (its bounds)")
    out += _budget_problems(method, o, n, gens, space, grid_size)
    if method == "known" and "points" in o:  # the known worst cases it was given, in order
        P = np.asarray(o["points"], float).reshape(-1, space.n_var)
        if P.shape != X.shape or not np.array_equal(P, X):
            out.append("the stored points are not the known cases of its options")
    out += _distinct_problems(method, X, gens, space)
    out += _envelope_share_problems(method, G, n, space, box)
    return out


def _point_problems(rows: np.ndarray, X: np.ndarray, G: np.ndarray, space: Any) -> list[str]:
    """The stored points against the space: inside the box, integers, the stored envelope
    margins ``G``, feasibility, values and worst noise seeds."""
    out: list[str] = []
    inside = np.all((X >= space.xl) & (X <= space.xu), axis=1)
    if not inside.all():
        out.append(f"{int((~inside).sum())} points outside the search box")
    ints = space.integrality
    if ints.any() and not np.array_equal(X[:, ints], np.round(X[:, ints])):
        out.append("integer variables hold non-integer values")
    if not np.array_equal(G, np.asarray(rows["margin"], float)):
        out.append("stored envelope margins differ from the margins of the stored points")
    feas = np.asarray(rows["feasible"]) == 1
    if np.any(feas & (G > 0.0)):
        out.append("points outside the envelope marked feasible")
    vals = np.asarray(rows["value"], float)
    if not np.isfinite(vals[feas]).all():
        out.append("feasible points without a finite value")
    if np.any(feas & (np.asarray(rows["worst_seed"]) < 0)):
        out.append("feasible points without a worst noise seed")
    if not feas.any():
        out.append("no feasible point")
    return out


def _budget_problems(method: str, o: dict[str, Any], n: int, gens: np.ndarray, space: Any,
                     grid_size: Any) -> list[str]:
    """The number of points and generations against the method's budget ``o``."""
    out: list[str] = []
    n_gen = int(gens.max()) + 1
    exact = None
    most = None
    if method == "grid":
        exact = grid_size(space, int(o["levels"]), o["variables"])
    elif method == "montecarlo":
        exact = int(o["samples"])
    elif method in _OWN_METHODS:
        exact = int(o["samples"])
    elif method in ("differential_evolution", "pymoo_ga", "pymoo_de"):
        from clearance.search.optimizers import expected_evaluations

        most = expected_evaluations(method, o, space)  # a DE's compass search included
        n_most = int(o["generations"]) + 1
        if method == "differential_evolution" and int(o["refine"]) > 0:
            n_most += int(o["refine_iterations"])  # at most one call per poll iteration
        if method != "differential_evolution" and n_gen != int(o["generations"]) + 1:
            out.append(f"{n_gen} generations, the budget gives {int(o['generations']) + 1}")
        if n_gen > n_most:
            out.append(f"{n_gen} generations, more than the budget's {n_most}")
    elif method == "multistart":
        from clearance.search.optimizers import expected_evaluations

        most = expected_evaluations(method, o, space)
        if int((gens == 0).sum()) != int(o["starts"]):
            out.append(f"{int((gens == 0).sum())} starting points, the budget gives "
                       f"{int(o['starts'])}")
    elif method == "direct":
        most = int(o["evaluations"]) + 2 * space.n_var + 1  # scipy's last division overshoots
    if exact is not None and n != exact:
        out.append(f"{n} points, the budget gives {exact}")
    if most is not None and n > most:
        out.append(f"{n} points, more than the budget's {most}")
    return out


def _distinct_problems(method: str, X: np.ndarray, gens: np.ndarray, space: Any) -> list[str]:
    """Repeated points where the method draws distinct ones (samplers, initial populations)."""
    out: list[str] = []
    n = X.shape[0]
    continuous = bool((~space.integrality & (space.xu > space.xl)).any())
    if method in ("grid", "reevaluation", "known") or (continuous and method in _UNIFORM):
        k = _n_distinct(X)
        if k != n:
            out.append(f"only {k} distinct points among {n} (a sampler must not repeat)")
    elif continuous and method in ("differential_evolution", "pymoo_ga", "pymoo_de",
                                   "multistart"):
        first = X[gens == 0]
        k = _n_distinct(first)
        if k != first.shape[0]:
            out.append(f"only {k} distinct points in the initial population of "
                       f"{first.shape[0]}")
    return out


def _envelope_share_problems(method: str, G: np.ndarray, n: int, space: Any,
                             box: tuple[np.ndarray, np.ndarray] | None = None) -> list[str]:
    """The share of points outside Π (margins ``G``) against what the method draws there
    (in ``box``, the stage's own bounds, when it has them)."""
    out: list[str] = []
    n_out = int((G > 0.0).sum())
    if method in _OWN_METHODS and n_out:
        out.append(f"{n_out} {method} points outside the envelope (it draws inside only)")
    elif method == "montecarlo" and n >= 16:
        p = _envelope_share(space, box=box)
        sd = np.sqrt(max(p * (1.0 - p), 1.0 / n) / n)
        if abs(n_out / n - p) > 6.0 * sd + 0.02:
            out.append(f"{n_out} of {n} points outside the envelope ({n_out / n:.1%}); a "
                       f"uniform sample of the box has {p:.1%} there")
    return out


def stage_problems(rf: Any, group: str, space: Any) -> list[str]:
    """:func:`check_stage` of a stored stage (its committed rows and stored attributes)."""
    a = rf.read_attrs(group) if rf.has(group) else {}
    rows = stage_rows(rf, group)
    if rows is None:
        return ["no evaluations dataset"]
    out = check_stage(rows, str(a.get("method", "")), stage_options(a), space)
    if a.get("status") == STATUS_COMPLETE and int(a.get("n_evaluations", len(rows))) != len(rows):
        out.append(f"summary says {a.get('n_evaluations')} points, {len(rows)} stored")
    return out


def recheck_on_resume(rf: Any, group: str, space: Any, say: Any = None) -> dict[str, Any]:
    """The attributes of a stage about to be resumed; a stage marked complete whose rows fail
    :func:`check_stage` is reset to an empty partial stage (loudly), so that it runs again."""
    a = rf.read_attrs(group) if rf.has(group) else {}
    if a.get("status") != STATUS_COMPLETE:
        return a
    problems = stage_problems(rf, group, space)
    if not problems:
        return a
    if say is not None:
        say(f"WARNING: stage {group} was marked complete but is not ({'; '.join(problems)}): "
            "it runs again")
    with deferred_signals():
        if rf.has(f"{group}/evaluations"):
            rf.truncate_rows(group, "evaluations", 0)
        rf.write_attrs(group, {"status": STATUS_PARTIAL, "n_committed": 0})
        rf.flush()
    return rf.read_attrs(group)
