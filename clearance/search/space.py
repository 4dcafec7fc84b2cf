"""Search spaces: the free parameters of Π, U, D, F of a criterion as a vector (docs/design.md §6).

A :class:`SearchSpace` maps a matrix ``X`` of shape (n, n_var) -- one candidate per row,
continuous and integer parts side by side -- to a :class:`ScenarioBatch` of n scenarios
(:meth:`SearchSpace.decode`) and back (:meth:`SearchSpace.encode`).  What is free, and within
which bounds, comes from a :class:`SpaceSpec` (built by :mod:`clearance.campaign` from the
campaign file); every parameter with equal bounds is fixed and does not appear in ``X``.

Variables, in this order (each only when it is free):

===========================  =======  ==========================================================
name                         type     meaning
===========================  =======  ==========================================================
``flight.<key>``             real     true flight point (V_cas [kt], h [ft], m [kg], X_cg [MAC])
``errors.<key>``             real     measurement/estimation errors seen by the detector (ρ1)
``maneuver.kind``            integer  index into the criterion's manoeuvre kinds
``maneuver.start_s``         real     start of the manoeuvre [s]
``maneuver.p1..p3``          real     fraction in [0, 1] of the chosen kind's range of the
                                      parameter in slot 1..3 (see ``clearance maneuvers``)
``wind.intensity``           integer  0 none, 1 light, 2 moderate, 3 severe (≤ the class bound)
``wind.seed``                integer  turbulence realisation (seed of its counter-based
                                      stream), 0 .. ``wind_seed_max``: every value is a fresh
                                      realisation, so the optimizers and samplers search the
                                      wind class, not a handful of draws
``gust.length_m``            real     1-cosine gust gradient distance H [m] (CS-25.341)
``gust.onset_s``             real     time the gust front reaches the aircraft [s]
``gust.vertical``            real     vertical gust, signed fraction of U_ds (0: none)
``gust.longitudinal``        real     longitudinal gust, signed fraction of U_ds (0: none)
``fault.case``               integer  index into the fault cases (kind, frequency, amplitude)
``fault.amplitude``          real     fraction in [0, 1] of the case's amplitude range
                                      (a band case: of [max(lo, A_req(f)), hi] at its f)
``fault.frequency``          real     fraction in [0, 1] of the case's frequency range
                                      (a band case: logarithmic, f_lo (f_hi/f_lo)^x)
``fault.phase_deg``          real     OFC phase [deg]
``fault.onset_s``            real     OFC onset t_f [s]
===========================  =======  ==========================================================

Integer variables take integer values in ``X`` (a method that works on a continuous
relaxation rounds them, see :meth:`SearchSpace.quantize`).  ``decode`` refuses a point outside
the bounds or with a non-integral integer part: nothing is clipped.  The envelope's Mach limit
cuts the box of the flight point: it is returned by :meth:`SearchSpace.margin` as a constraint
``g(x) <= 0`` for the optimizers (never clipped, never silently projected).

The sensor-noise seed is not a variable: sensor noise is stochastic by nature, and a
criterion evaluates every candidate with ``S`` noise seeds of its own, derived from the
candidate (:mod:`clearance.search.criteria`), and keeps an order statistic of the ``S`` values;
``decode`` leaves ``noise_seed`` at 0 and :meth:`SearchSpace.with_noise` repeats a batch over
the seeds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from clearance.models.aircraft import EnvelopeParams, envelope_margin
from clearance.simulation.maneuvers import (
    FAULT_KINDS,
    MANEUVER_KEYS,
    MANEUVER_KINDS,
    FaultBatch,
    GustBatch,
    ManeuverBatch,
    from_internal,
    to_internal,
)
from clearance.simulation.scenario import (
    FLIGHT_KEYS,
    INTENSITIES,
    Scenario,
    ScenarioBatch,
    parse_scenario,
)

__all__ = ["FaultCase", "SearchSpace", "SpaceSpec", "Variable", "SLOTS"]

#: Manoeuvre parameter slots searched as fractions (slot 0 is ``start_s``).
SLOTS = (1, 2, 3)
#: Largest turbulence seed of a search space: 2^31 - 1 realisations (as good as unbounded).
WIND_SEED_MAX = 2**31 - 1
#: Scenario durations are rounded up to 1/_DURATION_PER_S s (the 10 ms FDD sample time).
_DURATION_PER_S = 100.0


@dataclasses.dataclass(frozen=True)
class Variable:
    """One component of the search vector: name, bounds (inclusive), integer or real, unit."""

    name: str
    lo: float
    hi: float
    integer: bool = False
    unit: str = ""
    choices: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "lo": self.lo, "hi": self.hi, "integer": self.integer,
                "unit": self.unit, "choices": list(self.choices)}


@dataclasses.dataclass(frozen=True)
class FaultCase:
    """An OFC of the fault class F: kind, frequency range [Hz], amplitude range [mm].

    Fixed values have ``lo == hi``.  ``name`` (e.g. ``liquid-0.5``) labels the ϑ_det case.
    A *band* case also has a requirement curve A_req(f) (``a_req_hz``, ``a_req_mm``: piecewise
    linear breakpoints, covering the frequency range): its amplitude at frequency f ranges over
    ``[max(lo, A_req(f)), hi]`` (``hi >= A_req`` everywhere) and its frequency is searched
    logarithmically.
    """

    kind: str
    frequency_hz: tuple[float, float]
    amplitude_mm: tuple[float, float]
    a_req_hz: tuple[float, ...] = ()
    a_req_mm: tuple[float, ...] = ()
    #: A point case below the requirement curve of a band case of its kind (a Table 1 point of
    #: the paper smaller than A_req(f)): that A_req(f) [mm].  Its ϑ_det and frequency error
    #: are computed and reported beside the paper's, not required (:attr:`required`).
    below_a_req_mm: float | None = None

    @property
    def required(self) -> bool:
        """Whether the case is a requirement (ϑ_det ≤ 1, right bin): every case that is not
        a point below the A_req(f) of its kind's band (:attr:`below_a_req_mm`)."""
        return self.below_a_req_mm is None

    @property
    def band(self) -> bool:
        """A frequency band with a requirement curve A_req(f)."""
        return bool(self.a_req_hz)

    def a_req(self, f_hz: np.ndarray) -> np.ndarray:
        """A_req(f) [mm] (piecewise linear); the amplitude range's lower bound without a curve."""
        f = np.asarray(f_hz, float)
        if not self.band:
            return np.full(f.shape, self.amplitude_mm[0])
        return np.interp(f, self.a_req_hz, self.a_req_mm)

    def amplitude_range(self, f_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) amplitude bounds [mm] at the frequencies ``f_hz``."""
        f = np.asarray(f_hz, float)
        lo = np.maximum(self.amplitude_mm[0], self.a_req(f)) if self.band else np.full(
            f.shape, self.amplitude_mm[0])
        return lo, np.maximum(lo, self.amplitude_mm[1])

    def frequency_of(self, frac: np.ndarray) -> np.ndarray:
        """Frequency [Hz] of the encoded fraction (logarithmic for a band case)."""
        lo, hi = self.frequency_hz
        x = np.asarray(frac, float)
        if self.band and hi > lo:
            return lo * (hi / lo) ** x
        return lo + x * (hi - lo)

    def frequency_fraction(self, f_hz: float) -> float:
        """Inverse of :meth:`frequency_of`."""
        lo, hi = self.frequency_hz
        if not hi > lo:
            return 0.0
        if self.band:
            return float(np.log(f_hz / lo) / np.log(hi / lo))
        return (f_hz - lo) / (hi - lo)

    @property
    def name(self) -> str:
        lo, hi = self.frequency_hz
        f = f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}"
        return f"{self.kind}-{f}"


@dataclasses.dataclass(frozen=True)
class SpaceSpec:
    """What a criterion searches, in the units of the scenario files.

    Bounds are ``(lo, hi)`` pairs (``lo == hi``: fixed).  ``faults`` empty means fault-free
    scenarios of ``duration_s``; otherwise each scenario lasts
    ``onset_s[1] + periods_after * 3/f + extra_s`` (rounded up to 10 ms), so that the detection
    window [t_f, t_f + t_detec] (and, for ϑ_det, the identification) fits in the run.
    ``stop_at_identification``: each run ends at its OFC's identification
    (:class:`~clearance.simulation.scenario.ScenarioBatch`; the ϑ_det and frequency-error
    criteria, whose values are complete then).
    """

    flight: Mapping[str, tuple[float, float]]
    errors: Mapping[str, tuple[float, float]]
    maneuvers: tuple[str, ...]
    maneuver_bounds: Mapping[str, Mapping[str, tuple[float, float]]]
    start_s: tuple[float, float]
    wind_max: int = 0
    wind_seed_max: int = WIND_SEED_MAX
    gust: Mapping[str, tuple[float, float]] | None = None
    gust_alleviation: float = 1.0
    faults: tuple[FaultCase, ...] = ()
    phase_deg: tuple[float, float] = (0.0, 0.0)
    onset_s: tuple[float, float] = (0.0, 0.0)
    duration_s: float = 10.0
    periods_after: float = 1.0
    extra_s: float = 0.5
    stop_at_identification: bool = False


def _range_of(b: tuple[float, float]) -> bool:
    return float(b[1]) > float(b[0])


def _check_space_spec(spec: SpaceSpec) -> None:
    """ValueError for a search space that cannot be built (no manoeuvre, an unsearchable
    manoeuvre kind, a wind seed range out of bounds)."""
    if not spec.maneuvers:
        raise ValueError("a search space needs at least one manoeuvre kind")
    for k in spec.maneuvers:
        if k not in MANEUVER_KINDS or k == "profile":
            raise ValueError(f"manoeuvre kind {k!r} cannot be searched")
    if not 0 <= int(spec.wind_seed_max) <= WIND_SEED_MAX:
        raise ValueError(f"wind_seed_max must lie in [0, {WIND_SEED_MAX}]")


def _flight_unit(key: str) -> str:
    """The unit of a flight-point key (its suffix; MAC for the centre of gravity)."""
    return key.rsplit("_", 1)[-1] if key != "xcg_frac_mac" else "MAC"


def _add_variable(variables: list, fixed: dict, name: str, b: Any, unit: str) -> None:
    """A continuous variable over the range ``b`` = (lo, hi), or a fixed value when hi <= lo."""
    lo, hi = float(b[0]), float(b[1])
    if hi > lo:
        variables.append(Variable(name, lo, hi, False, unit, ()))
    else:
        fixed[name] = lo


def _maneuver_variables(spec: SpaceSpec, variables: list,
                        fixed: dict) -> dict[str, dict[int, tuple[str, float, float]]]:
    """The manoeuvre's variables (kind, start, the parameter slots any kind uses); returns
    the slot keys of each kind: slot -> (key name, lo, hi)."""
    kinds = tuple(spec.maneuvers)
    if len(kinds) > 1:
        variables.append(Variable("maneuver.kind", 0.0, float(len(kinds) - 1), True, "",
                                  kinds))
    else:
        fixed["maneuver.kind"] = kinds[0]
    if any(k != "level" for k in kinds):  # level flight has no start
        _add_variable(variables, fixed, "maneuver.start_s", spec.start_s, "s")
    else:
        fixed["maneuver.start_s"] = float(spec.start_s[0])
    slot_keys: dict[str, dict[int, tuple[str, float, float]]] = {}
    live_slots = set()
    for kind in kinds:
        bounds = spec.maneuver_bounds.get(kind, {})
        sk = {}
        for key in MANEUVER_KEYS[kind]:
            if key.slot == 0:
                continue
            lo, hi = bounds.get(key.name, (key.lo, key.hi))
            sk[key.slot] = (key.name, float(lo), float(hi))
            if hi > lo:
                live_slots.add(key.slot)
        slot_keys[kind] = sk
    for s in SLOTS:
        if s in live_slots:
            variables.append(Variable(f"maneuver.p{s}", 0.0, 1.0, False, "fraction"))
    return slot_keys


def _wind_variables(spec: SpaceSpec, variables: list, fixed: dict) -> None:
    """The wind's variables: Dryden intensity and seed, the discrete gust's parameters."""
    if spec.wind_max > 0:
        variables.append(Variable("wind.intensity", 0.0, float(spec.wind_max), True, "",
                                  ("none",) + INTENSITIES[: spec.wind_max]))
    else:
        fixed["wind.intensity"] = 0
    if spec.wind_max > 0 or spec.gust is not None:
        if spec.wind_seed_max > 0 and spec.wind_max > 0:
            variables.append(Variable("wind.seed", 0.0, float(spec.wind_seed_max), True,
                                      ""))
        else:
            fixed["wind.seed"] = 0
    if spec.gust is not None:
        for k, unit in (("length_m", "m"), ("onset_s", "s"), ("vertical", "fraction"),
                        ("longitudinal", "fraction")):
            _add_variable(variables, fixed, f"gust.{k}", spec.gust[k], unit)


def _fault_variables(spec: SpaceSpec, variables: list, fixed: dict) -> None:
    """The OFC's variables: the case, amplitude and frequency fractions, phase, onset."""
    cases = spec.faults
    if len(cases) > 1:
        variables.append(Variable("fault.case", 0.0, float(len(cases) - 1), True, "",
                                  tuple(c.name for c in cases)))
    else:
        fixed["fault.case"] = cases[0].name
    if any(_range_of(c.amplitude_mm) for c in cases):
        variables.append(Variable("fault.amplitude", 0.0, 1.0, False, "fraction"))
    if any(_range_of(c.frequency_hz) for c in cases):
        variables.append(Variable("fault.frequency", 0.0, 1.0, False, "fraction"))
    _add_variable(variables, fixed, "fault.phase_deg", spec.phase_deg, "deg")
    _add_variable(variables, fixed, "fault.onset_s", spec.onset_s, "s")


