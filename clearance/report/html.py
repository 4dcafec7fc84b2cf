"""HTML page and Markdown summary of a clearance report (see :mod:`clearance.report`).

The page is self-contained: the figures are embedded as base64 PNG data URIs and the
stylesheet is inline, so the file opens offline in any browser.  Every text taken from the
results file (names, configuration texts, warnings, scenario files) is escaped with
:func:`html.escape`: the file may come from someone else.
"""

from __future__ import annotations

import base64
import html
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clearance.campaign.inspection import Bounds, ClearanceInspection, CriterionRecord
from clearance.config import finite_or_none
from clearance.report.data import (
    Figure,
    PaperVerification,
    ReportData,
    Source,
    TuningData,
    WorstCaseData,
)
from clearance.report.table import Table1Row

__all__ = ["CSS", "present_sections", "render_html", "render_markdown"]

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif;
       max-width: 1080px; margin: 1.5em auto; padding: 0 1em; color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; border-bottom: 2px solid #345; padding-bottom: .2em; }
h2 { font-size: 1.25em; margin-top: 2em; border-bottom: 1px solid #bbb; }
h3 { font-size: 1.05em; }
nav a { margin-right: .8em; }
table { border-collapse: collapse; margin: .6em 0 1em; font-size: .92em; }
th, td { border: 1px solid #ccc; padding: .25em .55em; text-align: left; vertical-align: top; }
th { background: #eef1f5; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
pre { background: #f6f7f9; border: 1px solid #ddd; padding: .6em; overflow-x: auto;
      font-size: .82em; }
figure { margin: 1em 0 1.6em; }
figure img { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .88em; color: #444; margin-top: .3em; }
.pass { color: #11692b; font-weight: 600; }
.fail { color: #b00020; font-weight: 700; }
.na { color: #8a5a00; font-weight: 600; }
.box { border: 1px solid #d9b44a; background: #fff8e1; padding: .5em .8em; margin: 1em 0; }
.bad { border-color: #b00020; background: #fdecee; }
.muted { color: #666; font-size: .9em; }
"""

_TITLES = {
    "verdict": "Verdict",
    "provenance": "Provenance",
    "stages": "Stages",
    "lpv": "LPV model of the residual generator",
    "tuning": "Tuning of the residual evaluation",
    "bounds": "Clearance bounds J_f, J_d and the threshold J_th",
    "table1": "Table 1: worst-case normalised detection times",
    "montecarlo": "Monte Carlo validation",
    "convergence": "Convergence of the worst-case searches",
    "baseline": "Comparison with the in-service baseline monitor",
}


def e(v: Any) -> str:
    """Escaped text of any value."""
    return html.escape("" if v is None else str(v), quote=True)


_num = finite_or_none


def _fmt(v: Any, fmt: str = ".4g", unit: str = "") -> str:
    x = _num(v)
    return "—" if x is None else f"{x:{fmt}}{unit}"


#: The keys of an FDD design in the report's data: α, β, γ (1/s) and J_th.
DESIGN_KEYS = ("alpha", "beta", "gamma", "J_th")


def _fmts(d: Any, keys: tuple[str, ...], fmt: str = ".4g") -> tuple[str, ...]:
    """:func:`_fmt` of every key of ``d``: a mapping's items or a record's attributes
    (``—`` for a missing one)."""
    get = d.get if isinstance(d, Mapping) else (lambda k: getattr(d, k, None))
    return tuple(_fmt(get(k), fmt) for k in keys)


def present_sections(data: ReportData) -> list[str]:
    """The section ids the data allows, in order."""
    info = data.info
    b = info.bounds
    out = ["verdict", "provenance", "stages"]
    if data.lpv is not None or "plant_toml_lpv" in data.texts:
        out.append("lpv")
    tuning_file = data.source is not None
    if data.tuning is not None or tuning_file:
        out.append("tuning")
    if (
        tuning_file
        or any(v is not None for v in (b.J_f, b.J_d, b.threshold))
        or any(data.kind_of(n) in ("false_alarm", "detection") for n in data.worst)
    ):
        out.append("bounds")
    if data.rows or any(s.startswith("theta_det/") for s in info.stages):
        out.append("table1")
    if data.validation:
        out.append("montecarlo")
    if any(data.convergence.values()):
        out.append("convergence")
    if data.baseline is not None:
        out.append("baseline")
    return out


# ------------------------------------------------------------------------------ helpers


def _table(
    header: Sequence[str], rows: Sequence[Sequence[Any]], num_cols: Sequence[int] = ()
) -> str:
    """An HTML table; cells are escaped unless they are :class:`_Raw`."""
    h = "".join(f"<th>{e(c)}</th>" for c in header)
    body = []
    for r in rows:
        cells = []
        for j, c in enumerate(r):
            cls = ' class="num"' if j in num_cols else ""
            cells.append(f"<td{cls}>{c.html if isinstance(c, _Raw) else e(c)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><thead><tr>{h}</tr></thead><tbody>{''.join(body)}</tbody></table>"


class _Raw:
    """Markup built here (escaped pieces only), not to be escaped again."""

    def __init__(self, markup: str):
        self.html = markup


def _status(s: str) -> _Raw:
    cls = {"PASS": "pass", "FAIL": "fail", "complete": "pass", "missing": "fail"}.get(s, "na")
    return _Raw(f'<span class="{cls}">{e(s)}</span>')


def _figure(fig: Figure, out_dir: Path) -> str:
    p = out_dir / fig.file
    data = base64.b64encode(p.read_bytes()).decode("ascii")
    return (
        f'<figure id="fig-{e(Path(fig.file).stem)}"><img src="data:image/png;base64,'
        f'{data}" alt="{e(fig.title)}" data-file="{e(fig.file)}">'
        f"<figcaption><b>{e(fig.title)}.</b> {e(fig.caption)} "
        f"(<code>{e(fig.file)}</code>)</figcaption></figure>"
    )


def _figs(data: ReportData, section: str, out_dir: Path) -> str:
    return "".join(_figure(f, out_dir) for f in data.figures if f.section == section)


def _figs_named(data: ReportData, file: str, out_dir: Path) -> str:
    """The figure of file name ``file`` (markup; empty when it was not drawn)."""
    return "".join(_figure(f, out_dir) for f in data.figures if f.file == file)


def _pre(text: Any) -> str:
    return f"<pre>{e(text)}</pre>"


def _details(summary: str, inner: str) -> str:
    return f"<details><summary>{e(summary)}</summary>{inner}</details>"


def _source(data: ReportData) -> str:
    """For a tuning file: which verification clearance a section shows (a warning box when
    it is missing, unfinished or not verified); nothing for a clearance file."""
    src = data.source
    if src is None:
        return ""
    ok = (
        src.iteration is not None
        and src.status == "complete"
        and src.verified is True
        and src.final_iteration == src.iteration
    )
    if ok:
        return f'<p class="muted">{e(src.text)}</p>'
    return (
        f'<div class="box{"" if src.iteration is not None else " bad"}">'
        f"{e(src.text)}</div>"
    )


def _verdict_word(v: bool | None) -> str:
    return "—" if v is None else ("yes" if v else "NO")


# ------------------------------------------------------------------------------ sections


def _verdict(data: ReportData, out: Path) -> str:
    info = data.info
    parts = [_source(data), "<ul>"]
    for v in data.verdicts:
        parts.append(
            f"<li>{_status(v.status).html} <b>{e(v.requirement)}</b>: {e(v.text)}</li>"
        )
    parts.append("</ul>")
    bl = data.baseline
    if bl is not None:
        parts.append(f"<p>{e(baseline_verdict(bl))}</p>")
    if info.provenance.status != "complete" or data.missing:
        miss = [k for k, v in data.missing.items() if v == "missing"]
        part = [k for k, v in data.missing.items() if v == "partial"]
        parts.append(
            '<div class="box bad"><b>Unfinished campaign</b> (file status '
            f"{e(info.provenance.status)}). "
            + (f"Missing stages: {e(', '.join(miss))}. " if miss else "")
            + (f"Partial stages: {e(', '.join(part))}. " if part else "")
            + "Sections below show what the file holds; continue the run with "
            "<code>clearance run CAMPAIGN.toml -o FILE --resume</code>.</div>"
        )
    warns = list(info.warnings)
    if warns:
        parts.append(
            '<div class="box"><b>Warnings of the run</b><ul>'
            + "".join(f"<li>{e(w)}</li>" for w in warns)
            + "</ul></div>"
        )
    if data.notes:
        parts.append(
            '<div class="box"><b>Notes of the report</b><ul>'
            + "".join(f"<li>{e(n)}</li>" for n in data.notes)
            + "</ul></div>"
        )
    return "".join(parts)


def _campaign_description(data: ReportData) -> str:
    from clearance.config import tomllib

    try:
        d = tomllib.loads(data.texts.get("campaign_toml", ""))
        return str(d.get("campaign", {}).get("description", ""))
    except (tomllib.TOMLDecodeError, AttributeError, TypeError):
        return ""


def _provenance_rows(data: ReportData) -> list[tuple[str, Any]]:
    """The provenance table: file, campaign, status, versions, dates, host, backend."""
    from clearance._version import __version__

    root = data.root
    el = _num(root.elapsed_s)
    return [
        ("results file", data.info.provenance.file),
        ("campaign", root.campaign_name),
        ("description", _campaign_description(data)),
        ("campaign file", root.campaign_source),
        ("status", root.status),
        ("package version (clearance, run)", root.package_version),
        ("package version (clearance, report)", __version__),
        ("schema version", root.schema_version),
        ("created (UTC)", root.created_utc),
        ("started (UTC)", root.started_utc),
        ("finished (UTC)", root.finished_utc),
        ("completed (UTC)", root.completed_utc),
        ("run time", "—" if el is None else f"{el:.1f} s"),
        ("resumes", root.resumes),
        ("campaign seed", root.campaign_seed),
        ("host / platform", f"{root.host} / {root.platform}"),
        (
            "python / numpy / numba",
            f"{root.python_version} / {root.numpy_version} / {root.numba_version}",
        ),
        ("parallel backend", f"{root.parallel_backend} ({root.parallel_workers} workers)"),
        ("report generated in", f"{data.report_seconds:.1f} s"),
    ]


def _provenance(data: ReportData, out_dir: Path) -> str:
    out = [_table(["item", "value"], _provenance_rows(data))]
    seeds = data.seeds or {}
    if seeds:
        srows = []
        for name, s in seeds.items():
            if not isinstance(s, Mapping):
                continue
            srows.append(
                (
                    name,
                    ", ".join(str(x) for x in s.get("noise", [])),
                    ", ".join(str(x) for x in s.get("wind", [])),
                    ", ".join(f"{k}: {v}" for k, v in dict(s.get("searches", {})).items()),
                    s.get("validation"),
                )
            )
        out.append("<h3>Seeds (all derived from the campaign seed)</h3>")
        out.append(
            _table(
                ["criterion", "noise seeds", "turbulence seeds", "search seeds", "validation seed"],
                srows,
            )
        )
    out.append("<h3>Configurations of the run (as stored in the file)</h3>")
    for k in sorted(data.texts):
        out.append(_details(k, _pre(data.texts[k])))
    bl = data.baseline
    if bl is not None:
        out.append(
            _details(
                "baseline monitor (configs/baseline.toml used by the report)",
                _pre(bl.get("params_toml", "")),
            )
        )
    return "".join(out)


def _tuning_stages(data: ReportData) -> str:
    """The stages of a tuning campaign (library parts, iterations, verifications)."""
    st = data.inspection.stages
    rows = [(k, _status(str(v))) for k, v in st.items()]
    if not rows:
        return (
            '<p class="fail">The tuning has not started: no library, no iteration in the file.</p>'
        )
    n_miss = sum(1 for v in st.values() if v != "complete")
    return (
        f"<p>Tuning campaign: {len(rows)} stages, {len(rows) - n_miss} complete"
        + (f', <span class="fail">{n_miss} not complete</span>' if n_miss else "")
        + ".</p>"
        + _table(["tuning stage", "status"], rows)
    )


def _stage_row(info: ClearanceInspection, name: str, status: str) -> tuple[Any, ...]:
    """A row of the stages table: criterion, stage (worst marked), status, method,
    evaluations, worst value and run time of stage ``name`` (``criterion/stage``)."""
    crit, _, stage = name.rpartition("/")
    c = info.criteria.get(crit)
    d = None if c is None else c.stages.get(stage)
    mark = " (worst)" if c is not None and c.worst_stage == stage else ""
    if d is None:
        return (crit, stage + mark, _status(status), "—" if stage != "worst" else "replay",
                "—", _fmt(None, ".6g"), _fmt(None, ".1f", " s"))
    return (crit, stage + mark, _status(status), d.method, d.evaluations,
            _fmt(d.worst, ".6g"), _fmt(d.elapsed_s, ".1f", " s"))


def _stages(data: ReportData, out_dir: Path) -> str:
    info = data.info
    pre = ""
    src = data.source
    if src is not None:
        pre = (
            _tuning_stages(data) + "<h3>Verification clearance of the final design "
            f"({e(src.prefix)})</h3>" + _source(data)
        )
    rows = [_stage_row(info, s, st) for s, st in info.stages.items()]
    n_miss = sum(1 for v in info.stages.values() if v != "complete")
    head = (
        f"<p>{len(info.stages)} planned stages, "
        f"{len(info.stages) - n_miss} complete"
        + (f', <span class="fail">{n_miss} not complete</span>' if n_miss else "")
        + ".  “worst” is the most critical value the stage found.</p>"
    )
    return (
        pre
        + head
        + _table(
            ["criterion", "stage", "status", "method", "evaluations", "worst", "time"],
            rows,
            num_cols=(4, 5, 6),
        )
    )


def _lpv_header(text: str) -> str:
    lines = []
    for ln in text.splitlines():
        if not ln.startswith("#"):
            break
        lines.append(ln.lstrip("# ").rstrip())
    return " ".join(lines)


def _lpv(data: ReportData, out_dir: Path) -> str:
    out = []
    text = data.texts.get("plant_toml_lpv")
    if text:
        hdr = _lpv_header(text)
        out.append(
            "<p>The detector's LPV gain model C_i(p) of eq. (3) used by the campaign "
            "(plant part <code>lpv</code>); its configuration header says:</p>"
        )
        out.append(f"<blockquote>{e(hdr) if hdr else '(no header)'}</blockquote>")
        out.append(_details("LPV coefficients of the run", _pre(text)))
    lp = data.lpv
    if lp is not None:
        out.append(
            f"<p>Fit results file <code>{e(lp.file)}</code> "
            f"(method {e(lp.method)}, written {e(lp.created_utc)} by "
            f"clearance {e(lp.package_version)}): <code>{e(lp.command)}"
            "</code></p>"
        )
        fit = lp.fit or {}
        if fit:
            out.append(
                f"<p>IPOPT status {e(fit.get('status'))} after "
                f"{e(fit.get('iterations'))} iterations ({_fmt(fit.get('seconds'), '.1f')}"
                f" s); objective {_fmt(fit.get('objective_start_mm2'), '.3e')} → "
                f"{_fmt(fit.get('objective_mm2'), '.3e')} mm².</p>"
            )
        metrics = [
            ("rms_mm", "RMS y_nl − y [mm]"),
            ("max_mm", "max |y_nl − y| [mm]"),
            ("residual_rms_mm", "residual RMS, noise-free [mm]"),
            ("residual_rms_noisy_mm", "residual RMS with noise [mm]"),
            ("gain_rms_per_s", "RMS k − K [1/s]"),
        ]
        rows = [
            [m] + [_fmt(v.get(k), ".3e") for k, _ in metrics]
            for m, v in lp.models.items()
        ]
        out.append("<h3>Held-out quality (flight points and inputs not used in the fit)</h3>")
        out.append(_table(["model"] + [t for _, t in metrics], rows, num_cols=(1, 2, 3, 4, 5)))
        same = _lpv_same(lp.coefficients, text)
        if same is not None:
            out.append(
                f"<p>The campaign's LPV coefficients are {'' if same else '<b>not</b> '}"
                "those of this fit.</p>"
            )
    out.append(_figs(data, "lpv", out_dir))
    return "".join(out)


def _lpv_same(coef: Mapping[str, Any] | None, text: str | None) -> bool | None:
    from clearance.config import tomllib

    if not coef or not text:
        return None
    try:
        t = tomllib.loads(text)["lpv"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    try:
        return all(
            abs(float(t[k]) - float(v)) <= 1e-12 * max(1.0, abs(float(v))) for k, v in coef.items()
        )
    except (KeyError, TypeError, ValueError):
        return False


#: The tuning section of a tuning file whose ``/tuning`` group is not there yet.
_NO_TUNING = TuningData(front=np.zeros((0, 2)), chosen=None, paper=None,
                        population=np.zeros((0, 2)), rule=None, status="missing",
                        objectives=[], evaluations=0, final_front=True, front_iteration=None,
                        final_summary=True, speedup=None)


def _tuning_text(t: TuningData) -> str:
    """The tuning's status, front, evaluations, objectives and choice rule (markup)."""
    front = (
        f"{len(t.front)} designs on the Pareto front"
        if t.final_front
        else (
            "the final Pareto front is not in the file yet; "
            + (
                f"{len(t.front)} designs on the front of iteration {t.front_iteration}"
                if t.front_iteration is not None
                else "no iteration has a front yet"
            )
        )
    )
    return (
        f"<p>Tuning status {e(t.status)}; {e(front)}, {t.evaluations} "
        f"evaluated; objectives {e(', '.join(t.objectives))}.  Choice rule: "
        f"{e(t.rule or '—')}.  "
        + (
            "The bounds are the worse of the residual library's and the fresh verification "
            "clearance's."
            if t.final_summary
            else "The campaign has not finished: the chosen design's numbers are the residual "
            "library's prediction only (no verdict yet)."
        )
        + "</p>"
    )


def _tuning(data: ReportData, out_dir: Path) -> str:
    t = data.tuning or _NO_TUNING
    rows = []
    for label, d in (("chosen design", t.chosen), ("paper's design", t.paper)):
        if not d:
            continue
        rows.append(
            (
                label,
                *_fmts(d, DESIGN_KEYS + ("J_f", "J_d", "gap_normalized")),
                _theta_fmt(d.get("theta_det_worst")),
                _verdict_word(d.get("verified")),
            )
        )
    out = [_tuning_text(t)]
    if rows:
        out.append(
            _table(
                [
                    "design",
                    "α",
                    "β",
                    "γ [1/s]",
                    "J_th",
                    "J_f",
                    "J_d",
                    "(J_d − J_f)/J_d",
                    "worst ϑ_det",
                    "library confirmed by its verification",
                ],
                rows,
                num_cols=(1, 2, 3, 4, 5, 6, 7, 8),
            )
        )
    elif data.source is not None:
        out.append(
            '<p class="na">No design has been chosen yet (the tuning search of the '
            "first iteration did not finish).</p>"
        )
    sp = t.speedup
    if sp:
        out.append(
            f"<p>Library speed-up: {e(sp.get('population'))} tunings evaluated on "
            f"{e(sp.get('library_size'))} library scenarios in "
            f"{_fmt(sp.get('evaluate_s'), '.3f', ' s')}, against "
            f"{e(sp.get('population'))} × {_fmt(sp.get('simulate_s'), '.2f', ' s')} "
            f"of re-simulation: {_fmt(sp.get('ratio'), '.0f')}×.</p>"
        )
    out.append(_iterations_table(data))
    out.append(_paper_note(data))
    out.append(_figs(data, "tuning", out_dir))
    return "".join(out)


def _iterations_table(data: ReportData) -> str:
    """The tuning iterations: design, the library's and the verification's bounds, verdict."""
    its = data.iterations
    if data.source is None:
        return ""
    if not its:
        return '<p class="na">No tuning iteration is in the file yet.</p>'
    rows = []
    for h in its:
        lib, ver = h.library, h.verification
        res = h.result
        cls = "pass" if h.verified is True else ("fail" if h.verified is False else "na")
        rows.append(
            (
                h.iteration,
                *_fmts(h, DESIGN_KEYS),
                *_fmts(lib, ("J_f", "J_d"), ".5g"),
                *_fmts(ver, ("J_f", "J_d"), ".5g"),
                _theta_fmt(lib.theta_det_worst),
                _theta_fmt(ver.theta_det_worst),
                "—" if h.library_size is None else h.library_size,
                _Raw(f'<span class="{cls}">{e(res)}</span>'),
            )
        )
    return (
        "<h3>Iterations (tune on the library, verify by a fresh clearance)</h3>"
        "<p>Each iteration chooses a design on the residual library, then clears it "
        "afresh; a verification worse than the library's prediction (OPTIMISTIC) adds its "
        "worst cases to the library and the next iteration tunes again.</p>"
        + _table(
            [
                "iteration",
                "α",
                "β",
                "γ [1/s]",
                "J_th",
                "J_f library",
                "J_d library",
                "J_f verification",
                "J_d verification",
                "worst ϑ_det library",
                "worst ϑ_det verification",
                "library size",
                "result",
            ],
            rows,
            num_cols=tuple(range(1, 12)),
        )
    )


def _paper_note(data: ReportData) -> str:
    """Where the paper design's verification stands (its numbers are in the bounds and
    Table 1 sections)."""
    pv = data.paper_verification
    if data.source is None:
        return ""
    if pv is None:
        return (
            '<p class="muted">The campaign does not verify the paper\'s design '
            "(<code>[tuning] paper = false</code>).</p>"
        )
    if pv.status == "missing":
        return (
            '<p class="na">The paper design\'s verification clearance '
            f"(<code>{e(pv.prefix)}</code>) is not in the file yet: its column in the "
            "bounds and Table 1 is empty.</p>"
        )
    d = pv.design
    alpha, beta, gamma, j_th = _fmts(d, ("alpha", "beta", "gamma", "J_th"))
    return (
        f"<p>The paper's design (α = {alpha}, β = {beta}, γ = {gamma} 1/s, J_th = "
        f"{j_th}) was cleared afresh on our plant "
        f"(<code>{e(pv.prefix)}</code>, status {e(pv.status)}"
        + (f", missing stages: {e(', '.join(pv.missing))}" if pv.missing else "")
        + f"): J_f = {_fmt(pv.J_f, '.4g')}, J_d = {_fmt(pv.J_d, '.4g')}, "
        f"gap = {_fmt(pv.gap, '.4g')}, worst ϑ_det = "
        f"{_theta_fmt(pv.theta_det_worst)}; beside the tuned design in the bounds "
        "and Table 1 sections.</p>"
    )


def _scenario_summary(w: WorstCaseData) -> str:
    a = w.attrs
    return (
        f"value {_fmt(a.get('value'), '.6g')} (stage {a.get('stage')}, replay "
        f"{_fmt(a.get('replay_value'), '.6g')}), noise seed {a.get('noise_seed')}, run with "
        f"J_th = {_fmt(a.get('threshold'), '.4g')}"
    )


def _bound_rows(b: Bounds | PaperVerification) -> list[str]:
    """J_f, J_d, gap, normalised gap, J_th, κ and threshold mode of one clearance."""
    jf, jd = _num(b.J_f), _num(b.J_d)
    gap = _num(b.gap)
    neg = getattr(b, "negative_gap", False) or (gap is not None and gap < 0)
    return [
        _fmt(jf, ".6g"),
        _fmt(jd, ".6g"),
        _fmt(gap, ".6g") + ("  NEGATIVE" if neg else ""),
        _fmt((jd - jf) / jd if jf is not None and jd else None, ".4f"),
        _fmt(b.threshold, ".6g"),
        _fmt(b.kappa, ".3g"),
        b.threshold_mode or "—",
    ]


_BOUND_NAMES = (
    "J_f (eq. 15): sup max θ, fault free",
    "J_d (eq. 16): inf max θ over [t_f, t_f + t_detec]",
    "gap J_d − J_f",
    "normalised gap (J_d − J_f)/J_d",
    "J_th = J_f + κ (J_d − J_f)",
    "κ",
    "threshold mode",
)


def _bounds(data: ReportData, out_dir: Path) -> str:
    info = data.info
    src, pv = data.source, data.paper_verification
    cols = [_bound_rows(info.bounds)]
    header = ["quantity", "value"]
    if src is not None:
        it = src.iteration
        header = [
            "quantity",
            "tuned design" + ("" if it is None else f" (verification of iteration {it})"),
        ]
        if pv is not None:
            cols.append(_bound_rows(pv))
            header.append("paper design (our plant, verification)")
    rows = [(n, *(c[i] for c in cols)) for i, n in enumerate(_BOUND_NAMES)]
    out = [_source(data), _table(header, rows, num_cols=tuple(range(1, len(header))))]
    if pv is not None and pv.status == "missing":
        out.append('<p class="na">The paper design\'s verification is not in the file yet.</p>')
    for name, w in data.worst.items():
        if data.kind_of(name) not in ("false_alarm", "detection"):
            continue
        out.append(
            f"<h3>Worst case of {e(name)}</h3><p>{e(_scenario_summary(w))}; "
            + _replay_hint(data, name)
            + ".</p>"
        )
        out.append(_worst_case_body(data, name, w, out_dir))
    for name, d in data.search.items():
        if d.kind in ("false_alarm", "detection"):
            out.append(f"<h3>Where the searches of {e(name)} went</h3>"
                       + _figs_named(data, f"search_{_safe(name)}.png", out_dir))
    for name in ("J_f", "J_d"):
        if name in info.stages or any(s.startswith(f"{name}/") for s in info.stages):
            if name not in data.worst:
                out.append(
                    f'<p class="na">The worst case of {e(name)} is not in the file '
                    "(stage missing).</p>"
                )
    return "".join(out)


def _worst_case_body(data: ReportData, name: str, w: WorstCaseData, out_dir: Path) -> str:
    """The stored scenario (folded) and the figure of criterion ``name``'s worst case."""
    out = []
    if w.scenario_toml:
        out.append(_details(f"scenario of the worst case of {name}", _pre(w.scenario_toml)))
    out.append(_figs_named(data, f"worst_{_safe(name)}.png", out_dir))
    return "".join(out)


def _replay_hint(data: ReportData, name: str) -> str:
    """How to get the scenario of a worst case out of the file (markup)."""
    src = data.source
    if src is not None:
        return (
            f"its scenario is stored at <code>{e(src.prefix)}/stages/{e(name)}/worst/"
            "scenario_toml</code> (below)"
        )
    return (
        f"replay with <code>clearance export-scenario {e(data.info.provenance.file)} "
        f"{e(name)} -o wc.toml</code>"
    )


def _safe(name: str) -> str:
    from clearance.report.data import safe_name

    return safe_name(name)


def _table1_row(r: Table1Row, pd: bool, fe: bool) -> tuple[Any, ...]:
    """A computed row of Table 1 (``pd``: with the paper design's column, ``fe``: with the
    frequency error's)."""
    from clearance.report.table import (
        frequency_error_cell,
        identified_cell,
        not_required_text,
        paper_design_cell,
    )

    ok = r.identified and r.theta_det <= 1.0
    return (
        str(r.type).capitalize(),
        f"{r.frequency_hz:g} Hz",
        _fmt(r.amplitude_mm, "g", " mm"),
        _fmt(r.t_detec_s, ".3g", " s"),
        _fmt(r.paper_t_detec_s, "g", " s"),
        "MISSED" if not r.identified else _fmt(r.t_id_minus_tf_s, ".2f", " s"),
        _fmt(r.paper_t_id_minus_tf_s, ".2f", " s"),
        _identified_html(identified_cell(r)),
        _fmt(r.theta_det, ".3f"),
        *((paper_design_cell(r),) if pd else ()),
        _fmt(r.paper_theta_det, ".2f"),
        (_status("PASS" if ok else "FAIL") if ok or r.required else not_required_text(r)),
        *((_identified_html(frequency_error_cell(r)),) if fe else ()),
    )


def _table1_rows(data: ReportData, pd: bool, fe: bool) -> list[tuple[Any, ...]]:
    """The rows of Table 1: the computed ones, then a planned case that has none."""
    from clearance.report.table import planned_cases

    rows = [_table1_row(r, pd, fe) for r in data.rows]
    have = {r.case for r in data.rows}
    missing = _Raw('<span class="fail">not computed (stage missing)</span>')
    for c in planned_cases(data.info.stages):
        if c not in have:
            rows.append((c, "", "", "", "", missing, "", "", "", "", "")
                        + (("",) if pd else ()) + (("",) if fe else ()))
    return rows


_TABLE1_HEADER = (
    "OFC type",
    "frequency",
    "amplitude",
    "t_detec ours",
    "t_detec paper",
    "t_id − t_f ours",
    "t_id − t_f paper",
    "identified bin (ours)",
    "ϑ_det ours",
    "ϑ_det paper",
    "ϑ_det ≤ 1",
)


def _table1_worst_cases(data: ReportData, out_dir: Path) -> list[str]:
    """The ϑ_det worst cases (summary, scenario, figure) and where their searches went."""
    out = []
    for name, w in data.worst.items():
        if data.kind_of(name) != "detection_time":
            continue
        out.append(f"<h3>Worst case of {e(name)}</h3><p>{e(_scenario_summary(w))}.</p>")
        out.append(_worst_case_body(data, name, w, out_dir))
    searched = [n for n, d in data.search.items() if d.kind == "detection_time"]
    if searched:
        out.append("<h3>Where the searches of ϑ_det went</h3>"
                   + "".join(_details(f"{n}: evaluated scenarios",
                                      _figs_named(data, f"search_{_safe(n)}.png", out_dir))
                             for n in searched))
    return out


def _table1(data: ReportData, out_dir: Path) -> str:
    from clearance.report.table import PAPER_CITATION

    pv = data.paper_verification
    pd = pv is not None
    fe = any(r.frequency_error_value is not None for r in data.rows)
    header = list(_TABLE1_HEADER)
    if fe:
        header.append("frequency error (all scenarios)")
    intro = ""
    if pv is not None:
        header.insert(9, "ϑ_det paper design (our plant)")
        intro = (
            "  Ours is the tuned design; “paper design (our plant)” is the paper's "
            "design (α, β, γ, J_th of §7) cleared afresh on our plant with the same "
            f"searches ({e(pv.prefix)}, status {e(pv.status)}); “paper” is the "
            "paper's own Table 1."
        )
    out = [
        _source(data),
        f"<p>Ours: worst case over the searched envelope, manoeuvres, wind, OFC phase and "
        f"onset with J_th = {_fmt(data.info.bounds.threshold, '.4g')}.  Paper: "
        f"{e(PAPER_CITATION)}.  The OFC amplitudes are ours (the paper does not give them); "
        f"t_detec = 3/f.  Identified bin: the centre frequency of the DFT bin (eq. 19) that "
        "named the OFC in the worst case, and whether that bin contains the true frequency"
        + ("; frequency error: whether every scenario of the case's own searches was named "
           "in the right bin (its worst case otherwise)" if fe else "")
        + f".{intro}</p>",
        _table(header, _table1_rows(data, pd, fe),
               num_cols=tuple(range(1, len(header) - (2 if fe else 1)))),
        _library_worse_note(data),
        _figs_named(data, "table1.png", out_dir),
    ]
    return "".join(out + _table1_worst_cases(data, out_dir))


def _identified_html(text: str) -> Any:
    """A cell naming a wrong bin or a miss in the failure style, else plain text."""
    return _Raw(f'<span class="fail">{e(text)}</span>') if ("WRONG" in text
                                                            or text == "MISSED") else text


def _theta_fmt(v: Any) -> str:
    """ϑ_det for a table: a missed identification (the campaign's penalty value, ≥ 10) as
    "missed (ϑ = …)" instead of a bare number."""
    from clearance.report.verdicts import is_missed

    return f"missed (ϑ = {float(v):g})" if is_missed(v) else _fmt(v, ".3f")


def _library_worse_text(data: ReportData) -> str:
    from clearance.report.verdicts import library_worse, theta_text

    w = library_worse(data)
    if not w:
        return ""
    return ("The residual library holds worse cases for the chosen design than its "
            "verification's searches found (worst cases of earlier verifications); the "
            "campaign reports the worse of both: "
            + "; ".join(f"{c}: {theta_text(v)}" for c, v in w) + ".")


def _library_worse_note(data: ReportData) -> str:
    t = _library_worse_text(data)
    return f'<p class="fail">{e(t)}</p>' if t else ""


def _montecarlo(data: ReportData, out_dir: Path) -> str:
    info = data.info
    rows = []
    for name, v in info.validation.items():
        b = data.search_bound(name)
        n = v.n or 0
        exc = v.exceedances
        rows.append(
            (
                name,
                v.n,
                _Raw('<span class="pass">0</span>')
                if exc == 0
                else _Raw(f'<span class="fail">{e(exc)}</span>'),
                _fmt(v.worst, ".6g"),
                _fmt(b, ".6g"),
                _fmt(3.0 / n if n else None, ".3g"),
                v.text,
            )
        )
    out = [
        _source(data),
        "<p>An independent Monte Carlo sample of each criterion's space (its own seed) "
        "must never beat the bound of the searches; with n samples and 0 exceedances, "
        "P(exceedance) < 3/n at 95 % confidence.</p>",
        _table(
            ["criterion", "n", "exceedances", "worst sample", "search bound", "3/n", "report"],
            rows,
            num_cols=(1, 2, 3, 4, 5),
        ),
        _run_statistics_html(info.criteria),
        _rule_comparison_html(info.criteria),
        _figs(data, "montecarlo", out_dir),
    ]
    return "".join(out)


def rule_comparison_rows(criteria: Mapping[str, CriterionRecord]) -> list[tuple[Any, ...]]:
    """Rows (criterion, violation, runs, then per rule: violations per run and median) of the
    identification rules compared on the same validation runs
    (:mod:`clearance.campaign.rules`), from the criteria's ``rule_comparison``
    (:class:`~clearance.campaign.inspection.CriterionRecord`)."""
    rows = []
    for name, c in criteria.items():
        rc = c.rule_comparison
        if not rc:
            continue
        own, other = rc["own_rule"], rc["rule"]
        cells: list[Any] = [name, rc["violation"], rc["rules"][own]["runs"]]
        for rule in (own, other):
            st = rc["rules"][rule]
            med = st.get("median")
            cells += [_pct_ci({"runs": st["runs"], **st["violations"]}),
                      "—" if med is None else f"{med:.3g}"]
        rows.append(tuple(cells))
    return rows


def _rule_comparison_html(criteria: Mapping[str, CriterionRecord]) -> str:
    rows = rule_comparison_rows(criteria)
    if not rows:
        return ""
    rc = next(c.rule_comparison for c in criteria.values() if c.rule_comparison)
    own, other = rc["own_rule"], rc["rule"]
    return (
        "<h3>Identification rules on the same runs</h3>"
        f"<p>The validation runs of every identification criterion simulated again with the "
        f"<em>{e(other)}</em> rule: the same points, wind and noise realisations and the "
        f"same decision, only the DFT bank's rule switched "
        f"(<code>compare_identification</code>).  Per run: a violation is ϑ_det &gt; 1 or a "
        f"wrong bin, with its exact 95 % interval; the median is that of ϑ_det (the delay the "
        f"rule costs) or of the 0/1 frequency error.  The bounds and verdicts above are the "
        f"<em>{e(own)}</em> rule's (the FDD file's).</p>"
        + _table(["criterion", "violation", "runs", f"{own}: violations", f"{own}: median",
                  f"{other}: violations", f"{other}: median"], rows, num_cols=(2,))
    )


def _pct_ci(d: Mapping[str, Any] | None) -> str:
    """'k of N (p %, 95 % CI lo-hi %)' of a count/runs/ci95 record."""
    if not d or not d.get("runs"):
        return "—"
    lo, hi = d["ci95"]
    return (f"{d['count']} of {d['runs']} ({100 * d['fraction']:.3g} %, 95 % CI "
            f"{100 * lo:.3g}–{100 * hi:.3g} %)")


def run_statistics_rows(criteria: Mapping[str, CriterionRecord]) -> list[tuple[Any, ...]]:
    """Rows (criterion, noise quantile, runs, beyond J_th, beyond the bound, noise check at
    the worst case) of the per-run statistics of a results file's criteria
    (:class:`~clearance.campaign.inspection.CriterionRecord`)."""
    rows = []
    for name, c in criteria.items():
        st, nc, nz = c.run_statistics, c.noise_check, c.noise
        if not st and not nc:
            continue
        qtxt = nz.text()
        chk = "—"
        if nc:
            allowed = nc.get("expected_at_most")
            chk = _pct_ci(nc["beyond_bound"]) + (
                f"; allowed ≤ {100 * allowed:.3g} %" if allowed is not None else "") + (
                "" if nc.get("consistent") else " — INCONSISTENT")
        per_run = "—"
        if st:
            per_run = _pct_ci(st["beyond_threshold"]) + (
                f" ({st['violation_per_run']})" if st.get("violation_per_run") else "")
        rows.append((name, qtxt, st["runs"] if st else "—", per_run,
                     _pct_ci(st["beyond_bound"]) if st else "—", chk))
    return rows


def _run_statistics_html(criteria: Mapping[str, CriterionRecord]) -> str:
    rows = run_statistics_rows(criteria)
    if not rows:
        return ""
    return (
        "<h3>Per run, over fresh wind and noise realisations</h3>"
        "<p>Each bound is the worst case over (Π, U, D) of a quantile of the sensor noise "
        "(an order statistic of the noise draws of every candidate, which lie above that "
        "quantile with the stated confidence).  The validation runs above are independent "
        "flights: every point has a fresh turbulence realisation and fresh noise draws, never "
        "the searches' seeds.  <em>Beyond J_th</em> counts false alarms (J_f) or missed "
        "detections (J_d) per run at the campaign's threshold, with the exact (Clopper–Pearson) "
        "95 % interval of the probability per run (for the frequency error: runs named in a "
        "wrong bin; for ϑ_det: runs identified later than three periods, ϑ > 1); "
        "<em>beyond the bound</em> counts runs more "
        "critical than the searches' bound (before the validation joined it).  The "
        "<em>noise check</em> simulates the worst case "
        "again with fresh noise draws: the fraction beyond the bound may not exceed 1 − q.</p>"
        + _table(["criterion", "noise quantile", "runs", "beyond J_th (per run)",
                  "beyond the searches' bound", "noise check at the worst case"], rows,
                 num_cols=(2,))
    )



def re_search_rows(criteria: Mapping[str, CriterionRecord]
                   ) -> list[tuple[str, str, str, str, str, str]]:
    """Rows (criterion, stage, method, value, simulations to within 1 % of the bound, the
    criterion's spread of the optimizers' values / tolerance) of the independent searches
    (:func:`clearance.campaign.re_search_stats`) of a results file's criteria."""
    rows = []
    for name, c in criteria.items():
        rs = c.re_search
        if not rs:
            continue
        sp = ("—" if rs.get("spread") is None else
              f"{rs['spread']:.2%} / {rs['tolerance']:.2%}"
              + (" (EXCEEDS)" if rs["spread"] > rs["tolerance"] else ""))
        for k, r in enumerate(rs["searches"]):
            rows.append((name if k == 0 else "", r["stage"], r["method"],
                         "—" if r["value"] is None else f"{r['value']:.6g}",
                         "not reached" if r["reach_1pct"] is None else f"{r['reach_1pct']}",
                         sp if k == 0 else ""))
    return rows


def known_case_rows(criteria: Mapping[str, CriterionRecord]
                    ) -> list[tuple[str, str, str, str, str]]:
    """Rows (criterion, case number, value when found, where it was found, value in this run)
    of the known worst cases each criterion re-simulated (``[campaign] known_cases``,
    :mod:`clearance.campaign.known`)."""
    rows = []
    for name, c in criteria.items():
        for k, r in enumerate((c.re_search or {}).get("known", [])):
            rows.append((name if k == 0 else "", str(r["case"]),
                         "—" if r.get("recorded") is None else f"{r['recorded']:.6g}",
                         " ".join(x for x in (r.get("found_in") or "", r.get("found_stage") or "")
                                  if x) or "—",
                         "—" if r.get("value") is None else f"{r['value']:.6g}"))
    return rows


def _convergence(data: ReportData, out_dir: Path) -> str:
    warns = [w for w in data.info.warnings if "BEATEN" in w]
    out = [_source(data), _figs(data, "convergence", out_dir)]
    rows = re_search_rows(data.info.criteria)
    if rows:
        out.append(
            "<p>Independent searches of each bound (seeds drawn independently; "
            "simulations = candidates × noise seeds needed to come within 1 % of the "
            "criterion's final bound; spread = (max − min)/|bound| of the optimizers' values, "
            "against the campaign's tolerance):</p>"
            + _table(["criterion", "stage", "method", "value", "simulations to 1 %",
                      "spread / tolerance"], rows, num_cols=(3, 4))
        )
    krows = known_case_rows(data.info.criteria)
    if krows:
        out.append(
            "<p>Known worst cases (the campaign's <code>known_cases</code>: found by earlier "
            "runs, simulated again by this one beside its searches; the bound is never below "
            "them, and a search that misses one is reported beaten):</p>"
            + _table(["criterion", "case", "value when found", "found in (stage)",
                      "value in this run"], krows, num_cols=(2, 4))
        )
    if warns:
        out.append(
            "<p>Searches beaten by another stage (the criterion keeps the most critical "
            "value of all):</p><ul>" + "".join(f"<li>{e(w)}</li>" for w in warns) + "</ul>"
        )
    return "".join(out)


def baseline_verdict(bl: Mapping[str, Any]) -> str:
    """One line on the baseline monitor's clearance on the re-simulated scenarios."""
    parts = []
    fa = bl.get("false_alarm")
    if fa:
        parts.append(
            f"{fa['baseline_alarms']} false alarms in {_runs(fa)} fault-free "
            f"runs (margin {_fmt(fa.get('baseline_margin'), '.3g')})"
        )
    de = bl.get("detection")
    if de:
        parts.append(f"{de['baseline_missed']} missed detections in {_runs(de)} OFC runs")
    cases = bl.get("cases", [])
    if cases:
        live = [c for c in cases if not _all_diverged(c)]
        worst = [c["baseline_theta_det"] for c in live]
        if len(live) < len(cases):
            parts.append(f"{len(cases) - len(live)} OFC case(s) with every run DIVERGED")
        if any(w is None for w in worst):
            parts.append("an OFC case not detected")
        elif worst:
            parts.append(f"worst (t_det − t_f)/t_detec = {max(worst):.3f}")
    if bl.get("diverged"):
        parts.append(f"{bl['diverged']} runs DIVERGED (left out on both sides)")
    return "Baseline (oscillation counting, same scenarios): " + ("; ".join(parts) or "—") + "."


def _all_diverged(c: Mapping[str, Any]) -> bool:
    return bool(c.get("diverged")) and c.get("diverged") == c.get("n_scenarios")


def _runs(c: Mapping[str, Any]) -> str:
    """``N`` runs, or ``N (D DIVERGED)``."""
    d = c.get("diverged") or 0
    return f"{c['n_scenarios']}" + (f" ({d} DIVERGED)" if d else "")


def _baseline_counts(bl: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    """False alarms and missed detections of both monitors on the J_f and J_d runs."""
    rows = []
    fa, de = bl.get("false_alarm"), bl.get("detection")
    if fa:
        rows.append(
            (
                "false alarms (J_f scenarios)",
                f"{fa['n_points']} points × seeds = {_runs(fa)} runs",
                "all runs DIVERGED" if fa.get("dft_max_theta") is None else
                f"{fa['dft_alarms']} (max θ = {fa['dft_max_theta']:.4g}, J_th = "
                f"{fa['dft_threshold']:.4g}, θ/J_th = "
                f"{fa['dft_max_theta'] / fa['dft_threshold']:.3g})",
                "all runs DIVERGED" if fa.get("baseline_margin") is None else
                f"{fa['baseline_alarms']} (max |y_b|/A = {fa['baseline_margin']:.3g})",
            )
        )
    if de:
        rows.append(
            (
                "missed detections within t_detec (J_d scenarios)",
                f"{de['n_points']} points × seeds = {_runs(de)} runs",
                "all runs DIVERGED" if de.get("dft_min_window_theta") is None else
                f"{de['dft_missed']} (min window max θ = {de['dft_min_window_theta']:.4g})",
                "all runs DIVERGED" if de.get("baseline_min_margin") is None else
                f"{de['baseline_missed']} (min window max |y_b|/A = "
                f"{de['baseline_min_margin']:.3g})",
            )
        )
    return rows


def _amplitude_text(v: float | None, bound: str | None) -> str:
    """The smallest detectable amplitude of a scan (``bound``: ``<=``, ``diverged``)."""
    if bound == "diverged":
        return "every run DIVERGED"
    if v is None:
        return "not detected up to 4a"
    return ("≤ " if bound == "<=" else "") + f"{v:.3g} mm"


def _baseline_case_row(c: Mapping[str, Any]) -> tuple[Any, ...]:
    """One ϑ_det case of the baseline comparison: detection times and amplitudes."""
    alldiv = _all_diverged(c)
    return (
        str(c["type"]).capitalize(),
        f"{c['frequency_hz']:g} Hz",
        f"{c['amplitude_mm']:g} mm",
        _runs(c),
        _fmt(c.get("dft_theta_det_campaign"), ".3f"),
        "DIVERGED" if alldiv else _fmt(c.get("dft_theta_det"), ".3f"),
        "DIVERGED" if alldiv else "MISSED"
        if c.get("baseline_theta_det") is None
        else f"{c['baseline_theta_det']:.3f}",
        _fmt(c.get("baseline_t_minus_tf_s"), ".2f", " s"),
        _fmt(c.get("baseline_band_hz"), ".3g", " Hz"),
        f"{c['dft_missed']} / {c['baseline_missed']}",
        _amplitude_text(c.get("dft_min_amplitude_mm"), c.get("dft_min_amplitude_bound")),
        _amplitude_text(c.get("baseline_min_amplitude_mm"),
                        c.get("baseline_min_amplitude_bound")),
    )


def _baseline(data: ReportData, out_dir: Path) -> str:
    bl = data.baseline
    out = [_source(data), f"<p>{e(bl['method'])}</p>"]
    fl = bl["flops"]
    out.append(
        _table(
            ["cost per step (one scenario)", "DFT bank", "baseline"],
            [
                (
                    "arithmetic operations",
                    f"8M = 8 × {fl['dft_bins']} = {fl['dft']}",
                    f"{fl['baseline_bands']} bands × (9 per section × "
                    f"{bl['params']['filter_order']} + 7 counting) = {fl['baseline']}",
                )
            ],
        )
    )
    rows = _baseline_counts(bl)
    if rows:
        out.append(_table(["criterion", "scenarios", "DFT bank", "baseline"], rows))
    crow = [_baseline_case_row(c) for c in bl.get("cases", [])]
    if crow:
        out.append("<h3>Detection times and smallest detectable amplitudes</h3>")
        out.append(
            _table(
                [
                    "OFC type",
                    "frequency",
                    "amplitude",
                    "runs",
                    "DFT ϑ_det (campaign)",
                    "DFT ϑ (these runs)",
                    "baseline (t_det − t_f)/t_detec",
                    "baseline t_det − t_f",
                    "baseline band (centre)",
                    "missed DFT / baseline",
                    "smallest amplitude DFT",
                    "smallest amplitude baseline",
                ],
                crow,
                num_cols=(2, 3, 4, 5, 6, 7, 8, 10, 11),
            )
        )
    out.append(
        f'<p class="muted">Replay check: the DFT monitor\'s values recomputed from '
        f"these runs differ from the stored ones by at most "
        f"{bl.get('replay_max_diff', 0.0):.3g}.</p>"
    )
    for n in bl.get("notes", []):
        out.append(f'<p class="na">{e(n)}</p>')
    out.append(_figs(data, "baseline", out_dir))
    return "".join(out)


_RENDER = {
    "verdict": _verdict,
    "provenance": _provenance,
    "stages": _stages,
    "lpv": _lpv,
    "tuning": _tuning,
    "bounds": _bounds,
    "table1": _table1,
    "montecarlo": _montecarlo,
    "convergence": _convergence,
    "baseline": _baseline,
}


def render_html(data: ReportData, out_dir: str | Path) -> str:
    """The report page (figures read from ``out_dir`` and embedded)."""
    out = Path(out_dir)
    secs = data.sections or present_sections(data)
    pv = data.info.provenance
    body = []
    for s in secs:
        body.append(f'<section id="{s}"><h2>{e(_TITLES[s])}</h2>{_RENDER[s](data, out)}</section>')
    nav = " ".join(f'<a href="#{s}">{e(_TITLES[s])}</a>' for s in secs)
    title = f"Clearance report — {pv.campaign}"
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<title>{e(title)}</title><meta name="viewport" content="width=device-width'
        f', initial-scale=1"><style>{CSS}</style></head><body>'
        f'<h1>{e(title)}</h1><p class="muted">Worst-case clearance of the OFC monitor '
        "(Varga &amp; Ossmann, LPV-model based identification of oscillatory failure "
        f"cases) from <code>{e(pv.file)}</code>, status "
        f"<b>{e(pv.status)}</b>.</p><nav>{nav}</nav>{''.join(body)}"
        "</body></html>\n"
    )


# ------------------------------------------------------------------------------ Markdown


def _md(v: Any) -> str:
    """Free text for ``summary.md`` (:func:`clearance.report.table.md_text`)."""
    from clearance.report.table import md_text

    return md_text(v)


def _md_code(v: Any) -> str:
    """Free text inside a code span (:func:`clearance.report.table.md_code`)."""
    from clearance.report.table import md_code

    return md_code(v)


def _markdown_tuning(data: ReportData) -> list[str]:
    """The ``## Tuning`` part of ``summary.md``: the designs, the iterations, what is
    missing."""
    t = data.tuning or _NO_TUNING
    L = [
        "## Tuning",
        "",
        f"Tuning status {_md(t.status)}; choice rule: {_md(t.rule or '—')}.",
        "",
    ]
    designs = [(n, d) for n, d in (("chosen", t.chosen), ("paper", t.paper)) if d]
    if designs:
        L += [
            "| design | α | β | γ [1/s] | J_th | J_f | J_d | (J_d − J_f)/J_d | worst ϑ_det "
            "| library confirmed by its verification |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|:---:|",
        ]
        for n, d in designs:
            L.append(
                f"| {n} | {_fmt(d.get('alpha'))} | {_fmt(d.get('beta'))} | "
                f"{_fmt(d.get('gamma'))} | {_fmt(d.get('J_th'))} | {_fmt(d.get('J_f'))} | "
                f"{_fmt(d.get('J_d'))} | {_fmt(d.get('gap_normalized'))} | "
                f"{_theta_fmt(d.get('theta_det_worst'))} | "
                f"{_verdict_word(d.get('verified'))} |"
            )
        L.append("")
    its = data.iterations
    if its:
        L += [
            "| iteration | α | β | γ [1/s] | J_th | J_f library | J_d library "
            "| J_f verification | J_d verification | result |",
            "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for h in its:
            cells = (*_fmts(h, DESIGN_KEYS), *_fmts(h.library, ("J_f", "J_d"), ".5g"),
                     *_fmts(h.verification, ("J_f", "J_d"), ".5g"))
            L.append(f"| {h.iteration} | " + " | ".join(cells) + f" | {_md(h.result)} |")
        L.append("")
    else:
        L += ["No tuning iteration is in the file yet.", ""]
    pv = data.paper_verification
    if pv is not None and pv.status == "missing":
        L += [f"The paper design's verification (`{_md_code(pv.prefix)}`) is missing.", ""]
    return L


def _md_bounds(data: ReportData, src: Source | None) -> list[str]:
    """The bounds of ``summary.md`` (a tuning file: the tuned and the paper design's)."""
    L: list[str] = []
    cols: list[Any] = [data.info.bounds]
    head = "| quantity | value |"
    pv = data.paper_verification
    if src is not None:
        it = src.iteration
        head = (
            "| quantity | tuned design"
            + ("" if it is None else f" (verification of iteration {it})")
            + " |"
        )
        if pv is not None:
            cols.append(pv)
            head += " paper design (our plant, verification) |"
    L += (
        ["## Bounds", ""]
        + ([_md(src.text), ""] if src is not None else [])
        + [head, "|---|" + "---:|" * len(cols)]
    )
    for label, key in (
        ("J_f", "J_f"),
        ("J_d", "J_d"),
        ("gap J_d − J_f", "gap"),
        ("J_th", "threshold"),
    ):
        L.append(f"| {label} | " + " | ".join(_fmt(getattr(c, key), ".6g") for c in cols)
                 + " |")
    L.append("")
    return L


def _md_table1(data: ReportData, src: Source | None) -> list[str]:
    """Table 1 of ``summary.md`` (empty without detection-time cases)."""
    from clearance.report.table import markdown_table

    info = data.info
    L: list[str] = []
    if data.rows or any(s.startswith("theta_det/") for s in info.stages):
        L += (
            ["## Table 1", ""]
            + ([_md(src.text), ""] if src is not None else [])
            + [
                markdown_table(
                    data.rows,
                    info.to_dict(),
                    title=False,
                    paper_design=data.paper_verification is not None,
                )
            ]
            + (["", _md(_library_worse_text(data))] if _library_worse_text(data) else [])
        )
    return L


def _md_baseline(data: ReportData) -> list[str]:
    """The baseline comparison of ``summary.md`` (empty without one)."""
    L: list[str] = []
    bl = data.baseline
    if bl is not None and bl.get("cases"):
        L += [
            "## Baseline (oscillation counting) against the DFT bank",
            "",
            f"Cost per step: DFT bank 8M = {bl['flops']['dft']} flops, baseline "
            f"{bl['flops']['baseline']} flops.",
            "",
            "| case | DFT ϑ_det | baseline (t_det − t_f)/t_detec | smallest amplitude DFT "
            "| smallest amplitude baseline |",
            "|---|---:|---:|---:|---:|",
        ]
        for c in bl["cases"]:
            b = c.get("baseline_theta_det")
            alldiv = _all_diverged(c)

            def amp_md(c=c, side="dft"):
                if c.get(f"{side}_min_amplitude_bound") == "diverged":
                    return "DIVERGED"
                return _fmt(c.get(f"{side}_min_amplitude_mm"), ".3g", " mm")

            L.append(
                f"| {_md(c['case'])} | "
                f"{'DIVERGED' if alldiv else _fmt(c.get('dft_theta_det'), '.3f')} | "
                f"{'DIVERGED' if alldiv else 'MISSED' if b is None else f'{b:.3f}'} | "
                f"{amp_md(c, 'dft')} | {amp_md(c, 'baseline')} |"
            )
        L.append("")
    return L


def _md_head(data: ReportData) -> list[str]:
    """The title, file, verdicts, unfinished stages and warnings of ``summary.md``."""
    pv = data.info.provenance
    L = [
        f"# Clearance report — {_md(pv.campaign)}",
        "",
        f"Results file `{_md_code(pv.file)}`, status **{_md(pv.status)}**, "
        f"clearance {_md(pv.package_version)}, run time "
        f"{_fmt(pv.elapsed_s, '.1f', ' s')}.  Full report: `report.html`.",
        "",
        "## Verdict",
        "",
    ]
    if data.source is not None:
        L += [_md(data.source.text), ""]
    for v in data.verdicts:
        L.append(f"- **{v.status}** {_md(v.requirement)}: {_md(v.text)}")
    if data.baseline is not None:
        L.append(f"- {_md(baseline_verdict(data.baseline))}")
    L.append("")
    if data.missing:
        L += ["## Unfinished stages", ""]
        for k, v in data.missing.items():
            L.append(f"- `{_md_code(k)}`: {_md(v)}")
        L.append("")
    if data.info.warnings:
        L += ["## Warnings", ""] + [f"- {_md(w)}" for w in data.info.warnings] + [""]
    return L


def render_markdown(data: ReportData) -> str:
    """``summary.md``: verdicts, bounds, Table 1, validation, baseline, missing stages."""
    info = data.info
    src = data.source
    L = _md_head(data)
    if src is not None:
        L += _markdown_tuning(data)
    L += _md_bounds(data, src)
    L += _md_table1(data, src)
    rsr = re_search_rows(info.criteria)
    if rsr:
        L += ["## Independent searches", "",
              "| criterion | stage | method | value | simulations to 1 % | spread / tolerance |",
              "|---|---|---|---|---|---|"]
        L += ["| " + " | ".join(_md(c) for c in r) + " |" for r in rsr] + [""]
    krows = known_case_rows(info.criteria)
    if krows:
        L += ["## Known worst cases", "",
              "Found by earlier runs (the campaign's `known_cases`), simulated again by this "
              "one beside its searches:", "",
              "| criterion | case | value when found | found in (stage) | value in this run |",
              "|---|---|---|---|---|"]
        L += ["| " + " | ".join(_md(c) for c in r) + " |" for r in krows] + [""]
    if info.validation:
        L += ["## Monte Carlo validation", ""]
        for name, v in info.validation.items():
            L.append(f"- {_md(name)}: {_md(v.text)}")
        L.append("")
    rs = run_statistics_rows(info.criteria)
    if rs:
        L += ["Per run, over fresh wind and noise realisations (validation runs; noise check "
              "at the worst case):", "",
              "| criterion | noise quantile | runs | beyond J_th | beyond the bound "
              "| noise check |",
              "|---|---|---:|---|---|---|"]
        L += ["| " + " | ".join(_md(str(x)) for x in r) + " |" for r in rs]
        L.append("")
    rc = rule_comparison_rows(info.criteria)
    if rc:
        L += ["Identification rules on the same validation runs (the FDD file's rule first, "
              "then the other; violations per run: ϑ_det > 1 or a wrong bin):", "",
              "| criterion | violation | runs | own rule | median | other rule | median |",
              "|---|---|---:|---|---|---|---|"]
        L += ["| " + " | ".join(_md(str(x)) for x in r) + " |" for r in rc]
        L.append("")
    L += _md_baseline(data)
    if data.figures:
        L += ["## Figures", ""]
        for f in data.figures:
            L.append(f"- [{_md(f.title)}]({_md_code(f.file).replace(' ', '%20')})")
        L.append("")
    if data.notes:
        L += ["## Notes", ""] + [f"- {_md(n)}" for n in data.notes] + [""]
    return "\n".join(L) + "\n"
