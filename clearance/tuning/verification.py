"""Whether a verification clearance confirms the residual library's prediction of a design.

The tuning (:mod:`clearance.tuning.runner`) predicts J_f, J_d and ϑ_det of a design on the
residual library; its verification is a fresh clearance (:mod:`clearance.campaign.runner`).
The design is *verified* when no criterion is worse than predicted (up to the tuning's
``tolerance``) and the verification's independent searches agree within the campaign's
``spread_tolerance``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from clearance.campaign.reader import stage_attrs
from clearance.io import layout

__all__ = ["compare_to_library", "fail_text", "search_disagreements", "unachievable_cases"]


def _not_required(required: Sequence[bool] | None) -> set[int]:
    """Indices of the cases that are not requirements (points below A_req(f))."""
    if required is None:
        return set()
    return {c for c, r in enumerate(required) if not bool(r)}


def compare_to_library(pred: Mapping[str, Any], ver: Mapping[str, Any],
                       case_names: Sequence[str], tolerance: float,
                       required: Sequence[bool] | None = None) -> list[str]:
    """Criteria whose fresh value is worse than the library's prediction.

    The fault cases of the design's ``excluded_cases`` (no design of the front meets
    ϑ_det ≤ 1 there on the library, so the choice rule ignored them) are not compared:
    a worse fresh ϑ_det there is a violation of the requirement, which re-tuning cannot
    remove, not an optimistic library; :func:`unachievable_cases` lists them and the campaign
    reports them as violations (``requirements_met`` is false).  The cases that are not
    requirements (``required`` false: Table 1 points below A_req(f)) are not compared
    either: they are reported, never a reason to re-tune."""
    tol = tolerance
    excluded = set(int(c) for c in pred.get("excluded_cases", []))
    excluded |= _not_required(required)

    def t(v):
        return tol * max(1.0, abs(v))

    fails = []
    if ver["J_f"] > pred["J_f"] + t(pred["J_f"]):
        fails.append("J_f")
    if ver["J_d"] < pred["J_d"] - t(pred["J_d"]):
        fails.append("J_d")
    for c, name in enumerate(case_names):
        v = ver["theta_det"].get(name)
        if v is None or c in excluded:
            continue
        p = pred["theta_det"][c] if c < len(pred["theta_det"]) else None
        if p is None or not math.isfinite(p) or v > p + t(p):
            fails.append(f"theta_det/{name}")
    return fails


def search_disagreements(rf: Any, prefix: str, criteria: Sequence[str],
                         case_names: Sequence[str], pred: Mapping[str, Any],
                         required: Sequence[bool] | None = None) -> list[str]:
    """``spread:<criterion>`` for every criterion of the verification clearance at
    ``prefix`` whose independent searches disagree beyond the campaign's
    ``spread_tolerance`` (:func:`clearance.campaign.re_search_stats`): such a
    verification cannot confirm the library ("verified" means within that tolerance).
    The excluded fault cases (see :func:`compare_to_library`) are left out."""
    excluded = {f"theta_det/{case_names[int(c)]}"
                for c in set(int(c) for c in pred.get("excluded_cases", []))
                | _not_required(required)}
    out = []
    for name in criteria:
        a = stage_attrs(rf, f"{prefix}/{layout.criterion_group(name)}")
        try:
            rs = json.loads(a.get("re_search_json", "null"))
        except (TypeError, ValueError):
            rs = None
        if name in excluded or not rs or rs.get("spread") is None:
            continue
        if rs["spread"] > rs["tolerance"]:
            out.append(f"spread:{name}")
    return out


def unachievable_cases(pred: Mapping[str, Any], ver: Mapping[str, Any],
                       case_names: Sequence[str],
                       required: Sequence[bool] | None = None) -> list[str]:
    """Text per excluded fault case (see :func:`compare_to_library`): library and fresh ϑ_det
    (the cases that are not requirements are left out: they are reported as such)."""
    out = []
    skip = _not_required(required)
    for c in pred.get("excluded_cases", []):
        if int(c) in skip:
            continue
        name = case_names[int(c)]
        p = pred["theta_det"][int(c)] if int(c) < len(pred["theta_det"]) else None
        v = ver["theta_det"].get(name)
        out.append(f"theta_det/{name}: no design of the front meets theta_det <= 1 on the "
                   f"library (library {p if p is None else format(p, '.4g')}, fresh "
                   f"clearance {v if v is None else format(v, '.4g')}): excluded from the "
                   "choice and from the verification's comparison; the requirement "
                   "theta_det <= 1 is VIOLATED for this case by the chosen design")
    return out


def fail_text(f: str, pred: Mapping, ver: Mapping, names) -> str:
    """One line on a failed comparison ``f`` (:func:`compare_to_library`,
    :func:`search_disagreements`): the verification's value against the library's."""
    if f.startswith("spread:"):
        return (f"{f[len('spread:'):]}: the verification's independent searches disagree "
                "beyond spread_tolerance (its warnings give the values)")
    if f in ("J_f", "J_d"):
        return f"{f}: verification {ver[f]:.6g} vs library {pred[f]:.6g}"
    name = f.split("/", 1)[1]
    c = list(names).index(name)
    p = pred["theta_det"][c]
    return f"{f}: verification {ver['theta_det'][name]:.4g} vs library {p:.4g}"
