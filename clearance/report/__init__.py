"""Clearance reports: a self-contained HTML page, a Markdown summary and PNG figures from a
campaign results file (DESIGN §8; ``clearance report RESULTS.h5 -o reports/NAME/``).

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

__all__ = ["build_report", "collect", "verdicts"]

#: Sections of a full report, in order (the HTML ids).
SECTIONS = ("verdict", "provenance", "stages", "lpv", "tuning", "bounds", "table1",
            "montecarlo", "convergence", "baseline")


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


ROOT_KEYS = ("campaign_name", "campaign_source", "campaign_seed", "package_version",
             "schema_version", "created_utc", "started_utc", "finished_utc", "completed_utc",
             "elapsed_s", "status", "host", "platform", "python_version", "numpy_version",
             "numba_version", "parallel_backend", "parallel_workers", "resumes",
             "last_resumed_utc")


def _planned(root: Mapping[str, Any], name: str) -> list[str]:
    pre = f"{name}/"
    return [s[len(pre):] for s in root.get("stages", []) if s.startswith(pre)
            and "/" not in s[len(pre):]]


def _read_lpv(path: str | Path) -> dict[str, Any]:
    from clearance.io.storage import open_results

    with open_results(path, "r", kind="lpv-fit") as rf:
        root = rf.read_attrs("/")
        out: dict[str, Any] = {"file": str(path), "method": root.get("method"),
                               "command": root.get("command"), "models": {},
                               "created_utc": root.get("created_utc"),
                               "package_version": root.get("package_version")}
        if rf.has("validation"):
            out["summary"] = rf.read_attrs("validation")
        if rf.has("validation/heldout"):
            for m in rf.list("validation/heldout"):
                out["models"][m] = {k: v for k, v in
                                    rf.read_attrs(f"validation/heldout/{m}").items()
                                    if _num(v) is not None}
        if rf.has("fit"):
            out["fit"] = rf.read_attrs("fit")
        if rf.has("coefficients/fit"):
            out["coefficients"] = rf.read_attrs("coefficients/fit")
    return out


def _read_tuning(rf: Any) -> dict[str, Any] | None:
    """The tuning front, the chosen and the paper's design, every evaluated design, from the
    ``/tuning`` group of a tuning campaign (:mod:`clearance.tuning.campaign`); None without."""
    if not rf.has("tuning") or not rf.has("tuning/front_F"):
        return None
    a = rf.read_attrs("tuning")
    F = np.atleast_2d(np.asarray(rf.read_array("tuning", "front_F"), float))
    objs = [str(o) for o in a.get("objectives", ["gap", "theta_det"])]
    if "gap" not in objs or "theta_det" not in objs or F.shape[1] != len(objs):
        raise ValueError(f"objectives {objs} do not match front_F of shape {F.shape}")
    front = np.column_stack([-F[:, objs.index("gap")], F[:, objs.index("theta_det")]])
    summary = json.loads(a["summary_json"]) if "summary_json" in a else {}
    pop = []
    if rf.has("tuning/iterations"):
        for it in rf.list("tuning/iterations"):
            g = f"tuning/iterations/{it}"
            if rf.has(f"{g}/generations"):
                rows = rf.read_array(g, "generations")
                pop.append(np.column_stack([rows["gap_normalized"], rows["theta_det_worst"]]))
    pop_arr = np.vstack(pop) if pop else np.zeros((0, 2))
    pop_arr = pop_arr[np.isfinite(pop_arr).all(axis=1)]
    return {"front": front, "chosen": summary or None,
            "paper": summary.get("paper_design") if summary else None,
            "population": pop_arr, "rule": summary.get("rule"), "status": a.get("status"),
            "objectives": objs, "evaluations": int(len(pop_arr))}


def collect(path: str | Path, *, lpv: str | Path | None = None,
            tuning: str | Path | None = None) -> dict[str, Any]:
    """Everything the report shows, read from a campaign results file (partial ones too).

    Returns a dict: ``info`` (:func:`clearance.campaign.inspect_results`), ``root``
    (provenance attributes), ``texts`` (stored configuration texts), ``seeds``, ``rows``
    (Table 1), ``worst`` (criterion -> attrs, summary, history channels, scenario text),
    ``validation`` (criterion -> sample values), ``convergence`` (criterion -> stages),
    ``tuning``, ``lpv``, ``missing`` (stages not complete), ``notes``.
    """
    from clearance.campaign import inspect_results
    from clearance.io.storage import open_results
    from clearance.report.table import table_rows
    from clearance.search.stage import convergence_history, stage_rows

    path = Path(path)
    info = inspect_results(path)
    notes: list[str] = []
    data: dict[str, Any] = {"info": info, "rows": table_rows(info), "worst": {},
                            "validation": {}, "convergence": {}, "tuning": None, "lpv": None,
                            "notes": notes, "criterion_attrs": {}}
    data["missing"] = {k: v for k, v in info["stages"].items() if v != "complete"}
    with open_results(path, "r", kind="campaign", allow_incomplete=True) as rf:
        root = rf.read_attrs("/")
        data["root"] = {k: root.get(k) for k in ROOT_KEYS if k in root}
        data["texts"] = {k: v for k, v in root.items()
                         if (k.endswith("_toml") or k.startswith("plant_toml_"))
                         and isinstance(v, str)}
        try:
            data["seeds"] = json.loads(root.get("seeds_json", "{}"))
        except (TypeError, ValueError):
            data["seeds"] = {}
            notes.append("the seeds record (seeds_json) is not readable")
        data["results_attrs"] = rf.read_attrs("results") if rf.has("results") else {}
        for name in root.get("criteria", []):
            g = f"stages/{name}"
            if not rf.has(g):
                continue
            try:
                ga = rf.read_attrs(g)
                data["criterion_attrs"][name] = {
                    k: ga.get(k) for k in ("kind", "label", "sense", "value", "worst_stage",
                                           "search_bound", "threshold_used")}
                wg = f"{g}/worst"
                if rf.has(wg) and rf.read_attrs(wg).get("status") == "complete":
                    wa = rf.read_attrs(wg)
                    ch = ({k: rf.read_array(f"{wg}/history", k)
                           for k in rf.list(f"{wg}/history")}
                          if rf.has(f"{wg}/history") else {})
                    scen = (rf.read_array(wg, "scenario_toml")
                            if rf.has(f"{wg}/scenario_toml") else None)
                    data["worst"][name] = {
                        "attrs": {k: v for k, v in wa.items() if k != "summary_json"},
                        "summary": json.loads(wa.get("summary_json", "{}")),
                        "channels": ch, "scenario_toml": scen if isinstance(scen, str) else None}
                stages = []
                for s in _planned(root, name):
                    sg = f"{g}/{s}"
                    if s == "worst" or not rf.has(sg):
                        continue
                    sa = rf.read_attrs(sg)
                    rows = stage_rows(rf, sg)
                    if s == "validation" and rows is not None:
                        vals = rows["value"][rows["feasible"] == 1]
                        data["validation"][name] = np.asarray(vals, float)
                    if sa.get("status") == "complete" and rf.has(f"{sg}/history"):
                        hist = rf.read_array(sg, "history")
                    else:
                        hist = convergence_history(rows) if rows is not None else None
                    if hist is not None and len(hist):
                        stages.append({"stage": s, "method": sa.get("method"),
                                       "status": sa.get("status"),
                                       "evaluations": np.asarray(hist["evaluations"], float),
                                       "best": np.asarray(hist["best_value"], float)})
                data["convergence"][name] = stages
            except (KeyError, ValueError, TypeError, StorageError) as exc:
                notes.append(f"{name}: could not be read completely ({exc})")
        try:
            data["tuning"] = _read_tuning(rf)
        except (KeyError, ValueError, TypeError, StorageError) as exc:
            notes.append(f"tuning: could not be read ({exc})")
    if tuning is not None and data["tuning"] is None:
        with open_results(tuning, "r", allow_incomplete=True) as rf:
            data["tuning"] = _read_tuning(rf)
        if data["tuning"] is None:
            notes.append(f"{tuning}: holds no /tuning/front_F")
    if lpv is not None:
        data["lpv"] = _read_lpv(lpv)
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
        out.append({"requirement": "no false alarm", "status": "NOT ASSESSED",
                    "text": "J_f or J_th is not in the file (stage missing)"})
    else:
        ok = jf < thr
        out.append({"requirement": "no false alarm", "status": "PASS" if ok else "FAIL",
                    "text": f"J_f = {jf:.4g} {'<' if ok else '≥'} J_th = {thr:.4g}: the "
                            f"worst fault-free θ {'stays below' if ok else 'reaches'} the "
                            f"threshold{mc('J_f')}"})
    if jd is None or thr is None:
        out.append({"requirement": "no missed detection", "status": "NOT ASSESSED",
                    "text": "J_d or J_th is not in the file (stage missing)"})
    else:
        ok = jd > thr
        out.append({"requirement": "no missed detection", "status": "PASS" if ok else "FAIL",
                    "text": f"J_d = {jd:.4g} {'>' if ok else '≤'} J_th = {thr:.4g}: the "
                            f"weakest OFC's θ {'crosses' if ok else 'does not cross'} the "
                            f"threshold within t_detec{mc('J_d')}"
                            + ("" if jf is None or jd > jf else
                               f"; NEGATIVE GAP J_d − J_f = {jd - jf:.4g}")})
    rows = data["rows"]
    have = {r["case"] for r in rows}
    miss = [c for c in planned_cases(info) if c not in have]
    bad = [r for r in rows if not r["identified"] or r["theta_det"] > 1.0]
    if not rows and not miss:
        out.append({"requirement": "ϑ_det ≤ 1", "status": "NOT ASSESSED",
                    "text": "the campaign has no detection-time cases"})
    elif bad:
        out.append({"requirement": "ϑ_det ≤ 1", "status": "FAIL",
                    "text": "; ".join(f"{r['case']}: " + ("NOT IDENTIFIED" if not r["identified"]
                                                         else f"ϑ_det = {r['theta_det']:.3f}")
                                      for r in bad)})
    elif miss:
        out.append({"requirement": "ϑ_det ≤ 1", "status": "NOT ASSESSED",
                    "text": f"cases not computed (stages missing): {', '.join(miss)}"
                            + (f"; the {len(rows)} computed ones are ≤ 1" if rows else "")})
    else:
        w = max(rows, key=lambda r: r["theta_det"])
        out.append({"requirement": "ϑ_det ≤ 1", "status": "PASS",
                    "text": f"all {len(rows)} OFC cases identified within t_detec; worst "
                            f"ϑ_det = {w['theta_det']:.3f} ({w['case']})"})
    return out


# ------------------------------------------------------------------------------ figures


def _make_figures(data: dict[str, Any], out: Path, say: Callable[[str], None]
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
        fdd = fdd_from_table(tomllib.loads(data["texts"]["fdd_toml"])["fdd"], source="fdd_toml")
        grid = dft_grid_from_params(fdd)
    except (KeyError, ValueError, TypeError, ClearanceError) as exc:
        data["notes"].append(f"the stored FDD configuration is not readable ({exc}): no "
                             "time-history figures")
    say("report: figures")
    if grid is not None:
        for name, w in data["worst"].items():
            kind = data["criterion_attrs"].get(name, {}).get("kind")
            a = w["attrs"]
            val = _num(a.get("value"))
            val = math.nan if val is None else val
            thr_run = _num(a.get("threshold"))
            thr_run = math.nan if thr_run is None else thr_run
            if kind == "false_alarm":
                sec, fig, what = "bounds", "Fig. 2", "fault free"
                title = (f"Worst case of J_f (fault free): max θ = {val:.4g}, run with "
                         f"J_th = {thr_run:.4g}")
            elif kind == "detection":
                sec, fig, what = "bounds", "Fig. 3", "weakest detection"
                title = (f"Worst case of J_d: max θ over [t_f, t_f + t_detec] = {val:.4g} "
                         f"({a.get('amplitude_mm', 0):g} mm at {a.get('frequency_hz', 0):g} Hz), "
                         f"run with J_th = {thr_run:.4g}")
            else:
                sec, fig, what = "table1", "Fig. 3", "slowest identification"
                case = name.split("/", 1)[-1]
                tid, tf = _num(a.get("t_identify_s")), _num(a.get("t_fault_s"))
                title = (f"Worst case of ϑ_det, {case}: ϑ = {val:.3f}, " + (
                    f"t_id − t_f = {tid - tf:.2f} s" if a.get("identified") and tid is not None
                    and tf is not None else "NOT IDENTIFIED"))
            add(sec, f"worst_{safe_name(name)}.png", f"{fig}-style plot: worst case of {name}",
                f"{what}: rod command u and measured rod position y, residual r, evaluation "
                "signal θ with the threshold J_th, DFT magnitudes |Y(ω)| over their "
                "thresholds J_th,freq; t_f, t_d, t_id marked (dotted).",
                F.history_figure, w["channels"], w["summary"],
                thr_run, grid.freq_hz, grid.threshold_mm, title)
    rows = data["rows"]
    if rows:
        add("table1", "table1.png", "Table 1: ϑ_det, ours beside the paper's",
            "Worst-case ϑ_det of each OFC case (blue) and the paper's Table 1 (grey); the "
            "dashed line is the requirement ϑ_det = 1.", F.table1_figure, rows)
    panels = []
    thr = _num(info.get("threshold"))
    for name, kind_label in (("J_f", "max θ over the run (fault free)"),
                             ("J_d", "max θ over [t_f, t_f + t_detec] (OFC)")):
        v = data["validation"].get(name)
        b = _num(data["criterion_attrs"].get(name, {}).get("search_bound"))
        if v is not None and len(v) and b is not None:
            vi = info["validation"].get(name, {})
            panels.append({"kind": "hist", "values": v, "bound": b,
                           "bound_label": f"{name} search bound = {b:.4g}", "threshold": thr,
                           "xlabel": f"{kind_label} [-]",
                           "title": f"{name}: n = {vi.get('n', len(v))}, exceedances "
                                    f"{vi.get('exceedances', '?')}, P(exceedance) < 3/n = "
                                    f"{3.0 / max(1, len(v)):.3g} at 95 %"})
    th_cases = []
    for name, v in data["validation"].items():
        if name.startswith("theta_det/") and len(v):
            b = _num(data["criterion_attrs"].get(name, {}).get("search_bound"))
            th_cases.append((name.split("/", 1)[1], v, b if b is not None else np.nan))
    if th_cases:
        panels.append({"kind": "theta", "cases": th_cases,
                       "title": "ϑ_det: Monte Carlo samples per OFC case (box: quartiles)"})
    if panels:
        add("montecarlo", "montecarlo.png", "Monte Carlo validation",
            "Independent Monte Carlo samples of each criterion against the bound found by "
            "the searches (orange) and the threshold J_th (red, dashed).", F.montecarlo_figure,
            panels)
    conv = []
    for name, stages in data["convergence"].items():
        if not stages:
            continue
        kind = data["criterion_attrs"].get(name, {}).get("kind")
        ylabel = {"false_alarm": "best max θ so far [-]",
                  "detection": "best window max θ so far [-]"}.get(kind, "best ϑ so far [-]")
        conv.append({"name": name, "ylabel": ylabel,
                     "stages": [(s["stage"] + ("" if s["method"] == s["stage"]
                                               else f" ({s['method']})")
                                 + ("" if s["status"] == "complete" else " — partial"),
                                 s["evaluations"], s["best"]) for s in stages]})
    if conv:
        add("convergence", "convergence.png", "Convergence of the worst-case searches",
            "Most critical value found so far against the number of evaluated points, per "
            "search stage (sup criteria rise, the inf criterion J_d falls).",
            F.convergence_figure, conv)
    t = data.get("tuning")
    if t is not None:
        def point(d):
            if not d or d.get("gap_normalized") is None or d.get("theta_det_worst") is None:
                return None
            return (float(d["gap_normalized"]), float(d["theta_det_worst"]))

        add("tuning", "pareto.png", "Tuning Pareto front",
            "Normalised detection gap against the worst ϑ_det of the designs on the Pareto "
            "front (and every evaluated design, grey), with the chosen design (star) and the "
            "paper's (square).", F.pareto_figure, t["front"], point(t["chosen"]),
            point(t["paper"]), t["population"])
    lp = data.get("lpv")
    if lp is not None and lp.get("models"):
        add("lpv", "lpv.png", "LPV model quality (held out)",
            "Held-out output error and fault-free residual RMS of the fitted LPV model, the "
            "regression start and the constant gain k0 (log scale).", F.lpv_figure,
            lp["models"])
    bl = data.get("baseline")
    if bl is not None and bl.get("cases"):
        add("baseline", "baseline.png", "DFT bank against the oscillation-counting baseline",
            "Worst normalised detection time of both monitors on the same scenarios (top) and "
            "the smallest OFC amplitude each detects within t_detec at the worst-case scenario "
            "(bottom).", F.baseline_figure, bl["cases"])
    return figs


# ------------------------------------------------------------------------------ main


def build_report(results: str | Path, out_dir: str | Path | None = None, *,
                 lpv: str | Path | None = None, tuning: str | Path | None = None,
                 baseline: bool = True, baseline_points: int = 256,
                 baseline_config: str | Path | None = None,
                 say: Callable[[str], None] | None = None) -> dict[str, Any]:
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
    data["baseline"] = None
    if baseline_points < 1:
        raise ConfigError(f"--baseline-points must be >= 1, got {baseline_points}")
    if baseline:
        from clearance.fdd.baseline import load_baseline
        from clearance.io.storage import open_results
        from clearance.report.baseline import baseline_clearance

        params = load_baseline(baseline_config)
        with open_results(results, "r", kind="campaign", allow_incomplete=True) as rf:
            try:
                data["baseline"] = baseline_clearance(rf, params=params, points=baseline_points,
                                                      say=say)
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
        json_path.write_text(json.dumps(_jsonable(_report_json(data)), indent=2,
                                        ensure_ascii=False) + "\n", encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot write the report into {out}: {exc.strerror}") from None
    return {"html": str(html_path), "markdown": str(md_path), "json": str(json_path),
            "figures": [str(out / f["file"]) for f in figs],
            "sections": list(data["sections"]), "missing": data["missing"],
            "verdicts": data["verdicts"], "notes": data["notes"]}


def _report_json(data: Mapping[str, Any]) -> dict[str, Any]:
    info = dict(data["info"])
    return {"results": info, "table1": data["rows"], "verdicts": data["verdicts"],
            "baseline": data.get("baseline"), "missing": data["missing"],
            "figures": data["figures"], "sections": data["sections"], "notes": data["notes"],
            "lpv": ({k: v for k, v in data["lpv"].items()} if data.get("lpv") else None),
            "worst": {k: {"attrs": w["attrs"], "summary": w["summary"]}
                      for k, w in data["worst"].items()}}
