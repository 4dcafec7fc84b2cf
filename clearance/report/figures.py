"""Figures of the clearance report (matplotlib, Agg backend: no display needed).

Every function draws one figure from plain data (arrays and dicts read from a results file
by :mod:`clearance.report`), saves it as a PNG at ``path`` and returns ``path``.  Axes are
labelled with units; fonts and sizes are chosen to be readable at the report's width
(about 1000 px).  The time-history figures are :func:`clearance.plot.plot_history` (the
style of the paper's Fig. 2 and Fig. 3) of the stored worst cases.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from clearance.config import finite_or_none
from clearance.errors import ClearanceError
from clearance.report.data import BandCase, Figure, ReportData, safe_name
from clearance.report.search_figures import DPI, _pyplot, _save
from clearance.report.table import Table1Row

_num = finite_or_none

__all__ = [
    "make_figures",
    "DPI",
    "baseline_figure",
    "convergence_figure",
    "history_figure",
    "lpv_figure",
    "montecarlo_figure",
    "pareto_figure",
    "table1_figure",
]


# ------------------------------------------------------------------------------ Fig. 2 / 3


class _StoredRun:
    """What :func:`clearance.plot.plot_history` reads of a SimulationResult, from a stored
    worst case (its history channels, its summary and the FDD grid of the run)."""

    def __init__(
        self,
        history: Any,
        summary: Mapping[str, Any],
        threshold: float,
        grid_hz: np.ndarray,
        grid_threshold_mm: np.ndarray,
    ):
        self.histories = {0: history}
        self._summary = dict(summary)
        self.threshold = float(threshold)
        self.grid_hz = np.asarray(grid_hz, float)
        self.grid_threshold_mm = np.asarray(grid_threshold_mm, float)

    def summary(self, i: int = 0) -> dict[str, Any]:
        return self._summary


def history_figure(
    channels: Mapping[str, np.ndarray],
    summary: Mapping[str, Any],
    threshold: float,
    grid_hz: np.ndarray,
    grid_threshold_mm: np.ndarray,
    title: str,
    path: str | Path,
    criterion: str | None = None,
) -> Path:
    """Fig. 2 (fault free) / Fig. 3 (OFC) style plot of a stored worst case: u and y, r,
    θ with the J_th ``threshold`` (the campaign's), |Y(ω)|/J_th,freq, with t_f, t_d, t_id and
    the deadline t_f + t_detec marked, the criterion's window shaded and the θ sample that is
    its value marked (``criterion``: the criterion kind; :func:`clearance.plot.plot_history`).
    """
    from clearance.plot import plot_history
    from clearance.simulation.result import TimeHistory

    h = TimeHistory(**{k: np.asarray(channels[k], float) for k in TimeHistory.__dataclass_fields__})
    fig = plot_history(
        _StoredRun(h, summary, threshold, grid_hz, grid_threshold_mm), 0, title=title,
        threshold=threshold, criterion=criterion,
    )
    return _save(fig, path)


def _history_with_kind(kind: Any) -> Callable[..., Path]:
    """:func:`history_figure` drawn for criterion kind ``kind`` (looked up when called)."""

    def draw(*args: Any) -> Path:
        return history_figure(*args, criterion=kind if kind in _HISTORY_KINDS else None)

    return draw


_HISTORY_KINDS = ("false_alarm", "detection", "detection_time", "frequency_error")


# ------------------------------------------------------------------------------ Table 1


def table1_figure(rows: Sequence[Table1Row], path: str | Path) -> Path:
    """ϑ_det of each OFC case, ours beside the paper's, with the requirement ϑ_det = 1.

    Rows with the paper design's column (the report of a tuning file) get a third bar: the
    paper's design verified on our plant (empty where that verification is missing).
    """
    plt = _pyplot()

    def vals(key: str) -> list[float]:
        return [np.nan if getattr(r, key) is None else float(getattr(r, key)) for r in rows]

    def ident(r: Table1Row) -> str:
        if not r.identified or r.identified_hz is None:
            return "id.: MISSED"
        rb = r.right_bin
        return f"id.: {r.identified_hz:.4g} Hz" + (
            "" if rb is None else (" ✓" if rb else " WRONG"))

    labels = [f"{str(r.type).capitalize()}\n{r.frequency_hz:.4g} Hz\n{ident(r)}"
              for r in rows]
    ours = [float(r.theta_det) for r in rows]
    paper = vals("paper_theta_det")
    series = [(ours, "ours (worst-case search)", "C0")]
    if any(r.paper_design for r in rows):
        series = [
            (ours, "tuned design (worst-case search)", "C0"),
            (vals("paper_design_theta_det"), "paper's design on our plant", "C2"),
        ]
    series.append((paper, "paper, Table 1", "C7"))
    x = np.arange(len(rows))
    w = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(max(8.0, 1.35 * len(rows)), 4.4), constrained_layout=True)
    for j, (v, label, color) in enumerate(series):
        b = ax.bar(x + (j - (len(series) - 1) / 2) * w, v, w, label=label, color=color)
        ax.bar_label(b, labels=["" if math.isnan(p) else f"{p:.2f}" for p in v], fontsize=8)
    ax.axhline(1.0, color="C3", ls="--", lw=1.2, label="requirement ϑ_det = 1")
    ax.set_xticks(x, labels, fontsize=8)
    for tick, r in zip(ax.get_xticklabels(), rows):
        if r.right_bin is False or not r.identified:
            tick.set_color("C3")
    ax.set_xlabel("OFC case: true frequency and the identified DFT bin of the worst case "
                  "(✓: the bin contains the true frequency)", fontsize=8)
    ax.set_ylabel("normalised detection time ϑ_det [-]")
    top = max([1.0] + [p for v, _, _ in series for p in v if np.isfinite(p)])
    ax.set_ylim(0.0, 1.15 * top)
    ax.set_title("Worst-case normalised detection time ϑ_det = (t_id − t_f)/t_detec (eq. 21)")
    ax.legend(loc="upper left")
    ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    return _save(fig, path)


def band_figure(bands: Sequence[BandCase], path: str | Path, n_bins: int = 30) -> Path:
    """Worst ϑ_det per frequency over each band fault case: the requirement plot.

    ``bands``: per case its ``case``, ``frequency_hz`` (lo, hi), ``f`` and ``theta`` (every
    evaluated scenario's frequency [Hz] and ϑ_det, (n,) each).  Dots: the evaluations; line:
    the worst per log-spaced frequency interval (intervals without an evaluation are left
    empty); ϑ = 1 marked.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    top = 1.0
    for j, b in enumerate(bands):
        f, th = np.asarray(b.f, float), np.asarray(b.theta, float)
        lo, hi = b.frequency_hz
        color = f"C{j % 10}"
        ax.plot(f, th, ".", ms=2, alpha=0.25, color=color)
        edges = np.geomspace(lo, hi, n_bins + 1)
        k = np.clip(np.searchsorted(edges, f, side="right") - 1, 0, n_bins - 1)
        worst = np.full(n_bins, np.nan)
        for i in range(n_bins):
            if np.any(k == i):
                worst[i] = np.max(th[k == i])
        has = np.isfinite(worst)  # intervals without an evaluation stay empty
        ax.hlines(worst[has], edges[:-1][has], edges[1:][has], color=color, lw=2.0,
                  label=f"{b.case}: worst ϑ_det per interval (max {np.nanmax(worst):.3g})")
        top = max(top, float(np.nanmax(worst)))
    ax.axhline(1.0, color="C3", ls="--", lw=1.2, label="requirement ϑ_det = 1")
    ax.set_xscale("log")
    ax.set_xlabel("OFC frequency f [Hz]")
    ax.set_ylabel("ϑ_det [-]")
    ax.set_ylim(0.0, 1.1 * top)
    ax.set_title("Worst-case ϑ_det over the OFC band (amplitudes ≥ A_req(f))")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(True, which="both", lw=0.3, alpha=0.6)
    return _save(fig, path)


# ------------------------------------------------------------------------------ Monte Carlo


def montecarlo_figure(panels: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Monte Carlo validation samples against the search bounds.

    ``panels``: dicts with ``kind`` ``"hist"`` (``values``, ``bound``, ``bound_label``,
    ``threshold``, ``xlabel``, ``title``) or ``"theta"`` (``cases``: list of (label, values,
    bound)).
    """
    plt = _pyplot()
    from matplotlib.ticker import MaxNLocator

    n = len(panels)
    fig, axes = plt.subplots(n, 1, figsize=(8, 3.2 * n), constrained_layout=True, squeeze=False)
    for ax, p in zip(axes[:, 0], panels):
        if p["kind"] == "hist":
            v = np.asarray(p["values"], float)
            v = v[np.isfinite(v)]
            marks = [p["bound"]] + ([p["threshold"]] if p.get("threshold") is not None else [])
            lo, hi = float(min(v.min(), *marks)), float(max(v.max(), *marks))
            log = lo > 0 and hi / lo > 20.0
            nb = min(40, max(8, v.size // 6))
            bins = (
                np.geomspace(v.min(), v.max(), nb + 1)
                if log and v.min() > 0
                else np.histogram_bin_edges(v, nb)
            )
            ax.hist(
                v, bins=bins, color="C0", alpha=0.8, label=f"Monte Carlo samples (n = {v.size})"
            )
            ax.axvline(p["bound"], color="C1", lw=1.6, label=p["bound_label"])
            if p.get("threshold") is not None:
                ax.axvline(
                    p["threshold"],
                    color="C3",
                    lw=1.4,
                    ls="--",
                    label=f"J_th = {p['threshold']:.4g}",
                )
            if log:
                ax.set_xscale("log")
            spread = max(v.max(), p["bound"]) - min(v.min(), p["bound"])
            if not log and hi > lo and spread < 0.1 * (hi - lo):
                # the samples and the bound crowd into a sliver: zoom on them
                ins = ax.inset_axes([0.22, 0.3, 0.36, 0.56])
                zlo = min(v.min(), p["bound"]) - 0.15 * spread
                zhi = max(v.max(), p["bound"]) + 0.15 * spread
                ins.hist(v, bins=np.linspace(zlo, zhi, 30), color="C0", alpha=0.8)
                ins.axvline(p["bound"], color="C1", lw=1.6)
                ins.set_xlim(zlo, zhi)
                ins.tick_params(labelsize=7)
                ins.xaxis.set_major_locator(MaxNLocator(4))
                ins.set_title("zoom on the samples", fontsize=8)
                ins.grid(True, lw=0.3, alpha=0.6)
            ax.set_xlabel(p["xlabel"])
            ax.set_ylabel("samples [count]")
            ax.set_title(p["title"])
            ax.legend(loc="upper right")
        else:
            cases = p["cases"]
            data = [np.asarray(v, float)[np.isfinite(v)] for _, v, _ in cases]
            ax.boxplot(data, showfliers=True)
            xs = np.arange(1, len(cases) + 1)
            ax.plot(xs, [b for _, _, b in cases], "D", color="C1", label="search bound")
            ax.axhline(1.0, color="C3", ls="--", lw=1.2, label="requirement ϑ = 1")
            ax.set_xticks(xs, [c for c, _, _ in cases])
            ax.set_ylabel("ϑ = (t_id − t_f)/t_detec [-]")
            ax.set_title(p.get("title", "ϑ_det: Monte Carlo samples per OFC case"))
            ax.legend(loc="best")
        ax.grid(True, lw=0.3, alpha=0.6)
    return _save(fig, path)


# ------------------------------------------------------------------------------ convergence


def convergence_figure(criteria: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Best value so far against evaluations, per stage, one panel per criterion.

    ``criteria``: dicts with ``name``, ``ylabel`` and ``stages``: list of (stage label,
    evaluations (k,), best value (k,)).
    """
    plt = _pyplot()
    n = len(criteria)
    cols = 2 if n > 1 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(10, 2.9 * rows), constrained_layout=True, squeeze=False
    )
    for k, ax in enumerate(axes.ravel()):
        if k >= n:
            ax.set_visible(False)
            continue
        c = criteria[k]
        for j, (label, ev, best) in enumerate(c["stages"]):
            ev, best = np.asarray(ev, float), np.asarray(best, float)
            if ev.size == 0:
                continue
            ax.step(
                ev,
                best,
                where="post",
                color=f"C{j}",
                lw=1.4,
                label=label,
                marker="o" if ev.size < 3 else None,
                ms=4,
            )
        ax.set_title(c["name"])
        ax.set_xlabel("evaluations in the stage [-]")
        ax.set_ylabel(c["ylabel"])
        ax.grid(True, lw=0.3, alpha=0.6)
        ax.legend(loc="best")
    return _save(fig, path)


# ------------------------------------------------------------------------------ tuning


def pareto_figure(
    front: np.ndarray,
    chosen: tuple[float, float] | None,
    paper: tuple[float, float] | None,
    population: np.ndarray | None,
    path: str | Path,
) -> Path:
    """Tuning Pareto front: normalised gap (J_d − J_f)/J_d against the worst ϑ_det, with the
    chosen design and the paper's design marked.  ``front`` (K, 2) = (gap_norm, ϑ_det)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.6), constrained_layout=True)
    if population is not None and len(population):
        pop = np.asarray(population, float)
        ax.scatter(pop[:, 0], pop[:, 1], s=8, color="0.7", label="evaluated designs")
    f = np.asarray(front, float)
    if f.size:
        o = np.argsort(f[:, 0])
        ax.plot(f[o, 0], f[o, 1], "o-", color="C0", ms=4, lw=1.0, label="Pareto front")
    if chosen is not None:
        ax.plot(*chosen, "*", color="C3", ms=16, label="chosen design")
    if paper is not None:
        ax.plot(
            *paper,
            "s",
            color="C2",
            ms=10,
            mfc="none",
            mew=2,
            label="paper's design (α 0.85, β 0.8, γ 0.08)",
        )
    ax.axhline(1.0, color="C3", ls="--", lw=1.0)
    ax.set_xlabel("normalised detection gap (J_d − J_f)/J_d [-]")
    ax.set_ylabel("worst normalised detection time ϑ_det [-]")
    ax.set_title("Tuning of (α, β, γ): Pareto front (NSGA-II)")
    ax.grid(True, lw=0.3, alpha=0.6)
    ax.legend(loc="best")
    return _save(fig, path)


# ------------------------------------------------------------------------------ baseline


def baseline_figure(cases: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """DFT bank against the oscillation-counting baseline: worst ϑ per OFC case and the
    smallest detectable amplitude at each case's worst-case scenario."""
    plt = _pyplot()
    labels = [f"{str(c['type']).capitalize()}\n{c['frequency_hz']:g} Hz" for c in cases]
    x = np.arange(len(cases))

    def val(v):
        return np.nan if v is None else float(v)

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), constrained_layout=True)
    d = [val(c.get("dft_theta_det")) for c in cases]
    b = [val(c.get("baseline_theta_det")) for c in cases]
    r1 = a1.bar(x - 0.2, d, 0.4, color="C0", label="DFT bank (this method)")
    r2 = a1.bar(x + 0.2, b, 0.4, color="C1", label="oscillation counting (baseline)")
    a1.bar_label(r1, fmt="%.2f", fontsize=8)
    a1.bar_label(r2, labels=["MISSED" if math.isnan(v) else f"{v:.2f}" for v in b], fontsize=8)
    a1.axhline(1.0, color="C3", ls="--", lw=1.2, label="requirement = 1")
    a1.set_xticks(x, labels)
    a1.set_ylabel("worst (t_det − t_f)/t_detec [-]")
    a1.set_title("Worst normalised detection time on the same scenarios")
    a1.set_ylim(0, 1.2 * max([1.0] + [v for v in d + b if np.isfinite(v)]))
    a1.legend(loc="upper left")
    da = [val(c.get("dft_min_amplitude_mm")) for c in cases]
    ba = [val(c.get("baseline_min_amplitude_mm")) for c in cases]
    r3 = a2.bar(x - 0.2, da, 0.4, color="C0", label="DFT bank")
    r4 = a2.bar(x + 0.2, ba, 0.4, color="C1", label="baseline")
    a2.bar_label(r3, fmt="%.2f", fontsize=8)
    a2.bar_label(r4, fmt="%.2f", fontsize=8)
    a2.plot(
        x,
        [val(c.get("amplitude_mm")) for c in cases],
        "_",
        color="k",
        ms=30,
        mew=2,
        label="amplitude of the clearance case",
    )
    a2.set_xticks(x, labels)
    a2.set_ylabel("smallest OFC amplitude detected\nwithin t_detec [mm]")
    a2.set_title("Smallest detectable amplitude at the worst-case scenario")
    a2.legend(loc="upper left")
    for a in (a1, a2):
        a.grid(True, axis="y", lw=0.3, alpha=0.6)
    return _save(fig, path)