class SearchSpace:
    """Encoding of a criterion's scenarios as vectors (see the module docstring).

    Attributes
    ----------
    variables : tuple of Variable
    names : list of str
    xl, xu : ndarray (n_var,)
        Bounds (inclusive; integer variables: their smallest and largest value).
    integrality : ndarray of bool (n_var,)
    fixed : dict
        Parameters that are not free, name -> value (for the record).
    """

    def __init__(self, spec: SpaceSpec, envelope: EnvelopeParams):
        self.spec = spec
        self.envelope = envelope
        _check_space_spec(spec)
        variables: list[Variable] = []
        fixed: dict[str, Any] = {}
        for k in FLIGHT_KEYS:
            _add_variable(variables, fixed, f"flight.{k}", spec.flight[k], _flight_unit(k))
        for k in FLIGHT_KEYS:
            _add_variable(variables, fixed, f"errors.{k}", spec.errors[k], _flight_unit(k))
        self._slot_keys = _maneuver_variables(spec, variables, fixed)
        _wind_variables(spec, variables, fixed)
        self.faulty = bool(spec.faults)
        if self.faulty:
            _fault_variables(spec, variables, fixed)
        self.variables = tuple(variables)
        self.names = [v.name for v in variables]
        self._index = {n: i for i, n in enumerate(self.names)}
        self.xl = np.array([v.lo for v in variables], float)
        self.xu = np.array([v.hi for v in variables], float)
        self.integrality = np.array([v.integer for v in variables], bool)
        self.fixed = fixed

    # ------------------------------------------------------------------------------ basics

    @property
    def n_var(self) -> int:
        return len(self.variables)

    def describe(self) -> list[dict[str, Any]]:
        """The variables as plain dicts (for results files and reports)."""
        return [v.describe() for v in self.variables]

    def check(self, X: np.ndarray) -> np.ndarray:
        """``X`` as a float (n, n_var) array; raises ValueError outside the bounds or with a
        non-integral integer component (nothing is clipped)."""
        X = np.asarray(X, float)
        if X.ndim == 1:
            X = X[None, :]
        if X.ndim != 2 or X.shape[1] != self.n_var:
            raise ValueError(f"expected points of shape (n, {self.n_var}), got {X.shape}")
        if not np.isfinite(X).all():
            raise ValueError("points must be finite")
        bad = (X < self.xl) | (X > self.xu)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise ValueError(f"point {i}: {self.names[j]} = {X[i, j]!r} outside "
                             f"[{self.xl[j]:g}, {self.xu[j]:g}]")
        ints = X[:, self.integrality]
        if ints.size and not np.array_equal(ints, np.round(ints)):
            raise ValueError("integer variables must take integer values (use quantize)")
        return X

    def quantize(self, Y: np.ndarray) -> np.ndarray:
        """Map a point of the continuous relaxation (integer variables in
        ``[lo - 0.5, hi + 0.5]``) to the space: integer components rounded to the nearest
        value (``hi + 0.5`` itself counts as ``hi``); real components unchanged."""
        Y = np.array(Y, float, copy=True)
        if Y.ndim == 1:
            Y = Y[None, :]
        j = self.integrality
        if j.any():
            Y[:, j] = np.minimum(np.floor(Y[:, j] + 0.5), self.xu[j])
        return Y

    def from_unit(self, U: np.ndarray) -> np.ndarray:
        """Points of the unit cube (n, n_var) to the space: real parts affinely, integer parts
        to equally likely values (``lo + floor(u (hi - lo + 1))``)."""
        U = np.asarray(U, float)
        X = self.xl + U * (self.xu - self.xl)
        j = self.integrality
        if j.any():
            X[:, j] = np.minimum(self.xl[j] + np.floor(U[:, j] * (self.xu[j] - self.xl[j] + 1)),
                                 self.xu[j])
        return X

    def margin(self, X: np.ndarray) -> np.ndarray:
        """Envelope constraint ``g(x) <= 0`` (the Mach limit cuts the flight-point box), (n,)."""
        X = self.check(X)
        v, a, m, x = (self._col(X, f"flight.{k}") for k in FLIGHT_KEYS)
        return np.asarray(envelope_margin(self.envelope, v, a, m, x), float).reshape(-1)

    def _col(self, X: np.ndarray, name: str) -> np.ndarray:
        if name in self._index:
            return X[:, self._index[name]]
        val = self.fixed[name]
        return np.full(X.shape[0], val if not isinstance(val, str) else np.nan, float)

    # ------------------------------------------------------------------------------ decode

    def _choice(self, X: np.ndarray, name: str) -> np.ndarray:
        if name in self._index:
            return X[:, self._index[name]].astype(np.int64)
        return np.zeros(X.shape[0], np.int64)

    def decode(self, X: np.ndarray) -> ScenarioBatch:
        """Scenarios of the points ``X`` (n, n_var); noise seeds 0 (see :meth:`with_noise`)."""
        X = self.check(X)
        n = X.shape[0]
        sp = self.spec
        col = {f"flight.{k}": self._col(X, f"flight.{k}") for k in FLIGHT_KEYS}
        err = {k: self._col(X, f"errors.{k}") for k in FLIGHT_KEYS}
        kinds = sp.maneuvers
        ki = self._choice(X, "maneuver.kind")
        codes = np.array([MANEUVER_KINDS.index(k) for k in kinds], np.int64)[ki]
        mp = np.zeros((4, n))
        mp[0] = self._col(X, "maneuver.start_s")
        for j, kind in enumerate(kinds):
            mask = ki == j
            if not mask.any():
                continue
            for slot, (key, lo, hi) in self._slot_keys[kind].items():
                frac = self._frac(X, f"maneuver.p{slot}")[mask]
                mp[slot, mask] = to_internal(kind, key, lo + frac * (hi - lo))
        man = ManeuverBatch(codes, mp[0], mp[1], mp[2], mp[3],
                            np.zeros((n, 2)), np.zeros((n, 2)))
        inten = self._choice(X, "wind.intensity")
        wseed = self._choice(X, "wind.seed")
        if sp.gust is not None:
            gust = GustBatch(self._col(X, "gust.length_m"), self._col(X, "gust.onset_s"),
                             self._col(X, "gust.vertical"), self._col(X, "gust.longitudinal"),
                             np.full(n, float(sp.gust_alleviation)))
            none = (gust.vertical == 0.0) & (gust.longitudinal == 0.0)
            gust = gust._replace(onset_s=np.where(none, 1e9, gust.onset_s))
        else:
            gust = GustBatch.none(n)
        if self.faulty:
            case = self._choice(X, "fault.case")
            amp, freq = self._fault_values(X, case)
            kind = np.array([FAULT_KINDS.index(c.kind) for c in sp.faults], np.int64)[case]
            phase = np.deg2rad(self._col(X, "fault.phase_deg"))
            onset = self._col(X, "fault.onset_s")
            dur = self._durations(freq)
            fault = FaultBatch(kind, amp, freq, phase, onset, np.zeros(n), np.ones(n))
        else:
            fault = FaultBatch(np.zeros(n, np.int64), np.zeros(n), np.ones(n),
                               np.deg2rad(np.zeros(n)), np.full(n, 1e9), np.zeros(n),
                               np.ones(n))
            dur = np.full(n, float(sp.duration_s))
        return ScenarioBatch(
            col["flight.vcas_kt"], col["flight.altitude_ft"], col["flight.mass_kg"],
            col["flight.xcg_frac_mac"], err["vcas_kt"], err["altitude_ft"], err["mass_kg"],
            err["xcg_frac_mac"], man, fault, inten, wseed, np.zeros(n, np.int64), dur, gust,
            np.full(n, bool(sp.stop_at_identification)))

    def _frac(self, X: np.ndarray, name: str) -> np.ndarray:
        if name in self._index:
            return X[:, self._index[name]]
        return np.zeros(X.shape[0])

    def _fault_values(self, X: np.ndarray, case: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cases = self.spec.faults
        fa, ff = self._frac(X, "fault.amplitude"), self._frac(X, "fault.frequency")
        fa, ff = np.broadcast_to(fa, case.shape), np.broadcast_to(ff, case.shape)
        amp = np.empty(case.shape)
        freq = np.empty(case.shape)
        for j, c in enumerate(cases):
            m = case == j
            if not m.any():
                continue
            freq[m] = c.frequency_of(ff[m])
            a_lo, a_hi = c.amplitude_range(freq[m])
            amp[m] = a_lo + fa[m] * (a_hi - a_lo)
        return amp, freq

    def _durations(self, freq: np.ndarray) -> np.ndarray:
        sp = self.spec
        d = sp.onset_s[1] + sp.periods_after * 3.0 / freq + sp.extra_s
        return np.ceil(np.round(d * _DURATION_PER_S, 6)) / _DURATION_PER_S

    def max_duration_s(self) -> float:
        """Longest scenario of the space [s]."""
        if not self.faulty:
            return float(self.spec.duration_s)
        fmin = min(c.frequency_hz[0] for c in self.spec.faults)
        return float(self._durations(np.array([fmin]))[0])

    @staticmethod
    def with_noise(batch: ScenarioBatch, noise_seeds: Sequence[int] | np.ndarray
                   ) -> ScenarioBatch:
        """Each scenario once per noise seed, candidate-major: row ``i*S + s`` is scenario i with
        seed ``noise_seeds[s]`` (a sequence (S,): the same seeds for every scenario) or
        ``noise_seeds[i, s]`` (an array (B, S): seeds of each scenario)."""
        seeds = np.asarray(noise_seeds, np.int64)
        S = seeds.shape[-1]
        rep = batch.take(np.repeat(np.arange(batch.size), S))
        if seeds.ndim == 1:
            flat = np.tile(seeds, batch.size)
        else:
            if seeds.shape[0] != batch.size:
                raise ValueError(f"noise seeds of shape {seeds.shape} for {batch.size} scenarios")
            flat = seeds.reshape(-1)
        return dataclasses.replace(rep, noise_seed=flat)

    # ------------------------------------------------------------------------------ encode

    def encode(self, batch: ScenarioBatch) -> np.ndarray:
        """Points of the scenarios of ``batch`` (inverse of :meth:`decode` up to round-off).

        Raises ValueError for a scenario the space cannot represent (a fixed parameter at
        another value, a manoeuvre kind, turbulence seed or fault case not in the space).
        """
        n = batch.size
        X = np.zeros((n, self.n_var))
        sp = self.spec
        for k in FLIGHT_KEYS:
            self._put(X, f"flight.{k}", getattr(batch, k))
            self._put(X, f"errors.{k}", getattr(batch, f"err_{k}"))
        kinds = [MANEUVER_KINDS[c] for c in batch.maneuver.kind]
        try:
            ki = np.array([sp.maneuvers.index(k) for k in kinds], float)
        except ValueError:
            raise ValueError(f"manoeuvre kinds {sorted(set(kinds))} not all in "
                             f"{list(sp.maneuvers)}") from None
        self._put(X, "maneuver.kind", ki)
        self._put(X, "maneuver.start_s", batch.maneuver.start_s)
        self._encode_slots(X, batch, kinds)
        self._encode_wind(X, batch)
        if self.faulty:
            idx, afr, ffr = self._fault_fractions(batch)
            self._put(X, "fault.case", idx)
            if "fault.amplitude" in self._index:
                X[:, self._index["fault.amplitude"]] = afr
            if "fault.frequency" in self._index:
                X[:, self._index["fault.frequency"]] = ffr
            self._put(X, "fault.phase_deg", np.rad2deg(batch.fault.phase_rad))
            self._put(X, "fault.onset_s", batch.fault.onset_s)
        elif np.any(batch.fault.kind != 0):
            raise ValueError("this space is fault-free")
        return X

    def _put(self, X: np.ndarray, name: str, values: Any, fixed_name: str | None = None,
             tol: float = 1e-9) -> None:
        """Column ``name`` of X, or a check that the values equal the fixed parameter."""
        values = np.asarray(values, float)
        if name in self._index:
            X[:, self._index[name]] = values
            return
        ref = self.fixed.get(fixed_name or name)
        if isinstance(ref, (int, float)) and not np.allclose(values, ref, rtol=tol,
                                                             atol=tol):
            raise ValueError(f"{name} is fixed at {ref!r} in this space")

    def _encode_slots(self, X: np.ndarray, batch: ScenarioBatch, kinds: list[str]) -> None:
        """The manoeuvre parameter slots of X: each kind's key as a fraction of its range."""
        n = batch.size
        slots = {1: batch.maneuver.p1, 2: batch.maneuver.p2, 3: batch.maneuver.p3}
        for s in SLOTS:
            name = f"maneuver.p{s}"
            if name not in self._index:
                continue
            frac = np.zeros(n)
            for i, kind in enumerate(kinds):
                if s in self._slot_keys[kind]:
                    key, lo, hi = self._slot_keys[kind][s]
                    v = from_internal(kind, key, float(slots[s][i]))
                    frac[i] = (v - lo) / (hi - lo) if hi > lo else 0.0
            X[:, self._index[name]] = frac

    def _encode_wind(self, X: np.ndarray, batch: ScenarioBatch) -> None:
        """The Dryden and discrete-gust columns of X; ValueError for a wind the space lacks."""
        sp = self.spec
        if sp.wind_max > 0:
            self._put(X, "wind.intensity", batch.wind_intensity)
            if "wind.seed" in self._index:
                if np.any((batch.wind_seed < 0) | (batch.wind_seed > sp.wind_seed_max)):
                    raise ValueError("turbulence seed outside the space")
                X[:, self._index["wind.seed"]] = batch.wind_seed
        elif np.any(batch.wind_intensity != 0):
            raise ValueError("this space has no Dryden turbulence")
        g = batch.gust
        has = (g.vertical != 0.0) | (g.longitudinal != 0.0)
        if sp.gust is not None:
            self._put(X, "gust.length_m", g.length_m)
            self._put(X, "gust.onset_s", np.where(has, g.onset_s, float(sp.gust["onset_s"][0])))
            self._put(X, "gust.vertical", g.vertical)
            self._put(X, "gust.longitudinal", g.longitudinal)
        elif np.any(has):
            raise ValueError("this space has no discrete gust")

    def _fault_fractions(self, batch: ScenarioBatch) -> tuple[np.ndarray, np.ndarray,
                                                                np.ndarray]:
        """Each scenario's fault case (its index) and its amplitude and frequency as fractions
        of the case's ranges; ValueError for an OFC that is no case of the space."""
        n = batch.size
        cases = self.spec.faults
        idx = np.zeros(n)
        afr = np.zeros(n)
        ffr = np.zeros(n)
        for i in range(n):
            kind = FAULT_KINDS[int(batch.fault.kind[i])]
            a, f = float(batch.fault.amplitude_mm[i]), float(batch.fault.frequency_hz[i])
            for j, c in enumerate(cases):
                if not (c.kind == kind and c.frequency_hz[0] - 1e-12 <= f
                        <= c.frequency_hz[1] + 1e-12):
                    continue
                a_lo, a_hi = (float(v[0]) for v in c.amplitude_range(np.array([f])))
                if a_lo - 1e-12 <= a <= a_hi + 1e-12:
                    idx[i] = j
                    afr[i] = (a - a_lo) / (a_hi - a_lo) if a_hi > a_lo else 0.0
                    ffr[i] = c.frequency_fraction(f)
                    break
            else:
                raise ValueError(f"scenario {i}: {kind} OFC of {a:g} mm at {f:g} Hz is not a "
                                 "fault case of this space")
        return idx, afr, ffr

    # ------------------------------------------------------------------------------ export

    def scenario(self, x: np.ndarray, noise_seed: int, wind_seed: int | None = None
                 ) -> Scenario:
        """The scenario of one point as a validated :class:`Scenario` (file units), with its
        noise seed: ``ScenarioBatch.from_scenarios([s])`` equals ``with_noise(decode(x))``
        exactly, so ``clearance simulate`` of its TOML replays the point.  ``wind_seed``
        replaces the point's turbulence seed (a run in a fresh realisation,
        :attr:`clearance.search.criteria.Criterion.fresh_wind`)."""
        tables = self.scenario_tables(np.asarray(x, float).reshape(1, -1), noise_seed)[0]
        if wind_seed is not None:
            tables["wind"]["seed"] = int(wind_seed)
        return parse_scenario(tables, source="<search space>")

    def scenario_tables(self, X: np.ndarray, noise_seed: int) -> list[dict[str, Any]]:
        """The scenario tables (``flight``, ``errors``, ``maneuver``, ``wind``, ``fault``,
        ``run``; file units) of the points ``X`` (n, n_var), from one :meth:`decode`: what
        :meth:`scenario` validates, for many points at once (results readers decode every
        stored evaluation with it)."""
        X1 = self.check(np.asarray(X, float).reshape(-1, self.n_var))
        b = self.decode(X1)
        flight = {k: getattr(b, k) for k in FLIGHT_KEYS}
        errors = {k: getattr(b, f"err_{k}") for k in FLIGHT_KEYS}
        fracs = {f"maneuver.p{slot}": self._frac(X1, f"maneuver.p{slot}")
                 for kind in self._slot_keys for slot in self._slot_keys[kind]}
        g = b.gust
        phase = self._col(X1, "fault.phase_deg") if self.faulty else None
        out = []
        for i in range(X1.shape[0]):
            kind = MANEUVER_KINDS[int(b.maneuver.kind[i])]
            man: dict[str, Any] = {"kind": kind, "start_s": float(b.maneuver.start_s[i])}
            for slot, (key, lo, hi) in self._slot_keys[kind].items():
                man[key] = float(lo + float(fracs[f"maneuver.p{slot}"][i]) * (hi - lo))
            inten = int(b.wind_intensity[i])
            has_gust = bool(g.vertical[i] != 0.0 or g.longitudinal[i] != 0.0)
            wind: dict[str, Any] = {"kind": ("dryden" if inten else "none")
                                    + ("+gust" if inten and has_gust else "")}
            if has_gust and not inten:
                wind["kind"] = "gust"
            if inten:
                wind["intensity"] = INTENSITIES[inten - 1]
            wind["seed"] = int(b.wind_seed[i])
            if has_gust:
                wind.update(length_m=float(g.length_m[i]), onset_s=float(g.onset_s[i]),
                            vertical=float(g.vertical[i]),
                            longitudinal=float(g.longitudinal[i]),
                            alleviation=float(g.alleviation[i]))
            if self.faulty:
                fault = {"kind": FAULT_KINDS[int(b.fault.kind[i])],
                         "amplitude_mm": float(b.fault.amplitude_mm[i]),
                         "frequency_hz": float(b.fault.frequency_hz[i]),
                         "phase_deg": float(phase[i]),
                         "onset_s": float(b.fault.onset_s[i])}
            else:
                fault = {"kind": "none"}
            out.append({"flight": {k: float(v[i]) for k, v in flight.items()},
                        "errors": {k: float(v[i]) for k, v in errors.items()},
                        "maneuver": man, "wind": wind, "fault": fault,
                        "run": {"duration_s": float(b.duration_s[i]), "seed": int(noise_seed),
                                **({"stop_at_identification": True}
                                   if self.spec.stop_at_identification else {})}})
        return out

