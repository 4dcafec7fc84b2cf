"""What a report shows, read from a results file: :func:`collect` (the report's data).

Reads a clearance file, or a tuning campaign's file through the verification clearance of its
final design (:class:`clearance.io.view.SubTree`), and returns one dict that the verdicts
(:mod:`clearance.report.verdicts`), the figures (:mod:`clearance.report.figures`) and the
HTML and Markdown pages (:mod:`clearance.report.html`) read.  It never writes and never
simulates.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.config import finite_or_none
from clearance.errors import StorageError
from clearance.io import layout
from clearance.io.view import SubTree

__all__ = ["FILE_KEYS", "ROOT_KEYS", "SECTIONS", "collect", "collect_from", "safe_name"]

#: Sections of a full report, in order (the HTML ids).
SECTIONS = (
    "verdict",
    "provenance",
    "stages",
    "lpv",
    "tuning",
    "bounds",
    "table1",
    "montecarlo",
    "convergence",
    "baseline",
)


_num = finite_or_none


def safe_name(name: str) -> str:
    """A file-name stem from a criterion name taken from the file (no path separators)."""
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._")
    return s or "x"


# ------------------------------------------------------------------------------ reading


ROOT_KEYS = (
    "smoke_test",
    "campaign_name",
    "campaign_source",
    "campaign_seed",
    "package_version",
    "schema_version",
    "created_utc",
    "started_utc",
    "finished_utc",
    "completed_utc",
    "elapsed_s",
    "status",
    "host",
    "platform",
    "python_version",
    "numpy_version",
    "numba_version",
    "parallel_backend",
    "parallel_workers",
    "resumes",
    "last_resumed_utc",
)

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

#: Where a tuning file keeps the paper design's verification clearance.


def _planned(root: Mapping[str, Any], name: str) -> list[str]:
    pre = f"{name}/"
    return [
        s[len(pre) :]
        for s in root.get("stages", [])
        if s.startswith(pre) and "/" not in s[len(pre) :]
    ]


def _read_lpv(path: str | Path) -> dict[str, Any]:
    from clearance.io.storage import open_results

    with open_results(path, "r", kind="lpv-fit") as rf:
        root = rf.read_attrs("/")
        out: dict[str, Any] = {
            "file": str(path),
            "method": root.get("method"),
            "command": root.get("command"),
            "models": {},
            "created_utc": root.get("created_utc"),
            "package_version": root.get("package_version"),
        }
        if rf.has("validation"):
            out["summary"] = rf.read_attrs("validation")
        if rf.has("validation/heldout"):
            for m in rf.list("validation/heldout"):
                out["models"][m] = {
                    k: v
                    for k, v in rf.read_attrs(f"validation/heldout/{m}").items()
                    if _num(v) is not None
                }
        if rf.has("fit"):
            out["fit"] = rf.read_attrs("fit")
        if rf.has("coefficients/fit"):
            out["coefficients"] = rf.read_attrs("coefficients/fit")
    return out


def _read_tuning(rf: Any, fallback: Mapping[str, Any] | None = None) -> dict[str, Any] | None:
    """The tuning front, the chosen and the paper's design, every evaluated design, from the
    ``/tuning`` group of a tuning campaign (:mod:`clearance.tuning.campaign`); None without.

    An unfinished tuning (no final ``front_F`` yet) gives the front of its last iteration
    that has one (``front_iteration``; an empty front when none has) and, without the
    ``summary_json`` of a finished run, the chosen design of ``fallback`` (the ``tuning``
    object of :func:`clearance.tuning.campaign.inspect_tuning`).  A tuning file always gives
    a dict (``status`` ``"missing"`` before its ``/tuning`` group exists).
    """
    from clearance.tuning.campaign import iteration_numbers

    is_tuning = layout.is_tuning_root(rf.read_attrs("/"))
    if not rf.has("tuning") and not is_tuning:
        return None
    its = iteration_numbers(rf)
    a = rf.read_attrs("tuning") if rf.has("tuning") else {}
    objs = [str(o) for o in a.get("objectives", ["gap", "theta_det"])]
    front_group, front_it = "tuning", None
    if not rf.has(layout.TUNING_FRONT_F):
        done = [i for i in its if rf.has(layout.iteration_group(i) + "/front_F")]
        if not its and not is_tuning:
            return None
        front_group, front_it = (
            (layout.iteration_group(done[-1]), done[-1]) if done else (None, None)
        )
    if front_group is not None:
        F = np.atleast_2d(np.asarray(rf.read_array(front_group, "front_F"), float))
        if "gap" not in objs or "theta_det" not in objs or F.shape[1] != len(objs):
            raise ValueError(f"objectives {objs} do not match front_F of shape {F.shape}")
        front = np.column_stack([-F[:, objs.index("gap")], F[:, objs.index("theta_det")]])
    else:
        front = np.zeros((0, 2))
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
    return {
        "front": front,
        "chosen": summary or None,
        "paper": summary.get("paper_design") if summary else None,
        "population": pop_arr,
        "rule": summary.get("rule"),
        "status": a.get("status", "missing"),
        "objectives": objs,
        "evaluations": int(len(pop_arr)),
        "final_front": front_group == "tuning",
        "front_iteration": front_it,
        "final_summary": "summary_json" in a,
        "speedup": summary.get("speedup") if summary else None,
    }


def _read_clearance(rf: Any, data: dict[str, Any]) -> None:
    """Read the per-criterion contents of one clearance into ``data``.

    ``rf`` is a campaign results file or a :class:`clearance.io.view.SubTree` of a clearance
    sub-tree.
    Fills ``results_attrs``, ``criterion_attrs``, ``worst`` (attrs, summary, history
    channels, scenario text of each complete worst case), ``validation`` (the feasible Monte
    Carlo values) and ``convergence`` (best so far of every search stage); what cannot be
    read becomes a line of ``data["notes"]``.
    """
    notes = data["notes"]
    root = rf.read_attrs("/")
    data["results_attrs"] = rf.read_attrs(layout.RESULTS) if rf.has(layout.RESULTS) else {}
    for name in root.get("criteria", []):
        g = layout.criterion_group(name)
        if not rf.has(g):
            continue
        try:
            ga = rf.read_attrs(g)
            data["criterion_attrs"][name] = {
                k: ga.get(k)
                for k in (
                    "kind",
                    "label",
                    "sense",
                    "value",
                    "worst_stage",
                    "search_bound",
                    "threshold_used",
                )
            }
            worst = _read_worst(rf, f"{g}/worst")
            if worst is not None:
                data["worst"][name] = worst
            band = _band_case(ga) if ga.get("kind") == "detection_time" else None
            stages = _read_stages(rf, data, root, name, band)
            data["convergence"][name] = stages
            if band is not None and band["f"]:
                data.setdefault("band", {})[name] = {
                    "case": name.split("/", 1)[-1], "a_req_hz": band["a_req_hz"],
                    "a_req_mm": band["a_req_mm"], "frequency_hz": band["frequency_hz"],
                    "f": np.concatenate(band["f"]), "theta": np.concatenate(band["theta"])}
        except (KeyError, ValueError, TypeError, StorageError) as exc:
            notes.append(f"{name}: could not be read completely ({exc})")


def _read_worst(rf: Any, wg: str) -> dict[str, Any] | None:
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
    return {
        "attrs": {k: v for k, v in wa.items() if k != "summary_json"},
        "summary": json.loads(wa.get("summary_json", "{}")),
        "channels": ch,
        "scenario_toml": scen if isinstance(scen, str) else None,
    }


def _read_stages(rf: Any, data: dict[str, Any], root: Mapping[str, Any], name: str,
                 band: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The stages of criterion ``name``: the convergence history (best so far against
    evaluations) of each, the Monte Carlo values into ``data["validation"]`` and, for a band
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
            data["validation"][name] = np.asarray(vals, float)
        if sa.get("status") == "complete" and rf.has(f"{sg}/history"):
            hist = rf.read_array(sg, "history")
        else:
            hist = convergence_history(rows) if rows is not None else None
        if hist is not None and len(hist):
            stages.append(
                {
                    "stage": s,
                    "method": sa.get("method"),
                    "status": sa.get("status"),
                    "evaluations": np.asarray(hist["evaluations"], float),
                    "best": np.asarray(hist["best_value"], float),
                }
            )
    return stages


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


def _fdd_design(text: Any) -> dict[str, float | None]:
    """α, β, γ and J_th of a stored FDD text (None where it is not readable)."""
    from clearance.config import tomllib

    try:
        t = tomllib.loads(text)["fdd"] if isinstance(text, str) else {}
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        t = {}
    if not isinstance(t, Mapping):
        t = {}
    return {
        "alpha": _num(t.get("alpha")),
        "beta": _num(t.get("beta")),
        "gamma": _num(t.get("gamma_per_s")),
        "J_th": _num(t.get("threshold")),
    }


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


def _source_text(src: Mapping[str, Any]) -> str:
    """Which verification clearance the sections of a tuning report show, and its state."""
    it, final = src.get("iteration"), src.get("final_iteration")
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
        + f", iteration {it} ({src['prefix']})"
    )
    if src.get("status") != "complete":
        s += (
            f": the verification is {src.get('status')} (not finished), so its verdict on "
            "the library's prediction is not known yet; missing stages are listed under "
            "Stages"
        )
    elif src.get("verified") is True:
        s += ": VERIFIED, the fresh clearance is no worse than the residual library predicted"
    elif src.get("verified") is False:
        fails = ", ".join(src.get("fails") or []) or "some criteria"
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


def _iterations(rf: Any, case_names: list[str]) -> list[dict[str, Any]]:
    """One entry per tuning iteration: the chosen design (α, β, γ, J_th), the library's
    J_f, J_d and worst ϑ_det, the verification's, and the verdict (verified or not)."""
    from clearance.tuning.campaign import iteration_numbers, read_verification

    out = []
    for it in iteration_numbers(rf):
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
        if verified is True:
            result = "verified"
        elif verified is False:
            fails = [str(f) for f in a.get("fails", []) if f]
            result = "OPTIMISTIC" + (f" ({', '.join(fails)})" if fails else "")
        elif vstat == "missing":
            result = "no verification yet" if ch else "tuning not finished"
        else:
            result = f"verification {vstat}"
        out.append(
            {
                "iteration": it,
                "status": a.get("status", "partial"),
                "alpha": _num(ch.get("alpha")),
                "beta": _num(ch.get("beta")),
                "gamma": _num(ch.get("gamma_per_s")),
                "J_th": _num(ch.get("threshold")),
                "library": {
                    "J_f": _num(ch.get("J_f")),
                    "J_d": _num(ch.get("J_d")),
                    "gap_normalized": _num(ch.get("gap_normalized")),
                    "theta_det_worst": _num(ch.get("theta_det_worst")),
                },
                "verification": {
                    "J_f": _num(ver.get("J_f")),
                    "J_d": _num(ver.get("J_d")),
                    "gap_normalized": _num(ver.get("gap_normalized")),
                    "theta_det_worst": _num(ver.get("theta_det_worst")),
                    "status": vstat,
                },
                "library_size": a.get("library_size"),
                "verified": verified,
                "fails": [str(f) for f in a.get("fails", []) if f],
                "result": result,
            }
        )
    return out


