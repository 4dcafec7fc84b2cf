"""Reading a tuning campaign's results file: the iterations and verification clearances it
holds, the ``inspect`` record (:func:`inspect_tuning`), its printed summary, and
``clearance export-fdd`` of its tuned design (:func:`export_tuning_fdd`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from clearance import campaign as C
from clearance.campaign.inspection import Provenance, TuningInspection
from clearance.campaign.reader import inspect_record, open_read, stage_attrs
from clearance.config import (
    finite_or_none,
)
from clearance.errors import StorageError
from clearance.io import layout
from clearance.io.view import SubTree
from clearance.tuning.spec import CAMPAIGN_TYPE

_num = finite_or_none

__all__ = [
    "PAPER_VERIFICATION",
    "design_prediction",
    "export_tuning_fdd",
    "final_verification_iteration",
    "final_verification_prefix",
    "format_tuning_summary",
    "inspect_tuning",
    "inspect_tuning_file",
    "inspect_tuning_record",
    "iteration_numbers",
    "read_verification",
]


#: Group of the paper design's verification clearance in a tuning results file.
PAPER_VERIFICATION = layout.PAPER_VERIFICATION


def iteration_numbers(rf: Any) -> list[int]:
    """The tuning iterations stored in a results file, in order."""
    if not rf.has(layout.ITERATIONS):
        return []
    return sorted(int(i) for i in rf.list(layout.ITERATIONS) if str(i).isdigit())


def final_verification_iteration(rf: Any) -> int | None:
    """The last iteration that has a verification clearance (the final, chosen design's
    once the campaign is complete), or None."""
    its = [i for i in iteration_numbers(rf) if rf.has(layout.verification_group(i))]
    return its[-1] if its else None


def final_verification_prefix(rf: Any) -> str | None:
    """Group of :func:`final_verification_iteration`'s verification clearance, or None."""
    it = final_verification_iteration(rf)
    return None if it is None else layout.verification_group(it)


def design_prediction(d: Mapping, names) -> dict[str, Any]:
    """The library's prediction of a design: J_f, J_d, the gap and ϑ_det per case."""
    th = list(d.get("theta_det", []))
    return {"J_f": d["J_f"], "J_d": d["J_d"], "gap_normalized": d["gap_normalized"],
            "theta_det_worst": d["theta_det_worst"],
            "theta_det": {n: (th[i] if i < len(th) else None) for i, n in enumerate(names)}}


def read_verification(rf: Any, prefix: str, case_names) -> dict[str, Any]:
    """J_f, J_d, ϑ_det per case (and the worst) of a stored verification clearance."""
    res = stage_attrs(rf, f"{prefix}/{layout.RESULTS}")

    def val(name):
        a = stage_attrs(rf, f"{prefix}/{layout.criterion_group(name)}")
        return _num(a.get("value"))

    jf, jd = val("J_f"), val("J_d")
    th = {}
    for n in case_names:
        v = val(f"theta_det/{n}")
        if v is not None:
            th[n] = v
    thr = _num(res.get("threshold"))
    out = {"J_f": jf, "J_d": jd, "gap": (jd - jf) if jf is not None and jd is not None
           else None, "gap_normalized": ((jd - jf) / jd if jf is not None and jd else None),
           "threshold": thr, "theta_det": th,
           "theta_det_worst": max(th.values()) if th else None,
           "status": stage_attrs(rf, prefix).get("status"),
           "elapsed_s": _num(stage_attrs(rf, prefix).get("elapsed_s")),
           "warnings": [w for w in res.get("warnings", []) if w]}
    out["requirements_met"] = bool(jf is not None and jd is not None and thr is not None
                                   and jf < thr < jd and (not th or max(th.values()) <= 1.0))
    return out


def inspect_tuning_file(path: str | Path) -> dict[str, Any]:
    """:func:`inspect_tuning` of the tuning results file ``path``."""
    path = Path(path)
    with open_read(path) as rf:
        return inspect_tuning(rf, path)


def inspect_tuning(rf: Any, path: Path) -> dict[str, Any]:
    """What a tuning results file holds (``clearance inspect``): the keys of
    :func:`clearance.campaign.inspect_results` for the clearance of the final design (its
    last verification), ``stages`` of the whole campaign, and the ``tuning`` object (the
    :meth:`~clearance.campaign.inspection.TuningInspection.to_dict` of
    :func:`inspect_tuning_record`)."""
    return inspect_tuning_record(rf, path).to_dict()


