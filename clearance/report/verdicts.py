"""The report's verdicts: one plain PASS / FAIL / NOT ASSESSED line per requirement, from
the data of :func:`clearance.report.data.collect` (a :class:`~clearance.report.data.ReportData`)."""

from __future__ import annotations

from typing import Any

from clearance.config import finite_or_none
from clearance.report.data import ReportData, Verdict

__all__ = ["is_missed", "library_worse", "theta_text", "verdicts"]

_num = finite_or_none


_v = Verdict


def verdicts(data: ReportData) -> tuple[Verdict, ...]:
    """One plain verdict per requirement (no false alarm: J_f < J_th; no missed detection:
    J_d > J_th; ϑ_det ≤ 1 for every required OFC case, eq. 21; with ``[frequency_error]``
    criteria, the right frequency): ``requirement``, ``status`` (PASS, FAIL, NOT ASSESSED)
    and ``text``.  A Table 1 point below its kind's A_req(f) is reported beside the paper's,
    not required: it never fails a verdict, and the ϑ_det text names it."""
    from clearance.report.table import planned_cases

    info = data.info
    b = info.bounds
    jf, jd, thr = _num(b.J_f), _num(b.J_d), _num(b.threshold)
    val = info.validation
    out = []

    def mc(name: str) -> str:
        v = val.get(name)
        if not v:
            return ""
        return f"; Monte Carlo: {v.text}"

    if jf is None or thr is None:
        out.append(_v("no false alarm", "NOT ASSESSED",
                      "J_f or J_th is not in the file (stage missing)"))
    else:
        ok = jf < thr
        out.append(_v("no false alarm", "PASS" if ok else "FAIL",
                      f"J_f = {jf:.4g} {'<' if ok else '≥'} J_th = {thr:.4g}: the worst "
                      f"fault-free θ {'stays below' if ok else 'reaches'} the "
                      f"threshold{mc('J_f')}"))
    if jd is None or thr is None:
        out.append(_v("no missed detection", "NOT ASSESSED",
                      "J_d or J_th is not in the file (stage missing)"))
    else:
        ok = jd > thr
        out.append(_v("no missed detection", "PASS" if ok else "FAIL",
                      f"J_d = {jd:.4g} {'>' if ok else '≤'} J_th = {thr:.4g}: the weakest "
                      f"OFC's θ {'crosses' if ok else 'does not cross'} the threshold within "
                      f"t_detec{mc('J_d')}"
                      + ("" if jf is None or jd > jf
                         else f"; NEGATIVE GAP J_d − J_f = {jd - jf:.4g}")))
    rows = data.rows
    have = {r.case for r in rows}
    miss = [c for c in planned_cases(info.stages) if c not in have]
    worse = dict(library_worse(data))
    extra = [r for r in rows if not r.required]
    rows = [r for r in rows if r.required]
    note = "".join(
        f"; not required (below A_req = {r.a_req_mm:.3g} mm): {r.case} "
        + ("NOT IDENTIFIED" if not r.identified else f"ϑ_det = {r.theta_det:.3f}")
        for r in extra)
    bad = [r for r in rows if not r.identified or r.theta_det > 1.0
           or worse.get(r.case, 0.0) > 1.0]
    if not rows and not miss:
        out.append(_v("ϑ_det ≤ 1", "NOT ASSESSED", "the campaign has no detection-time cases"))
    elif bad:
        out.append(_v("ϑ_det ≤ 1", "FAIL", "; ".join(
            f"{r.case}: "
            + ("NOT IDENTIFIED" if not r.identified else f"ϑ_det = {r.theta_det:.3f}")
            + (f" (the residual library: {theta_text(worse[r.case])})"
               if r.case in worse else "")
            for r in bad) + note))
    elif miss:
        out.append(_v("ϑ_det ≤ 1", "NOT ASSESSED",
                      f"cases not computed (stages missing): {', '.join(miss)}"
                      + (f"; the {len(rows)} computed ones are ≤ 1" if rows else "")))
    else:
        w = max(rows, key=lambda r: r.theta_det)
        out.append(_v("ϑ_det ≤ 1", "PASS",
                      f"all {len(rows)} required OFC cases identified within t_detec; worst "
                      f"ϑ_det = {w.theta_det:.3f} ({w.case}){note}"))
    fv = frequency_verdict(data)
    if fv is not None:
        out.append(fv)
    return tuple(out)


