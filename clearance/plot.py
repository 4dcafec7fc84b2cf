"""Plots of simulation results (matplotlib, Agg backend; the numerics never import this)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_history(result: Any, i: int = 0, path: str | None = None,
                 title: str | None = None):
    """Figure in the style of the paper's Fig. 2 (fault free) and Fig. 3 (OFC).

    Panels, over time: rod command u (and the effective command with the OFC) and measured
    rod position y; residual r; evaluation signal θ with the threshold J_th; DFT magnitudes
    |Y(ω_ℓ)| divided by their thresholds J_th,freq (identification when one crosses 1).
    The fault onset t_f, detection time t_d and identification time t_id are marked.

    Returns the matplotlib Figure (saved to ``path`` when given).
    """
    plt = _pyplot()
    h = result.histories[i]
    s = result.summary(i)
    t = h.t_s
    fig, axes = plt.subplots(4, 1, figsize=(9, 9.5), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.plot(t, h.u_mm, lw=1.0, label="u (command)")
    if not np.allclose(h.u_eff_mm, h.u_mm):
        ax.plot(t, h.u_eff_mm, lw=0.6, alpha=0.6, label="u + f (inside the loop)")
    ax.plot(t, h.y_mm, lw=0.8, label="y (measured)")
    ax.set_ylabel("rod position [mm]")
    ax.legend(loc="best", fontsize=8)
    ax = axes[1]
    ax.plot(t, h.r_mm, lw=0.8, color="C3")
    ax.set_ylabel("residual r [mm]")
    ax = axes[2]
    ax.plot(t, h.theta, lw=1.0, color="C2", label="θ")
    ax.axhline(result.threshold, color="k", ls="--", lw=1.0, label=f"J_th = {result.threshold:g}")
    ax.set_ylabel("evaluation θ")
    ax.legend(loc="best", fontsize=8)
    ax = axes[3]
    ratio = h.abs_y / result.grid_threshold_mm[None, :]
    for m, f in enumerate(result.grid_hz):
        ax.plot(t, ratio[:, m], lw=0.9, label=f"{f:g} Hz")
    ax.axhline(1.0, color="k", ls="--", lw=1.0, label="J_th,freq")
    ax.set_ylabel("|Y(ω)| / J_th,freq")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper left", fontsize=7, ncol=4)
    marks = [("t_f", s["t_fault_s"], "C7"), ("t_d", s["t_detect_s"], "C1"),
             ("t_id", s["t_identify_s"], "C4")]
    for k, (name, tm, color) in enumerate(marks):
        if tm is None or not math.isfinite(tm):
            continue
        for a in axes:
            a.axvline(tm, color=color, lw=0.9, ls=":")
        axes[0].annotate(name, (tm, 1.0), xycoords=("data", "axes fraction"),
                         xytext=(3, -11 - 11 * k), textcoords="offset points", color=color,
                         fontsize=9)
    for a in axes:
        a.grid(True, lw=0.3, alpha=0.6)
    if title is None:
        if s["t_fault_s"] is None:
            title = "Fault-free scenario" + (" — false alarm" if s["alarm"] else " — no alarm")
        else:
            parts = [f"t_f = {s['t_fault_s']:.2f} s"]
            if s["t_detect_s"] is not None:
                parts.append(f"t_d − t_f = {s['t_detect_s'] - s['t_fault_s']:.2f} s")
            if s["t_identify_s"] is not None:
                parts.append(f"t_id − t_d = {s['t_identify_s'] - s['t_detect_s']:.2f} s")
                parts.append(f"t_id − t_f = {s['t_identify_s'] - s['t_fault_s']:.2f} s "
                             f"({s['frequency_hz']:g} Hz bin)")
            else:
                parts.append("not identified")
            title = "OFC: " + ", ".join(parts)
    fig.suptitle(title, fontsize=10)
    if path is not None:
        from pathlib import Path

        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig
