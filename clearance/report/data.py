"""What a report shows, read from a results file: :func:`collect` (the report's data).

Reads a clearance file, or a tuning campaign's file through the verification clearance of its
final design (:class:`clearance.io.view.SubTree`), into one :class:`ReportData`: typed,
frozen records that the verdicts (:mod:`clearance.report.verdicts`), the figures
(:mod:`clearance.report.figures`) and the HTML and Markdown pages
(:mod:`clearance.report.html`) read by attribute.  It never writes and never simulates.

Free-form parts stay JSON as stored (as in :mod:`clearance.campaign.inspection`): the HDF5
attributes and the simulation summary of a worst case, a tuning file's design summaries, the
seeds record and the stored baseline comparison.  The rows of Table 1 are
:class:`clearance.report.table.Table1Row` records.
"""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.inspection import (
    ClearanceInspection,
    Provenance,
    TuningInspection,
)
from clearance.config import finite_or_none
from clearance.errors import StorageError
from clearance.io import layout
from clearance.io.view import SubTree
from clearance.report.table import Table1Row, add_right_bin, table_rows

__all__ = [
    "FILE_KEYS",
    "ROOT_KEYS",
    "BandCase",
    "ConvergenceStage",
    "CriterionAttrs",
    "Design",
    "Figure",
    "Iteration",
    "IterationBounds",
    "VerificationBounds",
    "LpvFit",
    "PaperVerification",
    "ReportData",
    "RunAttributes",
    "SearchBox",
    "SearchData",
    "SearchEnvelope",
    "Source",
    "TuningData",
    "Verdict",
    "WorstCaseData",
    "collect",
    "collect_from",
    "safe_name",
]

_num = finite_or_none


def safe_name(name: str) -> str:
    """A file-name stem from a criterion name taken from the file (no path separators)."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._")
    return s or "x"


# ------------------------------------------------------------------------------ records


@dataclasses.dataclass(frozen=True)
class RunAttributes:
    """The provenance attributes of a results file's root (None where the file has none)."""

    smoke_test: Any = None
    campaign_name: str | None = None
    campaign_source: str | None = None
    campaign_seed: Any = None
    package_version: str | None = None
    schema_version: Any = None
    created_utc: str | None = None
    started_utc: str | None = None
    finished_utc: str | None = None
    completed_utc: str | None = None
    elapsed_s: Any = None
    status: str | None = None
    host: str | None = None
    platform: str | None = None
    python_version: str | None = None
    numpy_version: str | None = None
    numba_version: str | None = None
    parallel_backend: str | None = None
    parallel_workers: Any = None
    resumes: Any = None
    last_resumed_utc: str | None = None


#: The root attributes a report shows (the fields of :class:`RunAttributes`).
ROOT_KEYS = tuple(f.name for f in dataclasses.fields(RunAttributes))

#: Keys of :func:`clearance.campaign.inspect_results` that describe the file (not one
#: clearance in it): for a tuning file they come from the file root.
FILE_KEYS = (
    "file",
    "status",
    "kind",
    "campaign",
    "campaign_type",
    "schema_version",
    "package_version",
    "created_utc",
    "completed_utc",
    "elapsed_s",
    "host",
    "seed",
    "parallel_backend",
    "tuning",
    "warnings",
)


@dataclasses.dataclass(frozen=True)
class CriterionAttrs:
    """What the report uses of a criterion group's attributes: its kind (``false_alarm``,
    ``detection``, ``detection_time``, ``frequency_error``), label, sense, value (the bound),
    worst stage, search bound and the J_th its runs used."""

    kind: str | None = None
    label: str | None = None
    sense: str | None = None
    value: Any = None
    worst_stage: str | None = None
    search_bound: Any = None
    threshold_used: Any = None


@dataclasses.dataclass(frozen=True)
class WorstCaseData:
    """A complete stored worst case: its attributes (``summary_json`` left out), the run's
    summary (:meth:`clearance.simulation.result.SimulationResult.summary`), the history
    channels (name -> (n_t,)) and the scenario text.  ``drawn_threshold`` is the J_th of the
    history held, ``replayed_from`` the J_th the run was made with when it was replayed at
    the campaign's (:func:`clearance.report.search_figures.worst_at_campaign_threshold`)."""

    attrs: Mapping[str, Any]
    summary: Mapping[str, Any]
    channels: Mapping[str, np.ndarray]
    scenario_toml: str | None
    drawn_threshold: float | None = None
    replayed_from: float | None = None

    def to_json(self) -> dict[str, Any]:
        """The ``worst`` entry of ``report.json``: attributes and summary."""
        return {"attrs": self.attrs, "summary": self.summary}


@dataclasses.dataclass(frozen=True)
class ConvergenceStage:
    """The convergence of one search stage: best value so far (n,) against the number of
    evaluated points (n,)."""

    stage: str
    method: str | None
    status: str | None
    evaluations: np.ndarray
    best: np.ndarray


