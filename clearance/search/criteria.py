"""Clearance criteria as batch functions (paper eq. 15, 16, 21; DESIGN §5).

Per scenario (functions of a :class:`~clearance.simulation.result.SimulationResult`, or of
anything with the same arrays):

* :func:`false_alarm_values` -- max θ over the whole run of a fault-free scenario (eq. 15);
* :func:`detection_values` -- max θ over [t_f, t_f + t_detec] of a faulty one (eq. 16);
* :func:`detection_time_values` -- (t_id − t_f)/t_detec (eq. 21), a missed identification
  counted as the finite penalty ``missed_penalty`` (> 1: a violation), never NaN;
* :func:`frequency_error_values` -- 0 when the OFC is identified after t_f in the bin that
  contains its frequency, 1 otherwise (wrong bin, missed, false identification, diverged).

A run that diverged (a state became non-finite) is given the value that is worst for the
criterion (``diverged_theta`` for J_f, 0 for J_d, ``missed_penalty`` for ϑ_det) and is counted,
so that a broken simulation can never make a bound look better.

Sensor noise makes θ random.  A :class:`Criterion` evaluates every candidate with the same
fixed, finite set of noise seeds and keeps the worst (max for the sup criteria J_f and ϑ_det,
min for the inf criterion J_d): the objective is a deterministic function of the candidate.

Optimizers minimise: the objective of a candidate is ``F = -sense * value`` with ``sense = +1``
for a sup criterion and ``-1`` for an inf criterion.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from clearance.search.space import SearchSpace

__all__ = [
    "CRITERION_KINDS",
    "Criterion",
    "CriterionEvaluator",
    "Evaluation",
    "detection_time_values",
    "detection_values",
    "false_alarm_values",
    "frequency_error_values",
]

#: Kinds of criteria: eq. (15), eq. (16), eq. (21).
CRITERION_KINDS = ("false_alarm", "detection", "detection_time", "frequency_error")
#: Default value of ϑ for a missed identification (a violation: > 1).
MISSED_PENALTY = 10.0
#: Default value of max θ given to a diverged fault-free run.
DIVERGED_THETA = 1.0e3


def false_alarm_values(res: Any, diverged_theta: float = DIVERGED_THETA) -> np.ndarray:
    """max_t θ(t) of each (fault-free) scenario, eq. (15); diverged runs: ``diverged_theta``."""
    v = np.asarray(res.max_theta, float)
    bad = np.asarray(res.diverged, bool) | ~np.isfinite(v)
    return np.where(bad, float(diverged_theta), v)


def detection_values(res: Any) -> np.ndarray:
    """max of θ over [t_f, t_f + t_detec] of each faulty scenario, eq. (16).

    A diverged run (or one without a window) counts as 0: no detection.
    """
    v = np.asarray(res.max_theta_window, float)
    bad = np.asarray(res.diverged, bool) | ~np.isfinite(v)
    return np.where(bad, 0.0, v)


def detection_time_values(res: Any, missed_penalty: float = MISSED_PENALTY) -> np.ndarray:
    """(t_id − t_f)/t_detec of each faulty scenario, eq. (21); a missed identification, a false
    identification (t_id < t_f: the bank stopped before the fault, never a negative ϑ) or a
    diverged run counts as ``missed_penalty``: finite, and a violation when > 1."""
    v = np.asarray(res.theta_det, float)
    with np.errstate(invalid="ignore"):
        false_id = np.isfinite(v) & (v < 0.0)
    bad = np.asarray(res.diverged, bool) | ~np.isfinite(v) | false_id
    return np.where(bad, float(missed_penalty), v)


def frequency_error_values(res: Any) -> np.ndarray:
    """Frequency error of each faulty scenario: 0.0 when ``frequency_correct`` (identified after
    t_f in a bin containing the true frequency, edges of the eq. 19 grid), 1.0 otherwise -- a
    wrong bin, a missed or false identification or a diverged run.  A sup criterion: its bound
    over the class is 1 as soon as one scenario is named wrongly."""
    ok = np.asarray(res.frequency_correct, bool) & ~np.asarray(res.diverged, bool)
    return np.where(ok, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Criterion:
    """A clearance criterion over a search space.

    Attributes
    ----------
    name : ``"J_f"``, ``"J_d"`` or ``"theta_det/<case>"``.
    kind : one of :data:`CRITERION_KINDS`.
    space : the :class:`SearchSpace` of its scenarios.
    noise_seeds : sensor-noise seeds of every candidate (the worst is kept).
    missed_penalty, diverged_theta : see the module docstring.
    """

    name: str
    kind: str
    space: SearchSpace
    noise_seeds: tuple[int, ...]
    missed_penalty: float = MISSED_PENALTY
    diverged_theta: float = DIVERGED_THETA

    def __post_init__(self) -> None:
        if self.kind not in CRITERION_KINDS:
            raise ValueError(f"unknown criterion kind {self.kind!r}")
        if not self.noise_seeds:
            raise ValueError("a criterion needs at least one noise seed")
        if (self.kind == "false_alarm") == self.space.faulty:
            what = "faulty" if self.space.faulty else "fault-free"
            raise ValueError(f"{self.kind} criterion on a {what} space")

    @property
    def sense(self) -> int:
        """+1: the bound is a sup (J_f, ϑ_det); -1: an inf (J_d)."""
        return -1 if self.kind == "detection" else 1

    @property
    def label(self) -> str:
        return {"false_alarm": "false-alarm bound J_f (eq. 15)",
                "detection": "detection bound J_d (eq. 16)",
                "detection_time": "normalised detection time ϑ_det (eq. 21)",
                "frequency_error": "frequency error (1: not named in the OFC's bin)"}[self.kind]

    def scenario_values(self, res: Any) -> np.ndarray:
        """Value of each simulated scenario (B,)."""
        if self.kind == "false_alarm":
            return false_alarm_values(res, self.diverged_theta)
        if self.kind == "detection":
            return detection_values(res)
        if self.kind == "frequency_error":
            return frequency_error_values(res)
        return detection_time_values(res, self.missed_penalty)

    def reduce(self, seed_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Worst over the noise seeds: (values (n,), index of the worst seed (n,))."""
        sv = np.asarray(seed_values, float)
        idx = np.argmax(sv, axis=1) if self.sense > 0 else np.argmin(sv, axis=1)
        return sv[np.arange(sv.shape[0]), idx], idx

    def objective(self, values: np.ndarray) -> np.ndarray:
        """Minimisation objective F = -sense * value."""
        return -self.sense * np.asarray(values, float)

    def value_of(self, objective: np.ndarray) -> np.ndarray:
        return -self.sense * np.asarray(objective, float)

    def worse(self, a: float, b: float) -> bool:
        """Whether value ``a`` is strictly worse (more critical) than ``b``."""
        return a > b if self.sense > 0 else a < b

    @property
    def infeasible_objective(self) -> float:
        """An objective worse than that of any feasible point (for penalty-based methods):
        J_f and ϑ_det values are >= 0 (F <= 0); J_d values are below ``diverged_theta``."""
        return 0.0 if self.sense > 0 else float(self.diverged_theta)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Values of n candidates: ``values`` (n,), ``seed_values`` (n, S), ``worst_seed`` (n,),
    ``diverged`` (n,) count of diverged runs among the S, and the raw arrays of the worst
    seed's run (``theta_det``, ``t_identify_s``, ``t_fault_s``, ``t_detec_s``, ``identified``)."""

    values: np.ndarray
    seed_values: np.ndarray
    worst_seed: np.ndarray
    diverged: np.ndarray
    extra: dict[str, np.ndarray]
    valid: np.ndarray | None = None  # False: the flight point could not be trimmed

    @property
    def ok(self) -> np.ndarray:
        return np.ones(self.values.shape[0], bool) if self.valid is None else self.valid


