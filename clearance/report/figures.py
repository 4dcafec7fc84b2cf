"""Figures of the clearance report (matplotlib, Agg backend: no display needed).

Every function draws one figure from plain data (arrays and dicts read from a results file
by :mod:`clearance.report`), saves it as a PNG at ``path`` and returns ``path``.  Axes are
labelled with units; fonts and sizes are chosen to be readable at the report's width
(about 1000 px).  The time-history figures are :func:`clearance.plot.plot_history` (the
style of the paper's Fig. 2 and Fig. 3) of the stored worst cases.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DPI",
    "baseline_figure",
    "convergence_figure",
    "history_figure",
    "lpv_figure",
    "montecarlo_figure",
    "pareto_figure",
    "table1_figure",
]

DPI = 110


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {"font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10, "legend.fontsize": 8}
    )
    return plt


def _save(fig: Any, path: str | Path) -> Path:
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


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
) -> Path:
    """Fig. 2 (fault free) / Fig. 3 (OFC) style plot of a stored worst case: u and y, r,
    θ with J_th, |Y(ω)|/J_th,freq, with t_f, t_d, t_id marked (:func:`clearance.plot.plot_history`).
    """
    from clearance.plot import plot_history
    from clearance.simulation.result import TimeHistory

    h = TimeHistory(**{k: np.asarray(channels[k], float) for k in TimeHistory.__dataclass_fields__})
    fig = plot_history(
        _StoredRun(h, summary, threshold, grid_hz, grid_threshold_mm), 0, title=title
    )
    return _save(fig, path)


# ------------------------------------------------------------------------------ Table 1


def table1_figure(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """ϑ_det of each OFC case, ours beside the paper's, with the requirement ϑ_det = 1.

    Rows with a ``paper_design_theta_det`` key (the report of a tuning file) get a third bar:
    the paper's design verified on our plant (empty where that verification is missing).
    """
    plt = _pyplot()

    def vals(key: str) -> list[float]:
        return [np.nan if r.get(key) is None else float(r[key]) for r in rows]

    labels = [f"{str(r['type']).capitalize()}\n{r['frequency_hz']:g} Hz" for r in rows]
    ours = [float(r["theta_det"]) for r in rows]
    paper = vals("paper_theta_det")
    series = [(ours, "ours (worst-case search)", "C0")]
    if any("paper_design_theta_det" in r for r in rows):
        series = [
            (ours, "tuned design (worst-case search)", "C0"),
            (vals("paper_design_theta_det"), "paper's design on our plant", "C2"),
        ]
    series.append((paper, "paper, Table 1", "C7"))
    x = np.arange(len(rows))
    w = 0.8 / len(series)
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    for j, (v, label, color) in enumerate(series):
        b = ax.bar(x + (j - (len(series) - 1) / 2) * w, v, w, label=label, color=color)
        ax.bar_label(b, labels=["" if math.isnan(p) else f"{p:.2f}" for p in v], fontsize=8)
    ax.axhline(1.0, color="C3", ls="--", lw=1.2, label="requirement ϑ_det = 1")
    ax.set_xticks(x, labels)
    ax.set_ylabel("normalised detection time ϑ_det [-]")
    top = max([1.0] + [p for v, _, _ in series for p in v if np.isfinite(p)])
    ax.set_ylim(0.0, 1.15 * top)
    ax.set_title("Worst-case normalised detection time ϑ_det = (t_id − t_f)/t_detec (eq. 21)")
    ax.legend(loc="upper left")
    ax.grid(True, axis="y", lw=0.3, alpha=0.6)
    return _save(fig, path)


def band_figure(bands: Sequence[Mapping[str, Any]], path: str | Path, n_bins: int = 30) -> Path:
    """Worst ϑ_det per frequency over each band fault case: the requirement plot.

    ``bands``: per case ``case``, ``frequency_hz`` (lo, hi), ``f`` and ``theta`` (every evaluated
    scenario's frequency [Hz] and ϑ_det).  Dots: the evaluations; line: the worst per
    log-spaced frequency interval (intervals without an evaluation are left empty); ϑ = 1
    marked.
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    top = 1.0
    for j, b in enumerate(bands):
        f, th = np.asarray(b["f"], float), np.asarray(b["theta"], float)
        lo, hi = b["frequency_hz"]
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
                  label=f"{b['case']}: worst ϑ_det per interval (max {np.nanmax(worst):.3g})")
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