# ------------------------------------------------------------------------------ LPV fit


def lpv_figure(models: Mapping[str, Mapping[str, float]], path: str | Path) -> Path:
    """Held-out quality of the LPV gain model: RMS of y_nl − y_model and fault-free residual
    RMS for the fit, the regression start and the constant gain k0 (log scale)."""
    plt = _pyplot()
    names = list(models)
    metrics = [
        ("rms_mm", "RMS y_nl − y_model"),
        ("max_mm", "max |y_nl − y_model|"),
        ("residual_rms_mm", "fault-free residual RMS"),
    ]
    x = np.arange(len(metrics))
    w = 0.8 / max(1, len(names))
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    for j, n in enumerate(names):
        vals = [float(models[n].get(k, np.nan)) for k, _ in metrics]
        bars = ax.bar(x + (j - (len(names) - 1) / 2) * w, vals, w, label=n, color=f"C{j}")
        ax.bar_label(bars, fmt="%.2g", fontsize=8)
    ax.set_yscale("log")
    ax.set_xticks(x, [m for _, m in metrics])
    ax.set_ylabel("held-out error [mm]")
    ax.set_title("LPV model of eq. (3) on held-out flight points and inputs")
    ax.legend(loc="best")
    ax.grid(True, axis="y", which="both", lw=0.3, alpha=0.6)
    return _save(fig, path)


