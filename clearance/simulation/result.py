"""Results of a batch simulation: per-scenario summaries (arrays) plus optional histories.

Following python-control, a result is a data object: arrays with a leading batch axis,
named views (:meth:`SimulationResult.summary`), and plotting that lives in
:mod:`clearance.plot` and is only called from here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import numpy as np


@dataclasses.dataclass(frozen=True)
class TimeHistory:
    """Time histories of one scenario, every array of shape (T,) unless stated.

    t_s : sample times; stick : pilot stick; u_mm : rod command of the control law (what the
    monitor sees); u_eff_mm : effective command inside the loop (with the OFC); x_mm : rod
    position; y_mm : measured rod position; fault_mm : OFC signal f(t); r_mm : residual;
    theta : Narendra evaluation signal; abs_y : (T, M) DFT magnitudes |Y(ω_ℓ)| of the bank
    (0 before the bank starts); k_lpv : detector gain k(ρ2); v_tas_ms, alpha_rad, q_rad_s,
    pitch_rad, h_m, nz : aircraft states; ug_ms, wg_ms : gusts.
    """

    t_s: np.ndarray
    stick: np.ndarray
    u_mm: np.ndarray
    u_eff_mm: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    fault_mm: np.ndarray
    r_mm: np.ndarray
    theta: np.ndarray
    abs_y: np.ndarray
    k_lpv: np.ndarray
    v_tas_ms: np.ndarray
    alpha_rad: np.ndarray
    q_rad_s: np.ndarray
    pitch_rad: np.ndarray
    h_m: np.ndarray
    nz: np.ndarray
    ug_ms: np.ndarray
    wg_ms: np.ndarray


#: Per-scenario summary arrays of :class:`SimulationResult` (name -> meaning).
SUMMARY_FIELDS = {
    "alarm": "decision i = 1 at some step (eq. 14)",
    "t_detect_s": "first time θ ≥ J_th (eq. 17); NaN without alarm",
    "identified": "the DFT bank identified an oscillation (c = 1)",
    "t_identify_s": "identification time t_id; NaN when not identified",
    "id_bin": "index of the identified frequency bin; -1 when not identified",
    "frequency_hz": "frequency of the identified bin; NaN when not identified",
    "max_theta": "max of θ over the whole run",
    "max_theta_window": "max of θ over [t_f, t_f + t_detec] (eq. 16); NaN without a fault",
    "t_fault_s": "fault onset t_f; NaN without a fault",
    "t_detec_s": "three periods of the OFC, 6π/ω; NaN without a fault",
    "theta_det": "(t_id − t_f)/t_detec (eq. 21); NaN without a fault, +inf when missed "
                 "(negative for a false identification: see false_identification)",
    "diverged": "a state became NaN/inf (the scenario's other outputs are void)",
    "diverged_step": "first step with a non-finite state; -1 if none",
    "false_identification": "identified before the fault onset (t_id < t_f) or without a "
                            "fault: a violation, the OFC itself is then not identified",
    "frequency_correct": "identified after t_f in a bin containing the true OFC frequency "
                         "(edges of the eq. 19 grid; on an edge either bin); False otherwise",
    "frequency_offset": "relative distance of the true OFC frequency outside the identified "
                        "bin, |f - f_e|/f_e to its nearer edge f_e (0 inside the bin); NaN "
                        "when not identified after t_f or without a fault",
}


@dataclasses.dataclass(frozen=True)
class SimulationResult:
    """Per-scenario summaries of a batch, arrays of shape (B,); see :data:`SUMMARY_FIELDS`.

    Attributes
    ----------
    threshold : the decision threshold J_th used.
    grid_hz : (M,) centre frequencies of the DFT bank; grid_threshold_mm : (M,) thresholds
        J_th,freq = A_id·(N/2)·J_n.
    duration_s : (B,) run lengths; ts_s : sample time.
    fault_frequency_hz : (B,) true OFC frequencies (NaN without a fault); grid_lower_hz,
        grid_upper_hz : (M,) bin edges of the eq. 19 grid.  When not given they are derived
        from ``t_detec_s = 3/f`` and ``grid_hz = 0.75 upper`` (eq. 19).
    histories : scenario index -> :class:`TimeHistory`, for the scenarios asked for.
    residuals : (B, T+1) residual r of every scenario when ``record_residuals`` was asked
        (zero after a scenario's end), else None.
    residuals_id : (B, T+1) identification residual r_id (the DFT bank's input: r without the
        saturation gate) of every scenario, with ``residuals``; else None.
    rod_measured : (B, T+1) measured rod position y (the residual generator's input, sensor
        noise included) of every scenario when ``record_rod`` was asked, else None.
    """

    alarm: np.ndarray
    t_detect_s: np.ndarray
    identified: np.ndarray
    t_identify_s: np.ndarray
    id_bin: np.ndarray
    frequency_hz: np.ndarray
    max_theta: np.ndarray
    max_theta_window: np.ndarray
    t_fault_s: np.ndarray
    t_detec_s: np.ndarray
    theta_det: np.ndarray
    diverged: np.ndarray
    diverged_step: np.ndarray
    threshold: float
    grid_hz: np.ndarray
    grid_threshold_mm: np.ndarray
    duration_s: np.ndarray
    ts_s: float
    histories: dict[int, TimeHistory] = dataclasses.field(default_factory=dict)
    residuals: np.ndarray | None = None
    residuals_id: np.ndarray | None = None
    rod_measured: np.ndarray | None = None
    fault_frequency_hz: np.ndarray | None = None
    grid_lower_hz: np.ndarray | None = None
    grid_upper_hz: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.alarm.shape[0])

    def __len__(self) -> int:
        return self.size

    @property
    def false_identification(self) -> np.ndarray:
        """(B,) bool: identified before the fault onset, or identified without a fault."""
        ident = np.asarray(self.identified, bool)
        t_f = np.asarray(self.t_fault_s, float)
        with np.errstate(invalid="ignore"):
            early = np.isfinite(t_f) & (np.asarray(self.t_identify_s, float) < t_f)
        return ident & (early | ~np.isfinite(t_f))

    def true_bins(self) -> tuple[np.ndarray, np.ndarray]:
        """Bins containing the true OFC frequency, ``(lo, hi)`` of
        :func:`clearance.fdd.dft.bin_of_frequency` (-1: no fault or outside the grid)."""
        from clearance.fdd.dft import bin_of_frequency

        lower, upper, f = self._edges_and_frequency()
        edges = _Edges(lower, upper, np.asarray(self.grid_hz, float))
        return bin_of_frequency(edges, f)

    def _edges_and_frequency(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The bins' lower and upper edges (M,) and the true OFC frequency (B,): as given,
        else from ``grid_hz = 0.75 upper`` (eq. 19) and ``t_detec_s = 3/f``."""
        lower = self.grid_lower_hz
        upper = self.grid_upper_hz
        if lower is None or upper is None:
            upper = np.asarray(self.grid_hz, float) / 0.75
            lower = 0.5 * upper
        f = self.fault_frequency_hz
        if f is None:
            with np.errstate(divide="ignore", invalid="ignore"):
                f = 3.0 / np.asarray(self.t_detec_s, float)
        return np.asarray(lower, float), np.asarray(upper, float), np.asarray(f, float)

    @property
    def frequency_correct(self) -> np.ndarray:
        """(B,) bool: identified after t_f in a bin that contains the true frequency."""
        lo, hi = self.true_bins()
        b = np.asarray(self.id_bin)
        ok = np.asarray(self.identified, bool) & ~self.false_identification
        return ok & (lo >= 0) & ((b == lo) | (b == hi))

    @property
    def frequency_offset(self) -> np.ndarray:
        """(B,) float: how far the true OFC frequency f lies outside the identified bin
        [a_l, b_l] (edges of the eq. 19 grid), relative to the nearer edge:
        ``max(0, f/b_l - 1, 1 - f/a_l)``; 0 inside the bin, NaN when the OFC was not identified
        after t_f (missed, a false identification) or without a fault.

        ``frequency_correct`` is ``frequency_offset <= GATE_MARGIN`` (2 %, the edges'
        margin of :func:`clearance.fdd.dft.bin_of_frequency`) for frequencies inside the grid;
        a campaign's ``[frequency_error] edge_tolerance`` compares it with its own tolerance.
        """
        lower, upper, f = self._edges_and_frequency()
        b = np.asarray(self.id_bin, np.int64)
        ok = (np.asarray(self.identified, bool) & ~self.false_identification & (b >= 0)
              & np.isfinite(f))
        bi = np.where(ok, b, 0)
        a_l = lower[bi]
        b_l = upper[bi]
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.maximum(0.0, np.maximum(f / b_l - 1.0, 1.0 - f / a_l))
        return np.where(ok, off, np.nan)

    def summary(self, i: int = 0) -> dict[str, Any]:
        """JSON-ready summary of scenario ``i`` (times ``None`` when the event did not happen).

        ``normalized_detection_time`` is ϑ of eq. (21): ``None`` without a fault; when the
        OFC was not identified it is the lower bound (t_end − t_f)/t_detec and
        ``identification_missed`` is true -- a missed identification is a violation.
        """

        def num(v: float) -> float | None:
            v = float(v)
            return None if not math.isfinite(v) else v

        has_fault = bool(np.isfinite(self.t_fault_s[i]))
        false_id = bool(self.false_identification[i])
        # a false identification stops the bank before the fault: the OFC is not identified
        missed = has_fault and (not bool(self.identified[i]) or false_id)
        if not has_fault:
            ntd = None
        elif missed:
            ntd = (float(self.duration_s[i]) - float(self.t_fault_s[i])) / float(
                self.t_detec_s[i]
            )
        else:
            ntd = float(self.theta_det[i])  # unrounded: a replay must match bit for bit
        div = bool(self.diverged[i])
        return {
            "alarm": bool(self.alarm[i]),
            "t_detect_s": num(self.t_detect_s[i]),
            "identified": bool(self.identified[i]),
            "t_identify_s": num(self.t_identify_s[i]),
            "frequency_hz": num(self.frequency_hz[i]),
            "max_theta": num(self.max_theta[i]),
            "threshold": float(self.threshold),
            "normalized_detection_time": ntd,
            "identification_missed": missed,
            "false_identification": false_id,
            "frequency_correct": bool(self.frequency_correct[i]) if has_fault else None,
            "frequency_offset": num(self.frequency_offset[i]),
            "t_fault_s": num(self.t_fault_s[i]),
            "t_detec_s": num(self.t_detec_s[i]),
            "max_theta_window": num(self.max_theta_window[i]),
            "diverged": div,
            "diverged_at_s": float(self.diverged_step[i]) * self.ts_s if div else None,
        }

    def plot(self, i: int = 0, path: str | None = None, title: str | None = None):
        """Fig. 2/3-style plot of scenario ``i`` (needs its history); see clearance.plot."""
        from clearance.plot import plot_history

        if i not in self.histories:
            from clearance.errors import SimulationError

            raise SimulationError(f"no time history recorded for scenario {i}; "
                           f"simulate with history=[{i}]")
        return plot_history(self, i, path=path, title=title)


class _Edges(NamedTuple):
    """The bin edges that :func:`clearance.fdd.dft.bin_of_frequency` reads."""

    lower_hz: np.ndarray
    upper_hz: np.ndarray
    freq_hz: np.ndarray
