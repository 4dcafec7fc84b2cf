"""Clearance reports: a self-contained HTML page, a Markdown summary and PNG figures from a
campaign results file (docs/design.md §8; ``clearance report RESULTS.h5 -o reports/NAME/``).

What the report holds, each section only when the file holds its data:

``verdict``       one plain line per requirement: no false alarm (J_f < J_th), no missed
                  detection (J_d > J_th), ϑ_det ≤ 1 for every OFC case;
``provenance``    package version, campaign, configuration texts, seeds, dates, run time;
``stages``        every planned stage with its status (complete / partial / missing): a
                  report of an interrupted campaign says what is missing instead of failing;
``lpv``           the LPV gain model the campaign used (its config header) and, given an
                  LPV-fit results file (``--lpv results/lpv.h5``), its held-out quality;
``tuning``        the tuning Pareto front with the chosen and the paper's design, when the
                  file (or ``--tuning FILE``) has a ``/tuning`` group (layout below);
``bounds``        J_f, J_d, the gap and J_th, the worst case of J_f (Fig. 2 style) and of
                  J_d (Fig. 3 style) with their scenarios;
``table1``        Table 1 (type, frequency, t_detec, t_id − t_f, ϑ_det), ours beside the
                  paper's, and the Fig. 3-style plot of each case's worst case;
``montecarlo``    the Monte Carlo validation: histograms of max θ (J_f) and of the window
                  max of θ (J_d) with the bounds and J_th, n, exceedances, the 3/n bound;
``convergence``   best value so far against evaluations for every search stage;
``baseline``      the in-service oscillation-counting monitor through the same scenarios
                  (:mod:`clearance.report.baseline`): detection times, smallest detectable
                  amplitude, cost per step, side by side with the DFT bank.

Files written to the output directory: ``report.html`` (figures embedded as base64 PNG, a
small inline stylesheet: opens offline), ``summary.md``, ``report.json`` (the numbers) and
every figure as a PNG.

The tuning section reads the ``/tuning`` group of a tuning campaign's results file
(:mod:`clearance.tuning.campaign`): ``front_F`` with the ``objectives`` attribute, the
``summary_json`` attribute (the chosen design and ``paper_design``) and the ``generations``
of every iteration (all evaluated designs).

Report of a tuning results file (root attribute ``campaign_type = "tuning"``)
-----------------------------------------------------------------------------
Its clearance lives in sub-trees laid out like a clearance file: the fresh verification of
the design chosen by iteration ``<it>`` in ``tuning/iterations/<it>/verification``, the
paper design's in ``tuning/paper/verification``.  :func:`collect` reads them through a
:class:`clearance.io.view.SubTree` (``merged_root``: its root attributes
are the file root's updated with the sub-tree's), with the same code as a clearance file:

* ``bounds``, ``table1``, ``montecarlo``, ``convergence`` and ``baseline`` show the
  verification of the **final design**: the last iteration that has a verification (the
  chosen design of a finished run).  Each section says which iteration and whether it was
  verified (the fresh clearance no worse than the library predicted) or the library was
  OPTIMISTIC; the baseline monitor runs through that verification's scenarios (with its FDD
  text, the tuned design's);
* the paper design's verification stands beside it: a column "paper design (our plant)"
  in the bounds (J_f, J_d, gap, J_th) and in Table 1 (ϑ_det per case; HTML, Markdown and
  ``report.json``), next to the paper's own Table 1 numbers;
* the ``tuning`` section lists every iteration: the design (α, β, γ, J_th), the library's
  J_f and J_d against the verification's, and verified or OPTIMISTIC;
* provenance (root attributes, configuration texts, seeds) comes from the file root, with
  the FDD texts of the verified designs added;
* an unfinished tuning (no final front, no verification yet, no paper verification) still
  renders: ``stages`` lists the tuning stages and the verification's, ``missing`` holds
  every one not complete (``iterations/<it>/verification/<criterion>/<stage>``,
  ``paper/verification``), and the sections say what is missing.

``report.json`` of a tuning file adds ``verification`` (which sub-tree, iteration, verified,
its bounds and stages), ``paper_verification`` and ``iterations``; its ``results`` stays
:func:`clearance.campaign.inspect_results` of the file.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.config import finite_or_none
from clearance.errors import ClearanceError, StorageError
from clearance.io import layout
from clearance.io.view import SubTree

__all__ = ["build_report", "collect", "verdicts"]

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


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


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

    is_tuning = rf.read_attrs("/").get("campaign_type") == "tuning"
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
    from clearance.search.stage import convergence_history, stage_rows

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
            wg = f"{g}/worst"
            if rf.has(wg) and rf.read_attrs(wg).get("status") == "complete":
                wa = rf.read_attrs(wg)
                ch = (
                    {k: rf.read_array(f"{wg}/history", k) for k in rf.list(f"{wg}/history")}
                    if rf.has(f"{wg}/history")
                    else {}
                )
                scen = rf.read_array(wg, "scenario_toml") if rf.has(f"{wg}/scenario_toml") else None
                data["worst"][name] = {
                    "attrs": {k: v for k, v in wa.items() if k != "summary_json"},
                    "summary": json.loads(wa.get("summary_json", "{}")),
                    "channels": ch,
                    "scenario_toml": scen if isinstance(scen, str) else None,
                }
            stages = []
            band = _band_case(ga) if ga.get("kind") == "detection_time" else None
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
            data["convergence"][name] = stages
            if band is not None and band["f"]:
                data.setdefault("band", {})[name] = {
                    "case": name.split("/", 1)[-1], "a_req_hz": band["a_req_hz"],
                    "a_req_mm": band["a_req_mm"], "frequency_hz": band["frequency_hz"],
                    "f": np.concatenate(band["f"]), "theta": np.concatenate(band["theta"])}
        except (KeyError, ValueError, TypeError, StorageError) as exc:
            notes.append(f"{name}: could not be read completely ({exc})")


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
    from clearance.io.storage import open_results
    from clearance.report.table import table_rows
    from clearance.results import inspect_results

    path = Path(path)
    inspect = inspect_results(path)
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
    with open_results(path, "r", kind="campaign", allow_incomplete=True) as rf:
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
        if root.get("campaign_type") == "tuning":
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


# ------------------------------------------------------------------------------ verdicts


def verdicts(data: Mapping[str, Any]) -> list[dict[str, str]]:
    """One plain verdict per requirement: ``requirement``, ``status`` (PASS, FAIL, NOT
    ASSESSED) and ``text``."""
    from clearance.report.table import planned_cases

    info = data["info"]
    jf, jd, thr = _num(info.get("J_f")), _num(info.get("J_d")), _num(info.get("threshold"))
    val = info.get("validation", {})
    out = []

    def mc(name: str) -> str:
        v = val.get(name)
        if not v:
            return ""
        return f"; Monte Carlo: {v['text']}"

    if jf is None or thr is None:
        out.append(
            {
                "requirement": "no false alarm",
                "status": "NOT ASSESSED",
                "text": "J_f or J_th is not in the file (stage missing)",
            }
        )
    else:
        ok = jf < thr
        out.append(
            {
                "requirement": "no false alarm",
                "status": "PASS" if ok else "FAIL",
                "text": f"J_f = {jf:.4g} {'<' if ok else '≥'} J_th = {thr:.4g}: the "
                f"worst fault-free θ {'stays below' if ok else 'reaches'} the "
                f"threshold{mc('J_f')}",
            }
        )
    if jd is None or thr is None:
        out.append(
            {
                "requirement": "no missed detection",
                "status": "NOT ASSESSED",
                "text": "J_d or J_th is not in the file (stage missing)",
            }
        )
    else:
        ok = jd > thr
        out.append(
            {
                "requirement": "no missed detection",
                "status": "PASS" if ok else "FAIL",
                "text": f"J_d = {jd:.4g} {'>' if ok else '≤'} J_th = {thr:.4g}: the "
                f"weakest OFC's θ {'crosses' if ok else 'does not cross'} the "
                f"threshold within t_detec{mc('J_d')}"
                + ("" if jf is None or jd > jf else f"; NEGATIVE GAP J_d − J_f = {jd - jf:.4g}"),
            }
        )
    rows = data["rows"]
    have = {r["case"] for r in rows}
    miss = [c for c in planned_cases(info) if c not in have]
    worse = dict(library_worse(data))
    bad = [r for r in rows if not r["identified"] or r["theta_det"] > 1.0
           or worse.get(r["case"], 0.0) > 1.0]
    if not rows and not miss:
        out.append(
            {
                "requirement": "ϑ_det ≤ 1",
                "status": "NOT ASSESSED",
                "text": "the campaign has no detection-time cases",
            }
        )
    elif bad:
        out.append(
            {
                "requirement": "ϑ_det ≤ 1",
                "status": "FAIL",
                "text": "; ".join(
                    f"{r['case']}: "
                    + ("NOT IDENTIFIED" if not r["identified"] else f"ϑ_det = {r['theta_det']:.3f}")
                    + (f" (the residual library: {_theta_text(worse[r['case']])})"
                       if r["case"] in worse else "")
                    for r in bad
                ),
            }
        )
    elif miss:
        out.append(
            {
                "requirement": "ϑ_det ≤ 1",
                "status": "NOT ASSESSED",
                "text": f"cases not computed (stages missing): {', '.join(miss)}"
                + (f"; the {len(rows)} computed ones are ≤ 1" if rows else ""),
            }
        )
    else:
        w = max(rows, key=lambda r: r["theta_det"])
        out.append(
            {
                "requirement": "ϑ_det ≤ 1",
                "status": "PASS",
                "text": f"all {len(rows)} OFC cases identified within t_detec; worst "
                f"ϑ_det = {w['theta_det']:.3f} ({w['case']})",
            }
        )
    return out


def is_missed(v: Any) -> bool:
    """Whether a stored ϑ_det is a missed identification (the campaign's penalty value)."""
    from clearance.search.criteria import MISSED_PENALTY

    f = _num(v)
    return f is not None and f >= MISSED_PENALTY


def _theta_text(v: float) -> str:
    return "NOT IDENTIFIED" if is_missed(v) else f"ϑ_det = {v:.3f}"


def library_worse(data: Mapping[str, Any]) -> list[tuple[str, float]]:
    """Fault cases of a tuning file where the residual library's ϑ_det of the chosen design
    is worse than its verification clearance's (the library holds worst cases of earlier
    verifications): (case, library ϑ_det).  The campaign reports the worse of both; the
    report's Table 1 shows the verification's row and this list beside it."""
    t = data.get("tuning") or {}
    ch = t.get("chosen") or {}
    lib = ((ch.get("library") or {}).get("theta_det")) or {}
    out = []
    for r in data.get("rows", []):
        v = _num(lib.get(r["case"]))
        if v is not None and r["identified"] and v > r["theta_det"] + 1e-9:
            out.append((r["case"], v))
    return out


# ------------------------------------------------------------------------------ figures


def _make_figures(
    data: dict[str, Any], out: Path, say: Callable[[str], None]
) -> list[dict[str, str]]:
    """Draw every figure the data allows; returns [{section, file, title, caption}]."""
    from clearance.config import tomllib
    from clearance.fdd.dft import dft_grid_from_params
    from clearance.fdd.params import fdd_from_table
    from clearance.report import figures as F

    figs: list[dict[str, str]] = []
    info = data["info"]

    def add(section: str, fname: str, title: str, caption: str, fn, *args) -> None:
        try:
            fn(*args, out / fname)
        except (ClearanceError, KeyError, ValueError, TypeError) as exc:
            data["notes"].append(f"figure {fname}: not drawn ({exc})")
            return
        figs.append({"section": section, "file": fname, "title": title, "caption": caption})

    grid = None
    try:
        text = data.get("fdd_toml") or data["texts"]["fdd_toml"]
        fdd = fdd_from_table(tomllib.loads(text)["fdd"], source="fdd_toml")
        grid = dft_grid_from_params(fdd)
    except (KeyError, ValueError, TypeError, ClearanceError) as exc:
        data["notes"].append(
            f"the stored FDD configuration is not readable ({exc}): no time-history figures"
        )
    say("report: figures")
    if data.get("band"):
        add("table1", "band_theta_det.png",
            "Worst ϑ_det per frequency over the OFC band (requirement plot)",
            "Every evaluated scenario of each band case's searches and validation (dots) and the "
            "worst ϑ_det per frequency interval (line, 30 log-spaced intervals); the amplitude is "
            "searched above the requirement curve A_req(f) of the campaign; ϑ = 1 (dashed) is "
            "the requirement of eq. 21, a missed identification counts as the missed penalty.",
            F.band_figure, list(data["band"].values()))
    if grid is not None:
        for name, w in data["worst"].items():
            kind = data["criterion_attrs"].get(name, {}).get("kind")
            a = w["attrs"]
            val = _num(a.get("value"))
            val = math.nan if val is None else val
            thr_run = _num(a.get("threshold"))
            thr_run = math.nan if thr_run is None else thr_run
            # J_f and J_d run before the campaign's J_th exists (it is derived from them):
            # their plots draw the campaign's J_th, which θ does not depend on
            thr_campaign = _num(data["info"].get("threshold"))
            thr_line = thr_run
            if kind == "false_alarm":
                sec, fig, what = "bounds", "Fig. 2", "fault free"
                thr_line = thr_campaign if thr_campaign is not None else thr_run
                title = (
                    f"Worst case of J_f (fault free): max θ = {val:.4g}; campaign "
                    f"J_th = {thr_line:.4g}"
                )
            elif kind == "detection":
                sec, fig, what = "bounds", "Fig. 3", "weakest detection"
                thr_line = thr_campaign if thr_campaign is not None else thr_run
                title = (
                    f"Worst case of J_d: max θ over [t_f, t_f + t_detec] = {val:.4g} "
                    f"({a.get('amplitude_mm', 0):g} mm at {a.get('frequency_hz', 0):g} Hz); "
                    f"campaign J_th = {thr_line:.4g} (t_d marked at the run's {thr_run:.4g})"
                )
            elif kind == "frequency_error":
                sec, fig, what = "table1", "Fig. 3", "frequency error"
                case = name.split("/", 1)[-1]
                title = (f"Worst case of the frequency error, {case}: "
                         + ("named in the right bin" if val == 0.0 else "WRONG frequency bin"))
            else:
                sec, fig, what = "table1", "Fig. 3", "slowest identification"
                case = name.split("/", 1)[-1]
                tid, tf = _num(a.get("t_identify_s")), _num(a.get("t_fault_s"))
                title = f"Worst case of ϑ_det, {case}: ϑ = {val:.3f}, " + (
                    f"t_id − t_f = {tid - tf:.2f} s"
                    if a.get("identified") and tid is not None and tf is not None
                    else "NOT IDENTIFIED"
                )
            add(
                sec,
                f"worst_{safe_name(name)}.png",
                f"{fig}-style plot: worst case of {name}",
                f"{what}: rod command u and measured rod position y, residual r, evaluation "
                "signal θ with the threshold J_th, DFT magnitudes |Y(ω)| over their "
                "thresholds J_th,freq; t_f, t_d, t_id marked (dotted).",
                F.history_figure,
                w["channels"],
                w["summary"],
                thr_line,
                grid.freq_hz,
                grid.threshold_mm,
                title,
            )
    rows = data["rows"]
    if rows:
        pd = data.get("paper_verification") is not None
        add(
            "table1",
            "table1.png",
            "Table 1: ϑ_det, ours beside the paper's",
            "Worst-case ϑ_det of each OFC case (blue)"
            + (", of the paper's design verified on our plant (green)" if pd else "")
            + " and the paper's Table 1 (grey); the dashed line is the requirement ϑ_det = 1.",
            F.table1_figure,
            rows,
        )
    panels = []
    thr = _num(info.get("threshold"))
    for name, kind_label in (
        ("J_f", "max θ over the run (fault free)"),
        ("J_d", "max θ over [t_f, t_f + t_detec] (OFC)"),
    ):
        v = data["validation"].get(name)
        b = _num(data["criterion_attrs"].get(name, {}).get("search_bound"))
        if v is not None and len(v) and b is not None:
            vi = info["validation"].get(name, {})
            panels.append(
                {
                    "kind": "hist",
                    "values": v,
                    "bound": b,
                    "bound_label": f"{name} search bound = {b:.4g}",
                    "threshold": thr,
                    "xlabel": f"{kind_label} [-]",
                    "title": f"{name}: n = {vi.get('n', len(v))}, exceedances "
                    f"{vi.get('exceedances', '?')}, P(exceedance) < 3/n = "
                    f"{3.0 / max(1, len(v)):.3g} at 95 %",
                }
            )
    th_cases = []
    for name, v in data["validation"].items():
        if name.startswith("theta_det/") and len(v):
            b = _num(data["criterion_attrs"].get(name, {}).get("search_bound"))
            th_cases.append((name.split("/", 1)[1], v, b if b is not None else np.nan))
    if th_cases:
        panels.append(
            {
                "kind": "theta",
                "cases": th_cases,
                "title": "ϑ_det: Monte Carlo samples per OFC case (box: quartiles)",
            }
        )
    if panels:
        add(
            "montecarlo",
            "montecarlo.png",
            "Monte Carlo validation",
            "Independent Monte Carlo samples of each criterion against the bound found by "
            "the searches (orange) and the threshold J_th (red, dashed).",
            F.montecarlo_figure,
            panels,
        )
    conv = []
    for name, stages in data["convergence"].items():
        if not stages:
            continue
        kind = data["criterion_attrs"].get(name, {}).get("kind")
        ylabel = {
            "false_alarm": "best max θ so far [-]",
            "detection": "best window max θ so far [-]",
        }.get(kind, "best ϑ so far [-]")
        conv.append(
            {
                "name": name,
                "ylabel": ylabel,
                "stages": [
                    (
                        s["stage"]
                        + ("" if s["method"] == s["stage"] else f" ({s['method']})")
                        + ("" if s["status"] == "complete" else " — partial"),
                        s["evaluations"],
                        s["best"],
                    )
                    for s in stages
                ],
            }
        )
    if conv:
        add(
            "convergence",
            "convergence.png",
            "Convergence of the worst-case searches",
            "Most critical value found so far against the number of evaluated points, per "
            "search stage (sup criteria rise, the inf criterion J_d falls).",
            F.convergence_figure,
            conv,
        )
    t = data.get("tuning")
    if t is not None and (len(t["front"]) or len(t["population"])):

        def point(d):
            if not d or d.get("gap_normalized") is None or d.get("theta_det_worst") is None:
                return None
            return (float(d["gap_normalized"]), float(d["theta_det_worst"]))

        add(
            "tuning",
            "pareto.png",
            "Tuning Pareto front",
            "Normalised detection gap against the worst ϑ_det over all fault cases of the "
            "designs on the Pareto front (and every evaluated design, grey), with the chosen "
            "design (star) and the paper's (square); a missed identification counts as the "
            "campaign's penalty (10)."
            + (
                f"  No design meets ϑ_det ≤ 1 for {', '.join(excl)}: that case sets the worst "
                "ϑ_det of every design here, and the choice rule ranks the designs by the "
                "other cases."
                if (excl := list((t.get("chosen") or {}).get("excluded_cases") or []))
                else ""
            ),
            F.pareto_figure,
            t["front"],
            point(t["chosen"]),
            point(t["paper"]),
            t["population"],
        )
    lp = data.get("lpv")
    if lp is not None and lp.get("models"):
        add(
            "lpv",
            "lpv.png",
            "LPV model quality (held out)",
            "Held-out output error and fault-free residual RMS of the fitted LPV model, the "
            "regression start and the constant gain k0 (log scale).",
            F.lpv_figure,
            lp["models"],
        )
    bl = data.get("baseline")
    if bl is not None and bl.get("cases"):
        add(
            "baseline",
            "baseline.png",
            "DFT bank against the oscillation-counting baseline",
            "Worst normalised detection time of both monitors on the same scenarios (top) and "
            "the smallest OFC amplitude each detects within t_detec at the worst-case scenario "
            "(bottom).",
            F.baseline_figure,
            bl["cases"],
        )
    return figs


# ------------------------------------------------------------------------------ main


def build_report(
    results: str | Path,
    out_dir: str | Path | None = None,
    *,
    lpv: str | Path | None = None,
    tuning: str | Path | None = None,
    baseline: bool = True,
    baseline_points: int = 256,
    baseline_config: str | Path | None = None,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Write the report of a campaign results file into ``out_dir`` (default
    ``reports/<file stem>/``).

    Returns a dict: ``html``, ``markdown``, ``json`` (paths), ``figures`` (PNG paths),
    ``sections`` (ids present), ``missing`` (stages not complete), ``verdicts``.
    """
    from clearance.errors import ConfigError
    from clearance.report.html import present_sections, render_html, render_markdown

    say = say or (lambda _m: None)
    t0 = time.perf_counter()
    results = Path(results)
    out = Path(out_dir) if out_dir is not None else Path("reports") / results.stem
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a directory")
    data = collect(results, lpv=lpv, tuning=tuning)
    if data.get("root", {}).get("smoke_test"):
        from clearance.campaign import SMOKE_NOTE

        data["notes"].insert(0, SMOKE_NOTE)
    data["baseline"] = None
    if baseline_points < 1:
        raise ConfigError(f"--baseline-points must be >= 1, got {baseline_points}")
    if baseline:
        from clearance.fdd.baseline import load_baseline
        from clearance.io.storage import open_results
        from clearance.report.baseline import baseline_clearance

        params = load_baseline(baseline_config)
        src = data.get("source")
        if src is not None and src.get("iteration") is None:
            data["notes"].append(
                "baseline comparison not computed: the tuning file holds no "
                "verification clearance yet"
            )
        else:
            with open_results(results, "r", kind="campaign", allow_incomplete=True) as rf:
                view = SubTree(rf, src["prefix"], merged_root=True) if src is not None else rf
                try:
                    data["baseline"] = baseline_clearance(
                        view, params=params, points=baseline_points, say=say
                    )
                except ClearanceError as exc:
                    data["notes"].append(f"baseline comparison not computed: {exc}")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create {out}: {exc.strerror}") from None
    figs = _make_figures(data, out, say)
    data["verdicts"] = verdicts(data)
    data["figures"] = figs
    data["sections"] = present_sections(data)
    data["report_seconds"] = time.perf_counter() - t0
    html_text = render_html(data, out)
    md_text = render_markdown(data)
    html_path, md_path, json_path = out / "report.html", out / "summary.md", out / "report.json"
    try:
        html_path.write_text(html_text, encoding="utf-8")
        md_path.write_text(md_text, encoding="utf-8")
        json_path.write_text(
            json.dumps(_jsonable(_report_json(data)), indent=2, ensure_ascii=False) + "\n",
            encoding="utf-8",
        )
    except OSError as exc:
        raise ConfigError(f"cannot write the report into {out}: {exc.strerror}") from None
    return {
        "html": str(html_path),
        "markdown": str(md_path),
        "json": str(json_path),
        "figures": [str(out / f["file"]) for f in figs],
        "sections": list(data["sections"]),
        "missing": data["missing"],
        "verdicts": data["verdicts"],
        "notes": data["notes"],
    }


def _report_json(data: Mapping[str, Any]) -> dict[str, Any]:
    info = dict(data.get("inspect", data["info"]))
    out = {
        "results": info,
        "table1": data["rows"],
        "verdicts": data["verdicts"],
        "baseline": data.get("baseline"),
        "missing": data["missing"],
        "figures": data["figures"],
        "sections": data["sections"],
        "notes": data["notes"],
        "lpv": ({k: v for k, v in data["lpv"].items()} if data.get("lpv") else None),
        "worst": {
            k: {"attrs": w["attrs"], "summary": w["summary"]} for k, w in data["worst"].items()
        },
    }
    if data.get("source") is not None:
        ci = data["info"]
        out["verification"] = dict(
            data["source"],
            **{
                k: ci.get(k)
                for k in ("J_f", "J_d", "gap", "threshold", "kappa", "stages", "validation")
            },
        )
        out["paper_verification"] = data.get("paper_verification")
        out["iterations"] = data.get("iterations", [])
    return out