def _paper_verification(rf: Any, path: Path, enabled: bool) -> dict[str, Any] | None:
    """The paper design's verification clearance (on our plant): its bounds and ϑ_det per
    case; ``status`` ``"missing"`` when the file does not hold it (yet), None when the
    campaign does not verify the paper design."""
    from clearance.campaign.reader import inspect_file
    from clearance.tuning.campaign import PAPER_VERIFICATION

    if not rf.has(PAPER_VERIFICATION) and not enabled:
        return None
    view = SubTree(rf, PAPER_VERIFICATION, merged_root=True)
    pinfo = inspect_file(view, path)
    pa = rf.read_attrs(layout.PAPER) if rf.has(layout.PAPER) else {}
    rows = {r["case"]: r for r in pinfo.get("theta_det", [])}
    th = [float(r["theta_det"]) for r in rows.values()]
    jf, jd = pinfo.get("J_f"), pinfo.get("J_d")
    return {
        "prefix": PAPER_VERIFICATION,
        "status": view.read_attrs("/").get("status"),
        "design": _fdd_design(view.read_attrs("/").get("fdd_toml")) if view.exists else None,
        "J_f": jf,
        "J_d": jd,
        "gap": pinfo.get("gap"),
        "gap_normalized": (jd - jf) / jd if jf is not None and jd else None,
        "threshold": pinfo.get("threshold"),
        "kappa": pinfo.get("kappa"),
        "threshold_mode": pinfo.get("threshold_mode"),
        "theta_det": {c: float(r["theta_det"]) for c, r in rows.items()},
        "identified": {c: bool(r["identified"]) for c, r in rows.items()},
        "theta_det_worst": max(th) if th else None,
        "verified": bool(pa["verified"]) if "verified" in pa else None,
        "fails": [str(f) for f in pa.get("fails", []) if f],
        "missing": [s for s, v in pinfo["stages"].items() if v != "complete"],
    }


