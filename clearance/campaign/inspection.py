"""What ``clearance inspect`` shows of a results file, as typed, frozen records.

:func:`clearance.campaign.reader.inspect_record` reads a clearance results file (or a
clearance sub-tree of a tuning file) into a :class:`ClearanceInspection`;
:func:`clearance.tuning.reader.inspect_tuning_record` a tuning file into a
:class:`TuningInspection`.  Their ``to_dict()`` is the JSON of ``clearance inspect --json``
(key for key and in order: the dict every reader of that JSON depends on), and the printed
summaries (:func:`clearance.campaign.reader.format_summary`,
:func:`clearance.tuning.reader.format_tuning_summary`) are built from the records.
``from_dict`` reads such a dict back (a record of an older run, ``clearance run``'s return).

The free-form parts stay JSON as stored: a criterion's re-search statistics, noise check and
run statistics, and a tuning file's summary.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

__all__ = [
    "Bounds",
    "ClearanceInspection",
    "CriterionRecord",
    "FrequencyErrorRow",
    "MonteCarlo",
    "NoiseQuantile",
    "Provenance",
    "StageRecord",
    "ThetaDetRow",
    "TuningInspection",
    "ValidationRecord",
]


@dataclasses.dataclass(frozen=True)
class Provenance:
    """Where a results file comes from: the file, its status and kind, the campaign, the
    package and schema versions, dates, host, run time, cores, seed and backend."""

    file: str
    status: str | None
    kind: str | None
    campaign: str | None
    schema_version: Any
    package_version: str | None
    created_utc: str | None
    completed_utc: str | None
    elapsed_s: float | None
    host: str | None
    cpu_s: float | None
    cores: Any
    core_utilisation: float | None
    seed: Any
    smoke_test: bool
    parallel_backend: str | None


@dataclasses.dataclass(frozen=True)
class Bounds:
    """The clearance's bounds: J_f (eq. 15), J_d (eq. 16), the gap J_d − J_f, the threshold
    J_th (eq. 14) with how it was set (``threshold_mode``, ``kappa``)."""

    J_f: float | None
    J_d: float | None
    gap: float | None
    threshold: float | None
    threshold_mode: str | None
    kappa: float | None
    negative_gap: bool


@dataclasses.dataclass(frozen=True)
class StageRecord:
    """A search or validation stage: method, status, points requested (``evaluations``), of
    them outside Π (never simulated), its worst value (the best so far of a partial stage)
    and run time; ``box``: a search's own bounds inside the criterion's box (variable ->
    ``[lo, hi]`` in the search space's values, the ``bounds`` of its ``[search.NAME]``
    table), None for a search of the whole box."""

    method: str | None
    status: str | None
    evaluations: int
    outside_envelope: int
    worst: float | None
    elapsed_s: float | None
    box: dict[str, list[float]] | None = None


@dataclasses.dataclass(frozen=True)
class NoiseQuantile:
    """How a criterion's value is taken over the sensor noise: the ``rank``-th most critical
    of ``seeds`` noise draws, an upper bound at confidence ``confidence`` of the ``quantile``
    of the criterion over the noise (J_d: of the lower quantile 1 − q)."""

    seeds: int
    quantile: float | None
    confidence: float | None
    rank: int
    #: When the bound comes from re-evaluations (``reevaluation``): their draws per point, the
    #: quantile they bound, the rank of their order statistic and whether each draw ran in a
    #: fresh turbulence realisation (None: the bound is the searches' own statistic above).
    bound_seeds: int | None = None
    bound_quantile: float | None = None
    bound_rank: int | None = None
    bound_fresh_wind: bool | None = None

    def text(self) -> str:
        """``q = 0.7 at 90 % (8 draws, rank 1)``, with the re-evaluation's statistic first
        when the bound is taken over re-evaluations."""
        own = (f"q = {self.quantile:g} at {100 * (self.confidence or 0):g} % ({self.seeds} "
               f"draws, rank {self.rank})" if self.quantile is not None
               else f"worst of {self.seeds} draws")
        if self.bound_seeds is None:
            return own
        q = self.quantile if self.bound_quantile is None else self.bound_quantile
        return (f"bound: q = {q:g} at {100 * (self.confidence or 0):g} % "
                f"({self.bound_seeds} draws per re-evaluated point, rank {self.bound_rank}"
                + (", each in a fresh turbulence realisation" if self.bound_fresh_wind else "")
                + f"); searches: {own}")


@dataclasses.dataclass(frozen=True)
class CriterionRecord:
    """A criterion: kind, value (its bound), the independent searches' statistics
    (``re_search``), the worst stage, the search bound, every stage, the search variables,
    the noise handling, and (once computed) the worst case's fresh-noise check, the run
    statistics and the identification rules compared on the validation runs
    (:mod:`clearance.campaign.rules`; JSON as stored)."""

    kind: str | None
    value: float | None
    re_search: Mapping[str, Any] | None
    worst_stage: str | None
    search_bound: float | None
    stages: Mapping[str, StageRecord]
    variables: tuple[str, ...]
    noise: NoiseQuantile
    noise_check: Mapping[str, Any] | None = None
    run_statistics: Mapping[str, Any] | None = None
    rule_comparison: Mapping[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {"kind": self.kind, "value": self.value, "re_search": self.re_search,
               "worst_stage": self.worst_stage, "search_bound": self.search_bound,
               "stages": {k: dataclasses.asdict(v) for k, v in self.stages.items()},
               "variables": list(self.variables), "noise": dataclasses.asdict(self.noise)}
        if self.noise_check is not None:
            out["noise_check"] = self.noise_check
        if self.run_statistics is not None:
            out["run_statistics"] = self.run_statistics
        if self.rule_comparison is not None:
            out["rule_comparison"] = self.rule_comparison
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> CriterionRecord:
        return cls(kind=d.get("kind"), value=d.get("value"), re_search=d.get("re_search"),
                   worst_stage=d.get("worst_stage"), search_bound=d.get("search_bound"),
                   stages={k: StageRecord(**v) for k, v in d.get("stages", {}).items()},
                   variables=tuple(d.get("variables", [])), noise=NoiseQuantile(**d["noise"]),
                   noise_check=d.get("noise_check"), run_statistics=d.get("run_statistics"),
                   rule_comparison=d.get("rule_comparison"))


@dataclasses.dataclass(frozen=True)
class ValidationRecord:
    """A criterion's Monte Carlo validation: samples, exceedances of the bound, worst value,
    the 95 % upper confidence bound of the exceedance probability and its sentence."""

    n: int
    exceedances: int
    worst: float | None
    p95_upper: float | None
    text: str | None


@dataclasses.dataclass(frozen=True)
class MonteCarlo:
    """J_f's validation as the ``montecarlo`` entry: n, exceedances, max θ, 95 % bound."""

    n: int
    exceedances: int
    max_theta: float | None
    p95_upper: float | None