def inspect_tuning_record(rf: Any, path: Path) -> TuningInspection:
    """What a tuning results file holds, as a typed record
    (:class:`~clearance.campaign.inspection.TuningInspection`)."""
    root = rf.read_attrs("/")
    t = stage_attrs(rf, "tuning")
    its = sorted(int(n) for n in rf.list(layout.ITERATIONS)) \
        if rf.has(layout.ITERATIONS) else []
    last = None
    for i in reversed(its):
        if rf.has(layout.verification_group(i)):
            last = layout.verification_group(i)
            break
    base = inspect_record(SubTree(rf, last), path) if last else None
    return TuningInspection(
        provenance=Provenance(
            file=str(path), status=root.get("status"), kind=root.get("kind"),
            campaign=root.get("campaign_name"), schema_version=root.get("schema_version"),
            package_version=root.get("package_version"), created_utc=root.get("created_utc"),
            completed_utc=root.get("completed_utc"), elapsed_s=_num(root.get("elapsed_s")),
            host=root.get("host"), cpu_s=None, cores=None, core_utilisation=None,
            seed=root.get("campaign_seed"), smoke_test=bool(root.get("smoke_test", False)),
            parallel_backend=root.get("parallel_backend")),
        campaign_type=CAMPAIGN_TYPE, stages=_tuning_stages(rf, its),
        tuning=_tuning_summary(rf, t, its),
        warnings=tuple([w for w in t.get("warnings", []) if w]
                       + (list(base.warnings) if base is not None else [])),
        clearance=base)


def _tuning_stages(rf: Any, its: list[int]) -> dict[str, str]:
    """The status of every stage of a tuning campaign: the library parts, each iteration's
    NSGA-II and verification, the paper design's verification."""
    stages: dict[str, str] = {}
    if rf.has(layout.LIBRARY):
        for p in rf.list(layout.LIBRARY):
            stages[f"library/{p}"] = stage_attrs(rf, layout.library_group(p)).get("status",
                                                                                "partial")
    for i in its:
        ig = layout.iteration_group(i)
        st = stage_attrs(rf, ig).get("status", "partial")
        stages[f"iterations/{i}/nsga"] = "complete" if "chosen_json" in stage_attrs(rf, ig) \
            else "partial"
        if rf.has(f"{ig}/verification"):
            stages[f"iterations/{i}/verification"] = stage_attrs(
                rf, f"{ig}/verification").get("status", "partial")
        stages[f"iterations/{i}"] = st
    if rf.has(PAPER_VERIFICATION):
        stages["paper/verification"] = stage_attrs(rf, PAPER_VERIFICATION).get(
            "status", "partial")
    return stages


def _tuning_summary(rf: Any, t: Mapping[str, Any], its: list[int]) -> dict[str, Any]:
    """The stored tuning summary, or of a partial run what is known so far (the last
    iteration's chosen design as the library predicts it)."""
    summary = json.loads(t["summary_json"]) if "summary_json" in t else None
    if summary is None:  # a partial run: what is known so far
        summary = {"status": t.get("status", "missing"), "iterations": len(its),
                   "verified": None, "library_size": stage_attrs(rf, layout.LIBRARY).get("size")}
        for i in reversed(its):
            a = stage_attrs(rf, layout.iteration_group(i))
            if "chosen_json" in a:
                d = json.loads(a["chosen_json"])
                summary.update({"alpha": d["alpha"], "beta": d["beta"],
                                "gamma": d["gamma_per_s"], "J_th": d["threshold"],
                                "gap_normalized": d["gap_normalized"], "verified": None,
                                "library": design_prediction(d, list(t.get("case_names", [])))})
                if "variables" in d:  # tuned DFT variables (files without have none)
                    summary["variables"] = dict(d["variables"])
                break
    summary["status"] = t.get("status", "missing")
    return summary