def _tuning_clearance(rf: Any, path: Path, data: dict[str, Any]) -> SubTree:
    """Point the clearance sections of a tuning file's report at the verification of its
    final design; set ``info``, ``source``, ``missing``, ``iterations``,
    ``paper_verification`` and the stored FDD texts of the designs.  Returns the view."""
    from clearance.campaign.reader import inspect_file
    from clearance.tuning.campaign import (
        PAPER_VERIFICATION,
        final_verification_iteration,
        iteration_numbers,
    )

    tinfo = data["inspect"]
    root = rf.read_attrs("/")
    ta = rf.read_attrs("tuning") if rf.has("tuning") else {}
    cases = [str(c) for c in ta.get("case_names", []) if c]
    its = iteration_numbers(rf)
    it = final_verification_iteration(rf)
    final = its[-1] if its else None
    where = it if it is not None else (final if final is not None else 0)
    view = SubTree(rf, layout.verification_group(where), merged_root=True)
    info = inspect_file(view, path)
    vstatus = info.get("status")
    for k in FILE_KEYS:
        if k in tinfo:
            info[k] = tinfo[k]
    info["verification_status"] = vstatus
    data["info"] = info
    ia = rf.read_attrs(layout.iteration_group(it)) if it is not None else {}
    src = {
        "prefix": view.prefix,
        "iteration": it,
        "final_iteration": final,
        "status": vstatus,
        "verified": bool(ia["verified"]) if "verified" in ia else None,
        "fails": [str(f) for f in ia.get("fails", []) if f],
        "tuning_status": ta.get("status", "missing"),
    }
    src["text"] = _source_text(src)
    data["source"] = src
    short = f"iterations/{where}/verification"
    missing = {k: v for k, v in tinfo.get("stages", {}).items() if v != "complete"}
    if not rf.has("tuning"):
        missing["tuning"] = "missing"
    if view.exists:
        missing.update({f"{short}/{s}": v for s, v in info["stages"].items() if v != "complete"})
        data["texts"][f"{short}/fdd_toml"] = view.read_attrs("/").get("fdd_toml", "")
    else:
        missing[short] = "missing"
    if final is not None and final != where:
        missing[f"iterations/{final}/verification"] = "missing"
    data["missing"] = missing
    data["iterations"] = _iterations(rf, cases)
    pv = _paper_verification(rf, path, _paper_enabled(root))
    if pv is not None and pv["status"] == "missing":
        missing["paper/verification"] = "missing"
    elif pv is not None:
        data["texts"]["paper/verification/fdd_toml"] = (
            SubTree(rf, PAPER_VERIFICATION, merged_root=True).read_attrs("/").get("fdd_toml", "")
        )
    data["paper_verification"] = pv
    return view


