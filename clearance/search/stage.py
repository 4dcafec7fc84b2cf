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

Resume: given the rows of an interrupted run, the method is run again from the start with the
same seed; the first ``n_committed`` requested points must be exactly the stored ones (checked
byte for byte) and take their stored values without simulation, so the method follows the
same path and the stage ends with the same evaluated points and the same best.  Rows beyond
``n_committed`` (a batch whose append was cut by a kill) are dropped and recomputed.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from clearance.errors import StorageError
from clearance.search.criteria import Criterion

__all__ = ["RecordedProblem", "row_dtype", "stage_best", "stage_rows"]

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
    """

    def __init__(self, criterion: Criterion, evaluator: Any, rf: Any, group: str, *,
                 attrs: dict[str, Any] | None = None, progress: Any = None):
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
        self.dtype = row_dtype(sp.n_var, len(criterion.noise_seeds))
        self.calls = 0
        self.n_requested = 0
        self.n_simulated = 0
        self.cache: dict[bytes, np.void] = {}
        self.t0 = time.perf_counter()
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
        returns the summary."""
        rows = stage_rows(self.rf, self.group)
        if rows is None:
            rows = np.zeros(0, self.dtype)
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
        self.rf.write_attrs(self.group, summary)
        self.rf.flush()
        return summary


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