@dataclasses.dataclass(frozen=True)
class ThetaDetRow:
    """A row of Table 1: an OFC case's ϑ_det (eq. 21) and t_id − t_f, whether and where it
    was identified.  ``derived``: read from ``results/<criterion>`` (with the missed-
    identification bound, the misses and the run horizon), else from the stored worst case
    before the results were derived (without them)."""

    case: str
    type: str
    frequency_hz: float
    amplitude_mm: float
    t_detec_s: float
    t_id_minus_tf_s: float | None
    theta_det: float
    identified: bool
    identified_hz: float | None
    derived: bool = True
    missed_lower_bound: float | None = None
    n_missed: int = 0
    horizon_t_detec: float | None = None
    #: A Table 1 point below its kind's A_req(f): that A_req [mm] (reported, not required;
    #: ``FaultCase.below_a_req_mm``); None for a requirement.
    a_req_mm: float | None = None

    _BASE = ("case", "type", "frequency_hz", "amplitude_mm", "t_detec_s", "t_id_minus_tf_s",
             "theta_det", "identified", "identified_hz")
    _DERIVED = ("missed_lower_bound", "n_missed", "horizon_t_detec")

    @property
    def required(self) -> bool:
        """Whether ϑ_det ≤ 1 is required of the case (not a point below A_req(f))."""
        return self.a_req_mm is None

    def to_dict(self) -> dict[str, Any]:
        keys = self._BASE + (self._DERIVED if self.derived else ())
        out = {k: getattr(self, k) for k in keys}
        if self.a_req_mm is not None:
            out["a_req_mm"] = self.a_req_mm
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ThetaDetRow:
        derived = "n_missed" in d
        return cls(**{k: d[k] for k in cls._BASE + (cls._DERIVED if derived else ())},
                   derived=derived, a_req_mm=d.get("a_req_mm"))


@dataclasses.dataclass(frozen=True)
class FrequencyErrorRow:
    """An OFC case's frequency error at its worst case: whether the identified bin holds the
    OFC's frequency (``violation`` when it does not or nothing was identified, and the case
    is required).  ``frequency_offset``: how far (relative) the true frequency lies outside
    the named bin; ``edge_tolerance``: the criterion's tolerance on it (None: the simulator's
    2 %); ``required``: False for a Table 1 point below A_req(f) (reported only)."""

    case: str
    type: str
    frequency_hz: float
    amplitude_mm: float
    frequency_error: Any
    identified: bool
    identified_hz: float | None
    violation: bool
    frequency_offset: float | None = None
    edge_tolerance: float | None = None
    required: bool = True


