"""The in-service oscillation-counting monitor through the same clearance (docs/design.md §4.4),
computed by the campaign layer and stored in the results file (``baseline`` group of
:mod:`clearance.io.layout`; the report only reads it).

A campaign with a ``[baseline]`` table (``points``, ``config``, ``amplitudes``; see
:class:`BaselineConfig`) runs it at the end of its run (:func:`run_baseline`; a tuning
campaign for its final design's verification clearance), and :func:`store_baseline` adds it
to an existing file; :func:`read_baseline` reads the stored record.

The baseline (:mod:`clearance.fdd.baseline`: sub-band filtering, alternating threshold
crossings, a confirmation count, a time-out) runs on the same LPV residual r as the DFT bank,
so both methods are compared on the same scenarios:

1. **Scenarios.**  For each criterion of the campaign (J_f, J_d, ϑ_det per fault case), the
   points its searches and its Monte Carlo validation evaluated (``evaluations`` of every
   stage, feasible and simulated rows, repeated points once) are mapped back to scenarios
   through the criterion's search space -- rebuilt from the campaign, plant and FDD texts
   stored in the results file -- and simulated again with every noise seed of the criterion
   and ``record_residuals=True``.  At most ``points`` points per criterion: the
   ``points // 2`` most critical ones for the DFT monitor, and an evenly spaced selection
   (in the order of criticality) of the others.  The DFT monitor's values are recomputed from
   the same runs; they reproduce the stored ones (``replay_max_diff``).
2. **False alarms** (the J_f scenarios, fault free): the baseline's margin is the largest
   filtered-residual peak over its crossing threshold, max over scenarios, bands and time of
   ``|y_b(t)|/A_b`` (below 1: no crossing at all), and its alarms are the scenarios where it
   confirmed an OFC.
3. **Missed detections** (the J_d scenarios): the baseline detects an OFC when it confirms it
   within [t_f, t_f + t_detec]; crossings are counted from t_f on (alarms before the fault
   are the J_f scenarios' business).  The DFT monitor misses when max θ over the window stays
   below J_th.
4. **Detection times** (the ϑ_det scenarios of each fault case): the baseline's
   (t_conf − t_f)/t_detec, worst over the points and noise seeds, against the DFT monitor's
   (t_id − t_f)/t_detec on the same runs and the campaign's worst case.
5. **Smallest detectable amplitude**, at the stored worst-case scenario of each ϑ_det case
   (its point and noise seed): the smallest OFC amplitude that each method detects (DFT:
   identified, baseline: confirmed) within t_detec of the onset.  A scan of 25 amplitudes
   (a/16 .. 4a, a the case's amplitude, geometric) brackets the amplitude above which every
   scanned amplitude is detected; a bisection of 8 steps refines it.
6. **Cost per step**: the DFT bank's 8M flops (paper §6, M bins) against
   :func:`clearance.fdd.baseline.baseline_flops_per_step`.

The worst cases of the baseline are taken over scenarios that the searches chose for the DFT
monitor: they are lower bounds of the baseline's own worst cases (no search was run for it).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from clearance.campaign.spec import campaign_from_texts
from clearance.io import layout

__all__ = ["METHOD_TEXT", "baseline_clearance", "read_baseline", "run_baseline",
           "select_points", "store_baseline", "write_baseline"]

METHOD_TEXT = (
    "The in-service monitor (sub-band Butterworth band-pass filters, alternating threshold "
    "crossings, a confirmation count, a time-out; configs/baseline.toml) runs on the same "
    "LPV residual as the DFT bank.  The points that the campaign's searches and Monte Carlo "
    "validation evaluated for each criterion (at most {points} per criterion: the most "
    "critical half for the DFT monitor and an evenly spaced selection of the others) were "
    "simulated again from the stored campaign, plant and FDD texts with every noise seed and "
    "the residuals recorded; both monitors were evaluated on these same runs.  Baseline "
    "false-alarm margin: max over the fault-free scenarios, bands and time of |y_b|/A_b "
    "(< 1: no threshold crossing).  Detection: confirmation within [t_f, t_f + t_detec], "
    "crossings counted from t_f.  Smallest detectable amplitude: at the stored worst-case "
    "scenario of each ϑ_det case, a scan of 25 amplitudes (a/16 to 4a) and an 8-step "
    "bisection.  The baseline's worst cases are taken over scenarios chosen for the DFT "
    "monitor, so they are lower bounds of its own worst cases (no search was run for it)."
)


def _say_nothing(_msg: str) -> None:
    pass


# ------------------------------------------------------------------------------ points


def select_points(rows_list: list[np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``n`` distinct simulated points of a criterion's stages, most critical first.

    Returns ``(X (k, n_var), stored values (k,))``: the ``n // 2`` points of smallest
    objective and an evenly spaced selection of the others (in order of objective).
    """
    parts = [r[(r["feasible"] == 1) & (r["simulated"] == 1)] for r in rows_list if r is not None]
    parts = [p for p in parts if len(p)]
    if not parts:
        return np.zeros((0, 0)), np.zeros(0)
    rows = np.concatenate(parts)
    order = np.argsort(rows["objective"], kind="stable")
    rows = rows[order]
    _, first = np.unique(
        np.ascontiguousarray(rows["x"])
        .view(np.dtype((np.void, rows["x"].dtype.itemsize * rows["x"].shape[1])))
        .ravel(),
        return_index=True,
    )
    rows = rows[np.sort(first)]
    if len(rows) > n:
        top = n // 2
        rest = np.arange(top, len(rows))
        pick = np.unique(np.round(np.linspace(0, rest.size - 1, n - top)).astype(int))
        rows = np.concatenate([rows[:top], rows[rest[pick]]])
    return np.asarray(rows["x"], float), np.asarray(rows["value"], float)


