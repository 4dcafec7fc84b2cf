"""Where the worst-case searches went: the report's search figures.

Read through the typed reader (:func:`clearance.open_results`): every evaluated scenario of a
criterion (all its searches and its Monte Carlo validation; points outside Π, never
simulated, left out), decoded into named columns by
:meth:`clearance.results.Results.evaluations`.  One figure per criterion
(:func:`search_figure`):

* the evaluated flight points in the V_cas–altitude plane, coloured by the criterion's value,
  with the searched box and the Mach limit M_MO of the plant's envelope (the points above it
  are outside Π);
* the most critical value per manoeuvre kind and per wind class (kind and intensity), with the
  number of evaluations of each (the max for J_f and ϑ_det, the min for J_d);
* parallel coordinates of the most critical 1 % of the evaluations (at least 5), each axis
  scaled to the range the evaluations covered.

The J_f and J_d worst cases run before the campaign's J_th exists (it is derived from them);
:func:`worst_at_campaign_threshold` replays them with it, so that their time histories show
t_d, the identification and the DFT bank at the J_th the campaign cleared.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from clearance.config import finite_or_none
from clearance.errors import ClearanceError
from clearance.report.data import SearchBox, SearchData, SearchEnvelope

if TYPE_CHECKING:
    from clearance.report.data import CriterionAttrs, WorstCaseData

__all__ = [
    "PARALLEL_COLUMNS",
    "SEARCH_KINDS",
    "mach_limit_line",
    "search_data",
    "search_figure",
    "top_fraction",
    "worst_at_campaign_threshold",
]

#: Criterion kinds that get a search figure (the frequency error is 0/1: nothing to colour).
SEARCH_KINDS = ("false_alarm", "detection", "detection_time")

#: Numeric columns of :meth:`clearance.results.Results.evaluations` drawn as parallel
#: coordinates (those the criterion has and that vary), with their axis labels.
PARALLEL_COLUMNS = (
    ("flight_vcas_kt", "V_cas\n[kt]"),
    ("flight_altitude_ft", "altitude\n[ft]"),
    ("flight_mass_kg", "mass\n[kg]"),
    ("flight_xcg_frac_mac", "x_cg\n[MAC]"),
    ("errors_vcas_kt", "ΔV_cas\n[kt]"),
    ("errors_altitude_ft", "Δh\n[ft]"),
    ("errors_mass_kg", "Δm\n[kg]"),
    ("errors_xcg_frac_mac", "Δx_cg\n[MAC]"),
    ("maneuver_start_s", "manoeuvre\nstart [s]"),
    ("fault_amplitude_mm", "OFC ampl.\n[mm]"),
    ("fault_frequency_hz", "OFC freq.\n[Hz]"),
    ("fault_phase_deg", "OFC phase\n[deg]"),
    ("fault_onset_s", "OFC onset\n[s]"),
)

#: Resolution of every figure of the report (also :data:`clearance.report.figures.DPI`).
DPI = 110
#: Colour of the worst evaluation (stands out of the magma colour scale).
_WORST = "#00a6ff"
#: Share of the evaluations drawn as parallel coordinates (the most critical ones).
TOP_FRACTION = 0.01
#: At least this many lines in the parallel coordinates (when there are as many evaluations).
TOP_MIN = 5

_num = finite_or_none


# ------------------------------------------------------------------------------ reading


def _column(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows], float)


def _text(rows: Sequence[Mapping[str, Any]], key: str) -> list[str]:
    return ["—" if r.get(key) is None else str(r[key]) for r in rows]


def mach_limit_line(envelope: Any, altitude_ft: np.ndarray) -> np.ndarray:
    """V_cas [kt] of the Mach limit M_MO (``envelope.mach_max``) at ISA altitudes
    ``altitude_ft`` (shape (K,)): above it a flight point is outside Π."""
    from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, isa, tas_to_cas

    h = np.asarray(altitude_ft, float) * FT_TO_M
    a = isa(h)[3]
    return np.asarray(tas_to_cas(float(envelope.mach_max) * a, h), float) / KT_TO_MS


def _bounds(sp: Any, var: str) -> tuple[float, float] | None:
    """The search bounds of variable ``var`` of search space ``sp`` (None when not searched)."""
    names = list(sp.names)
    if var not in names:
        return None
    k = names.index(var)
    return float(sp.xl[k]), float(sp.xu[k])


def search_data(r: Any, kinds: Sequence[str] = SEARCH_KINDS) -> dict[str, SearchData]:
    """What the search figures draw, per criterion of the clearance ``r`` shows (an open
    :class:`clearance.results.Results`): criterion name ->
    :class:`~clearance.report.data.SearchData` (criteria of a kind not in ``kinds`` and
    without evaluations left out)."""
    out: dict[str, SearchData] = {}
    camp = r.campaign()
    env = camp.plant.envelope
    for name in r.criteria:
        cc = camp.criterion(name).criterion
        if cc.kind not in kinds:
            continue
        ev = r.evaluations(name)
        rows = ev.rows
        if not rows:
            continue
        sp = cc.space

        wind = [f"{w} / {i}" if i != "—" else w
                for w, i in zip(_text(rows, "wind_kind"), _text(rows, "wind_intensity"))]
        par = {}
        for col, _lab in PARALLEL_COLUMNS:
            if col in ev.columns:
                v = _column(rows, col)
                if np.isfinite(v).any() and np.nanmax(v) > np.nanmin(v):
                    par[col] = v
        out[name] = SearchData(
            kind=cc.kind,
            sense="min" if cc.kind == "detection" else "max",
            unit=ev.value_unit.split(" (")[0],
            value=_column(rows, "value"),
            vcas_kt=_column(rows, "flight_vcas_kt"),
            altitude_ft=_column(rows, "flight_altitude_ft"),
            maneuver_kind=_text(rows, "maneuver_kind"),
            wind=wind,
            parallel=par,
            box=SearchBox(vcas_kt=_bounds(sp, "flight.vcas_kt"),
                          altitude_ft=_bounds(sp, "flight.altitude_ft")),
            envelope=SearchEnvelope(vcas_kt=(env.vcas_min_kt, env.vcas_max_kt),
                                    altitude_ft=(env.altitude_min_ft, env.altitude_max_ft),
                                    mach_max=float(env.mach_max), params=env),
            not_simulated=int(ev.not_simulated),
            stages=list(ev.stages),
        )
    return out


def worst_at_campaign_threshold(r: Any, worst: Mapping[str, WorstCaseData],
                                criterion_attrs: Mapping[str, CriterionAttrs],
                                threshold: float | None
                                ) -> tuple[dict[str, WorstCaseData], list[str]]:
    """Replay the stored J_f and J_d worst cases (criterion kinds ``false_alarm`` and
    ``detection``) with the campaign's J_th ``threshold`` where they ran with another one.

    θ does not depend on J_th (eq. 13), so the replay must give the stored value; t_d, the
    start of the DFT bank (eq. 18) and t_id do.

    Returns
    -------
    worst
        Every entry of ``worst`` with ``drawn_threshold`` (the J_th of the history it holds)
        and ``replayed_from`` (the run's J_th, when replayed); a replayed one's ``channels``
        and ``summary`` are the replay's.
    notes
        One line per replay that failed or gave another value (that entry keeps the stored
        run).
    """
    out: dict[str, WorstCaseData] = {}
    notes: list[str] = []
    for name, w in worst.items():
        a = criterion_attrs.get(name)
        kind = None if a is None else a.kind
        run_thr = _num(w.attrs.get("threshold"))
        out[name] = dataclasses.replace(w, drawn_threshold=run_thr)
        if kind not in ("false_alarm", "detection") or threshold is None or run_thr is None:
            continue
        if abs(run_thr - threshold) <= 1e-12 * max(1.0, abs(threshold)):
            continue
        try:
            wc = r.worst(name)
            value, res = dataclasses.replace(wc, threshold=float(threshold)).replay(history=True)
        except (ClearanceError, KeyError, ValueError, TypeError) as exc:
            notes.append(f"{name}: worst case not replayed at the campaign's J_th ({exc}); "
                         f"its plot shows the stored run at J_th = {run_thr:.4g}")
            continue
        if not (math.isfinite(value) and value == float(wc.value)):
            notes.append(f"{name}: the replay at the campaign's J_th gives {value!r}, the "
                         f"stored value is {wc.value!r}; its plot shows the stored run at "
                         f"J_th = {run_thr:.4g}")
            continue
        h = res.histories[0]
        out[name] = dataclasses.replace(
            w, channels={f.name: np.asarray(getattr(h, f.name)) for f in dataclasses.fields(h)},
            summary=res.summary(0), drawn_threshold=float(threshold), replayed_from=run_thr)
    return out, notes


# ------------------------------------------------------------------------------ drawing


def top_fraction(value: np.ndarray, sense: str, fraction: float = TOP_FRACTION,
                 minimum: int = TOP_MIN) -> np.ndarray:
    """Indices of the most critical ``fraction`` of the finite values (at least ``minimum``,
    at most all), the most critical first (``sense`` ``max``: largest; ``min``: smallest)."""
    v = np.asarray(value, float)
    ok = np.flatnonzero(np.isfinite(v))
    k = min(ok.size, max(minimum, int(math.ceil(fraction * ok.size))))
    key = -v[ok] if sense == "max" else v[ok]
    return ok[np.argsort(key, kind="stable")[:k]]


def _worst_by(labels: Sequence[str], value: np.ndarray, sense: str
              ) -> list[tuple[str, float, int]]:
    """(label, most critical value, count) per distinct label, the most critical first."""
    out = []
    lab = np.asarray(labels, object)
    for g in dict.fromkeys(labels):
        v = value[(lab == g) & np.isfinite(value)]
        if v.size:
            out.append((str(g), float(v.max() if sense == "max" else v.min()), int(v.size)))
    out.sort(key=lambda t: -t[1] if sense == "max" else t[1])
    return out


def _strip(ax: Any, labels: Sequence[str], value: np.ndarray, sense: str, title: str,
           xlabel: str, color: str, seed: int = 0) -> None:
    """Strip chart: every value of each group (jittered dots) and its most critical value
    (red diamond, labelled with the number of evaluations); the most critical group on top."""
    groups = _worst_by(labels, value, sense)
    lab = np.asarray(labels, object)
    rng = np.random.default_rng(seed)  # jitter only, no numbers depend on it
    for j, (g, worst, _n) in enumerate(groups):
        v = value[(lab == g) & np.isfinite(value)]
        ax.plot(v, j + rng.uniform(-0.28, 0.28, v.size), ".", ms=2.5, alpha=0.35, color=color)
        ax.plot([worst], [j], "D", ms=6, color="C3")
    word = "max" if sense == "max" else "min"
    ax.set_yticks(np.arange(len(groups)),
                  [f"{g}: {word} {w:.4g}, n = {n}" for g, w, n in groups],
                  fontsize=7 if len(groups) < 7 else 6)
    ax.set_ylim(len(groups) - 0.5, -0.5)
    fin = value[np.isfinite(value)]
    if fin.size:
        lo, hi = float(fin.min()), float(fin.max())
        pad = 0.05 * (hi - lo or abs(hi) or 1.0)
        if lo > 0 and 5 < hi / lo < 1000:
            ax.set_xscale("log")
            ax.set_xlim(lo / 1.15, hi * 1.15)
            _plain_ticks(ax.xaxis, hi / lo)
        else:
            ax.set_xlim(lo - pad, hi + pad)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.tick_params(axis="x", labelsize=8)
    ax.grid(True, axis="x", lw=0.3, alpha=0.6)


def _flight_panel(fig: Any, ax: Any, d: SearchData, v: np.ndarray, sense: str,
                  short: str, threshold: float | None) -> None:
    """The evaluated flight points in the V_cas–altitude plane coloured by the value ``v``
    (n,), with the colour bar, the worst evaluation, the Mach limit and the searched box."""
    fin = np.isfinite(v)
    # the critical points drawn last (on top)
    order = np.argsort(np.where(fin, v, np.nan if sense == "max" else np.inf), kind="stable")
    if sense == "min":
        order = order[::-1]
    order = order[fin[order]]
    big = order.size > 4000
    sc = ax.scatter(d.vcas_kt[order], d.altitude_ft[order], c=v[order], s=2 if big else 6,
                    cmap=_cmap(sense), norm=_norm(v[order]), alpha=0.6 if big else 0.85, lw=0)
    cb = fig.colorbar(sc, ax=ax, shrink=0.9)
    if sc.norm is not None and type(sc.norm).__name__ == "LogNorm":
        _plain_ticks(cb.ax.yaxis, sc.norm.vmax / sc.norm.vmin)
    cb.set_label(f"{short} [{d.unit}]", fontsize=8)
    if threshold is not None and d.kind in ("false_alarm", "detection"):
        lo, hi = float(np.nanmin(v)), float(np.nanmax(v))
        if lo <= threshold <= hi:
            cb.ax.axhline(threshold, color="C3", lw=2)
            cb.ax.text(1.6, threshold, "J_th", color="C3", fontsize=8, va="center",
                       transform=cb.ax.get_yaxis_transform())
    if d.kind == "detection_time" and np.nanmin(v) <= 1.0 <= np.nanmax(v):
        cb.ax.axhline(1.0, color="C3", lw=2)
    k = top_fraction(v, sense, 0.0, 1)
    if k.size:
        ax.plot(d.vcas_kt[k], d.altitude_ft[k], "*", ms=18, mfc="none", mec=_WORST,
                mew=2.0, label=f"worst evaluation: {v[k[0]]:.4g}")
    env = d.envelope
    alo, ahi = env.altitude_ft
    box = d.box
    if box.altitude_ft:
        alo, ahi = min(alo, box.altitude_ft[0]), max(ahi, box.altitude_ft[1])
    h = np.linspace(alo, ahi, 200)
    vm = mach_limit_line(env.params, h)
    ax.plot(vm, h, color="C3", lw=1.6, ls="--", label=f"Mach limit M_MO = {env.mach_max:g}")
    if box.vcas_kt and box.altitude_ft:
        (v0, v1), (h0, h1) = box.vcas_kt, box.altitude_ft
        ax.plot([v0, v1, v1, v0, v0], [h0, h0, h1, h1, h0], color="k", lw=0.9,
                label="searched box")
        ax.set_xlim(v0 - 0.04 * (v1 - v0), v1 + 0.04 * (v1 - v0))
        ax.set_ylim(h0 - 0.04 * (h1 - h0), h1 + 0.04 * (h1 - h0))
    ax.set_xlabel("V_cas [kt]")
    ax.set_ylabel("altitude [ft]")
    ax.set_title(f"Evaluated flight points (n = {int(fin.sum())}; "
                 f"{d.not_simulated} outside Π not simulated)", fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    ax.grid(True, lw=0.3, alpha=0.6)


def _parallel_panel(fig: Any, ax: Any, d: SearchData, v: np.ndarray, sense: str,
                    short: str) -> None:
    """Parallel coordinates of the most critical :data:`TOP_FRACTION` of the evaluations
    (the worst in blue), each axis over the range the evaluations covered."""
    plt = _pyplot()
    cols = [(c, lab) for c, lab in PARALLEL_COLUMNS if c in d.parallel]
    top = top_fraction(v, sense)
    tied = False
    if cols and top.size:
        lo = np.array([np.nanmin(d.parallel[c]) for c, _ in cols])
        hi = np.array([np.nanmax(d.parallel[c]) for c, _ in cols])
        M = np.column_stack([d.parallel[c] for c, _ in cols])
        Z = (M - lo) / np.where(hi > lo, hi - lo, 1.0)
        xs = np.arange(len(cols))
        import matplotlib.colors as mcolors

        lo_v, hi_v = float(np.nanmin(v[top])), float(np.nanmax(v[top]))
        tied = hi_v <= lo_v  # e.g. every line a missed identification (the penalty)
        norm = mcolors.Normalize(lo_v, hi_v if not tied else lo_v + 1.0)
        cm = _cmap(sense)
        for i in top[::-1]:  # the worst drawn last
            ax.plot(xs, Z[i], color=cm(norm(v[i])), lw=1.0, alpha=0.75)
        ax.plot(xs, Z[top[0]], color="k", lw=4.0)
        ax.plot(xs, Z[top[0]], color=_WORST, lw=2.4)
        for j in xs:
            ax.axvline(j, color="0.4", lw=0.6)
            ax.text(j, -0.04, _fmt(lo[j]), ha="center", va="top", fontsize=7)
            ax.text(j, 1.04, _fmt(hi[j]), ha="center", va="bottom", fontsize=7)
        ax.set_xticks(xs, [lab for _, lab in cols], fontsize=7)
        ax.tick_params(axis="x", pad=14)
        ax.set_yticks([])
        ax.set_ylim(-0.12, 1.12)
        ax.set_xlim(-0.3, len(cols) - 0.7)
        if not tied:
            sm = plt.cm.ScalarMappable(norm=norm, cmap=cm)
            fig.colorbar(sm, ax=ax, shrink=0.9).set_label(f"{short} [{d.unit}]", fontsize=8)
    ax.set_title(f"Parallel coordinates of the most critical {100 * TOP_FRACTION:g} % of the "
                 f"evaluations ({top.size} of {int(np.isfinite(v).sum())}; blue: the worst, "
                 + (f"{v[top[0]]:.4g}" if top.size else "none")
                 + (f"; every line at {v[top[0]]:.4g}" if top.size and tied else "")
                 + ")\neach axis spans the "
                 "range the evaluations covered (bottom: min, top: max)", fontsize=9)


def search_figure(name: str, d: SearchData, threshold: float | None,
                  path: str | Path) -> Path:
    """The search figure of criterion ``name`` (``d``: its entry of :func:`search_data`);
    ``threshold``: the campaign's J_th (marked on the colour bar of J_f and J_d)."""
    plt = _pyplot()
    sense = d.sense
    short = "ϑ_det" if d.kind == "detection_time" else name
    v = np.asarray(d.value, float)
    fig = plt.figure(figsize=(10.5, 10), constrained_layout=True)
    gs = fig.add_gridspec(2, 2, height_ratios=[1.15, 1.0], width_ratios=[1.15, 1.0])
    _flight_panel(fig, fig.add_subplot(gs[0, 0]), d, v, sense, short, threshold)
    sub = gs[0, 1].subgridspec(2, 1, height_ratios=[1.2, 1.0])
    worst_word = "max" if sense == "max" else "min"
    _strip(fig.add_subplot(sub[0]), d.maneuver_kind, v, sense,
           f"per manoeuvre kind (◆ {worst_word})", f"{short} [{d.unit}]", "C0")
    _strip(fig.add_subplot(sub[1]), d.wind, v, sense,
           f"per wind kind / intensity (◆ {worst_word})",
           f"{short} [{d.unit}]", "C2", seed=1)
    _parallel_panel(fig, fig.add_subplot(gs[1, :]), d, v, sense, short)
    fig.suptitle(f"Where the searches of {name} went (every search and the validation)",
                 fontsize=10)
    return _save(fig, path)


def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, with the report's font sizes (every figure of
    the report: :mod:`clearance.report.figures` draws with these too)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {"font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10, "legend.fontsize": 8}
    )
    return plt


