"""Clearance criteria as batch functions (paper eq. 15, 16, 21; docs/design.md §5).

Per scenario (functions of a :class:`~clearance.simulation.result.SimulationResult`, or of
anything with the same arrays):

* :func:`false_alarm_values` -- max θ over the whole run of a fault-free scenario (eq. 15);
* :func:`detection_values` -- max θ over [t_f, t_f + t_detec] of a faulty one (eq. 16);
* :func:`detection_time_values` -- (t_id − t_f)/t_detec (eq. 21), a missed identification
  counted as the finite penalty ``missed_penalty`` (> 1: a violation), never NaN;
* :func:`frequency_error_values` -- 0 when the OFC is identified after t_f in the bin that
  contains its frequency (edges widened by the 2 % margin of ``frequency_correct``, or by the
  criterion's ``edge_tolerance``), 1 otherwise (wrong bin, missed, false identification,
  diverged).

A run that diverged (a state became non-finite) is given the value that is worst for the
criterion (``diverged_theta`` for J_f, 0 for J_d, ``missed_penalty`` for ϑ_det) and is counted,
so that a broken simulation can never make a bound look better.

Sensor noise makes θ random: the criteria are stated over the noise as a quantile.  A
:class:`Criterion` evaluates every candidate with ``S`` sensor-noise realisations of its own
(seeds derived from the criterion's seed set and the candidate's coordinates,
:func:`candidate_noise_seeds`: fresh for every candidate, so no search can tune itself to a
handful of fixed draws, yet a deterministic function of the candidate for resumes and
replays) and keeps an *order statistic*: for a sup criterion (J_f, ϑ_det) the k-th largest of
the S values, for the inf criterion J_d the k-th smallest.  With the campaign's quantile q and
confidence c, ``k`` is the largest rank with

    P(Binomial(S, 1 - q) >= k) >= c                                    (order statistics)

so that the k-th largest of S independent draws lies above the q-quantile of the noise
distribution with probability >= c (for J_d: the k-th smallest below the (1 - q)-quantile);
:func:`order_rank` computes k and refuses an S too small for (q, c).  ``k = 1`` (the worst of
the S draws) bounds the q-quantile with confidence ``1 - q^S``.  The criterion over the whole
class is then the worst case over (Π, U, D) of that quantile bound.

A criterion with ``fresh_wind`` (the re-evaluation of a false-alarm bound,
``reevaluation = { ..., fresh_wind = true }``) treats the Dryden turbulence *realisation* like
the noise: draw ``s`` of a candidate runs in its own realisation, seed
:func:`fresh_wind_seed` of the draw's noise seed (over the whole seed range, whatever
``wind.seed`` range the space searches), in place of the candidate's ``wind.seed``;
the order statistic is then a quantile over (realisation, noise), and the sup is over Π, U and
the rest of D (turbulence intensity, discrete gust, manoeuvre).  :meth:`Criterion.batch` and
:meth:`Criterion.scenario` are the only ways scenarios are built from points and seeds, so
replays, exports and ``clearance verify`` apply the same rule.

Optimizers minimise: the objective of a candidate is ``F = -sense * value`` with ``sense = +1``
for a sup criterion and ``-1`` for an inf criterion.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from clearance.search.space import WIND_SEED_MAX, SearchSpace

__all__ = [
    "CRITERION_KINDS",
    "Criterion",
    "CriterionEvaluator",
    "Evaluation",
    "detection_time_values",
    "detection_values",
    "false_alarm_values",
    "fresh_wind_seed",
    "quiet_plant",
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


def frequency_error_values(res: Any, edge_tolerance: float | None = None) -> np.ndarray:
    """Frequency error of each faulty scenario, 0.0 or 1.0 (B,).

    0.0 when the OFC is identified after t_f in a bin containing its frequency: with
    ``edge_tolerance = None`` the simulator's ``frequency_correct`` (edges of the eq. 19 grid
    widened by 2 %, :data:`clearance.fdd.dft.GATE_MARGIN`); with a number δ, when the true
    frequency lies at most δ (relative) outside the named bin, ``frequency_offset <= δ``.
    1.0 otherwise -- a wrong bin, a missed or false identification or a diverged run.  A sup
    criterion: its bound over the class is 1 as soon as one scenario is named wrongly.

    Why a tolerance at all: the probability that the bank names the bin below an edge f_e is
    continuous in the OFC frequency (the runs are continuous in f, the noise has a density),
    so at f_e it is some p and, on the two sides of the edge arbitrarily close to it, the
    wrong-bin probability tends to p and to 1 - p: one of them is at least 1/2.  No rule can
    name the right bin everywhere next to an edge; a clearance states the tolerance.
    """
    if edge_tolerance is None:
        ok = np.asarray(res.frequency_correct, bool)
    else:
        off = np.asarray(res.frequency_offset, float)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(off) & (off <= float(edge_tolerance))
    ok = ok & ~np.asarray(res.diverged, bool)
    return np.where(ok, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class Criterion:
    """A clearance criterion over a search space.

    Attributes
    ----------
    name : ``"J_f"``, ``"J_d"`` or ``"theta_det/<case>"``.
    kind : one of :data:`CRITERION_KINDS`.
    space : the :class:`SearchSpace` of its scenarios.
    noise_seeds : the base seeds of the S noise realisations of every candidate (mixed with
        the candidate's coordinates by :func:`candidate_noise_seeds`).
    missed_penalty, diverged_theta : see the module docstring.
    quantile, confidence : the noise quantile q and the confidence c of its order-statistic
        bound (module docstring); ``quantile = None``: the worst of the S draws (k = 1).
    fresh_noise : False: every candidate uses the base seeds themselves (common random
        numbers; used by the tuning's residual library).
    fresh_wind : True: each noise draw also runs in a fresh turbulence realisation
        (:func:`fresh_wind_seed` of its noise seed) instead of the candidate's ``wind.seed``
        (module docstring).
    """

    name: str
    kind: str
    space: SearchSpace
    noise_seeds: tuple[int, ...]
    missed_penalty: float = MISSED_PENALTY
    diverged_theta: float = DIVERGED_THETA
    quantile: float | None = None
    confidence: float | None = None
    fresh_noise: bool = True
    fresh_wind: bool = False
    #: False: the runs are simulated without sensor noise (the plant's ``rod_noise_std_mm`` =
    #: 0, :func:`quiet_plant`), one draw per candidate: the disturbance's share of the
    #: criterion, which a search of the manoeuvres, gusts and flight points can resolve where
    #: the noise's scatter hides it (:meth:`without_sensor_noise`; a search option
    #: ``sensor_noise = false``, whose best candidates are re-evaluated with the noise).
    sensor_noise: bool = True
    #: ``frequency_error`` criteria: the relative distance outside the named bin that still
    #: counts as the right frequency (:func:`frequency_error_values`); None: the simulator's
    #: ``frequency_correct`` (2 %).
    edge_tolerance: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in CRITERION_KINDS:
            raise ValueError(f"unknown criterion kind {self.kind!r}")
        if not self.noise_seeds:
            raise ValueError("a criterion needs at least one noise seed")
        if self.quantile is not None:
            order_rank(len(self.noise_seeds), self.quantile, float(self.confidence or 0.0))
        if (self.kind == "false_alarm") == self.space.faulty:
            what = "faulty" if self.space.faulty else "fault-free"
            raise ValueError(f"{self.kind} criterion on a {what} space")

    def without_sensor_noise(self) -> Criterion:
        """The criterion without sensor noise: one draw per candidate (the first base noise
        seed, which still draws the turbulence realisation of a random-wind criterion), the
        worst of it as the value, the plant's sensor noise off in the runs."""
        return dataclasses.replace(self, noise_seeds=tuple(self.noise_seeds[:1]), quantile=None,
                                   sensor_noise=False)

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
            return frequency_error_values(res, self.edge_tolerance)
        return detection_time_values(res, self.missed_penalty)

    @property
    def rank(self) -> int:
        """Rank k of the order statistic kept over the S noise draws (1: the worst)."""
        if self.quantile is None:
            return 1
        return order_rank(len(self.noise_seeds), self.quantile, float(self.confidence or 0.0))

    def reduce(self, seed_values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The k-th worst over the noise draws: (values (n,), index of its draw (n,)).

        ``seed_values`` has shape (n, S).  For k = 1 this is the max (sup criteria) or the min
        (J_d), ties resolved to the first draw.
        """
        sv = np.asarray(seed_values, float)
        key = -sv if self.sense > 0 else sv
        order = np.argsort(key, axis=1, kind="stable")
        idx = order[:, self.rank - 1] if sv.shape[0] else np.zeros(0, np.int64)
        return sv[np.arange(sv.shape[0]), idx], idx

    def seeds_of(self, X: np.ndarray) -> np.ndarray:
        """Noise seeds of the candidates ``X`` (n, n_var): (n, S) int64."""
        X = np.asarray(X, float).reshape(-1, self.space.n_var)
        base = np.asarray(self.noise_seeds, np.int64)
        if not self.fresh_noise:
            return np.tile(base, (X.shape[0], 1))
        return candidate_noise_seeds(X, base)

    def batch(self, X: np.ndarray, noise_seeds: np.ndarray | None = None) -> Any:
        """The runs of the candidates ``X`` (n, n_var): each candidate once per noise seed,
        candidate-major (:meth:`SearchSpace.with_noise`), with ``noise_seeds`` (n, S') or, by
        default, :meth:`seeds_of`; with :attr:`fresh_wind` each run's turbulence seed is
        :func:`fresh_wind_seed` of its noise seed.  Returns a ScenarioBatch of n·S' runs."""
        X = np.asarray(X, float).reshape(-1, self.space.n_var)
        seeds = self.seeds_of(X) if noise_seeds is None else np.asarray(noise_seeds, np.int64)
        b = SearchSpace.with_noise(self.space.decode(X), seeds)
        if self.fresh_wind:
            b = dataclasses.replace(b, wind_seed=fresh_wind_seed(b.noise_seed, WIND_SEED_MAX))
        return b

    def scenario(self, x: np.ndarray, noise_seed: int) -> Any:
        """The run of point ``x`` with ``noise_seed`` as a validated Scenario (file units):
        ``ScenarioBatch.from_scenarios([s])`` equals ``batch(x, [[noise_seed]])`` exactly, so
        ``clearance simulate`` of its TOML replays the run."""
        ws = (int(fresh_wind_seed(np.array([noise_seed], np.int64), WIND_SEED_MAX)[0])
              if self.fresh_wind else None)
        return self.space.scenario(x, int(noise_seed), wind_seed=ws)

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
        batch = c.batch(X)
        out = (self.runner(batch, self.fdd) if c.sensor_noise
               else self.runner(batch, self.fdd, plant=quiet_plant(self.plant)))
        sv = c.scenario_values(out).reshape(n, S)
        values, worst = c.reduce(sv)
        div = np.asarray(out.diverged, bool).reshape(n, S).sum(axis=1)
        rows = np.arange(n) * S + worst
        extra = {k: np.asarray(getattr(out, k))[rows] for k in
                 ("max_theta", "theta_det", "t_identify_s", "t_fault_s", "t_detec_s",
                  "identified", "frequency_correct", "false_identification")
                 if hasattr(out, k)}
        return Evaluation(values, sv, worst.astype(np.int64), div.astype(np.int64), extra)


def quiet_plant(plant: Any) -> Any:
    """``plant`` without sensor noise (``rod_noise_std_mm`` = 0; the quantisation kept)."""
    return dataclasses.replace(plant, sensor=plant.sensor._replace(rod_noise_std_mm=0.0))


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


def order_rank(n: int, quantile: float, confidence: float) -> int:
    """Largest k with ``P(Binomial(n, 1 - q) >= k) >= c`` (module docstring).

    Raises
    ------
    ValueError
        ``q`` or ``c`` outside (0, 1), or ``n`` too small: even the worst of n draws (k = 1,
        confidence ``1 - q^n``) does not reach c.
    """
    from scipy.stats import binom

    q, c = float(quantile), float(confidence)
    if not 0.0 < q < 1.0:
        raise ValueError(f"the noise quantile must lie in (0, 1), got {q:g}")
    if not 0.0 < c < 1.0:
        raise ValueError(f"the confidence must lie in (0, 1), got {c:g}")
    k = 0
    for j in range(1, int(n) + 1):
        if binom.sf(j - 1, int(n), 1.0 - q) >= c:
            k = j
        else:
            break
    if k == 0:
        need = int(np.ceil(np.log(1.0 - c) / np.log(q)))
        raise ValueError(f"{n} noise seeds are too few for the {q:g} quantile at {c:g} "
                         f"confidence (the worst of {n} draws gives only {1.0 - q ** n:.3g}); "
                         f"need at least {need}")
    return k


_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser (a bijection of uint64), vectorised."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
        return z ^ (z >> np.uint64(31))


def candidate_noise_seeds(X: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Sensor-noise seeds of each candidate: the base seeds mixed with the candidate's bits.

    ``seed[i, s] = mix(h(x_i) + base[s]) >> 1`` (non-negative int63), with ``h`` a SplitMix64
    chain over the IEEE-754 bits of the row ``x_i``: a deterministic function of the
    candidate (resumes and replays reproduce it), different for every candidate.

    Parameters
    ----------
    X : ndarray (n, n_var)
    base : ndarray (S,) int64

    Returns
    -------
    ndarray (n, S) int64
    """
    X = np.ascontiguousarray(np.asarray(X, np.float64))
    bits = X.view(np.uint64).reshape(X.shape)
    h = np.full(X.shape[0], np.uint64(0x5DEECE66D), np.uint64)
    with np.errstate(over="ignore"):
        for j in range(X.shape[1]):
            h = _mix64(h + _GOLDEN + bits[:, j])
        z = _mix64(h[:, None] + np.asarray(base, np.int64).astype(np.uint64)[None, :] * _GOLDEN)
    return (z >> np.uint64(1)).astype(np.int64)


def fresh_wind_seed(noise_seeds: np.ndarray, wind_seed_max: int) -> np.ndarray:
    """Turbulence seed of a run with a fresh realisation (:attr:`Criterion.fresh_wind`): a
    SplitMix64 mix of the run's noise seed, in [0, ``wind_seed_max``].

    Parameters
    ----------
    noise_seeds : ndarray (B,) int64, non-negative
    wind_seed_max : int, >= 0

    Returns
    -------
    ndarray (B,) int64
    """
    z = np.asarray(noise_seeds, np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        z = _mix64(z ^ np.uint64(0x7475726275)) >> np.uint64(1)
    return (z % np.uint64(int(wind_seed_max) + 1)).astype(np.int64)


def noise_seed_set(seed_sequence: Any, n: int) -> tuple[int, ...]:
    """``n`` scenario seeds (non-negative int63) from a ``numpy.random.SeedSequence``."""
    words = seed_sequence.generate_state(n, dtype=np.uint64)
    return tuple(int(w >> np.uint64(1)) for w in words)