#: The share of fresh validation runs that may be named in a wrong bin (issue 12: at least
#: 99.9 % right in a Monte Carlo of >= 10^4 random faulty runs).
WRONG_BIN_SHARE = 1e-3


def frequency_verdict(data: ReportData) -> Verdict | None:
    """The verdict "right frequency" of a campaign with ``[frequency_error]`` criteria (None
    without): FAIL when the worst case of a required case is named outside its bin (beyond
    the criterion's edge tolerance) or not identified, or when more than
    :data:`WRONG_BIN_SHARE` of a criterion's fresh validation runs are; PASS otherwise."""
    fe = list(getattr(data.info, "frequency_error", ()) or ())
    if not fe:
        return None
    crits = data.info.criteria
    bad, mc = [], []
    for r in fe:
        name = f"frequency_error/{r.case}"
        if r.required and r.violation:
            bad.append(f"{r.case}: a {r.frequency_hz:.4g} Hz OFC "
                       + (f"named {r.identified_hz:g} Hz" if r.identified and r.identified_hz
                          else "not identified")
                       + ("" if r.frequency_offset is None
                          else f" ({100 * r.frequency_offset:.3g} % outside its bin)"))
        st = getattr(crits.get(name), "run_statistics", None) if crits else None
        if st and r.required:
            k, n = int(st["beyond_threshold"]["count"]), int(st["runs"])
            mc.append((r.case, k, n))
            if n and k / n > WRONG_BIN_SHARE:
                bad.append(f"{r.case}: {k} of {n} fresh runs in a wrong bin "
                           f"({100 * k / n:.3g} % > {100 * WRONG_BIN_SHARE:g} %)")
    tols = {r.edge_tolerance for r in fe if r.edge_tolerance is not None}
    tol = (f" (edge tolerance {', '.join(f'{100 * t:g} %' for t in sorted(tols))})" if tols
           else " (edges widened by 2 %)")
    runs = sum(n for _c, _k, n in mc)
    wrong = sum(k for _c, k, _n in mc)
    mc_text = ""
    if mc:
        mc_text = f"; Monte Carlo: {wrong} of {runs} fresh faulty runs named in a wrong bin"
        if runs:
            mc_text += f" ({100 * wrong / runs:.3g} %)"
        if wrong:
            c, share = max(((c, k / n) for c, k, n in mc if n), key=lambda t: t[1])
            mc_text += f", the most in {c}: {100 * share:.3g} %"
    n_req = sum(1 for r in fe if r.required)
    if bad:
        return _v("right frequency", "FAIL", "; ".join(bad) + tol + mc_text)
    return _v("right frequency", "PASS",
              f"the worst case of all {n_req} required OFC cases named in its bin{tol}"
              + mc_text)


def is_missed(v: Any) -> bool:
    """Whether a stored ϑ_det is a missed identification (the campaign's penalty value)."""
    from clearance.search.criteria import MISSED_PENALTY

    f = _num(v)
    return f is not None and f >= MISSED_PENALTY


def theta_text(v: float) -> str:
    """ϑ_det as text: ``NOT IDENTIFIED`` for a missed identification (:func:`is_missed`)."""
    return "NOT IDENTIFIED" if is_missed(v) else f"ϑ_det = {v:.3f}"


def library_worse(data: ReportData) -> list[tuple[str, float]]:
    """Fault cases of a tuning file where the residual library's ϑ_det of the chosen design
    is worse than its verification clearance's (the library holds worst cases of earlier
    verifications): (case, library ϑ_det).  The campaign reports the worse of both; the
    report's Table 1 shows the verification's row and this list beside it."""
    ch = (data.tuning.chosen if data.tuning is not None else None) or {}
    lib = ((ch.get("library") or {}).get("theta_det")) or {}
    out = []
    for r in data.rows:
        v = _num(lib.get(r.case))
        if v is not None and r.identified and v > r.theta_det + 1e-9:
            out.append((r.case, v))
    return out