# ------------------------------------------------------------------------------ the set


def _worst_title(name: str, kind: Any, a: Mapping[str, Any], val: float, thr_line: float,
                 t_d_note: str) -> tuple[str, str, str, str]:
    """Section, figure style, what the run is and title of the plot of criterion ``name``'s
    worst case (``a``: its attributes, ``val``: its value, ``thr_line``: the J_th drawn)."""
    case = name.split("/", 1)[-1]
    if kind == "false_alarm":
        return ("bounds", "Fig. 2", "fault free",
                f"Worst case of J_f (fault free): max θ = {val:.4g}; campaign "
                f"J_th = {thr_line:.4g}{t_d_note}")
    if kind == "detection":
        return ("bounds", "Fig. 3", "weakest detection",
                f"Worst case of J_d: max θ over [t_f, t_f + t_detec] = {val:.4g} "
                f"({a.get('amplitude_mm', 0):g} mm at {a.get('frequency_hz', 0):g} Hz)"
                f"; campaign J_th = {thr_line:.4g}{t_d_note}")
    if kind == "frequency_error":
        return ("table1", "Fig. 3", "frequency error",
                f"Worst case of the frequency error, {case}: "
                + ("named in the right bin" if val == 0.0 else "WRONG frequency bin"))
    tid, tf = _num(a.get("t_identify_s")), _num(a.get("t_fault_s"))
    return ("table1", "Fig. 3", "slowest identification",
            f"Worst case of ϑ_det, {case}: ϑ = {val:.3f}, " + (
                f"t_id − t_f = {tid - tf:.2f} s"
                if a.get("identified") and tid is not None and tf is not None
                else "NOT IDENTIFIED"))


