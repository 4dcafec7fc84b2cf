"""Reading a clearance results file: the open, the ``inspect`` record and the per-group reads.

The group paths come from :mod:`clearance.io.layout`; the typed face over all of this (bounds,
stages, worst cases, decoded evaluations) is :func:`clearance.results.open_results`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from clearance.campaign.inspection import (
    Bounds,
    ClearanceInspection,
    CriterionRecord,
    FrequencyErrorRow,
    NoiseQuantile,
    Provenance,
    StageRecord,
    ThetaDetRow,
    TuningInspection,
    ValidationRecord,
)
from clearance.campaign.spec import SMOKE_NOTE
from clearance.config import finite_or_none
from clearance.errors import StorageError
from clearance.io import layout
from clearance.io.lock import raise_if_held
from clearance.io.storage import open_results
from clearance.search.stage import stage_options

__all__ = ["RESULTS_KIND", "decode_rows", "format_summary", "inspect_clearance", "inspect_file",
           "inspect_record", "open_read", "stage_attrs", "summary_tail", "unit_suffixed"]

#: The ``kind`` of a campaign results file (clearance and tuning campaigns alike).
RESULTS_KIND = "campaign"

_num = finite_or_none


def stage_attrs(rf: Any, group: str) -> dict[str, Any]:
    """The attributes of ``group``, or ``{}`` when the file does not hold it (yet)."""
    return rf.read_attrs(group) if rf.has(group) else {}


def open_read(path: str | Path) -> Any:
    """Open a campaign (or tuning campaign) results file for reading, a partial one too.

    A file a live process is writing is a one-line error naming that process.
    """
    path = Path(path)
    try:
        return open_results(path, "r", kind=RESULTS_KIND, allow_incomplete=True)
    except StorageError as exc:
        if "unable to lock file" in str(exc):
            raise_if_held(path)  # names the writer when it is one of ours
            raise StorageError(f"{path}: is open for writing by another process (a running "
                               "campaign shows its progress itself; inspect the file once it "
                               "has stopped or finished)") from None
        raise


def inspect_file(rf: Any, path: Path) -> dict[str, Any]:
    """What a clearance results file holds, as one JSON-ready dict (partial files too): the
    :meth:`~clearance.campaign.inspection.ClearanceInspection.to_dict` of
    :func:`inspect_record`.

    ``rf`` is an open file (:func:`open_read`) or a clearance sub-tree of one (a tuning
    campaign's verification, :class:`clearance.io.view.SubTree`).

    Keys: ``file``, ``status``, ``campaign``, ``schema_version``, ``package_version``,
    ``created_utc``, ``completed_utc``, ``host``, ``seed``, ``stages`` (name -> ``complete`` |
    ``partial`` | ``missing``), ``J_f``, ``J_d``, ``gap``, ``threshold``, ``kappa``,
    ``evaluations`` (per criterion), ``montecarlo`` (J_f's validation: ``n``,
    ``exceedances``, ``max_theta``, ``p95_upper``), ``validation`` (per criterion),
    ``theta_det`` (list of ``{type, frequency_hz, t_detec_s, t_id_minus_tf_s, theta_det}``),
    ``frequency_error``, ``criteria`` (per criterion: value, worst stage, per-stage bests,
    noise quantile, re-search statistics), ``warnings``.
    """
    return inspect_record(rf, path).to_dict()


def inspect_record(rf: Any, path: Path) -> ClearanceInspection:
    """What a clearance results file (or clearance sub-tree) holds, as a typed record
    (:class:`~clearance.campaign.inspection.ClearanceInspection`; partial files too)."""
    root = rf.read_attrs("/")
    planned = list(root.get("stages", []))
    stages = _stage_status(rf, planned)
    res = rf.read_attrs(layout.RESULTS) if rf.has(layout.RESULTS) else {}
    crits: dict[str, CriterionRecord] = {}
    evaluations: dict[str, int] = {}
    validation: dict[str, ValidationRecord] = {}
    theta: list[ThetaDetRow] = []
    for name in root.get("criteria", []):
        g = layout.criterion_group(name)
        if not rf.has(g):
            evaluations[name] = 0
            continue
        ca = rf.read_attrs(g)
        per = _stage_records(rf, name, planned, stages)
        evaluations[name] = sum(d.evaluations for d in per.values())
        crits[name] = _criterion_record(rf, name, ca, per)
        if "validation_n" in ca:
            validation[name] = ValidationRecord(
                n=int(ca["validation_n"]), exceedances=int(ca["validation_exceedances"]),
                worst=_num(ca["validation_worst"]),
                p95_upper=_num(ca.get("validation_p95_upper")), text=ca.get("validation_text"))
        if ca.get("kind") == "detection_time":
            row = _theta_row(rf, name, ca)
            if row is not None:
                theta.append(row)
    return ClearanceInspection(
        provenance=_provenance(root, path), stages=stages, bounds=_bounds(res, crits),
        evaluations=evaluations, validation=validation, theta_det=tuple(theta),
        frequency_error=tuple(_frequency_error_rows(rf, crits)), criteria=crits,
        warnings=tuple(w for w in res.get("warnings", []) if w))


def _provenance(root: Mapping[str, Any], path: Path) -> Provenance:
    """The provenance of a results file from its root attributes."""
    return Provenance(
        file=str(path), status=root.get("status"), kind=root.get("kind"),
        campaign=root.get("campaign_name"), schema_version=root.get("schema_version"),
        package_version=root.get("package_version"), created_utc=root.get("created_utc"),
        completed_utc=root.get("completed_utc"), elapsed_s=_num(root.get("elapsed_s")),
        host=root.get("host"), cpu_s=_num(root.get("cpu_s")), cores=root.get("cores"),
        core_utilisation=_num(root.get("core_utilisation")), seed=root.get("campaign_seed"),
        smoke_test=bool(root.get("smoke_test", False)),
        parallel_backend=root.get("parallel_backend"))


def _bounds(res: Mapping[str, Any], crits: Mapping[str, CriterionRecord]) -> Bounds:
    """The bounds of ``results`` (before they are derived: the criteria's values; the gap
    from J_f and J_d when it is not stored)."""
    jf = _num(res.get("J_f", crits["J_f"].value if "J_f" in crits else None))
    jd = _num(res.get("J_d", crits["J_d"].value if "J_d" in crits else None))
    gap = _num(res.get("gap"))
    if gap is None and jf is not None and jd is not None:
        gap = jd - jf
    return Bounds(J_f=jf, J_d=jd, gap=gap, threshold=_num(res.get("threshold")),
                  threshold_mode=res.get("threshold_mode"), kappa=_num(res.get("kappa")),
                  negative_gap=bool(res.get("negative_gap", False)))


def _frequency_error_rows(rf: Any, crits: Mapping[str, CriterionRecord]
                          ) -> list[FrequencyErrorRow]:
    """The derived frequency error of every frequency-error criterion."""
    out = []
    for name, c in crits.items():
        rg = layout.result_group(name)
        if c.kind == "frequency_error" and rf.has(rg):
            ra = rf.read_attrs(rg)
            out.append(FrequencyErrorRow(**_case_fields(name, ra, ra["type"]),
                                         frequency_error=ra["frequency_error"],
                                         identified=bool(ra["identified"]),
                                         identified_hz=_num(ra.get("identified_hz")),
                                         violation=bool(ra["violation"]),
                                         frequency_offset=_num(ra.get("frequency_offset")),
                                         edge_tolerance=_num(ra.get("edge_tolerance")),
                                         required=bool(ra.get("required", True))))
    return out


def _stage_status(rf: Any, planned: list[str]) -> dict[str, str]:
    """``complete`` | ``partial`` | ``missing`` of every planned stage."""
    stages = {}
    for s in planned:
        g = layout.criterion_group(s)
        if not rf.has(g):
            stages[s] = "missing"
        else:
            st = rf.read_attrs(g).get("status")
            stages[s] = "complete" if st == "complete" else "partial"
    return stages


def _stage_records(rf: Any, name: str, planned: list[str], stages: Mapping[str, str]
                   ) -> dict[str, StageRecord]:
    """Per search and validation stage of criterion ``name``: method, status, evaluations
    (every requested point), outside_envelope (of them outside Π, never simulated), worst
    (the best so far of a partial stage) and elapsed_s."""
    g = layout.criterion_group(name)
    per = {}
    for s in [p.split("/")[-1] for p in planned if p.rsplit("/", 1)[0] == name]:
        sg = f"{g}/{s}"
        if s == layout.WORST or not rf.has(sg):
            continue
        sa = rf.read_attrs(sg)
        n = int(sa.get("n_committed", 0))
        worst = _num(sa.get("best_value"))
        outside = int(sa.get("n_infeasible", 0))
        if sa.get("status") != "complete" and n > 0:  # best so far of a partial stage
            rows = rf.read_array(sg, layout.EVALUATIONS)[:n]
            ok = rows["feasible"] == 1
            outside = int((~ok).sum())
            if ok.any():
                worst = float(rows["value"][ok][np.argmin(rows["objective"][ok])])
        box = stage_options(sa).get("bounds")
        per[s] = StageRecord(method=sa.get("method"), status=stages.get(f"{name}/{s}"),
                             evaluations=n, outside_envelope=outside, worst=worst,
                             elapsed_s=_num(sa.get("elapsed_s")), box=box or None)
    return per


def _criterion_record(rf: Any, name: str, ca: Mapping[str, Any],
                      per: dict[str, StageRecord]) -> CriterionRecord:
    """The ``criteria.<name>`` record of :func:`inspect_record` (``ca``: the criterion's
    attributes, ``per``: :func:`_stage_records`)."""
    try:
        rsj = json.loads(ca["re_search_json"]) if "re_search_json" in ca else None
    except (TypeError, ValueError):
        rsj = None
    nc = stage_attrs(rf, layout.stage_group(name, layout.NOISE_CHECK))
    ra = stage_attrs(rf, layout.result_group(name))
    return CriterionRecord(
        kind=ca.get("kind"), value=_num(ca.get("value")), re_search=rsj,
        worst_stage=ca.get("worst_stage"), search_bound=_num(ca.get("search_bound")),
        stages=per, variables=tuple(ca.get("variables", [])),
        noise=NoiseQuantile(seeds=len(ca.get("noise_seeds", [])),
                          quantile=_num(ca.get("noise_quantile")),
                          confidence=_num(ca.get("noise_confidence")),
                          rank=int(ca.get("noise_rank", 1)),
                          bound_seeds=(int(ca["bound_noise_draws"]) if "bound_noise_draws" in ca
                                       else None),
                          bound_quantile=_num(ca.get("bound_quantile")),
                          bound_rank=(int(ca["bound_rank"]) if "bound_rank" in ca else None),
                          bound_fresh_wind=(bool(ca["bound_fresh_wind"])
                                            if "bound_fresh_wind" in ca else None)),
        noise_check=json.loads(nc["json"]) if nc.get("status") == "complete" else None,
        run_statistics=(json.loads(ra["run_statistics_json"]) if "run_statistics_json" in ra
                        else None),
        rule_comparison=(json.loads(ra["rule_comparison_json"]) if "rule_comparison_json" in ra
                         else None))


def _case_fields(name: str, a: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """``case``, ``type``, ``frequency_hz``, ``amplitude_mm`` of a fault-case criterion."""
    return {"case": name.split("/", 1)[1], "type": kind, "frequency_hz": a["frequency_hz"],
            "amplitude_mm": a["amplitude_mm"]}


def _theta_row(rf: Any, name: str, ca: Mapping[str, Any]) -> ThetaDetRow | None:
    """The ϑ_det row of a detection-time criterion: from ``results/<name>`` once derived,
    else from its stored worst case; None before either."""
    rg = layout.result_group(name)
    wg = layout.worst_group(name)
    if rf.has(rg):
        ra = rf.read_attrs(rg)
        return ThetaDetRow(**_case_fields(name, ra, ra["type"]), t_detec_s=ra["t_detec_s"],
                           t_id_minus_tf_s=_num(ra["t_id_minus_tf_s"]),
                           theta_det=ra["theta_det"], identified=bool(ra["identified"]),
                           identified_hz=_num(ra.get("identified_hz")), derived=True,
                           missed_lower_bound=_num(ra.get("missed_lower_bound")),
                           n_missed=int(ra.get("n_missed", 0)),
                           horizon_t_detec=_num(ra.get("horizon_t_detec")),
                           a_req_mm=_num(ra.get("a_req_mm")))
    if rf.has(wg) and rf.read_attrs(wg).get("status") == "complete":
        wa = rf.read_attrs(wg)
        return ThetaDetRow(**_case_fields(name, wa, name.split("/")[1].split("-")[0]),
                           t_detec_s=wa["t_detec_s"],
                           t_id_minus_tf_s=(round(wa["t_identify_s"] - wa["t_fault_s"], 9)
                                            if wa["identified"] else None),
                           theta_det=float(ca["value"]), identified=bool(wa["identified"]),
                           identified_hz=_num(json.loads(wa["summary_json"]).get(
                               "frequency_hz")), derived=False)
    return None


def inspect_clearance(path: str | Path) -> dict[str, Any]:
    """:func:`inspect_file` of the clearance results file ``path``."""
    path = Path(path)
    with open_read(path) as rf:
        if layout.is_tuning_root(rf.read_attrs("/")):
            raise StorageError(f"{path}: a tuning campaign's results file (read it with "
                               "clearance.results.inspect_results)")
        return inspect_file(rf, path)


# ============================================================================ evaluations


_UNIT_SUFFIX = {"s": "_s", "deg": "_deg", "kt": "_kt", "kt/s": "_kt_per_s",
                "deg/s": "_deg_s", "stick": "_stick", "mm": "_mm", "Hz": "_hz"}
FLIGHT = ("vcas_kt", "altitude_ft", "mass_kg", "xcg_frac_mac")


def unit_suffixed(key: str, unit: str) -> str:
    """``key`` with its unit as a suffix unless it already ends with it
    (``("amplitude", "stick")`` → ``amplitude_stick``, ``("gamma_deg", "deg")`` unchanged)."""
    suf = _UNIT_SUFFIX.get(unit, "_" + unit.replace("/", "_per_") if unit else "")
    return key if not suf or key.endswith(suf) else key + suf


#: Export columns of the discrete gust of a criterion with a gust class (the scenario's
#: ``[wind]`` keys: gradient distance [m], onset [s], vertical and longitudinal as signed
#: fractions of the design gust velocity U_ds).
GUST_COLUMNS = {"gust_length_m": "length_m", "gust_onset_s": "onset_s",
                "gust_vertical_frac_uds": "vertical", "gust_longitudinal_frac_uds": "longitudinal"}


def decode_rows(name: str, stages: list[tuple[str, Any, np.ndarray]], criterion: Any, *,
                include_unsimulated: bool = False, reeval_seeds: tuple[int, ...] = (),
                reeval_fresh_wind: bool = False
                ) -> tuple[list[str], list[dict[str, Any]], int]:
    """Decode the stored rows of criterion ``name``'s stages into table rows.

    Parameters
    ----------
    name
        The criterion (``J_f``, ``theta_det/liquid-0.5``).
    stages
        ``(stage, method, evaluations)`` per stage, the evaluations as stored
        (:func:`clearance.search.stage.row_dtype`).
    criterion
        The criterion (:class:`clearance.search.criteria.Criterion`): its search space
        decodes x, its noise seeds name the per-seed columns.
    reeval_seeds
        The noise seeds of the criterion's re-evaluation stages (``<stage>.reeval``): their
        per-seed columns follow the searches' (each row fills those of its own stage).
    reeval_fresh_wind
        Whether those stages ran each draw in a fresh turbulence realisation
        (``fresh_wind``): their rows then have no single ``wind_seed`` (empty).

    Returns
    -------
    columns, rows, not_simulated : the column names, one dict per row, and the points left
        out (never simulated) unless ``include_unsimulated``.
    """
    from clearance.simulation.maneuvers import MANEUVER_KEYS

    space, seeds = criterion.space, tuple(int(s) for s in criterion.noise_seeds)
    man_cols: dict[str, tuple[str, str]] = {}
    for kind in space.spec.maneuvers:
        for k in MANEUVER_KEYS[kind]:
            man_cols.setdefault(k.name, (unit_suffixed(f"maneuver_{k.name}", k.unit), k.unit))
    columns = (["criterion", "stage", "method", "generation", "row", "simulated", "feasible",
                "diverged", "value", "objective", "worst_noise_seed"]
               + [f"value_seed_{s}" for s in seeds]
               + [f"value_seed_{s}" for s in reeval_seeds if s not in seeds]
               + [f"flight_{k}" for k in FLIGHT] + [f"errors_{k}" for k in FLIGHT]
               + ["maneuver_kind"] + [col for col, _ in man_cols.values()]
               + ["wind_kind", "wind_intensity", "wind_seed"]
               + (list(GUST_COLUMNS) if space.spec.gust else [])
               + ["fault_case", "fault_kind",
                  "fault_amplitude_mm", "fault_frequency_hz", "fault_phase_deg",
                  "fault_onset_s", "t_detec_s"])
    rows: list[dict[str, Any]] = []
    skipped = 0
    for stage, method, ev in stages:
        if ev is None or len(ev) == 0:
            continue
        sim = np.asarray(ev["simulated"]).astype(bool)
        keep = np.flatnonzero(sim | include_unsimulated)
        skipped += len(ev) - keep.size
        # one decode of the stage's points (SearchSpace.scenario_tables), not one per row
        X = np.asarray(ev["x"], float).reshape(len(ev), -1)[keep]
        tables = space.scenario_tables(X, seeds[0] if seeds else 0) if keep.size else []
        re = str(method) == "reevaluation"
        own = tuple(int(x) for x in reeval_seeds) if re else seeds
        for i, tab in zip(keep, tables):
            rows.append(_row(name, stage, str(method), ev[i], int(i), bool(sim[i]), space,
                             own, man_cols, SimpleNamespace(**tab)))
            if (re and reeval_fresh_wind) or criterion.fresh_wind:
                rows[-1]["wind_seed"] = None  # every draw had its own realisation
    return columns, rows, skipped


def _finite(v: Any) -> float | None:
    f = float(v)
    return f if math.isfinite(f) else None


def _row(name: str, stage: str, method: str, r: Any, i: int, simulated: bool, space: Any,
         seeds: tuple[int, ...], man_cols: dict[str, tuple[str, str]], scen: Any
         ) -> dict[str, Any]:
    ws = int(r["worst_seed"])
    out: dict[str, Any] = {
        "criterion": name, "stage": stage, "method": method, "generation": int(r["generation"]),
        "row": i, "simulated": int(simulated), "feasible": int(r["feasible"]),
        "diverged": int(r["diverged"]),
        "value": _finite(r["value"]) if simulated else None,
        "objective": _finite(r["objective"]) if simulated else None,
        "worst_noise_seed": seeds[ws] if simulated and 0 <= ws < len(seeds) else None,
    }
    sv = np.atleast_1d(r["seed_values"])
    for k, s in enumerate(seeds):
        out[f"value_seed_{s}"] = _finite(sv[k]) if simulated and k < sv.size else None
    for k in FLIGHT:
        out[f"flight_{k}"] = scen.flight[k]
        out[f"errors_{k}"] = scen.errors[k]
    m = scen.maneuver
    out["maneuver_kind"] = m["kind"]
    for key, (col, _unit) in man_cols.items():
        out[col] = m.get(key)
    w = scen.wind
    out["wind_kind"] = w["kind"]
    out["wind_intensity"] = w.get("intensity", "none")
    out["wind_seed"] = int(w["seed"])
    if space.spec.gust:  # the 1-cosine gust (empty when the row has none)
        for col, key in GUST_COLUMNS.items():
            out[col] = w.get(key)
    f = scen.fault
    out["fault_kind"] = f["kind"]
    if f["kind"] == "none":
        out.update(fault_case=None, fault_amplitude_mm=None, fault_frequency_hz=None,
                   fault_phase_deg=None, fault_onset_s=None, t_detec_s=None)
    else:
        freq = float(f["frequency_hz"])
        out.update(fault_case=_case_name(space, r), fault_amplitude_mm=f["amplitude_mm"],
                   fault_frequency_hz=freq, fault_phase_deg=f.get("phase_deg", 0.0),
                   fault_onset_s=f["onset_s"], t_detec_s=3.0 / freq)
    return out


def _case_name(space: Any, r: Any) -> str | None:
    """The fault case of a row by name (``liquid-0.5``), from its ``fault.case`` variable."""
    cases = space.spec.faults
    if len(cases) == 1:
        return cases[0].name
    idx = space._choice(np.asarray(r["x"], float)[None, :], "fault.case")
    return cases[int(idx[0])].name


# ================================================================================ summary


def format_summary(info: ClearanceInspection | Mapping[str, Any]) -> str:
    """The summary table printed at the end of ``clearance run`` and by ``clearance inspect``,
    from an inspection record (:func:`inspect_record`; an :func:`inspect_file` dict is read
    into one)."""
    rec = info if isinstance(info, ClearanceInspection) else ClearanceInspection.from_dict(info)
    pv, b = rec.provenance, rec.bounds
    lines = [f"campaign {pv.campaign}  ({pv.file}, status {pv.status})"]
    if pv.smoke_test:
        lines.append(SMOKE_NOTE)
    lines += _criteria_lines(rec)

    def s(v):
        return "—" if v is None else f"{v:.6g}"

    lines.append("")
    mode = f" ({b.threshold_mode}, kappa = {s(b.kappa)})" if b.threshold_mode else ""
    lines.append(f"J_f = {s(b.J_f)}   J_d = {s(b.J_d)}   gap J_d - J_f = {s(b.gap)}"
                 f"{'  (NEGATIVE)' if b.negative_gap else ''}   J_th = {s(b.threshold)}"
                 f"{mode}")
    if rec.theta_det:
        lines += [""] + _theta_det_lines(rec.theta_det)
    if rec.frequency_error:
        lines.append("")
        lines.append(f"{'OFC type':<9} {'frequency':>10} {'amplitude':>10}  frequency error "
                     "of the worst case")
        for r in rec.frequency_error:
            lines.append(f"{r.type:<9} {r.frequency_hz:>7.3g} Hz "
                         f"{r.amplitude_mm:>7.3g} mm  {frequency_error_text(r)}")
    return "\n".join(lines + summary_tail(rec))


def _criteria_lines(rec: ClearanceInspection) -> list[str]:
    """The stage table of the summary: every stage of every criterion (points simulated
    inside Π, points outside it, worst value, run time), its validation and re-searches."""
    lines = [f"{'criterion':<22} {'stage':<17} {'method':<24} {'evals':>7} {'outside':>7} "
             f"{'worst':>12} {'time':>8}"]
    # evals: points simulated (inside Π); outside: points outside Π, never simulated
    for name, c in rec.criteria.items():
        first = True
        for s, d in c.stages.items():
            w = "—" if d.worst is None else f"{d.worst:.6g}"
            t = "" if d.elapsed_s is None else f"{d.elapsed_s:.1f} s"
            mark = " *" if s == c.worst_stage else ""
            if d.status != "complete":
                mark += f" ({d.status})"
            out_pi = int(d.outside_envelope)
            lines.append(f"{name if first else '':<22} {s:<17} {str(d.method):<24} "
                         f"{d.evaluations - out_pi:>7} {out_pi:>7} {w:>12} {t:>8}{mark}")
            first = False
        boxes: dict[str, list[str]] = {}
        for s, d in c.stages.items():
            if d.box:
                text = ", ".join(f"{k} = {lo:g}" if lo == hi else f"{k} in [{lo:g}, {hi:g}]"
                                 for k, (lo, hi) in d.box.items())
                boxes.setdefault(text, []).append(s)
        for text, names in boxes.items():
            lines.append(f"{'':<22} {'':<17} {', '.join(names)}: searched a sub-class, the box "
                         f"with {text} (search bounds)")
        v = rec.validation.get(name)
        if v:
            lines.append(f"{'':<22} {'':<17} {v.text}")
        rsj = c.re_search
        if rsj and rsj.get("spread") is not None:
            reach = ", ".join(f"{r['stage']} " + ("—" if r["reach_1pct"] is None
                                                  else f"{r['reach_1pct']}")
                              for r in rsj["searches"])
            lines.append(f"{'':<22} {'':<17} {rsj['n']} independent searches "
                         f"({', '.join(rsj.get('spread_of', []))}), spread "
                         f"{rsj['spread']:.2%} (tolerance {rsj['tolerance']:.2%}); "
                         f"simulations to within 1 % of the bound: {reach}")
        if rsj and rsj.get("known"):
            cases = "; ".join(
                f"case {k['case']} " + ("—" if k["value"] is None else f"{k['value']:.6g}")
                + ("" if k["recorded"] is None else f" (found {k['recorded']:.6g})")
                for k in rsj["known"])
            lines.append(f"{'':<22} {'':<17} known worst cases re-simulated: {cases}")
        rc = c.rule_comparison
        if rc:
            per = "; ".join(
                f"{rule} rule {st['violations']['count']} "
                f"({100 * st['violations']['fraction']:.3g} %), median {st['median']:.3g}"
                for rule, st in rc["rules"].items() if st["runs"])
            lines.append(f"{'':<22} {'':<17} {rc['violation']} in the same "
                         f"{rc['rules'][rc['own_rule']]['runs']} validation runs: {per}")
    return lines


def frequency_error_text(r: FrequencyErrorRow) -> str:
    """The worst case of a frequency-error criterion as text: ``right bin``, ``right bin
    (within the 5 % edge tolerance: 2.06 % outside)``, ``WRONG: named 3.75 Hz, 2.06 %
    outside its bin``, ``WRONG: not identified``; ``(below A_req, not required)`` appended
    for a point below the requirement curve."""
    hz = r.identified_hz
    off = r.frequency_offset
    tol = "" if r.edge_tolerance is None else f" (tolerance {100 * r.edge_tolerance:g} %)"
    wrong = bool(_num(r.frequency_error) or 0.0)
    if not wrong:
        what = "right bin"
        if off:
            what += f" (true frequency {100 * off:.3g} % outside it{tol})"
    elif r.identified and hz is not None:
        what = f"WRONG: named {hz:g} Hz" + ("" if off is None else
                                            f", {100 * off:.3g} % outside its bin") + tol
    else:
        what = "WRONG: not identified"
    return what + ("" if r.required else " (below A_req(f): reported, not required)")


def _theta_det_lines(rows: tuple[ThetaDetRow, ...]) -> list[str]:
    """Table 1 of the summary: ϑ_det and t_id − t_f per OFC case, and the run horizon."""
    lines = [f"{'OFC type':<9} {'frequency':>10} {'amplitude':>10} {'t_detec':>9} "
             f"{'t_id - t_f':>11} {'theta_det':>10}  identified bin"]
    for r in rows:
        tid = "MISSED" if not r.identified else f"{r.t_id_minus_tf_s:.2f} s"
        if not r.identified and r.missed_lower_bound is not None:
            tid = f"MISSED (ϑ ≥ {r.missed_lower_bound:.2f})"
        hz = r.identified_hz
        lines.append(f"{r.type:<9} {r.frequency_hz:>7.3g} Hz "
                     f"{r.amplitude_mm:>7.3g} mm "
                     f"{r.t_detec_s:>7.3g} s {tid:>11} {r.theta_det:>10.3f}  "
                     f"{'—' if hz is None else f'{hz:g} Hz'}"
                     + ("" if r.required else f"  (below A_req = {r.a_req_mm:.3g} mm: "
                        "reported beside the paper's, not required)"))
    miss = sum(int(r.n_missed or 0) for r in rows)
    hor = [r.horizon_t_detec for r in rows if r.horizon_t_detec]
    if hor:
        lines.append(f"ϑ_det runs last at least {min(hor):g} t_detec after the onset; "
                     f"{miss} evaluations not identified within them (real misses, "
                     f"ϑ_det ≥ {min(hor):g})")
    return lines


def summary_tail(info: Any) -> list[str]:
    """The closing lines of a printed summary: the warnings and the run time (of an
    inspection record, :class:`~clearance.campaign.inspection.ClearanceInspection` or
    :class:`~clearance.campaign.inspection.TuningInspection`; an :func:`inspect_file` or
    tuning ``inspect`` dict is read into one)."""
    if isinstance(info, Mapping):
        info = (TuningInspection.from_dict(info) if "tuning" in info
                else ClearanceInspection.from_dict(info))
    warnings = info.warnings
    pv = info.provenance if isinstance(info, ClearanceInspection) else (
        info.clearance.provenance if info.clearance is not None else None)
    elapsed = info.provenance.elapsed_s if isinstance(info, ClearanceInspection) \
        else info.elapsed_s
    lines = [f"WARNING: {w}" for w in warnings]
    if elapsed is not None:
        u = pv.core_utilisation if pv is not None else None
        lines.append(f"run time {elapsed:.1f} s" + (
            f" (CPU {pv.cpu_s:.0f} s on {pv.cores} cores: {100 * u:.0f} % "
            "utilisation)" if u is not None else ""))
    return lines