def _save(fig: Any, path: str | Path) -> Path:
    """Save ``fig`` as a PNG at the report's resolution (110 dpi) and close it."""
    plt = _pyplot()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _plain_ticks(axis: Any, span: float = 10.0) -> None:
    """Tick labels of a log axis as plain numbers at 1, 2, 5 × 10^k (``5``, not ``5×10⁰``),
    no labels on the other minor ticks."""
    import matplotlib.ticker as mticker

    subs = (1.0, 2.0, 5.0) if span <= 100 else (1.0,)  # ``span``: max/min of the axis
    axis.set_major_locator(mticker.LogLocator(base=10.0, subs=subs))
    axis.set_major_formatter(mticker.FormatStrFormatter("%g"))
    axis.set_minor_formatter(mticker.NullFormatter())


def _cmap(sense: str) -> Any:
    """magma without its near-white end, reversed for a sup criterion: the critical values
    dark."""
    import matplotlib.colors as mcolors
    from matplotlib import colormaps

    c = colormaps["magma"](np.linspace(0.0, 0.82, 256))
    return mcolors.ListedColormap(c[::-1] if sense == "max" else c)


def _norm(v: np.ndarray) -> Any:
    """A log colour scale when the positive values span more than a factor 5, else linear."""
    import matplotlib.colors as mcolors

    fin = v[np.isfinite(v)]
    if fin.size and fin.min() > 0 and fin.max() / fin.min() > 5:
        return mcolors.LogNorm(float(fin.min()), float(fin.max()))
    return None


def _fmt(x: float) -> str:
    a = abs(x)
    if a >= 1000:
        return f"{x:.0f}"
    if a >= 10:
        return f"{x:.1f}"
    return f"{x:.3g}"