# ------------------------------------------------------------------------------ monitors


def _band_peaks(
    r: np.ndarray, filt: Any, start: np.ndarray, end: np.ndarray, chunk_elements: int = 2**22
) -> np.ndarray:
    """max over bands and steps start..end (inclusive) of |y_b|/A_b per scenario (B,)."""
    from scipy import signal

    b, t = r.shape
    nb = filt.sos.shape[0]
    out = np.zeros(b)
    idx = np.arange(t)[None, :]
    chunk = max(1, int(chunk_elements) // max(1, t))
    for c0 in range(0, b, chunk):
        rc = r[c0 : c0 + chunk]
        mask = (idx >= start[c0 : c0 + chunk, None]) & (idx <= end[c0 : c0 + chunk, None])
        for k in range(nb):
            zi = filt.zi[k][:, None, :] * rc[None, :, 0, None]
            y = signal.sosfilt(filt.sos[k], rc, axis=-1, zi=zi)[0]
            peak = np.max(np.where(mask, np.abs(y), 0.0), axis=1) / filt.threshold_mm[k]
            out[c0 : c0 + chunk] = np.maximum(out[c0 : c0 + chunk], peak)
    return out


def _simulate(batch: Any, plant: Any, fdd: Any) -> Any:
    from clearance.simulation.engine import simulate

    return simulate(batch.whole_runs(), plant, fdd, record_residuals=True)


def _steps(batch: Any, ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run length, onset step and window length (steps) per scenario."""
    from clearance.simulation.engine import onset_steps, step_counts

    n = step_counts(batch.duration_s, ts)
    nf = onset_steps(batch, ts)
    f = np.asarray(batch.fault.frequency_hz, float)
    win = np.ceil(3.0 / np.maximum(f, 1e-12) / ts - 1e-9).astype(np.int64)
    return n, nf, win


def _criterion_runs(
    c: Any, X: np.ndarray, plant: Any, fdd: Any, params: Any
) -> dict[str, np.ndarray]:
    """Simulate the points X with every noise seed; both monitors' per-run outputs."""
    from clearance.fdd.baseline import baseline_detect, baseline_filters

    batch = c.batch(X)
    res = _simulate(batch, plant, fdd)
    ts = float(fdd.ts_s)
    n, nf, win = _steps(batch, ts)
    faulty = c.space.faulty
    start = np.minimum(nf, n) if faulty else np.zeros(batch.size, np.int64)
    det = baseline_detect(res.residuals, ts, params, start_step=start)
    div = np.asarray(res.diverged, bool)
    ok = det.detected & (det.detect_step <= n) & ~div  # a diverged run's outputs are void
    out = {
        "diverged": div,
        "values": c.scenario_values(res),
        "baseline_detected": ok,
        "baseline_step": np.where(ok, det.detect_step, -1),
        "baseline_band_hz": np.where(ok, det.band_freq_hz, np.nan),
        "n_f": nf,
        "n": n,
        "win": win,
        "max_theta": np.asarray(res.max_theta, float),
        "max_theta_window": np.asarray(res.max_theta_window, float),
        "t_identify_s": np.asarray(res.t_identify_s, float),
        "t_fault_s": np.asarray(res.t_fault_s, float),
        "t_detec_s": np.asarray(res.t_detec_s, float),
        "identified": np.asarray(res.identified, bool),
    }
    if not faulty:
        filt = baseline_filters(params, ts)
        out["baseline_peak"] = _band_peaks(res.residuals, filt, start, n)
    elif c.kind == "detection":
        filt = baseline_filters(params, ts)
        out["baseline_peak"] = _band_peaks(res.residuals, filt, start, np.minimum(nf + win, n))
    return out


# ------------------------------------------------------------------------------ amplitudes


def _detects(res: Any, batch: Any, det: Any, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """(DFT identified within t_detec, baseline confirmed within t_detec) per scenario."""
    n, nf, win = _steps(batch, ts)
    div = np.asarray(res.diverged, bool)  # a diverged run detects nothing, on either side
    dft = (np.asarray(res.identified, bool) & (np.asarray(res.theta_det, float) <= 1.0 + 1e-12)
           & ~div)
    bl = (
        ~div
        & det.detected
        & (det.detect_step >= nf)
        & (det.detect_step - nf <= win)
        & (det.detect_step <= n)
    )
    return dft, bl


def smallest_amplitudes(
    cases: list[dict[str, Any]], plant: Any, params: Any, scan: int = 25, steps: int = 8
) -> list[dict[str, Any]]:
    """Smallest detectable OFC amplitude of both methods at each case's worst scenario.

    ``cases``: dicts with ``batch`` (one scenario, its noise seed set), ``fdd`` and
    ``amplitude_mm``.  Returns per case ``dft_mm``, ``baseline_mm`` (None: not detected up to
    the largest scanned amplitude), ``dft_bound`` / ``baseline_bound`` (``"="``, ``"<="`` when
    even the smallest scanned amplitude is detected, ``">"`` when none is), and the scan.
    """
    from clearance.fdd.baseline import baseline_detect
    from clearance.simulation.scenario import FAULT_BOUNDS

    out = []
    amax = FAULT_BOUNDS["amplitude_mm"][1]
    for case in cases:
        b1, fdd, a0 = case["batch"], case["fdd"], float(case["amplitude_mm"])
        ts = float(fdd.ts_s)
        grid = np.minimum(a0 * 2.0 ** (np.arange(scan) / 4.0 - 4.0), amax)

        def run(amps: np.ndarray, b1=b1, fdd=fdd, ts=ts):
            b = b1.take(np.zeros(amps.size, np.int64))
            b = dataclasses.replace(b, fault=b.fault._replace(amplitude_mm=np.asarray(amps, float)))
            res = _simulate(b, plant, fdd)
            n, nf, _ = _steps(b, ts)
            det = baseline_detect(res.residuals, ts, params, start_step=np.minimum(nf, n))
            return (*_detects(res, b, det, ts), np.asarray(res.diverged, bool))

        dft, bl, diverged = run(grid)
        entry: dict[str, Any] = {
            "scan_mm": grid.tolist(),
            "scan_dft": dft.tolist(),
            "scan_baseline": bl.tolist(),
            "scan_diverged": diverged.tolist(),
        }
        brackets = []
        for name, ok in (("dft", dft), ("baseline", bl)):
            if diverged.all():  # nothing to say about either method: every run diverged
                brackets.append((name, None, None))
                entry[f"{name}_mm"], entry[f"{name}_bound"] = None, "diverged"
                continue
            if not ok[-1]:
                brackets.append((name, None, None))
                entry[f"{name}_mm"], entry[f"{name}_bound"] = None, ">"
                continue
            k = len(ok) - 1
            while k > 0 and ok[k - 1]:
                k -= 1
            if k == 0:
                brackets.append((name, None, None))
                entry[f"{name}_mm"], entry[f"{name}_bound"] = float(grid[0]), "<="
                continue
            brackets.append((name, float(grid[k - 1]), float(grid[k])))
        live = [(nm, lo, hi) for nm, lo, hi in brackets if lo is not None]
        for _ in range(steps if live else 0):
            mids = np.array([0.5 * (lo + hi) for _, lo, hi in live])
            d, b, _div = run(mids)
            nxt = []
            for j, (nm, lo, hi) in enumerate(live):
                hit = d[j] if nm == "dft" else b[j]
                nxt.append((nm, lo, mids[j]) if hit else (nm, mids[j], hi))
            live = nxt
        for nm, _lo, hi in live:
            entry[f"{nm}_mm"], entry[f"{nm}_bound"] = float(hi), "="
        out.append(entry)
    return out


# ------------------------------------------------------------------------------ main


def _f(v: Any) -> float | None:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _header(params: Any, points: int, m: int) -> dict[str, Any]:
    """The record of :func:`baseline_clearance` before any criterion: the method, the
    baseline's parameters and the cost per step of both monitors (``m`` DFT bins)."""
    from clearance.fdd.baseline import baseline_flops_per_step, baseline_to_toml

    return {
        "method": METHOD_TEXT.format(points=points),
        "points_per_criterion": int(points),
        "params": {
            "band_edges_hz": [float(x) for x in params.band_edges_hz],
            "threshold_mm": (
                float(params.threshold_mm)
                if np.ndim(params.threshold_mm) == 0
                else [float(x) for x in params.threshold_mm]
            ),
            "confirm_half_periods": int(params.confirm_half_periods),
            "timeout_factor": float(params.timeout_factor),
            "filter_order": int(params.filter_order),
        },
        "params_toml": baseline_to_toml(params),
        "flops": {
            "dft_bins": m,
            "dft": 8 * m,
            "baseline": int(baseline_flops_per_step(params)),
            "baseline_bands": len(params.band_edges_hz) - 1,
        },
        "false_alarm": None,
        "detection": None,
        "cases": [],
        "replay_max_diff": 0.0,
        "notes": [],
    }


def _false_alarm_record(c: Any, runs: Mapping[str, np.ndarray], live: np.ndarray,
                        common: dict[str, Any], X: np.ndarray, thr: float) -> dict[str, Any]:
    """Both monitors on the fault-free (J_f) runs: DFT alarms at ``thr``, the baseline's
    largest crossing margin and alarms."""
    peak = np.where(live, runs["baseline_peak"], -np.inf)
    i = int(np.argmax(peak))
    S = len(c.noise_seeds)
    return dict(
        common,
        dft_max_theta=_f(np.max(runs["max_theta"][live])) if live.any() else None,
        dft_threshold=thr,
        dft_alarms=int(np.sum(live & (runs["values"] >= thr))),
        baseline_margin=_f(peak[i]) if live.any() else None,
        baseline_alarms=int(np.sum(live & runs["baseline_detected"])),
        baseline_margin_point=X[i // S].tolist(),
        baseline_margin_noise_seed=int(c.seeds_of(X[i // S])[0, i % S]),
    )


def _detection_record(runs: Mapping[str, np.ndarray], live: np.ndarray,
                      common: dict[str, Any], thr: float) -> dict[str, Any]:
    """Both monitors on the J_d runs: DFT misses at ``thr``, baseline confirmations within
    the detection window."""
    bl_ok = runs["baseline_detected"] & (runs["baseline_step"] - runs["n_f"] <= runs["win"])
    return dict(
        common,
        dft_min_window_theta=_f(np.min(runs["values"][live])) if live.any() else None,
        dft_threshold=thr,
        dft_missed=int(np.sum(live & (runs["values"] < thr))),
        baseline_missed=int(np.sum(live & ~bl_ok)),
        baseline_min_margin=(_f(np.min(runs["baseline_peak"][live])) if live.any()
                             else None),
    )


def _case_record(cc: Any, runs: Mapping[str, np.ndarray], live: np.ndarray,
                 common: dict[str, Any], fdd: Any, ga: Mapping[str, Any]) -> dict[str, Any]:
    """Both monitors' detection times on the runs of a ϑ_det case (``ga``: the criterion's
    stored attributes)."""
    td = runs["t_detec_s"]
    bl_theta = np.where(
        runs["baseline_detected"],
        (runs["baseline_step"] - runs["n_f"]) * float(fdd.ts_s) / td,
        np.inf,
    )
    bl_theta = np.where(live, bl_theta, -np.inf)
    k = int(np.argmax(bl_theta))
    kd = int(np.argmax(np.where(live, runs["values"], -np.inf)))
    case = cc.case
    return dict(
        common,
        case=case.name,
        type=case.kind,
        frequency_hz=float(case.frequency_hz[0]),
        amplitude_mm=float(case.amplitude_mm[0]),
        t_detec_s=float(td[0]),
        dft_theta_det_campaign=_f(ga.get("value")),
        dft_theta_det=_f(runs["values"][kd]) if live.any() else None,
        dft_missed=int(np.sum(live & ~runs["identified"])),
        baseline_theta_det=_f(bl_theta[k]),
        baseline_t_minus_tf_s=(_f(bl_theta[k] * td[k])),
        baseline_missed=int(np.sum(live & ~runs["baseline_detected"])),
        baseline_late=int(np.sum(live & (bl_theta > 1.0))),
        baseline_band_hz=_f(runs["baseline_band_hz"][k]),
        dft_min_amplitude_mm=None,
        baseline_min_amplitude_mm=None,
    )


def baseline_clearance(
    rf: Any,
    *,
    params: Any = None,
    points: int = 256,
    amplitudes: bool = True,
    say: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Both monitors on the scenarios of a campaign results file (see the module docstring).

    Parameters
    ----------
    rf
        An open campaign results file (:func:`clearance.io.storage.open_results`); partial
        files too (criteria without evaluations are left out); or a
        :class:`clearance.io.view.SubTree` of a tuning file's verification clearance.
    params
        Baseline tuning (default :func:`clearance.fdd.baseline.load_baseline`).
    points
        Points per criterion re-simulated (× its noise seeds).
    amplitudes
        Also the smallest detectable amplitudes (a few small batches per case).

    Returns
    -------
    dict
        JSON-ready: ``params``, ``params_toml``, ``flops``, ``false_alarm``, ``detection``,
        ``cases`` (per ϑ_det case), ``replay_max_diff``, ``notes``, ``method``.
    """
    from clearance.fdd.baseline import load_baseline
    from clearance.fdd.dft import dft_grid_from_params

    say = say or _say_nothing
    params = params if params is not None else load_baseline()
    camp = campaign_from_texts(rf.read_attrs("/"))
    out = _header(params, points, int(len(dft_grid_from_params(camp.fdd).freq_hz)))
    res_attrs = rf.read_attrs(layout.RESULTS) if rf.has(layout.RESULTS) else {}
    j_th = _f(res_attrs.get("threshold"))
    amp_cases = []
    for cc in camp.criteria:
        picked = _criterion_points(rf, cc, points, out["notes"])
        if picked is None:
            continue
        X, stored, ga = picked
        c = cc.criterion
        fdd = camp.fdd._replace(threshold=float(ga.get("threshold_used", camp.fdd.threshold)))
        say(f"baseline: {c.name}: {X.shape[0]} points x {len(c.noise_seeds)} noise seeds")
        runs = _criterion_runs(c, X, camp.plant, fdd, params)
        live, common = _replay_bookkeeping(out, c, runs, X, stored)
        thr = j_th if j_th is not None else float(fdd.threshold)
        if c.kind == "false_alarm":
            out["false_alarm"] = _false_alarm_record(c, runs, live, common, X, thr)
        elif c.kind == "detection":
            out["detection"] = _detection_record(runs, live, common, thr)
        else:
            entry = _case_record(cc, runs, live, common, fdd, ga)
            out["cases"].append(entry)
            w = _complete_worst(rf, c.name)
            if amplitudes and w is not None:
                amp_cases.append((entry, _amplitude_case(cc.stage_criterion(str(w["stage"])),
                                                         w, camp.fdd)))
    if amp_cases:
        say(f"baseline: smallest detectable amplitudes of {len(amp_cases)} cases")
        _add_amplitudes(amp_cases, camp.plant, params)
    json.dumps(out)  # JSON-ready, or fail here rather than in the writer
    return out


def _criterion_points(rf: Any, cc: Any, points: int, notes: list[str]
                      ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]] | None:
    """The points of criterion ``cc`` to re-simulate (:func:`select_points` over its stored
    search and validation stages), their stored values and the criterion's attributes; None
    with a line in ``notes`` when the file has none or its space does not match the text."""
    from clearance.search.stage import stage_rows

    c = cc.criterion
    g = layout.criterion_group(c.name)
    if not rf.has(g):
        notes.append(f"{c.name}: no evaluations in the file (stage missing)")
        return None
    ga = rf.read_attrs(g)
    if list(ga.get("variables", [])) != list(c.space.names) or [
        int(s) for s in ga.get("noise_seeds", [])
    ] != [int(s) for s in c.noise_seeds]:
        notes.append(
            f"{c.name}: the stored search space does not match the stored "
            "campaign text; left out"
        )
        return None
    # the stages whose stored values are the criterion's own (a search without sensor noise,
    # sensor_noise = false, stores the noise-free values of its candidates: left out)
    stages = ([s.name for s in cc.searches if s.sensor_noise]
              + (["validation"] if cc.validation else []))
    rows = [stage_rows(rf, f"{g}/{s}") if rf.has(f"{g}/{s}") else None for s in stages]
    X, stored = select_points(rows, points)
    if X.shape[0] == 0:
        notes.append(f"{c.name}: no simulated point in the file yet")
        return None
    return X, stored, ga


def _replay_bookkeeping(out: dict[str, Any], c: Any, runs: Mapping[str, np.ndarray],
                        X: np.ndarray, stored: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """The replay check (the DFT monitor's recomputed values against the stored ones) and
    the diverged runs of a criterion, into ``out``; returns (the live runs, the counts every
    record of the criterion holds).

    Diverged runs (their outputs are void) are counted apart and left out of both monitors'
    alarms, misses and worst values; with every run diverged there is none.
    """
    n_pts, S = X.shape[0], len(c.noise_seeds)
    red = c.reduce(runs["values"].reshape(n_pts, S))[0]
    diff = float(np.max(np.abs(red - stored))) if n_pts else 0.0
    out["replay_max_diff"] = max(out["replay_max_diff"], diff)
    div = runs["diverged"]
    n_div = int(np.sum(div))
    if n_div:
        out["notes"].append(f"{c.name}: {n_div} of {n_pts * S} runs DIVERGED; they are "
                            "left out of both monitors' counts and worst values")
    out["diverged"] = int(out.get("diverged", 0)) + n_div
    return ~div, {"n_points": int(n_pts), "n_scenarios": int(n_pts * S), "diverged": n_div}


def _complete_worst(rf: Any, name: str) -> dict[str, Any] | None:
    """The attributes of criterion ``name``'s stored worst case when it is complete."""
    wg = layout.worst_group(name)
    w = rf.read_attrs(wg) if rf.has(wg) else {}
    return w if w.get("status") == "complete" else None


def _amplitude_case(c: Any, w: Mapping[str, Any], fdd: Any) -> dict[str, Any]:
    """The amplitude scan's case of a ϑ_det criterion: its stored worst scenario (point and
    noise seed), amplitude and FDD at the worst case's threshold."""
    b1 = c.batch(np.asarray(w["x"], float)[None, :], [[int(w["noise_seed"])]])
    return {"batch": b1, "amplitude_mm": float(w["amplitude_mm"]),
            "fdd": fdd._replace(threshold=float(w["threshold"]))}


def _add_amplitudes(amp_cases: list[tuple[dict[str, Any], dict[str, Any]]], plant: Any,
                    params: Any) -> None:
    """The smallest detectable amplitudes (:func:`smallest_amplitudes`) into each case's
    record."""
    amps = smallest_amplitudes([a for _, a in amp_cases], plant, params)
    for (entry, _), a in zip(amp_cases, amps):
        entry["dft_min_amplitude_mm"] = a["dft_mm"]
        entry["dft_min_amplitude_bound"] = a["dft_bound"]
        entry["baseline_min_amplitude_mm"] = a["baseline_mm"]
        entry["baseline_min_amplitude_bound"] = a["baseline_bound"]
        entry["amplitude_scan"] = {k: a[k] for k in ("scan_mm", "scan_dft", "scan_baseline")}


# ------------------------------------------------------------------------------ campaign


def write_baseline(rf: Any, record: Mapping[str, Any], prefix: str = "") -> None:
    """Store a :func:`baseline_clearance` record in the ``baseline`` group of the clearance
    at ``prefix`` (the file's root clearance, or a tuning verification's group)."""
    from clearance.config import jsonable

    g = layout.baseline_group(prefix)
    rf.write_attrs(g, {"status": "partial"})
    rf.write_attrs(g, {"json": json.dumps(jsonable(dict(record))),
                       "points": int(record["points_per_criterion"]), "status": "complete"})
    rf.flush()


def read_baseline(rf: Any) -> dict[str, Any] | None:
    """The stored baseline record of a clearance (a results file or a
    :class:`clearance.io.view.SubTree` of one), or None when none is stored (complete)."""
    g = layout.baseline_group()
    if not rf.has(g):
        return None
    a = rf.read_attrs(g)
    if a.get("status") != "complete" or "json" not in a:
        return None
    return json.loads(a["json"])


def run_baseline(rf: Any, settings: Any, say: Callable[[str], None],
                 prefix: str = "") -> dict[str, Any]:
    """Compute the baseline comparison of the clearance at ``prefix`` of the open results
    file ``rf`` with the campaign's ``[baseline]`` settings
    (:class:`clearance.campaign.spec.BaselineConfig`) and store it (kept as it is when
    a complete one is stored: a resumed run does not repeat it)."""
    from clearance.fdd.baseline import load_baseline
    from clearance.io.view import SubTree

    view = SubTree(rf, prefix, merged_root=True) if prefix else rf
    done = read_baseline(view)
    if done is not None:
        return done
    say(f"baseline comparison: {settings.points} points per criterion")
    params = settings.params if settings.params is not None else load_baseline(settings.config)
    record = baseline_clearance(view, params=params, points=settings.points,
                                amplitudes=settings.amplitudes, say=say)
    write_baseline(rf, record, prefix)
    return record


def store_baseline(path: Any, *, points: int = 256, config: Any = None,
                   amplitudes: bool = True, say: Callable[[str], None] | None = None
                   ) -> dict[str, Any]:
    """Compute the baseline comparison of an existing results file (finished or not; of a
    tuning file, of its final design's verification) and store it there, replacing a stored
    one.  The file is opened for writing (its lock taken)."""
    from clearance.errors import StorageError
    from clearance.fdd.baseline import load_baseline
    from clearance.io.storage import open_results
    from clearance.io.view import SubTree

    say = say or _say_nothing
    with open_results(path, "a", allow_incomplete=True) as rf:
        prefix = ""
        if layout.is_tuning_root(rf.read_attrs("/")):
            its = [i for i in _iterations(rf) if rf.has(layout.verification_group(i))]
            if not its:
                raise StorageError(f"{path}: the tuning file holds no verification clearance "
                                   "yet")
            prefix = layout.verification_group(its[-1])
        view = SubTree(rf, prefix, merged_root=True) if prefix else rf
        record = baseline_clearance(view, params=load_baseline(config), points=points,
                                    amplitudes=amplitudes, say=say)
        write_baseline(rf, record, prefix)
    return record


def _iterations(rf: Any) -> list[int]:
    """The tuning iterations stored in a tuning results file, in order."""
    if not rf.has(layout.ITERATIONS):
        return []
    return sorted(int(i) for i in rf.list(layout.ITERATIONS) if str(i).isdigit())