#: The figures whose section, file name, title and caption do not depend on the data.
_FIXED: dict[str, tuple[str, str, str, str]] = {
    "band": (
        "table1", "band_theta_det.png",
        "Worst ϑ_det per frequency over the OFC band (requirement plot)",
        "Every evaluated scenario of each band case's searches and validation (dots) and "
        "the worst ϑ_det per frequency interval (line, 30 log-spaced intervals); the "
        "amplitude is searched above the requirement curve A_req(f) of the campaign; "
        "ϑ = 1 (dashed) is the requirement of eq. 21, a missed identification counts as "
        "the missed penalty."),
    "montecarlo": (
        "montecarlo", "montecarlo.png", "Monte Carlo validation",
        "Independent Monte Carlo samples of each criterion against the bound found by "
        "the searches (orange) and the threshold J_th (red, dashed)."),
    "convergence": (
        "convergence", "convergence.png", "Convergence of the worst-case searches",
        "Most critical value found so far against the number of evaluated points, per "
        "search stage (sup criteria rise, the inf criterion J_d falls)."),
    "lpv": (
        "lpv", "lpv.png", "LPV model quality (held out)",
        "Held-out output error and fault-free residual RMS of the fitted LPV model, the "
        "regression start and the constant gain k0 (log scale)."),
    "baseline": (
        "baseline", "baseline.png", "DFT bank against the oscillation-counting baseline",
        "Worst normalised detection time of both monitors on the same scenarios (top) and "
        "the smallest OFC amplitude each detects within t_detec at the worst-case scenario "
        "(bottom)."),
}