@dataclasses.dataclass(frozen=True)
class BandCase:
    """The points of a ϑ_det criterion over an OFC band: the frequency (n,) [Hz] and ϑ (n,)
    of every feasible evaluation, the band's frequency range and the requirement curve
    A_req(f) (``a_req_hz``, ``a_req_mm``)."""

    case: str
    a_req_hz: list[float]
    a_req_mm: list[float]
    frequency_hz: tuple[float, float]
    f: np.ndarray
    theta: np.ndarray


@dataclasses.dataclass(frozen=True)
class SearchBox:
    """The searched V_cas [kt] and altitude [ft] bounds of a criterion (None: not searched)."""

    vcas_kt: tuple[float, float] | None
    altitude_ft: tuple[float, float] | None


@dataclasses.dataclass(frozen=True)
class SearchEnvelope:
    """The plant's flight envelope Π: V_cas [kt] and altitude [ft] bounds, the Mach limit
    M_MO and the envelope parameters (for the Mach limit line)."""

    vcas_kt: tuple[float, float]
    altitude_ft: tuple[float, float]
    mach_max: float
    params: Any


@dataclasses.dataclass(frozen=True)
class SearchData:
    """What the search figure of one criterion draws
    (:func:`clearance.report.search_figures.search_data`): its kind, which values are
    critical (``sense``: ``max`` or ``min``), the value's unit, and per evaluated scenario
    (n each) the value, V_cas [kt], altitude [ft], manoeuvre kind and wind class names and
    the varying parameters (column -> (n,)); the searched box, the envelope, the points
    outside Π (never simulated, left out) and the stages read."""

    kind: str
    sense: str
    unit: str
    value: np.ndarray
    vcas_kt: np.ndarray
    altitude_ft: np.ndarray
    maneuver_kind: list[str]
    wind: list[str]
    parallel: Mapping[str, np.ndarray]
    box: SearchBox
    envelope: SearchEnvelope
    not_simulated: int
    stages: list[str]


@dataclasses.dataclass(frozen=True)
class TuningData:
    """The tuning of a tuning campaign's file (:mod:`clearance.tuning`): the Pareto front
    (n, 2: normalised gap, worst ϑ_det), the chosen and the paper's design (their stored
    summaries, JSON), every evaluated design (m, 2), the choice rule, status, objectives,
    whether the front is the final one (else of iteration ``front_iteration``), whether the
    run's final summary is in the file, and the library's speed-up record."""

    front: np.ndarray
    chosen: Mapping[str, Any] | None
    paper: Mapping[str, Any] | None
    population: np.ndarray
    rule: Any
    status: str
    objectives: list[str]
    evaluations: int
    final_front: bool
    front_iteration: int | None
    final_summary: bool
    speedup: Mapping[str, Any] | None


