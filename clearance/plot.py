"""Plots of simulation results (matplotlib, Agg backend; the numerics never import this).

:func:`history_marks` computes what a Fig. 2/3-style plot marks (the threshold line, the
criterion's window, the deadline t_f + t_detec, the θ sample that *is* the criterion, the
event times) from a time history and its summary, without drawing; :func:`plot_history`
draws it.  Tests check the marks, not pixels.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["CRITERION_KINDS", "history_marks", "plot_history"]

#: What a time-history plot can be drawn for: the criterion whose worst case it shows.
CRITERION_KINDS = ("false_alarm", "detection", "detection_time", "frequency_error")

#: Colours of the marks (shared by every panel).
_COLORS = {"t_f": "C7", "t_d": "C1", "t_id": "C4", "deadline": "C3"}


def _finite(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def history_marks(t_s: np.ndarray, theta: np.ndarray, abs_y: np.ndarray | None,
                  summary: Mapping[str, Any], threshold: float,
                  criterion: str | None = None) -> dict[str, Any]:
    """What a Fig. 2/3-style plot of one run marks, computed from its history.

    Parameters
    ----------
    t_s, theta : ndarray, shape (T,)
        Sample times [s] and the evaluation signal θ (eq. 13).
    abs_y : ndarray, shape (T, M), or None
        DFT magnitudes |Y(ω_ℓ)| of the bank (eq. 18); 0 before the bank starts.
    summary : mapping
        :meth:`clearance.simulation.result.SimulationResult.summary` of the run
        (``t_fault_s``, ``t_detect_s``, ``t_identify_s``, ``t_detec_s``, ``frequency_hz``,
        ``frequency_correct``, ``normalized_detection_time``).
    threshold : float
        The J_th the plot draws (a report passes the campaign's, with which the run was made).
    criterion : str, optional
        One of :data:`CRITERION_KINDS`; None: ``detection`` for a run with an OFC, else
        ``false_alarm``.

    Returns
    -------
    dict
        ``threshold``; ``criterion``; ``events`` (list of (name, t [s]) for t_f, t_d, t_id,
        finite ones only); ``window`` ((t0, t1) [s] of the criterion's window: J_d's
        [t_f, t_f + t_detec] of eq. 16, ϑ_det's [t_f, t_f + t_detec] of eq. 21; None for
        J_f) and ``window_label``; ``deadline`` (t_f + t_detec [s] or None); ``point``
        (``t``, ``theta``, ``label``: the θ sample that is the criterion's value -- J_f:
        the max over the run (eq. 15), J_d: the max inside the window (eq. 16); None for
        ϑ_det, whose value is t_id); ``dft_panel`` (False for a fault-free run the bank never
        ran on: no detection, every |Y| zero); ``identified_hz``, ``true_hz`` (3/t_detec),
        ``frequency_correct``.
    """
    t = np.asarray(t_s, float)
    th = np.asarray(theta, float)
    t_f = _finite(summary.get("t_fault_s"))
    t_d = _finite(summary.get("t_detect_s"))
    t_id = _finite(summary.get("t_identify_s"))
    t_detec = _finite(summary.get("t_detec_s"))
    if criterion is None:
        criterion = "detection" if t_f is not None else "false_alarm"
    if criterion not in CRITERION_KINDS:
        raise ValueError(f"criterion {criterion!r}: expected one of {', '.join(CRITERION_KINDS)}")
    events = [(n, v) for n, v in (("t_f", t_f), ("t_d", t_d), ("t_id", t_id)) if v is not None]
    window = deadline = point = None
    label = ""
    if t_f is not None and t_detec is not None:
        deadline = t_f + t_detec
        window = (t_f, deadline)
        label = ("J_d window [t_f, t_f + t_detec]" if criterion == "detection"
                 else "ϑ_det ≤ 1 window [t_f, t_f + t_detec]")
    ok = np.isfinite(th)
    if criterion == "false_alarm" and ok.any():
        k = int(np.argmax(np.where(ok, th, -np.inf)))
        point = {"t": float(t[k]), "theta": float(th[k]), "label": f"J_f: max θ = {th[k]:.4g}"}
    elif criterion == "detection" and window is not None:
        ts = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        inside = ok & (t >= window[0] - 0.5 * ts) & (t <= window[1] + 0.5 * ts)
        if inside.any():
            k = int(np.argmax(np.where(inside, th, -np.inf)))
            point = {"t": float(t[k]), "theta": float(th[k]),
                     "label": f"J_d: max θ in the window = {th[k]:.4g}"}
    bank_ran = abs_y is not None and bool(np.any(np.asarray(abs_y, float) > 0.0))
    dft = bank_ran or t_f is not None or t_d is not None
    true_hz = 3.0 / t_detec if t_detec else None
    return {"threshold": float(threshold), "criterion": criterion, "events": events,
            "window": window, "window_label": label, "deadline": deadline, "point": point,
            "dft_panel": bool(dft), "identified_hz": _finite(summary.get("frequency_hz")),
            "true_hz": true_hz, "frequency_correct": summary.get("frequency_correct")}


def _label_levels(xs: list[float], widths: list[float], lo: float, hi: float,
                  gap: float = 0.01) -> list[int]:
    """A row for each label starting at data positions ``xs`` (sorted) and ``widths`` wide
    (fractions of the axis width): two labels that would overlap never share a row."""
    span = (hi - lo) or 1.0
    ends: list[float] = []  # where the last label of each row ends
    out = []
    for x, w in zip(xs, widths):
        f = (x - lo) / span
        for row, end in enumerate(ends):
            if f >= end + gap:
                ends[row] = f + w
                out.append(row)
                break
        else:
            ends.append(f + w)
            out.append(len(ends) - 1)
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_history(result: Any, i: int = 0, path: str | None = None,
                 title: str | None = None, *, threshold: float | None = None,
                 criterion: str | None = None):
    """Figure in the style of the paper's Fig. 2 (fault free) and Fig. 3 (OFC).

    Panels, over time: rod command u (and the effective command with the OFC) and measured
    rod position y; residual r; evaluation signal θ with the threshold J_th; DFT magnitudes
    |Y(ω_ℓ)| divided by their thresholds J_th,freq (identification when one crosses 1; left
    out for a fault-free run the bank never ran on).  The fault onset t_f, detection time t_d,
    identification time t_id and the deadline t_f + t_detec are marked, labelled in rows that
    do not overlap; the criterion's window is shaded and the θ sample that is its value
    marked (:func:`history_marks`).

    ``threshold`` (default: the run's ``result.threshold``) is the J_th drawn; ``criterion``
    one of :data:`CRITERION_KINDS` (default from the run: ``detection`` with an OFC, else
    ``false_alarm``).  Returns the matplotlib Figure (saved to ``path`` when given).
    """
    plt = _pyplot()
    h = result.histories[i]
    s = result.summary(i)
    thr = float(result.threshold if threshold is None else threshold)
    mk = history_marks(h.t_s, h.theta, h.abs_y, s, thr, criterion)
    n_pan = 4 if mk["dft_panel"] else 3
    fig, axes = plt.subplots(n_pan, 1, figsize=(9, 2.4 * n_pan + 0.6), sharex=True,
                             constrained_layout=True)
    _rod_and_residual_panels(axes[0], axes[1], h)
    _theta_panel(axes[2], h, thr, mk)
    if mk["dft_panel"]:
        _dft_panel(axes[3], h, result, mk)
    axes[-1].set_xlabel("time [s]")
    _event_lines(fig, axes, mk)
    for a in axes:
        a.grid(True, lw=0.3, alpha=0.6)
    fig.suptitle(_history_title(s) if title is None else title, fontsize=10)
    fig.marks = mk  # what was drawn (tests and callers read it)
    if path is not None:
        from pathlib import Path

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig


def _rod_and_residual_panels(ax, ax_r, h: Any) -> None:
    """Panels 1-2 of :func:`plot_history`: u (and u + f), y; the residual r."""
    t = h.t_s
    ax.plot(t, h.u_mm, lw=1.0, label="u (command)")
    if not np.allclose(h.u_eff_mm, h.u_mm):
        ax.plot(t, h.u_eff_mm, lw=0.6, alpha=0.6, label="u + f (inside the loop)")
    ax.plot(t, h.y_mm, lw=0.8, label="y (measured)")
    ax.set_ylabel("rod position [mm]")
    ax.legend(loc="best", fontsize=8)
    ax_r.plot(t, h.r_mm, lw=0.8, color="C3")
    ax_r.set_ylabel("residual r [mm]")


def _theta_panel(ax, h: Any, thr: float, mk: dict) -> None:
    """Panel 3 of :func:`plot_history`: θ, J_th and the criterion's sample."""
    ax.plot(h.t_s, h.theta, lw=1.0, color="C2", label="θ")
    ax.axhline(thr, color="k", ls="--", lw=1.0, label=f"J_th = {thr:.4g}")
    p = mk["point"]
    if p is not None:
        ax.plot([p["t"]], [p["theta"]], "o", ms=7, mfc="none", mew=1.8, color="C3",
                label=p["label"] + f" at t = {p['t']:.2f} s")
    ax.set_ylabel("evaluation θ")
    top = max(thr, float(np.nanmax(h.theta)) if np.isfinite(h.theta).any() else thr)
    ax.set_ylim(min(0.0, float(np.nanmin(h.theta))) - 0.03 * top, 1.45 * top)  # legend room
    ax.legend(loc="upper left", fontsize=8)


def _dft_panel(ax, h: Any, result: Any, mk: dict) -> None:
    """Panel 4 of :func:`plot_history`: |Y(ω_ℓ)| / J_th,freq of every bin, the bin named."""
    ratio = h.abs_y / result.grid_threshold_mm[None, :]
    for m, f in enumerate(result.grid_hz):
        ax.plot(h.t_s, ratio[:, m], lw=0.9, label=f"{f:g} Hz")
    ax.axhline(1.0, color="k", ls="--", lw=1.0, label="J_th,freq")
    ax.set_ylabel("|Y(ω)| / J_th,freq")
    top = float(np.nanmax(ratio)) if np.isfinite(ratio).any() else 1.0
    ax.set_ylim(-0.05 * max(1.0, top), 1.4 * max(1.0, top))  # a free row for the legend
    ax.legend(loc="upper left", fontsize=7, ncol=len(result.grid_hz) + 1,
              columnspacing=1.0, handlelength=1.5)
    if mk["identified_hz"] is not None:
        ok = mk["frequency_correct"]
        ax.set_title(
            f"identified: {mk['identified_hz']:g} Hz bin"
            + (f"; true OFC frequency {mk['true_hz']:g} Hz: "
               + ("the right bin" if ok else "WRONG bin") if mk["true_hz"] else ""),
            fontsize=9, loc="right")
    elif mk["true_hz"] is not None:
        ax.set_title(f"not identified (true OFC frequency {mk['true_hz']:g} Hz)",
                     fontsize=9, loc="right")


def _event_lines(fig, axes, mk: dict) -> None:
    """The criterion's window, the event lines (t_f, t_d, t_id, the deadline) on every panel
    and their labels on the top panel, in rows that do not overlap."""
    if mk["window"] is not None:
        for a in axes:
            a.axvspan(*mk["window"], color="C1", alpha=0.10, lw=0,
                      label=mk["window_label"] if a is axes[2] else None)
    lines = [(n, v, _COLORS[n]) for n, v in mk["events"]]
    if mk["deadline"] is not None:
        lines.append(("t_f + t_detec", mk["deadline"], _COLORS["deadline"]))
    for _name, tm, color in lines:
        for a in axes:
            a.axvline(tm, color=color, lw=1.0, ls="-." if _name == "t_f + t_detec" else ":")
    if mk["window"] is not None:
        axes[2].legend(loc="upper left", fontsize=8)  # with the window's entry
    lo, hi = axes[0].get_xlim()
    lines.sort(key=lambda m: m[1])
    texts = [f"{name} = {tm:.2f} s" for name, tm, _c in lines]
    width_pt = fig.get_figwidth() * 72.0 * 0.85  # the axes' width, about
    widths = [(len(tx) * 0.55 * 8 + 4) / width_pt for tx in texts]
    rows = _label_levels([m[1] for m in lines], widths, lo, hi)
    for (_n, tm, color), tx, row in zip(lines, texts, rows):
        axes[0].annotate(tx, (tm, 1.0), xycoords=("data", "axes fraction"),
                         xytext=(2, 3 + 11 * row), textcoords="offset points", color=color,
                         fontsize=8, va="bottom")
    mk["label_rows"] = dict(zip(texts, rows))


def _history_title(s: dict) -> str:
    """The default title of :func:`plot_history` from the run's summary."""
    if s["t_fault_s"] is None:
        return "Fault-free scenario" + (" — false alarm" if s["alarm"] else " — no alarm")
    parts = [f"t_f = {s['t_fault_s']:.2f} s"]
    if s["t_detect_s"] is not None:
        parts.append(f"t_d − t_f = {s['t_detect_s'] - s['t_fault_s']:.2f} s")
    if s["t_identify_s"] is not None:
        parts.append(f"t_id − t_d = {s['t_identify_s'] - s['t_detect_s']:.2f} s")
        parts.append(f"t_id − t_f = {s['t_identify_s'] - s['t_fault_s']:.2f} s "
                     f"({s['frequency_hz']:g} Hz bin)")
    else:
        parts.append("not identified")
    return "OFC: " + ", ".join(parts)