def collect(
    path: str | Path, *, lpv: str | Path | None = None, tuning: str | Path | None = None
) -> dict[str, Any]:
    """Everything the report shows, read from a campaign results file (partial ones too).

    For a tuning results file (root attribute ``campaign_type = "tuning"``) the clearance
    parts (``info``, ``rows``, ``worst``, ``validation``, ``convergence``) are read from the
    verification clearance of the final design (:class:`clearance.io.view.SubTree` of
    ``tuning/iterations/<it>/verification``, the last iteration that has one), the
    provenance from the file root.

    Returns
    -------
    dict
        ``inspect`` (:func:`clearance.campaign.inspect_results` of the file), ``info`` (the
        same for a clearance file; for a tuning file the clearance of the final design, with
        the file's provenance keys), ``root`` (provenance attributes), ``texts`` (stored
        configuration texts), ``seeds``, ``rows`` (Table 1; with ``paper_design_theta_det``
        for a tuning file), ``worst`` (criterion -> attrs, summary, history channels,
        scenario text), ``validation`` (criterion -> sample values), ``convergence``
        (criterion -> stages), ``fdd_toml`` (the FDD text of the clearance shown),
        ``tuning``, ``lpv``, ``missing`` (stages not complete), ``notes``; for a tuning file
        also ``source`` (which verification: ``prefix``, ``iteration``, ``final_iteration``,
        ``status``, ``verified``, ``fails``, ``text``; None for a clearance file),
        ``iterations`` (:func:`_iterations`) and ``paper_verification``
        (:func:`_paper_verification`).
    """
    from clearance.results import open_results

    with open_results(path) as r:
        return collect_from(r, lpv=lpv, tuning=tuning)