@dataclasses.dataclass(frozen=True)
class LpvFit:
    """An LPV-fit results file (``clearance fit-lpv``): provenance, the held-out quality of
    each model (model -> metric -> value), the fit's attributes and fitted coefficients;
    ``summary``, ``fit`` and ``coefficients`` are None where the file has no such group."""

    file: str
    method: Any
    command: Any
    models: Mapping[str, Mapping[str, Any]]
    created_utc: Any
    package_version: Any
    summary: Mapping[str, Any] | None = None
    fit: Mapping[str, Any] | None = None
    coefficients: Mapping[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The ``lpv`` entry of ``report.json`` (the groups the file lacks left out)."""
        out = {k: getattr(self, k) for k in ("file", "method", "command", "models",
                                             "created_utc", "package_version")}
        out.update({k: getattr(self, k) for k in ("summary", "fit", "coefficients")
                    if getattr(self, k) is not None})
        return out


@dataclasses.dataclass(frozen=True)
class Source:
    """Which verification clearance the sections of a tuning file's report show: its group,
    iteration (None: none in the file yet), the final tuning iteration, its status, whether
    it was verified, the criteria the library was optimistic about, the tuning's status and
    the sentence the report prints."""

    prefix: str
    iteration: int | None
    final_iteration: int | None
    status: str | None
    verified: bool | None
    fails: list[str]
    tuning_status: Any
    text: str = ""


@dataclasses.dataclass(frozen=True)
class Design:
    """An FDD design: α, β, γ [1/s] (eq. 13) and J_th (eq. 14); None where not readable."""

    alpha: float | None
    beta: float | None
    gamma: float | None
    J_th: float | None


@dataclasses.dataclass(frozen=True)
class IterationBounds:
    """J_f, J_d, the normalised gap (J_d − J_f)/J_d and the worst ϑ_det of a design as the
    residual library predicts them (:class:`VerificationBounds`: as its verification
    clearance found them)."""

    J_f: float | None
    J_d: float | None
    gap_normalized: float | None
    theta_det_worst: float | None


@dataclasses.dataclass(frozen=True)
class VerificationBounds(IterationBounds):
    """:class:`IterationBounds` of a verification clearance, with its status."""

    status: str = "missing"


@dataclasses.dataclass(frozen=True)
class Iteration:
    """One tuning iteration: the chosen design, the library's and the verification's bounds,
    the library size and the verdict (``verified``; ``result`` the text)."""

    iteration: int
    status: str
    alpha: float | None
    beta: float | None
    gamma: float | None
    J_th: float | None
    library: IterationBounds
    verification: VerificationBounds
    library_size: Any
    verified: bool | None
    fails: list[str]
    result: str


@dataclasses.dataclass(frozen=True)
class PaperVerification:
    """The paper design's verification clearance on our plant: its design, bounds (eq. 14-16)
    and ϑ_det per case (eq. 21); ``status`` ``"missing"`` when the file does not hold it."""

    prefix: str
    status: str | None
    design: Design | None
    J_f: float | None
    J_d: float | None
    gap: float | None
    gap_normalized: float | None
    threshold: float | None
    kappa: float | None
    threshold_mode: str | None
    theta_det: Mapping[str, float]
    identified: Mapping[str, bool]
    theta_det_worst: float | None
    verified: bool | None
    fails: list[str]
    missing: list[str]


@dataclasses.dataclass(frozen=True)
class Verdict:
    """One requirement's verdict: ``status`` PASS, FAIL or NOT ASSESSED and its sentence."""

    requirement: str
    status: str
    text: str


@dataclasses.dataclass(frozen=True)
class Figure:
    """A figure of the report: its section id, PNG file name (in the output directory),
    title and caption."""

    section: str
    file: str
    title: str
    caption: str


def _empty_inspection(stages: Mapping[str, str] | None = None) -> ClearanceInspection:
    return ClearanceInspection.from_dict({"stages": dict(stages or {})})


@dataclasses.dataclass(frozen=True)
class ReportData:
    """Everything a report shows of a results file (partial ones too).

    Attributes
    ----------
    inspection
        The file's record (:func:`clearance.campaign.inspect_results`; ``report.json``'s
        ``results``).
    info
        The clearance shown: the file's, or for a tuning file the verification clearance of
        the final design with the file's provenance and warnings.
    root, texts, seeds
        Provenance attributes, stored configuration texts, the seeds record (JSON).
    rows
        Table 1 (:func:`clearance.report.table.table_rows`, with ``right_bin`` and, for a
        tuning file, the paper design's ϑ_det).
    worst, criterion_attrs, validation, convergence, band
        Per criterion: the stored worst case, its attributes, the feasible Monte Carlo values
        (n,), the search stages' convergence, the OFC band points.
    fdd_toml, tuning, lpv, missing, notes
        The FDD text of the clearance shown, the tuning, the LPV fit (``--lpv``), the stages
        not complete, the report's notes.
    source, iterations, paper_verification
        A tuning file's: which verification is shown, every iteration, the paper design's
        verification (None, () and None for a clearance file).
    search, baseline
        What the search figures draw (:func:`clearance.report.search_figures.search_data`)
        and the stored baseline comparison (:func:`clearance.campaign.baseline.read_baseline`).
    verdicts, figures, sections, report_seconds
        Set by :func:`clearance.report.build_report` once the figures are drawn.
    """

    inspection: ClearanceInspection | TuningInspection
    info: ClearanceInspection
    root: RunAttributes = RunAttributes()
    texts: Mapping[str, str] = dataclasses.field(default_factory=dict)
    seeds: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    rows: tuple[Table1Row, ...] = ()
    worst: Mapping[str, WorstCaseData] = dataclasses.field(default_factory=dict)
    criterion_attrs: Mapping[str, CriterionAttrs] = dataclasses.field(default_factory=dict)
    validation: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    convergence: Mapping[str, tuple[ConvergenceStage, ...]] = dataclasses.field(
        default_factory=dict)
    band: Mapping[str, BandCase] = dataclasses.field(default_factory=dict)
    fdd_toml: str | None = None
    tuning: TuningData | None = None
    lpv: LpvFit | None = None
    missing: Mapping[str, str] = dataclasses.field(default_factory=dict)
    notes: tuple[str, ...] = ()
    source: Source | None = None
    iterations: tuple[Iteration, ...] = ()
    paper_verification: PaperVerification | None = None
    search: Mapping[str, SearchData] = dataclasses.field(default_factory=dict)
    baseline: Mapping[str, Any] | None = None
    verdicts: tuple[Verdict, ...] = ()
    figures: tuple[Figure, ...] = ()
    sections: tuple[str, ...] = ()
    report_seconds: float = 0.0

    def kind_of(self, criterion: str) -> str | None:
        """The kind of a criterion (None when its attributes were not read)."""
        a = self.criterion_attrs.get(criterion)
        return None if a is None else a.kind

    def search_bound(self, criterion: str) -> float | None:
        """The search bound of a criterion (None without one)."""
        a = self.criterion_attrs.get(criterion)
        return None if a is None else _num(a.search_bound)

    def to_json(self) -> dict[str, Any]:
        """``report.json``: the file's inspection, Table 1, verdicts, baseline, missing
        stages, figures, sections, notes, the LPV fit and the worst cases; for a tuning file
        also ``verification``, ``paper_verification`` and ``iterations``."""
        out: dict[str, Any] = {
            "results": self.inspection.to_dict(),
            "table1": [r.to_dict() for r in self.rows],
            "verdicts": [dataclasses.asdict(v) for v in self.verdicts],
            "baseline": self.baseline,
            "missing": dict(self.missing),
            "figures": [dataclasses.asdict(f) for f in self.figures],
            "sections": list(self.sections),
            "notes": list(self.notes),
            "lpv": self.lpv.to_json() if self.lpv is not None else None,
            "worst": {k: w.to_json() for k, w in self.worst.items()},
        }
        if self.source is not None:
            b, ci = self.info.bounds, self.info.to_dict()
            out["verification"] = dict(
                dataclasses.asdict(self.source), J_f=b.J_f, J_d=b.J_d, gap=b.gap,
                threshold=b.threshold, kappa=b.kappa, stages=ci["stages"],
                validation=ci["validation"])
            pv = self.paper_verification
            out["paper_verification"] = None if pv is None else dataclasses.asdict(pv)
            out["iterations"] = [dataclasses.asdict(h) for h in self.iterations]
        return out


# ------------------------------------------------------------------------------ reading


def _planned(root: Mapping[str, Any], name: str) -> list[str]:
    pre = f"{name}/"
    return [
        s[len(pre) :]
        for s in root.get("stages", [])
        if s.startswith(pre) and "/" not in s[len(pre) :]
    ]


def _read_lpv(path: str | Path) -> LpvFit:
    """The LPV-fit results file ``path`` (``clearance fit-lpv``)."""
    from clearance.io.storage import open_results

    with open_results(path, "r", kind="lpv-fit") as rf:
        root = rf.read_attrs("/")
        models: dict[str, dict[str, Any]] = {}
        if rf.has("validation/heldout"):
            for m in rf.list("validation/heldout"):
                models[m] = {k: v for k, v in rf.read_attrs(f"validation/heldout/{m}").items()
                             if _num(v) is not None}
        return LpvFit(
            file=str(path), method=root.get("method"), command=root.get("command"),
            models=models, created_utc=root.get("created_utc"),
            package_version=root.get("package_version"),
            summary=rf.read_attrs("validation") if rf.has("validation") else None,
            fit=rf.read_attrs("fit") if rf.has("fit") else None,
            coefficients=(rf.read_attrs("coefficients/fit") if rf.has("coefficients/fit")
                          else None))


def _front(rf: Any, objs: list[str], its: list[int], is_tuning: bool
           ) -> tuple[np.ndarray, str | None, int | None] | None:
    """The tuning front (n, 2: gap, worst ϑ_det), the group it was read from and its
    iteration (None: the final front); None when the file has no tuning at all."""
    front_group, front_it = "tuning", None
    if not rf.has(layout.TUNING_FRONT_F):
        done = [i for i in its if rf.has(layout.iteration_group(i) + "/front_F")]
        if not its and not is_tuning:
            return None
        front_group, front_it = (
            (layout.iteration_group(done[-1]), done[-1]) if done else (None, None)
        )
    if front_group is None:
        return np.zeros((0, 2)), None, None
    F = np.atleast_2d(np.asarray(rf.read_array(front_group, "front_F"), float))
    if "gap" not in objs or "theta_det" not in objs or F.shape[1] != len(objs):
        raise ValueError(f"objectives {objs} do not match front_F of shape {F.shape}")
    front = np.column_stack([-F[:, objs.index("gap")], F[:, objs.index("theta_det")]])
    return front, front_group, front_it


def _read_tuning(rf: Any, fallback: Mapping[str, Any] | None = None) -> TuningData | None:
    """The tuning front, the chosen and the paper's design, every evaluated design, from the
    ``/tuning`` group of a tuning campaign (:mod:`clearance.tuning.campaign`); None without.

    An unfinished tuning (no final ``front_F`` yet) gives the front of its last iteration
    that has one (``front_iteration``; an empty front when none has) and, without the
    ``summary_json`` of a finished run, the chosen design of ``fallback`` (the ``tuning``
    object of :func:`clearance.tuning.campaign.inspect_tuning`).  A tuning file always gives
    a record (``status`` ``"missing"`` before its ``/tuning`` group exists).
    """
    from clearance.tuning.campaign import iteration_numbers

    is_tuning = layout.is_tuning_root(rf.read_attrs("/"))
    if not rf.has("tuning") and not is_tuning:
        return None
    its = iteration_numbers(rf)
    a = rf.read_attrs("tuning") if rf.has("tuning") else {}
    objs = [str(o) for o in a.get("objectives", ["gap", "theta_det"])]
    fr = _front(rf, objs, its, is_tuning)
    if fr is None:
        return None
    front, front_group, front_it = fr
    summary = json.loads(a["summary_json"]) if "summary_json" in a else {}
    if not summary and fallback and fallback.get("alpha") is not None:
        summary = {k: v for k, v in fallback.items() if k != "status"}
    pop = []
    for it in its:
        g = layout.iteration_group(it)
        if rf.has(f"{g}/generations"):
            rows = rf.read_array(g, "generations")
            pop.append(np.column_stack([rows["gap_normalized"], rows["theta_det_worst"]]))
    pop_arr = np.vstack(pop) if pop else np.zeros((0, 2))
    pop_arr = pop_arr[np.isfinite(pop_arr).all(axis=1)]
    return TuningData(
        front=front,
        chosen=summary or None,
        paper=summary.get("paper_design") if summary else None,
        population=pop_arr,
        rule=summary.get("rule"),
        status=a.get("status", "missing"),
        objectives=objs,
        evaluations=int(len(pop_arr)),
        final_front=front_group == "tuning",
        front_iteration=front_it,
        final_summary="summary_json" in a,
        speedup=summary.get("speedup") if summary else None,
    )


def _read_clearance(rf: Any) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The per-criterion contents of one clearance.

    ``rf`` is a campaign results file or a :class:`clearance.io.view.SubTree` of a clearance
    sub-tree.

    Returns
    -------
    fields
        The :class:`ReportData` fields ``criterion_attrs``, ``worst`` (each complete worst
        case: attrs, summary, history channels, scenario text), ``validation`` (the feasible
        Monte Carlo values), ``convergence`` (best so far of every search stage) and
        ``band``, criterion -> value each.
    notes
        One line per criterion that could not be read completely.
    """
    out: dict[str, dict[str, Any]] = {k: {} for k in ("criterion_attrs", "worst", "validation",
                                                        "convergence", "band")}
    notes: list[str] = []
    root = rf.read_attrs("/")
    for name in root.get("criteria", []):
        g = layout.criterion_group(name)
        if not rf.has(g):
            continue
        try:
            ga = rf.read_attrs(g)
            out["criterion_attrs"][name] = CriterionAttrs(
                **{f.name: ga.get(f.name) for f in dataclasses.fields(CriterionAttrs)})
            worst = _read_worst(rf, f"{g}/worst")
            if worst is not None:
                out["worst"][name] = worst
            band = _band_case(ga) if ga.get("kind") == "detection_time" else None
            out["convergence"][name] = _read_stages(rf, out["validation"], root, name, band)
            if band is not None and band["f"]:
                out["band"][name] = BandCase(
                    case=name.split("/", 1)[-1], a_req_hz=band["a_req_hz"],
                    a_req_mm=band["a_req_mm"], frequency_hz=band["frequency_hz"],
                    f=np.concatenate(band["f"]), theta=np.concatenate(band["theta"]))
        except (KeyError, ValueError, TypeError, StorageError) as exc:
            notes.append(f"{name}: could not be read completely ({exc})")
    return out, notes


def _read_worst(rf: Any, wg: str) -> WorstCaseData | None:
    """A complete stored worst case (group ``wg``): its attributes, summary, history channels
    and scenario text; None when it is not complete."""
    if not (rf.has(wg) and rf.read_attrs(wg).get("status") == "complete"):
        return None
    wa = rf.read_attrs(wg)
    ch = (
        {k: rf.read_array(f"{wg}/history", k) for k in rf.list(f"{wg}/history")}
        if rf.has(f"{wg}/history")
        else {}
    )
    scen = rf.read_array(wg, "scenario_toml") if rf.has(f"{wg}/scenario_toml") else None
    return WorstCaseData(
        attrs={k: v for k, v in wa.items() if k != "summary_json"},
        summary=json.loads(wa.get("summary_json", "{}")),
        channels=ch,
        scenario_toml=scen if isinstance(scen, str) else None,
    )


def _read_stages(rf: Any, validation: dict[str, np.ndarray], root: Mapping[str, Any],
                 name: str, band: dict[str, Any] | None) -> tuple[ConvergenceStage, ...]:
    """The stages of criterion ``name``: the convergence history (best so far against
    evaluations) of each, the Monte Carlo values into ``validation`` and, for a band
    case, the (frequency, ϑ) points of every feasible evaluation into ``band``."""
    from clearance.search.stage import convergence_history, stage_rows

    g = layout.criterion_group(name)
    stages = []
    for s in _planned(root, name):
        sg = f"{g}/{s}"
        if s == "worst" or not rf.has(sg):
            continue
        sa = rf.read_attrs(sg)
        rows = stage_rows(rf, sg)
        if band is not None and rows is not None:
            ok = rows["feasible"] == 1
            fr = rows["x"][ok][:, band["index"]] if band["index"] >= 0 else np.zeros(
                int(ok.sum()))
            lo, hi = band["frequency_hz"]
            band["f"].append(lo * (hi / lo) ** np.asarray(fr, float))
            band["theta"].append(np.asarray(rows["value"][ok], float))
        if s == "validation" and rows is not None:
            vals = rows["value"][rows["feasible"] == 1]
            validation[name] = np.asarray(vals, float)
        if sa.get("status") == "complete" and rf.has(f"{sg}/history"):
            hist = rf.read_array(sg, "history")
        else:
            hist = convergence_history(rows) if rows is not None else None
        if hist is not None and len(hist):
            stages.append(ConvergenceStage(
                stage=s, method=sa.get("method"), status=sa.get("status"),
                evaluations=np.asarray(hist["evaluations"], float),
                best=np.asarray(hist["best_value"], float)))
    return tuple(stages)


def _band_case(ga: Mapping[str, Any]) -> dict[str, Any] | None:
    """The band fault case of a ϑ_det criterion (from its ``space_json``), or None."""
    try:
        spec = json.loads(ga.get("space_json", "{}"))
        faults = spec.get("faults") or []
        if len(faults) != 1 or not faults[0].get("a_req_hz"):
            return None
        f = faults[0]
        names = list(ga.get("variables", []))
        lo, hi = (float(v) for v in f["frequency_hz"])
    except (TypeError, ValueError, KeyError):
        return None
    return {"frequency_hz": (lo, hi), "a_req_hz": [float(v) for v in f["a_req_hz"]],
            "a_req_mm": [float(v) for v in f["a_req_mm"]],
            "index": names.index("fault.frequency") if "fault.frequency" in names else -1,
            "f": [], "theta": []}


def _fdd_design(text: Any) -> Design:
    """α, β, γ and J_th of a stored FDD text (None where it is not readable)."""
    from clearance.config import tomllib

    try:
        t = tomllib.loads(text)["fdd"] if isinstance(text, str) else {}
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        t = {}
    if not isinstance(t, Mapping):
        t = {}
    return Design(alpha=_num(t.get("alpha")), beta=_num(t.get("beta")),
                  gamma=_num(t.get("gamma_per_s")), J_th=_num(t.get("threshold")))


def _paper_enabled(root: Mapping[str, Any]) -> bool:
    """Whether the stored tuning campaign text asks for the paper design's verification
    (``[tuning] paper``, default on, as in
    :func:`clearance.tuning.campaign.parse_tuning_campaign`)."""
    from clearance.config import tomllib

    try:
        t = tomllib.loads(str(root.get("campaign_toml", ""))).get("tuning", {})
    except tomllib.TOMLDecodeError:
        return True
    p = t.get("paper", {}) if isinstance(t, Mapping) else {}
    if isinstance(p, bool):
        return p
    return not isinstance(p, Mapping) or bool(p.get("enabled", True))


def _source_text(src: Source) -> str:
    """Which verification clearance the sections of a tuning report show, and its state."""
    it, final = src.iteration, src.final_iteration
    if it is None:
        where = (
            "before its first tuning iteration"
            if final is None
            else f"before the verification of iteration {final}"
        )
        return (
            "No verification clearance is in the file yet (the tuning campaign stopped "
            f"{where}): J_f, J_d, Table 1, the Monte Carlo validation, the convergence of "
            "the searches and the baseline comparison of the chosen design are missing."
        )
    latest = final is None or final == it
    s = (
        "These results are the fresh verification clearance of the "
        + ("final (chosen) design" if latest else "latest design that has one")
        + f", iteration {it} ({src.prefix})"
    )
    if src.status != "complete":
        s += (
            f": the verification is {src.status} (not finished), so its verdict on "
            "the library's prediction is not known yet; missing stages are listed under "
            "Stages"
        )
    elif src.verified is True:
        s += ": VERIFIED, the fresh clearance is no worse than the residual library predicted"
    elif src.verified is False:
        fails = ", ".join(src.fails or []) or "some criteria"
        s += (
            f": NOT VERIFIED, the residual library was OPTIMISTIC about {fails}; the values "
            "shown are the fresh (worse) ones"
        )
    else:
        s += ": the verification is complete, its comparison with the library is not recorded"
    if not latest:
        s += (
            f".  The design of iteration {final} has no verification yet (the campaign "
            "stopped while tuning it) and is not cleared"
        )
    return s + "."




def _iteration(rf: Any, it: int, case_names: list[str]) -> Iteration:
    """Tuning iteration ``it``: the chosen design (α, β, γ, J_th), the library's J_f, J_d
    and worst ϑ_det, the verification's, and the verdict (verified or not)."""
    from clearance.tuning.campaign import read_verification

    ig = layout.iteration_group(it)
    vg = f"{ig}/verification"
    a = rf.read_attrs(ig)
    ch = json.loads(a["chosen_json"]) if "chosen_json" in a else {}
    if "verification_json" in a:
        ver = json.loads(a["verification_json"])
    elif rf.has(vg):
        ver = read_verification(rf, vg, case_names)
    else:
        ver = {}
    vstat = rf.read_attrs(vg).get("status", "partial") if rf.has(vg) else "missing"
    verified = bool(a["verified"]) if "verified" in a else None
    fails = [str(f) for f in a.get("fails", []) if f]
    if verified is True:
        result = "verified"
    elif verified is False:
        result = "OPTIMISTIC" + (f" ({', '.join(fails)})" if fails else "")
    elif vstat == "missing":
        result = "no verification yet" if ch else "tuning not finished"
    else:
        result = f"verification {vstat}"
    keys = ("J_f", "J_d", "gap_normalized", "theta_det_worst")
    return Iteration(
        iteration=it, status=a.get("status", "partial"), alpha=_num(ch.get("alpha")),
        beta=_num(ch.get("beta")), gamma=_num(ch.get("gamma_per_s")),
        J_th=_num(ch.get("threshold")),
        library=IterationBounds(*(_num(ch.get(k)) for k in keys)),
        verification=VerificationBounds(*(_num(ver.get(k)) for k in keys), status=vstat),
        library_size=a.get("library_size"), verified=verified, fails=fails, result=result)


def _paper_verification(rf: Any, path: Path, enabled: bool) -> PaperVerification | None:
    """The paper design's verification clearance (on our plant): its bounds and ϑ_det per
    case; ``status`` ``"missing"`` when the file does not hold it (yet), None when the
    campaign does not verify the paper design."""
    from clearance.campaign.reader import inspect_record
    from clearance.tuning.campaign import PAPER_VERIFICATION

    if not rf.has(PAPER_VERIFICATION) and not enabled:
        return None
    view = SubTree(rf, PAPER_VERIFICATION, merged_root=True)
    rec = inspect_record(view, path)
    pa = rf.read_attrs(layout.PAPER) if rf.has(layout.PAPER) else {}
    rows = {r.case: r for r in rec.theta_det}
    th = [float(r.theta_det) for r in rows.values()]
    b = rec.bounds
    return PaperVerification(
        prefix=PAPER_VERIFICATION,
        status=view.read_attrs("/").get("status"),
        design=_fdd_design(view.read_attrs("/").get("fdd_toml")) if view.exists else None,
        J_f=b.J_f, J_d=b.J_d, gap=b.gap,
        gap_normalized=(b.J_d - b.J_f) / b.J_d if b.J_f is not None and b.J_d else None,
        threshold=b.threshold, kappa=b.kappa, threshold_mode=b.threshold_mode,
        theta_det={c: float(r.theta_det) for c, r in rows.items()},
        identified={c: bool(r.identified) for c, r in rows.items()},
        theta_det_worst=max(th) if th else None,
        verified=bool(pa["verified"]) if "verified" in pa else None,
        fails=[str(f) for f in pa.get("fails", []) if f],
        missing=[s for s, v in rec.stages.items() if v != "complete"],
    )


#: The provenance fields a tuning file's report takes from the file (not the verification).
_FILE_PROVENANCE = tuple(k for k in FILE_KEYS if k in {f.name for f in dataclasses.fields(
    Provenance)})


def _with_file_provenance(rec: ClearanceInspection, file: ClearanceInspection |
                          TuningInspection) -> ClearanceInspection:
    """The clearance ``rec`` with the provenance and warnings of the file's record."""
    pv = dataclasses.replace(rec.provenance, **{k: getattr(file.provenance, k)
                                                for k in _FILE_PROVENANCE})
    return dataclasses.replace(rec, provenance=pv, warnings=tuple(file.warnings))


@dataclasses.dataclass(frozen=True)
class _TuningClearance:
    """The verification clearance a tuning file's report shows (:func:`_tuning_clearance`)."""

    view: SubTree
    info: ClearanceInspection
    source: Source
    missing: dict[str, str]
    iterations: tuple[Iteration, ...]
    paper_verification: PaperVerification | None
    texts: dict[str, str]


def _tuning_clearance(rf: Any, path: Path, tinfo: TuningInspection) -> _TuningClearance:
    """The clearance sections of a tuning file's report: the verification of its final
    design (its view, record, which one it is), the stages not complete, every iteration,
    the paper design's verification and the stored FDD texts of the designs."""
    from clearance.campaign.reader import inspect_record
    from clearance.tuning.campaign import (
        PAPER_VERIFICATION,
        final_verification_iteration,
        iteration_numbers,
    )

    root = rf.read_attrs("/")
    ta = rf.read_attrs("tuning") if rf.has("tuning") else {}
    cases = [str(c) for c in ta.get("case_names", []) if c]
    its = iteration_numbers(rf)
    it = final_verification_iteration(rf)
    final = its[-1] if its else None
    where = it if it is not None else (final if final is not None else 0)
    view = SubTree(rf, layout.verification_group(where), merged_root=True)
    rec = inspect_record(view, path)
    ia = rf.read_attrs(layout.iteration_group(it)) if it is not None else {}
    src = Source(prefix=view.prefix, iteration=it, final_iteration=final,
                 status=rec.provenance.status,
                 verified=bool(ia["verified"]) if "verified" in ia else None,
                 fails=[str(f) for f in ia.get("fails", []) if f],
                 tuning_status=ta.get("status", "missing"))
    src = dataclasses.replace(src, text=_source_text(src))
    short = f"iterations/{where}/verification"
    missing = {k: v for k, v in tinfo.stages.items() if v != "complete"}
    texts: dict[str, str] = {}
    if not rf.has("tuning"):
        missing["tuning"] = "missing"
    if view.exists:
        missing.update({f"{short}/{s}": v for s, v in rec.stages.items() if v != "complete"})
        texts[f"{short}/fdd_toml"] = view.read_attrs("/").get("fdd_toml", "")
    else:
        missing[short] = "missing"
    if final is not None and final != where:
        missing[f"iterations/{final}/verification"] = "missing"
    iterations = tuple(_iteration(rf, i, cases) for i in its)
    pv = _paper_verification(rf, path, _paper_enabled(root))
    if pv is not None and pv.status == "missing":
        missing["paper/verification"] = "missing"
    elif pv is not None:
        texts["paper/verification/fdd_toml"] = (
            SubTree(rf, PAPER_VERIFICATION, merged_root=True).read_attrs("/").get("fdd_toml", "")
        )
    return _TuningClearance(view=view, info=_with_file_provenance(rec, tinfo), source=src,
                            missing=missing, iterations=iterations, paper_verification=pv,
                            texts=texts)


def collect(
    path: str | Path, *, lpv: str | Path | None = None, tuning: str | Path | None = None
) -> ReportData:
    """Everything the report shows, read from a campaign results file (partial ones too).

    For a tuning results file (root attribute ``campaign_type = "tuning"``) the clearance
    parts (``info``, ``rows``, ``worst``, ``validation``, ``convergence``) are read from the
    verification clearance of the final design (:class:`clearance.io.view.SubTree` of
    ``tuning/iterations/<it>/verification``, the last iteration that has one), the
    provenance from the file root.

    Parameters
    ----------
    path
        The results file.
    lpv
        Optional LPV-fit results file (``clearance fit-lpv``) for the ``lpv`` section.
    tuning
        Optional tuning results file whose ``/tuning`` group the tuning section shows when
        ``path`` has none.

    Returns
    -------
    ReportData
        See its attributes; ``verdicts``, ``figures``, ``sections`` are still empty.
    """
    from clearance.results import open_results

    with open_results(path) as r:
        return collect_from(r, lpv=lpv, tuning=tuning)


def _root_texts(root: Mapping[str, Any]) -> dict[str, str]:
    """The configuration texts stored in the file root (``*_toml``, ``plant_toml_*``)."""
    return {k: v for k, v in root.items()
            if (k.endswith("_toml") or k.startswith("plant_toml_")) and isinstance(v, str)}


def _with_paper_design(rows: list[Table1Row], pv: PaperVerification | None
                       ) -> list[Table1Row]:
    """The Table 1 rows with the paper design's ϑ_det and identification (tuning files)."""
    if pv is None:
        return rows
    return [dataclasses.replace(r, paper_design=True,
                                paper_design_theta_det=pv.theta_det.get(r.case),
                                paper_design_identified=pv.identified.get(r.case))
            for r in rows]


def collect_from(r: Any, *, lpv: str | Path | None = None, tuning: str | Path | None = None
                 ) -> ReportData:
    """:func:`collect` of an open :class:`clearance.results.Results` (the file is read
    through it, once)."""
    from clearance.io.storage import open_results

    path, ins, rf = r.path, r.inspection, r.file
    notes: list[str] = []
    root = rf.read_attrs("/")
    texts = _root_texts(root)
    try:
        seeds = json.loads(root.get("seeds_json", "{}"))
    except (TypeError, ValueError):
        seeds = {}
        notes.append("the seeds record (seeds_json) is not readable")
    view: Any = rf
    info = ins if isinstance(ins, ClearanceInspection) else _with_file_provenance(
        ins.clearance or _empty_inspection(ins.stages), ins)
    tc = None
    if layout.is_tuning_root(root):
        try:
            tc = _tuning_clearance(rf, path, ins)
            view, info = tc.view, tc.info
            texts.update(tc.texts)
        except (KeyError, ValueError, TypeError, StorageError) as exc:
            notes.append(f"tuning: the verification clearances could not be read ({exc})")
    fdd_toml = view.read_attrs("/").get("fdd_toml")
    cl, cl_notes = _read_clearance(view)
    notes += cl_notes
    tuning_data = None
    try:
        tuning_data = _read_tuning(rf, ins.tuning if isinstance(ins, TuningInspection)
                                   else None)
    except (KeyError, ValueError, TypeError, StorageError) as exc:
        notes.append(f"tuning: could not be read ({exc})")
    if tuning is not None and tuning_data is None:
        with open_results(tuning, "r", allow_incomplete=True) as tf:
            tuning_data = _read_tuning(tf)
        if tuning_data is None:
            notes.append(f"{tuning}: holds no /tuning/front_F")
    pv = tc.paper_verification if tc is not None else None
    rows = add_right_bin(table_rows(info.to_dict()),
                         {k: w.summary for k, w in cl["worst"].items()})
    rows = _with_paper_design(rows, pv)
    return ReportData(
        inspection=ins, info=info,
        root=RunAttributes(**{k: root.get(k) for k in ROOT_KEYS if k in root}),
        texts=texts, seeds=seeds, rows=tuple(rows), **cl, fdd_toml=fdd_toml, tuning=tuning_data,
        lpv=_read_lpv(lpv) if lpv is not None else None,
        missing=(tc.missing if tc is not None
                 else {k: v for k, v in ins.stages.items() if v != "complete"}),
        notes=tuple(notes), source=tc.source if tc is not None else None,
        iterations=tc.iterations if tc is not None else (), paper_verification=pv)