def format_tuning_summary(info: TuningInspection | Mapping[str, Any]) -> str:
    """The text summary of a tuning results file (``clearance run`` / ``clearance inspect``),
    from its inspection record (:func:`inspect_tuning_record`; an :func:`inspect_tuning`
    dict is read into one)."""
    rec = info if isinstance(info, TuningInspection) else TuningInspection.from_dict(info)
    t = rec.tuning or {}
    lines = [f"tuning campaign {rec.campaign}  ({rec.file}, status {rec.status})"]

    def f(v, fmt=".6g"):
        return "—" if v is None else format(v, fmt)

    rows = [("tuned", t)]
    if t.get("paper_design"):
        rows.append(("paper", t["paper_design"]))
    lines.append(f"{'design':<7} {'alpha':>9} {'beta':>9} {'gamma':>8} {'J_th':>8} {'J_f':>9} "
                 f"{'J_d':>9} {'gap/J_d':>8} {'theta_det':>9} {'verified':>8} {'iter':>4} "
                 f"{'library':>7}")
    for name, d in rows:
        if not d or d.get("alpha") is None:
            continue
        ver = d.get("verified")
        lines.append(f"{name:<7} {f(d.get('alpha')):>9} {f(d.get('beta')):>9} "
                     f"{f(d.get('gamma'), '.4g'):>8} {f(d.get('J_th'), '.4g'):>8} "
                     f"{f(d.get('J_f')):>9} {f(d.get('J_d')):>9} "
                     f"{f(d.get('gap_normalized'), '.4f'):>8} "
                     f"{f(d.get('theta_det_worst'), '.3f'):>9} "
                     f"{'—' if ver is None else ('yes' if ver else 'NO'):>8} "
                     f"{f(d.get('iterations'), 'd'):>4} {f(d.get('library_size'), 'd'):>7}")
    lines.append("(J_f, J_d, gap and theta_det: the worse of the library's prediction and the "
                 "fresh verification clearance)")
    if t.get("variables"):
        lines.append("tuned DFT variables: " + ", ".join(f"{k} = {f(v)}" for k, v in
                                                         t["variables"].items())
                     + (f"; library: {t['wrong_bins']} theta_det scenarios named wrongly"
                        if t.get("wrong_bins") is not None else ""))
    for h in t.get("history", []):
        lib, ver = h["library"], h["verification"]
        lines.append(f"iteration {h['iteration']}: library J_f {f(lib['J_f'])}, J_d "
                     f"{f(lib['J_d'])}; verification J_f {f(ver['J_f'])}, J_d "
                     f"{f(ver['J_d'])}, theta_det {f(ver['theta_det_worst'], '.3f')} -> "
                     + ("verified" if h["verified"] else
                        "OPTIMISTIC library (" + ", ".join(h["fails"]) + ")"))
    sp = t.get("speedup")
    if sp:
        lines.append(f"library speed-up: {sp['population']} tunings on {sp['library_size']} "
                     f"scenarios in {sp['evaluate_s']:.3f} s vs {sp['population']} x "
                     f"{sp['simulate_s']:.2f} s of re-simulation: {sp['ratio']:.0f}x")
    if t.get("rule"):
        lines.append(f"choice rule: {t['rule']}; J_th = J_f + kappa (J_d - J_f), kappa = "
                     f"{f(t.get('kappa'), 'g')}")
    return "\n".join(lines + C.summary_tail(rec))


def _tuned_fdd_header(root: Mapping[str, Any], s: Mapping[str, Any], cmd: str) -> str:
    """The header of the tuned design's FDD file: where it comes from (``root``: the results
    file's root attributes; ``s``: the tuning summary), how it was tuned and verified, the
    paper design beside it, and the untuned parameters (lines wrapped at 90)."""
    p = s.get("paper_design") or {}

    def g(v, fmt=".6g"):
        return "—" if v is None else format(v, fmt)

    header = "\n".join([
        "FDD chain parameters: residual generator (eq. 7, 11), Narendra evaluation (eq. 12,",
        "13), decision (eq. 14), recursive DFT bank (eq. 18-20).  Read by",
        "clearance.fdd.params.load_fdd.",
        "Units: s, s^-1, Hz; residuals, thresholds and amplitudes in mm of rod.",
        "",
        f"Written by: {cmd}",
        f"from the tuning campaign {root.get('campaign_name')} ({root.get('campaign_source')}),",
        f"finished {root.get('completed_utc')} (clearance {root.get('package_version')}).",
        "Tuned (NSGA-II on a residual library, paper sec. 5 and 7, docs/design.md §7):",
        "alpha, beta (Narendra weights, eq. 12), gamma_per_s (forgetting factor [1/s], eq. 13)",
        "and threshold J_th = J_f + kappa (J_d - J_f) (eq. 14), with (alpha, beta) scaled so that",
        f"J_th = {g(s['J_th'])}.  Choice rule: {s.get('rule')}.",
        *([("Also tuned, the DFT identification ([tuning.variables], docs/tuning-variables.md): "
            + ", ".join(f"{k} = {g(v)}" for k, v in s["variables"].items())
            + f"; on the library {s.get('wrong_bins')} theta_det scenarios named wrongly (a "
            "wrong bin or before the onset).")] if s.get("variables") else []),
        f"Verified by a fresh worst-case clearance: {'yes' if s.get('verified') else 'NO'} "
        f"({s.get('iterations')} iteration(s), library of {s.get('library_size')} scenarios):",
        f"J_f = {g(s.get('J_f'))}, J_d = {g(s.get('J_d'))}, (J_d - J_f)/J_d = "
        f"{g(s.get('gap_normalized'), '.4f')}, worst theta_det = "
        f"{g(s.get('theta_det_worst'), '.3f')}.",
        f"The paper's design (alpha = {g(p.get('alpha'))}, beta = {g(p.get('beta'))}, gamma = "
        f"{g(p.get('gamma'))} 1/s, J_th = {g(p.get('J_th'))}) on the same plant: J_f = "
        f"{g(p.get('J_f'))}, J_d = {g(p.get('J_d'))},",
        f"(J_d - J_f)/J_d = {g(p.get('gap_normalized'), '.4f')}, worst theta_det = "
        f"{g(p.get('theta_det_worst'), '.3f')}." if p else "",
        ("All other parameters are those of the campaign's FDD file (stored in the results file)"
         + (" (for a tuned one above, the tuned value):" if s.get("variables") else ":")),
        "a_per_s detector pole a [1/s] (eq. 7; chosen here, trade-off 7 Hz pass-band vs noise",
        "gain a/k0), k0_per_s nominal actuator gain (paper sec. 3: 14), f_min_hz/f_max_hz DFT",
        "band [Hz] (paper sec. 6: [0.15, 10]), a_id_mm smallest residual oscillation amplitude to",
        "identify [mm] (ours), j_n normalised DFT threshold (paper: 2/pi), window DFT policy",
        "(restart | sliding), dft_min_fill (1.0: a bin identifies only with a full window),",
        "ts_s FCS sampling period [s] (paper sec. 6: 0.01).",
    ])
    import textwrap

    return "\n".join(textwrap.fill(line, 90) if line else "" for line in header.split("\n"))