class CriterionEvaluator:
    """Evaluates candidates of a criterion: one batched simulation of all candidates × noise
    seeds per call (through a :class:`~clearance.search.parallel.BatchRunner`)."""

    def __init__(self, criterion: Criterion, plant: Any, fdd: Any, runner: Any):
        self.criterion = criterion
        self.plant = plant
        self.fdd = fdd
        self.runner = runner

    def __call__(self, X: np.ndarray) -> Evaluation:
        """Values of the candidates ``X`` (n, n_var), all inside Π.

        A flight point inside Π that cannot be trimmed (should not happen with a consistent
        plant) is not simulated: ``valid`` is False there and its values are NaN.
        """
        from clearance.errors import FlightPointError

        c = self.criterion
        X = c.space.check(X)
        n, S = X.shape[0], len(c.noise_seeds)
        if n == 0:
            z = np.zeros(0)
            return Evaluation(z, np.zeros((0, S)), np.zeros(0, np.int64), np.zeros(0, np.int64),
                              {})
        try:
            return self._evaluate(X)
        except FlightPointError:
            valid = trimmable(c.space.decode(X), self.plant)
            if valid.all():
                raise
        sub = self._evaluate(X[valid]) if valid.any() else None
        values = np.full(n, np.nan)
        sv = np.full((n, S), np.nan)
        worst = np.full(n, -1, np.int64)
        div = np.zeros(n, np.int64)
        extra: dict[str, np.ndarray] = {}
        if sub is not None:
            values[valid], sv[valid], worst[valid], div[valid] = (sub.values, sub.seed_values,
                                                                  sub.worst_seed, sub.diverged)
            for k, v in sub.extra.items():
                full = np.zeros(n, v.dtype) if v.dtype.kind in "biu" else np.full(n, np.nan)
                full[valid] = v
                extra[k] = full
        return Evaluation(values, sv, worst, div, extra, valid)

    def _evaluate(self, X: np.ndarray) -> Evaluation:
        c = self.criterion
        n, S = X.shape[0], len(c.noise_seeds)
        batch = SearchSpace.with_noise(c.space.decode(X), c.noise_seeds)
        out = self.runner(batch, self.fdd)
        sv = c.scenario_values(out).reshape(n, S)
        values, worst = c.reduce(sv)
        div = np.asarray(out.diverged, bool).reshape(n, S).sum(axis=1)
        rows = np.arange(n) * S + worst
        extra = {k: np.asarray(getattr(out, k))[rows] for k in
                 ("max_theta", "theta_det", "t_identify_s", "t_fault_s", "t_detec_s",
                  "identified", "frequency_correct", "false_identification")
                 if hasattr(out, k)}
        return Evaluation(values, sv, worst.astype(np.int64), div.astype(np.int64), extra)


def trimmable(batch: Any, plant: Any) -> np.ndarray:
    """Which flight points of a batch can be trimmed (one trim per point), (B,) bool."""
    from clearance.errors import FlightPointError
    from clearance.models.aircraft import trim

    ok = np.ones(batch.size, bool)
    for i in range(batch.size):
        try:
            trim(plant.aircraft, plant.envelope, batch.vcas_kt[i:i + 1], batch.altitude_ft[i:i + 1],
                 batch.mass_kg[i:i + 1], batch.xcg_frac_mac[i:i + 1])
        except FlightPointError:
            ok[i] = False
    return ok


def noise_seed_set(seed_sequence: Any, n: int) -> tuple[int, ...]:
    """``n`` scenario seeds (non-negative int63) from a ``numpy.random.SeedSequence``."""
    words = seed_sequence.generate_state(n, dtype=np.uint64)
    return tuple(int(w >> np.uint64(1)) for w in words)


def as_tuple(seq: Sequence[int]) -> tuple[int, ...]:
    return tuple(int(s) for s in seq)