def collect_from(r: Any, *, lpv: str | Path | None = None, tuning: str | Path | None = None
                 ) -> dict[str, Any]:
    """:func:`collect` of an open :class:`clearance.results.Results` (the file is read
    through it, once)."""
    from clearance.io.storage import open_results
    from clearance.report.table import table_rows

    path = r.path
    inspect = r.info
    notes: list[str] = []
    data: dict[str, Any] = {
        "inspect": inspect,
        "info": inspect,
        "worst": {},
        "validation": {},
        "convergence": {},
        "tuning": None,
        "lpv": None,
        "notes": notes,
        "criterion_attrs": {},
        "source": None,
        "iterations": [],
        "paper_verification": None,
    }
    data["missing"] = {k: v for k, v in inspect["stages"].items() if v != "complete"}
    rf = r.file
    root = rf.read_attrs("/")
    data["root"] = {k: root.get(k) for k in ROOT_KEYS if k in root}
    data["texts"] = {
        k: v
        for k, v in root.items()
        if (k.endswith("_toml") or k.startswith("plant_toml_")) and isinstance(v, str)
    }
    try:
        data["seeds"] = json.loads(root.get("seeds_json", "{}"))
    except (TypeError, ValueError):
        data["seeds"] = {}
        notes.append("the seeds record (seeds_json) is not readable")
    view: Any = rf
    if layout.is_tuning_root(root):
        try:
            view = _tuning_clearance(rf, path, data)
        except (KeyError, ValueError, TypeError, StorageError) as exc:
            notes.append(f"tuning: the verification clearances could not be read ({exc})")
    data["fdd_toml"] = view.read_attrs("/").get("fdd_toml")
    _read_clearance(view, data)
    try:
        data["tuning"] = _read_tuning(rf, inspect.get("tuning"))
    except (KeyError, ValueError, TypeError, StorageError) as exc:
        notes.append(f"tuning: could not be read ({exc})")
    if tuning is not None and data["tuning"] is None:
        with open_results(tuning, "r", allow_incomplete=True) as rf:
            data["tuning"] = _read_tuning(rf)
        if data["tuning"] is None:
            notes.append(f"{tuning}: holds no /tuning/front_F")
    if lpv is not None:
        data["lpv"] = _read_lpv(lpv)
    data["rows"] = table_rows(data["info"])
    pv = data["paper_verification"]
    if pv is not None:
        for r in data["rows"]:
            r["paper_design_theta_det"] = pv["theta_det"].get(r["case"])
            r["paper_design_identified"] = pv["identified"].get(r["case"])
    return data