def export_tuning_fdd(path: str | Path, output: str | Path, *, allow_unverified: bool = False,
                      command: str | None = None, overwrite: bool = False) -> dict[str, Any]:
    """Write the chosen design of a finished tuning results file as an FDD TOML file
    (``clearance simulate --fdd``, ``[campaign] fdd``): the campaign's FDD parameters with the
    tuned α, β, γ and J_th (and the tuned DFT variables of ``[tuning.variables]``, if any).
    An unverified design is refused unless ``allow_unverified``; an existing ``output`` unless
    ``overwrite``."""
    from clearance.config import check_writable, tomllib, write_text_file
    from clearance.fdd.params import fdd_from_table, fdd_to_toml

    path = Path(path)
    check_writable([Path(output)], overwrite=overwrite)
    with open_read(path) as rf:
        root = rf.read_attrs("/")
        t = stage_attrs(rf, "tuning")
        if t.get("status") != "complete" or "summary_json" not in t:
            raise StorageError(f"{path}: the tuning is not finished (no chosen design yet)")
        s = json.loads(t["summary_json"])
        fdd_text = root.get("fdd_toml", "")
        prefix = final_verification_prefix(rf)
        cleared = None
        if prefix is not None:
            try:
                cleared = C.cleared_record(SubTree(rf, prefix), path,
                                           str(root.get("campaign_name")))
            except StorageError:
                cleared = None
    if not s.get("verified") and not allow_unverified:
        raise StorageError(f"{path}: the chosen design is NOT VERIFIED (the fresh clearance "
                           "found worse bounds than the library); pass --allow-unverified to "
                           "export it anyway")
    try:
        base = fdd_from_table(tomllib.loads(fdd_text)["fdd"], source=f"{path}:fdd_toml")
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        raise StorageError(f"{path}: the stored FDD configuration is not readable") from None
    fdd = base._replace(alpha=s["alpha"], beta=s["beta"], gamma_per_s=s["gamma"],
                        threshold=s["J_th"],
                        **{k: float(v) for k, v in (s.get("variables") or {}).items()})
    cmd = command or f"clearance export-fdd {path} -o {output}"
    header = _tuned_fdd_header(root, s, cmd)
    text = fdd_to_toml(fdd, header=header, cleared=cleared)
    out = write_text_file(output, text, overwrite=overwrite)
    out_d = {"output": str(out), "alpha": fdd.alpha, "beta": fdd.beta,
             "gamma_per_s": fdd.gamma_per_s, "threshold": fdd.threshold,
             "verified": bool(s.get("verified"))}
    if s.get("variables"):
        out_d["variables"] = {k: getattr(fdd, k) for k in s["variables"]}
    return out_d