@dataclasses.dataclass(frozen=True)
class ClearanceInspection:
    """What a clearance results file holds (partial files too): provenance, every planned
    stage's status, the bounds, the evaluations and validation per criterion, Table 1, the
    frequency errors, the criteria and the warnings."""

    provenance: Provenance
    stages: Mapping[str, str]
    bounds: Bounds
    evaluations: Mapping[str, int]
    validation: Mapping[str, ValidationRecord]
    theta_det: tuple[ThetaDetRow, ...]
    frequency_error: tuple[FrequencyErrorRow, ...]
    criteria: Mapping[str, CriterionRecord]
    warnings: tuple[str, ...]

    @property
    def montecarlo(self) -> MonteCarlo | None:
        """J_f's Monte Carlo validation, or None without one."""
        v = self.validation.get("J_f")
        return None if v is None else MonteCarlo(v.n, v.exceedances, v.worst, v.p95_upper)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict of ``clearance inspect --json``."""
        mc = self.montecarlo
        return {
            **dataclasses.asdict(self.provenance),
            "stages": dict(self.stages),
            **dataclasses.asdict(self.bounds),
            "evaluations": dict(self.evaluations),
            "montecarlo": None if mc is None else dataclasses.asdict(mc),
            "validation": {k: dataclasses.asdict(v) for k, v in self.validation.items()},
            "theta_det": [r.to_dict() for r in self.theta_det],
            "frequency_error": [dataclasses.asdict(r) for r in self.frequency_error],
            "criteria": {k: c.to_dict() for k, c in self.criteria.items()},
            "warnings": list(self.warnings),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ClearanceInspection:
        """The record of a :meth:`to_dict` dict."""
        return cls(
            provenance=Provenance(**{f.name: d.get(f.name)
                                     for f in dataclasses.fields(Provenance)}),
            stages=dict(d.get("stages", {})),
            bounds=Bounds(**{f.name: d.get(f.name) for f in dataclasses.fields(Bounds)}),
            evaluations=dict(d.get("evaluations", {})),
            validation={k: ValidationRecord(**v) for k, v in d.get("validation", {}).items()},
            theta_det=tuple(ThetaDetRow.from_dict(r) for r in d.get("theta_det", [])),
            frequency_error=tuple(FrequencyErrorRow(**r) for r in d.get("frequency_error", [])),
            criteria={k: CriterionRecord.from_dict(c) for k, c in d.get("criteria", {}).items()},
            warnings=tuple(d.get("warnings", [])),
        )


#: The provenance keys of a tuning file's ``inspect --json`` (its own, over the verification's).
_TUNING_PROVENANCE = ("file", "status", "kind", "campaign_type", "campaign", "schema_version",
                      "package_version", "created_utc", "completed_utc", "elapsed_s", "host",
                      "seed", "parallel_backend")


@dataclasses.dataclass(frozen=True)
class TuningInspection:
    """What a tuning results file holds: its provenance (the file root's; run time, cores and
    utilisation are not recorded for a tuning run), the stages of the whole tuning campaign,
    the tuning summary (JSON as stored: the chosen design, its verification, the history; of
    a partial run what is known so far) and the warnings; ``clearance`` is the inspection of
    the final design's (last) verification clearance, None before one."""

    provenance: Provenance
    stages: Mapping[str, str]
    tuning: Mapping[str, Any]
    warnings: tuple[str, ...]
    clearance: ClearanceInspection | None = None
    campaign_type: str = "tuning"

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict of ``clearance inspect --json``: the verification clearance's
        keys, updated with the tuning file's."""
        out = self.clearance.to_dict() if self.clearance is not None else {}
        pv = dataclasses.asdict(self.provenance)
        out.update({k: self.campaign_type if k == "campaign_type" else pv[k]
                    for k in _TUNING_PROVENANCE})
        out.update({"stages": dict(self.stages), "tuning": self.tuning,
                    "warnings": list(self.warnings)})
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TuningInspection:
        """The record of a :meth:`to_dict` dict."""
        pv = {f.name: (d.get(f.name) if f.name in _TUNING_PROVENANCE else None)
              for f in dataclasses.fields(Provenance)}
        pv["smoke_test"] = bool(d.get("smoke_test", False))
        # the verification clearance's keys (to_dict overwrites the shared ones again)
        base = ClearanceInspection.from_dict(d) if "criteria" in d else None
        return cls(provenance=Provenance(**pv), stages=dict(d.get("stages", {})),
                   tuning=d.get("tuning") or {}, warnings=tuple(d.get("warnings", [])),
                   clearance=base, campaign_type=d.get("campaign_type", "tuning"))

    @property
    def file(self) -> str:
        return self.provenance.file

    @property
    def status(self) -> str | None:
        return self.provenance.status

    @property
    def campaign(self) -> str | None:
        return self.provenance.campaign

    @property
    def elapsed_s(self) -> float | None:
        return self.provenance.elapsed_s
