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
                  J_d (Fig. 3 style) with their scenarios, replayed at the campaign's J_th
                  (:func:`clearance.report.search_figures.worst_at_campaign_threshold`), and
                  where their searches went (:mod:`clearance.report.search_figures`);
``table1``        Table 1 (type, frequency, t_detec, t_id − t_f, the identified bin against
                  the true frequency, ϑ_det), ours beside the paper's, the Fig. 3-style plot
                  of each case's worst case and where its searches went;
``montecarlo``    the Monte Carlo validation: histograms of max θ (J_f) and of the window
                  max of θ (J_d) with the bounds and J_th, n, exceedances, the 3/n bound;
``convergence``   best value so far against evaluations for every search stage;
``baseline``      the in-service oscillation-counting monitor through the same scenarios
                  as the campaign stored it (:mod:`clearance.campaign.baseline`): detection
                  times, smallest detectable amplitude, cost per step, side by side with the
                  DFT bank.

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

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from clearance.config import jsonable
from clearance.errors import ClearanceError
from clearance.io.view import SubTree
from clearance.report.data import ReportData, collect, collect_from
from clearance.report.figures import make_figures
from clearance.report.verdicts import verdicts

__all__ = ["ReportData", "build_report", "collect", "verdicts"]


def build_report(
    results: str | Path,
    out_dir: str | Path | None = None,
    *,
    lpv: str | Path | None = None,
    tuning: str | Path | None = None,
    baseline: bool = True,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Write the report of a campaign results file into ``out_dir`` (default
    ``reports/<file stem>/``).

    The report only reads the file: the baseline comparison is the one the campaign stored
    (its ``[baseline]`` stage, :mod:`clearance.campaign.baseline`); without one the report
    says so (``baseline=False`` leaves it out).

    Returns a dict: ``html``, ``markdown``, ``json`` (paths), ``figures`` (PNG paths),
    ``sections`` (ids present), ``missing`` (stages not complete), ``verdicts`` (dicts of
    :class:`~clearance.report.data.Verdict`), ``notes``.
    """
    from clearance.errors import ConfigError
    from clearance.report.html import present_sections, render_html, render_markdown

    say = say or (lambda _m: None)
    t0 = time.perf_counter()
    results = Path(results)
    out = Path(out_dir) if out_dir is not None else Path("reports") / results.stem
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: exists and is not a directory")
    from clearance.results import open_results

    with open_results(results) as r:  # the file is opened once for the whole report
        data = collect_from(r, lpv=lpv, tuning=tuning)
        if data.root.smoke_test:
            from clearance.campaign import SMOKE_NOTE

            data = dataclasses.replace(data, notes=(SMOKE_NOTE, *data.notes))
        data = _searches(r, data, say)
        data = _baseline(r.file, data) if baseline else data
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create {out}: {exc.strerror}") from None
    figs, fig_notes = make_figures(data, out, say)
    data = dataclasses.replace(data, notes=data.notes + fig_notes, figures=figs,
                               verdicts=verdicts(data))
    data = dataclasses.replace(data, sections=tuple(present_sections(data)),
                               report_seconds=time.perf_counter() - t0)
    html_text = render_html(data, out)
    md_text = render_markdown(data)
    html_path, md_path, json_path = out / "report.html", out / "summary.md", out / "report.json"
    try:
        html_path.write_text(html_text, encoding="utf-8")
        md_path.write_text(md_text, encoding="utf-8")
        json_path.write_text(
            json.dumps(jsonable(data.to_json()), indent=2, ensure_ascii=False) + "\n",
            encoding="utf-8",
        )
    except OSError as exc:
        raise ConfigError(f"cannot write the report into {out}: {exc.strerror}") from None
    return {
        "html": str(html_path),
        "markdown": str(md_path),
        "json": str(json_path),
        "figures": [str(out / f.file) for f in figs],
        "sections": list(data.sections),
        "missing": dict(data.missing),
        "verdicts": [dataclasses.asdict(v) for v in data.verdicts],
        "notes": list(data.notes),
    }


def _searches(r: Any, data: ReportData, say: Callable[[str], None]) -> ReportData:
    """What the report draws of the searches, read through the typed reader ``r``: the J_f
    and J_d worst cases replayed at the campaign's J_th and every criterion's evaluations
    (:mod:`clearance.report.search_figures`); what cannot be read is a note."""
    from clearance.report.search_figures import search_data, worst_at_campaign_threshold

    say("report: worst cases at the campaign's J_th")
    worst, notes = worst_at_campaign_threshold(r, data.worst, data.criterion_attrs,
                                               data.info.bounds.threshold)
    say("report: evaluations of the searches")
    try:
        search = search_data(r)
    except (ClearanceError, KeyError, ValueError, TypeError) as exc:
        search = {}
        notes.append(f"search figures not drawn: the evaluations could not be read ({exc})")
    return dataclasses.replace(data, worst=worst, search=search,
                               notes=data.notes + tuple(notes))


def _baseline(rf: Any, data: ReportData) -> ReportData:
    """``data`` with the stored baseline comparison
    (:func:`clearance.campaign.baseline.read_baseline`) of the clearance the report shows,
    or with a note saying why there is none."""
    from clearance.campaign.baseline import read_baseline

    src = data.source
    if src is not None and src.iteration is None:
        return dataclasses.replace(data, notes=data.notes + (
            "baseline comparison not computed: the tuning file holds no "
            "verification clearance yet",))
    view = SubTree(rf, src.prefix, merged_root=True) if src is not None else rf
    try:
        stored = read_baseline(view)
    except (ClearanceError, ValueError) as exc:
        return dataclasses.replace(data, notes=data.notes + (
            f"baseline comparison not readable: {exc}",))
    if stored is None:
        return dataclasses.replace(data, notes=data.notes + (
            "baseline comparison not computed: the results file holds none (a campaign "
            "with a [baseline] table stores it at the end of its run; "
            "clearance.campaign.baseline.store_baseline adds it to an existing file)",))
    return dataclasses.replace(data, baseline=stored)