class _FigureSet:
    """The figures of one report: each method draws one group of them (those the data
    allows) and :meth:`add` records it, or notes why it was not drawn."""

    def __init__(self, data: ReportData, out: Path):
        self.data = data
        self.out = out
        self.figs: list[Figure] = []
        self.notes: list[str] = []

    def add(self, section: str, fname: str, title: str, caption: str, fn, *args) -> None:
        try:
            fn(*args, self.out / fname)
        except (ClearanceError, KeyError, ValueError, TypeError) as exc:
            self.notes.append(f"figure {fname}: not drawn ({exc})")
            return
        self.figs.append(Figure(section=section, file=fname, title=title, caption=caption))

    def grid(self) -> Any:
        """The DFT grid of the stored FDD text (None, with a note, when it is unreadable)."""
        from clearance.config import tomllib
        from clearance.fdd.dft import dft_grid_from_params
        from clearance.fdd.params import fdd_from_table

        data = self.data
        grid = None
        try:
            text = data.fdd_toml or data.texts["fdd_toml"]
            fdd = fdd_from_table(tomllib.loads(text)["fdd"], source="fdd_toml")
            grid = dft_grid_from_params(fdd)
        except (KeyError, ValueError, TypeError, ClearanceError) as exc:
            self.notes.append(
                f"the stored FDD configuration is not readable ({exc}): no time-history figures"
            )
        return grid

    def band(self) -> None:
        """The worst ϑ_det per frequency over each OFC band."""
        data, add = self.data, self.add
        if data.band:
            add(*_FIXED["band"], band_figure, list(data.band.values()))

    def worst_cases(self, grid: Any) -> None:
        """The Fig. 2/3-style plot of every stored worst case (``grid``: :meth:`grid`)."""
        data, add = self.data, self.add
        if grid is not None:
            for name, w in data.worst.items():
                kind = data.kind_of(name)
                a = w.attrs
                val = _num(a.get("value"))
                val = math.nan if val is None else val
                thr_run = _num(a.get("threshold"))
                thr_run = math.nan if thr_run is None else thr_run
                # J_f and J_d run before the campaign's J_th exists (it is derived from them):
                # their plots draw the campaign's J_th, which θ does not depend on, and show
                # the run replayed with it (search_figures.worst_at_campaign_threshold) so
                # that t_d and the DFT bank are the campaign's too
                thr_campaign = _num(data.info.bounds.threshold)
                thr_drawn = _num(w.drawn_threshold)
                thr_drawn = thr_run if thr_drawn is None else thr_drawn
                thr_line = thr_run
                if kind in ("false_alarm", "detection") and thr_campaign is not None:
                    thr_line = thr_campaign
                t_d_note = ("" if thr_campaign is None or thr_drawn == thr_campaign
                            else f" (t_d, t_id at the run's J_th = {thr_drawn:.4g})")
                sec, fig, what, title = _worst_title(name, kind, a, val, thr_line, t_d_note)
                add(
                    sec,
                    f"worst_{safe_name(name)}.png",
                    f"{fig}-style plot: worst case of {name}",
                    f"{what}: rod command u and measured rod position y, residual r, evaluation "
                    "signal θ with the campaign's threshold J_th, DFT magnitudes |Y(ω)| over "
                    "their thresholds J_th,freq (left out on a fault-free run the bank never "
                    "ran on) with the identified and the true frequency; t_f, t_d, t_id "
                    "dotted, the deadline t_f + t_detec dash-dotted, the criterion's window "
                    "shaded and the θ sample that is the criterion (J_f: max over the run, "
                    "J_d: max inside the window) circled."
                    + (f"  Replayed with the campaign's J_th = {thr_line:.4g} (the search ran "
                       f"with {w.replayed_from:.4g}; θ and the value are the same)."
                       if w.replayed_from is not None else ""),
                    _history_with_kind(kind),
                    w.channels,
                    w.summary,
                    thr_line,
                    grid.freq_hz,
                    grid.threshold_mm,
                    title,
                )

    def search(self) -> None:
        """Where the searches went, per criterion (:mod:`clearance.report.search_figures`):
        section ``bounds`` for J_f and J_d, ``table1`` for ϑ_det."""
        from clearance.report.search_figures import search_figure

        data, add = self.data, self.add
        thr = _num(data.info.bounds.threshold)
        for name, d in data.search.items():
            crit = ("max" if d.sense == "max" else "min")
            add("bounds" if d.kind in ("false_alarm", "detection") else "table1",
                f"search_{safe_name(name)}.png",
                f"Where the searches of {name} went",
                f"Every evaluated scenario of {name} ({', '.join(d.stages)}; points outside "
                "Π, never simulated, left out).  Top left: the flight points in the "
                "V_cas–altitude plane coloured by the value, with the searched box, the Mach "
                "limit M_MO of the envelope and the worst evaluation (star).  Right: the "
                f"{crit} of {name} per manoeuvre kind and per wind class, with the number of "
                "evaluations of each.  Bottom: parallel coordinates of the most critical 1 % "
                "of the evaluations (the worst in blue).",
                lambda p, name=name, d=d: search_figure(name, d, thr, p))

    def table1(self) -> None:
        """Table 1, ours beside the paper's."""
        data, add = self.data, self.add
        rows = data.rows
        if rows:
            pd = data.paper_verification is not None
            add(
                "table1",
                "table1.png",
                "Table 1: ϑ_det, ours beside the paper's",
                "Worst-case ϑ_det of each OFC case (blue)"
                + (", of the paper's design verified on our plant (green)" if pd else "")
                + " and the paper's Table 1 (grey); the dashed line is the requirement ϑ_det = 1.",
                table1_figure,
                rows,
            )

    def montecarlo(self) -> None:
        """The Monte Carlo validation against the bounds."""
        data, info, add = self.data, self.data.info, self.add
        panels = []
        thr = _num(info.bounds.threshold)
        for name, kind_label in (
            ("J_f", "max θ over the run (fault free)"),
            ("J_d", "max θ over [t_f, t_f + t_detec] (OFC)"),
        ):
            v = data.validation.get(name)
            b = data.search_bound(name)
            if v is not None and len(v) and b is not None:
                vi = info.validation.get(name)
                panels.append(
                    {
                        "kind": "hist",
                        "values": v,
                        "bound": b,
                        "bound_label": f"{name} search bound = {b:.4g}",
                        "threshold": thr,
                        "xlabel": f"{kind_label} [-]",
                        "title": f"{name}: n = {len(v) if vi is None else vi.n}, exceedances "
                        f"{'?' if vi is None else vi.exceedances}, P(exceedance) < 3/n = "
                        f"{3.0 / max(1, len(v)):.3g} at 95 %",
                    }
                )
        th_cases = []
        for name, v in data.validation.items():
            if name.startswith("theta_det/") and len(v):
                b = data.search_bound(name)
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
            add(*_FIXED["montecarlo"], montecarlo_figure, panels)

    def convergence(self) -> None:
        """The convergence of the worst-case searches."""
        data, add = self.data, self.add
        conv = []
        for name, stages in data.convergence.items():
            if not stages:
                continue
            kind = data.kind_of(name)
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
                            s.stage
                            + ("" if s.method == s.stage else f" ({s.method})")
                            + ("" if s.status == "complete" else " — partial"),
                            s.evaluations,
                            s.best,
                        )
                        for s in stages
                    ],
                }
            )
        if conv:
            add(*_FIXED["convergence"], convergence_figure, conv)

    def others(self) -> None:
        """The tuning Pareto front, the LPV model quality, the baseline comparison."""
        data, add = self.data, self.add
        t = data.tuning
        if t is not None and (len(t.front) or len(t.population)):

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
                    if (excl := list((t.chosen or {}).get("excluded_cases") or []))
                    else ""
                ),
                pareto_figure,
                t.front,
                point(t.chosen),
                point(t.paper),
                t.population,
            )
        lp = data.lpv
        if lp is not None and lp.models:
            add(*_FIXED["lpv"], lpv_figure, lp.models)
        bl = data.baseline
        if bl is not None and bl.get("cases"):
            add(*_FIXED["baseline"], baseline_figure, bl["cases"])


def make_figures(
    data: ReportData, out: Path, say: Callable[[str], None]
) -> tuple[tuple[Figure, ...], tuple[str, ...]]:
    """Draw every figure the data allows into ``out``.

    Returns
    -------
    figures
        The figures drawn, in the order of the report.
    notes
        Why a figure was not drawn (one line each).
    """
    fs = _FigureSet(data, out)
    grid = fs.grid()
    say("report: figures")
    fs.band()
    if grid is not None:
        fs.worst_cases(grid)
    fs.table1()
    fs.search()
    fs.montecarlo()
    fs.convergence()
    fs.others()
    return tuple(fs.figs), tuple(fs.notes)
