"""In-service style OFC monitor: sub-band filtering and oscillation counting (docs/design.md §4.4).

The baseline against which the DFT bank (:mod:`clearance.fdd.dft`) is compared, written from the
published description of the A380 monitor (Goupil 2010, Control Engineering Practice 18): the
residual r [mm] is band-pass filtered into sub-bands covering the OFC band, and in each band the
successive threshold crossings of alternating sign are counted.

Filters
-------
Band b covers ``[lower_hz[b], upper_hz[b]]`` (contiguous bands, highest first, as the DFT grid).
Its filter is a digital Butterworth band-pass of prototype order ``filter_order`` (scipy's N:
band-pass order 2N, N second-order sections), designed once by
``scipy.signal.butter(N, [lo, hi], btype="band", fs=1/Ts, output="sos")``; the edges are
pre-warped, so ``|H_b| = 1/sqrt(2)`` exactly at both edges and ``|H_b| = 1`` exactly at

    centre_hz = (fs/pi) atan(sqrt(tan(pi lo/fs) tan(pi hi/fs)))

(the bilinear image of the analogue geometric centre; 7.10, 3.54, ..., 0.221 Hz for the default
octave bands).  Adjacent bands meet at -3 dB, so ``max_b |H_b(f)| >= 1/sqrt(2)`` over the whole
covered band.  Each section is evaluated per step in transposed direct form II (the form of
``scipy.signal.sosfilt``).  The filter state starts at the steady state of a constant input equal
to the first residual sample (``sosfilt_zi``), so a constant initial residual causes no
transient (the band-pass has zero DC gain).

Counting (per scenario and band)
--------------------------------
With ``A = threshold_mm[b]`` and filtered residual ``y``, the sample is an *exceedance* of sign
``s = +1`` if ``y > A``, ``s = -1`` if ``y < -A``.  A counted *crossing* is an exceedance whose
sign differs from that of the last counted crossing:

- if the last counted crossing is older than ``timeout_steps[b]`` (or there is none), the
  counter restarts: ``count = 1``;
- otherwise ``count += 1``; exceedances of the same sign as the last crossing are ignored.

``timeout_steps = ceil(timeout_factor / (lower_hz Ts))``: ``timeout_factor`` periods of the band's
low edge.  The alternating crossings of an in-band sinusoid are half a period apart (at most
``1/(2 lower_hz)``), so ``timeout_factor >= 0.5`` is required and the default 1.0 leaves a
factor 2.  The time-out is evaluated lazily at the next exceedance, which is equivalent to a
reset timer (a stale counter has no effect until an exceedance arrives).  An OFC is declared in
band b at the step where ``count`` reaches ``confirm_half_periods`` (N_conf); when several bands
confirm at the same step, the band with the largest ``|y|/A`` is reported.  A scenario stops
being monitored after its detection (first detection is recorded, as for the DFT bank).

Detection time of a sinusoid
----------------------------
A steady in-band sinusoid of filtered amplitude ``a |H_b| > A`` produces one crossing every half
period, so it is confirmed ``(N_conf - 1)/2`` periods after its first crossing, which comes within
half a period once the filter output has built up: ``t_det <= t_rise + N_conf/2`` periods.  The
default N_conf = 3 half periods (1.5 periods) matches the DFT bins, whose windows hold 1.5 periods
of the bin centre.  A sinusoid with ``a max_b |H_b(f)| < A`` is never detected in steady state.

Spikes and steps
----------------
The time-out stops *separate* events (spikes further apart than the time-out) from
accumulating, but a band-pass filter rings: one spike or step gives a decaying sequence of
alternating lobes, so it is confirmed if the N_conf-th lobe exceeds A.  For the default
(2nd-order band-pass, 1 section, octave bands, Ts = 0.01 s) the lobes of the step response are
0.448, -0.136, 0.0416, ... per mm of step (every band), so with N_conf = 3 a residual step below
``A / 0.0416`` (13.2 mm for A = 0.55 mm) never triggers; a one-sample spike is confirmed above
``A / 0.038`` (top band, 14.5 mm).  A 4th-order band-pass (``filter_order = 2``) rings much
longer (step lobes 0.222, -0.297, 0.151: a 3.6 mm step triggers), which is why the default is 1.

Cost per sample
---------------
:func:`baseline_flops_per_step`: per section 5 multiplications + 4 additions (transposed direct
form II, coefficients used as they are), per band 7 comparisons/counting operations.  Default:
6 bands x (9 + 7) = 96 per step, against the DFT bank's 8M = 48 (paper §6, M = 6).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from scipy import signal

from clearance.config import (
    build_record,
    check_keys,
    check_number,
    default_config_path,
    dict_to_toml,
    load_toml,
)
from clearance.errors import ConfigError, RangeError

__all__ = [
    "BaselineFilters",
    "BaselineParams",
    "BaselineResult",
    "BaselineState",
    "FLOPS_PER_SECTION",
    "FLOPS_PER_BAND_COUNTING",
    "band_centre_hz",
    "baseline_detect",
    "baseline_filters",
    "baseline_flops_per_step",
    "baseline_from_table",
    "baseline_init",
    "baseline_to_toml",
    "baseline_update",
    "load_baseline",
]

#: Flops of one second-order section per sample, transposed direct form II:
#: ``y = b0 x + z1`` (1 mul, 1 add); ``z1 = b1 x - a1 y + z2`` (2 mul, 2 add);
#: ``z2 = b2 x - a2 y`` (2 mul, 1 add).
FLOPS_PER_SECTION = 9
#: Comparisons/counting per band and sample (worst case): ``y > A``, ``y < -A``, sign differs
#: from the last crossing, ``n - last`` and its comparison with the time-out, counter
#: increment, ``count >= N_conf``.
FLOPS_PER_BAND_COUNTING = 7

_NEVER = np.iinfo(np.int64).min // 4  # "last crossing" of a counter that never counted


class BaselineParams(NamedTuple):
    """Tuning of the oscillation-counting monitor.

    Attributes
    ----------
    band_edges_hz : tuple of float, length n_bands + 1
        Edges of the contiguous sub-bands [Hz], strictly decreasing (highest first, as the DFT
        grid); band b is ``[band_edges_hz[b+1], band_edges_hz[b]]``.
    threshold_mm : float or tuple of float (length n_bands)
        Crossing threshold A [mm of residual], one value for all bands or one per band.
    confirm_half_periods : int
        N_conf: number of alternating crossings (half periods) that confirm an OFC (>= 1).
    timeout_factor : float
        Time-out, in periods of the band's lower edge (>= 0.5).
    filter_order : int
        Butterworth prototype order N (band-pass order 2N, N second-order sections).
    """

    band_edges_hz: tuple[float, ...] = (10.0, 5.0, 2.5, 1.25, 0.625, 0.3125, 0.15625)
    threshold_mm: float | tuple[float, ...] = 0.55
    confirm_half_periods: int = 3
    timeout_factor: float = 1.0
    filter_order: int = 1


class _BaselineScalars(NamedTuple):
    """Scalar fields of :class:`BaselineParams`, validated by :func:`build_record`."""

    confirm_half_periods: int = 3
    timeout_factor: float = 1.0
    filter_order: int = 1

    BOUNDS = {
        "confirm_half_periods": (1, 1000),
        "timeout_factor": (0.5, 1000.0),
        "filter_order": (1, 10),
    }
    INTEGERS = frozenset({"confirm_half_periods", "filter_order"})


class BaselineFilters(NamedTuple):
    """Designed monitor for a sampling period: filters, thresholds, time-outs.

    Attributes
    ----------
    sos : ndarray, shape (n_bands, n_sections, 6)
        Second-order sections ``[b0, b1, b2, 1, a1, a2]`` of each band-pass.
    zi : ndarray, shape (n_bands, n_sections, 2)
        Section states for a constant unit input (``scipy.signal.sosfilt_zi``).
    lower_hz, upper_hz : ndarray, shape (n_bands,)
        Band edges [Hz] (``|H| = 1/sqrt(2)``).
    centre_hz : ndarray, shape (n_bands,)
        Frequency of unit gain [Hz] (:func:`band_centre_hz`).
    threshold_mm : ndarray, shape (n_bands,)
        Crossing thresholds A [mm].
    timeout_steps : ndarray of int64, shape (n_bands,)
        ``ceil(timeout_factor / (lower_hz Ts))`` [samples].
    confirm_half_periods : int
        N_conf.
    ts_s : float
        Sampling period [s].
    """

    sos: np.ndarray
    zi: np.ndarray
    lower_hz: np.ndarray
    upper_hz: np.ndarray
    centre_hz: np.ndarray
    threshold_mm: np.ndarray
    timeout_steps: np.ndarray
    confirm_half_periods: int
    ts_s: float


class BaselineResult(NamedTuple):
    """Detections of the baseline monitor for B scenarios.

    Attributes
    ----------
    detected : ndarray of bool, shape (B,)
        OFC declared.
    detect_step : ndarray of int64, shape (B,)
        Time index of the confirmation (index into the residual's time axis), -1 if none.
    band : ndarray of int64, shape (B,)
        Band of the confirmation (0 = highest), -1 if none.
    band_freq_hz : ndarray, shape (B,)
        Centre (unit-gain frequency) of that band [Hz], NaN if none.
    """

    detected: np.ndarray
    detect_step: np.ndarray
    band: np.ndarray
    band_freq_hz: np.ndarray


class BaselineState(NamedTuple):
    """State of the monitors of B scenarios (arrays updated in place by :func:`baseline_update`).

    Attributes
    ----------
    z : ndarray, shape (B, n_bands, n_sections, 2)
        Transposed-direct-form-II states of the sections.
    y : ndarray, shape (B, n_bands)
        Filtered residual of the last step [mm].
    count : ndarray of int64, shape (B, n_bands)
        Alternating crossings counted since the last restart.
    last_sign : ndarray of int8, shape (B, n_bands)
        Sign of the last counted crossing (0: none yet).
    last_step : ndarray of int64, shape (B, n_bands)
        Time index of the last counted crossing (very negative: none).
    start_step : ndarray of int64, shape (B,)
        First time index at which crossings are counted (filters run before).
    detected : ndarray of bool, shape (B,)
        OFC declared.
    detect_step, band : ndarray of int64, shape (B,)
        Time index and band of the confirmation, -1 if none.
    """

    z: np.ndarray
    y: np.ndarray
    count: np.ndarray
    last_sign: np.ndarray
    last_step: np.ndarray
    start_step: np.ndarray
    detected: np.ndarray
    detect_step: np.ndarray
    band: np.ndarray


# --------------------------------------------------------------------------------------------
# design


def band_centre_hz(lower_hz: Any, upper_hz: Any, ts_s: float) -> Any:
    """Unit-gain frequency of a pre-warped digital Butterworth band-pass [Hz].

    Parameters
    ----------
    lower_hz, upper_hz : float or ndarray
        Band edges [Hz], below Nyquist ``1/(2 Ts)``.
    ts_s
        Sampling period [s].

    Returns
    -------
    float or ndarray
        ``(fs/pi) atan(sqrt(tan(pi lo Ts) tan(pi hi Ts)))`` with ``fs = 1/Ts``.
    """
    lo = np.tan(np.pi * np.asarray(lower_hz, dtype=float) * ts_s)
    hi = np.tan(np.pi * np.asarray(upper_hz, dtype=float) * ts_s)
    return np.arctan(np.sqrt(lo * hi)) / (np.pi * ts_s)


def _edges_and_thresholds(params: BaselineParams) -> tuple[np.ndarray, np.ndarray]:
    edges = np.asarray(params.band_edges_hz, dtype=float).ravel()
    if edges.size < 2 or not np.all(np.isfinite(edges)) or not np.all(edges > 0.0):
        raise RangeError(
            f"expected at least 2 finite positive edges, got {list(edges)}", key="band_edges_hz"
        )
    if not np.all(np.diff(edges) < 0.0):
        raise RangeError(
            f"edges must be strictly decreasing (highest first), got {list(edges)}",
            key="band_edges_hz",
        )
    n_bands = edges.size - 1
    thr = np.asarray(params.threshold_mm, dtype=float).ravel()
    if thr.size == 1:
        thr = np.full(n_bands, thr[0])
    if thr.size != n_bands:
        raise RangeError(
            f"expected one threshold or {n_bands} (one per band), got {thr.size}",
            key="threshold_mm",
        )
    if not np.all(np.isfinite(thr) & (thr > 0.0)):
        raise RangeError(f"thresholds must be finite and > 0, got {list(thr)}", key="threshold_mm")
    return edges, thr


def baseline_filters(params: BaselineParams, ts_s: float) -> BaselineFilters:
    """Design the band-pass filters, thresholds and time-outs for sampling period ``ts_s``.

    Parameters
    ----------
    params
        Monitor tuning.
    ts_s
        Sampling period Ts [s]; the highest edge must lie below Nyquist ``1/(2 Ts)``.

    Returns
    -------
    BaselineFilters
        ``n_bands = len(band_edges_hz) - 1`` bands, highest first.

    Raises
    ------
    RangeError
        Invalid edges, thresholds, orders, time-out or sampling period.
    """
    if not (math.isfinite(ts_s) and ts_s > 0.0):
        raise RangeError(f"ts_s must be finite and > 0, got {ts_s!r}", key="ts_s")
    edges, thr = _edges_and_thresholds(params)
    nyq = 0.5 / ts_s
    if not edges[0] < nyq:
        raise RangeError(
            f"highest edge {edges[0]!r} Hz must lie below Nyquist 1/(2 Ts) = {nyq!r} Hz",
            key="band_edges_hz",
        )
    order = params.filter_order
    if isinstance(order, bool) or int(order) != order or not 1 <= order <= 10:
        raise RangeError(f"filter_order must be an integer in [1, 10], got {order!r}",
                         key="filter_order")
    n_conf = params.confirm_half_periods
    if isinstance(n_conf, bool) or int(n_conf) != n_conf or n_conf < 1:
        raise RangeError(f"confirm_half_periods must be an integer >= 1, got {n_conf!r}",
                         key="confirm_half_periods")
    if not (math.isfinite(params.timeout_factor) and params.timeout_factor >= 0.5):
        raise RangeError(
            f"timeout_factor must be >= 0.5 (alternating crossings are half a period apart), "
            f"got {params.timeout_factor!r}",
            key="timeout_factor",
        )
    upper, lower = edges[:-1], edges[1:]
    fs = 1.0 / ts_s
    sos = np.stack(
        [
            signal.butter(int(order), [lo, hi], btype="band", fs=fs, output="sos")
            for lo, hi in zip(lower, upper)
        ]
    )
    zi = np.stack([signal.sosfilt_zi(s) for s in sos])
    timeout = np.ceil(params.timeout_factor / (lower * ts_s) - 1e-9).astype(np.int64)
    return BaselineFilters(
        sos=sos,
        zi=zi,
        lower_hz=lower.copy(),
        upper_hz=upper.copy(),
        centre_hz=np.asarray(band_centre_hz(lower, upper, ts_s), dtype=float),
        threshold_mm=thr,
        timeout_steps=timeout,
        confirm_half_periods=int(n_conf),
        ts_s=float(ts_s),
    )


def baseline_flops_per_step(params: BaselineParams) -> int:
    """Arithmetic operations per sample of one scenario's monitor.

    ``n_bands * (filter_order * FLOPS_PER_SECTION + FLOPS_PER_BAND_COUNTING)``: each band has
    ``filter_order`` second-order sections of 5 multiplications and 4 additions (transposed
    direct form II, no use made of zero or unit coefficients) and 7 comparisons/counting
    operations (worst case, see :data:`FLOPS_PER_BAND_COUNTING`).  Default: 6 x 16 = 96,
    versus 8M = 48 for the DFT bank of M = 6 bins (paper §6).

    Parameters
    ----------
    params
        Monitor tuning (edges and filter order are used).

    Returns
    -------
    int
        Operations per sample.
    """
    n_bands = len(params.band_edges_hz) - 1
    return int(n_bands * (int(params.filter_order) * FLOPS_PER_SECTION + FLOPS_PER_BAND_COUNTING))


# --------------------------------------------------------------------------------------------
# counting logic (shared by the batch and the per-step evaluations)


def _count_step(
    st: BaselineState,
    y: np.ndarray,
    rows: np.ndarray,
    n: int,
    filt: BaselineFilters,
) -> np.ndarray:
    """Count the crossings of filtered samples ``y`` (len(rows), n_bands) at time index n.

    Updates ``st`` in place for the scenarios ``rows`` (active ones); returns the rows that
    confirm an OFC at this step.
    """
    thr = filt.threshold_mm
    s = np.zeros(y.shape, dtype=np.int8)
    s[y > thr] = 1
    s[y < -thr] = -1
    cand = s != 0
    if not cand.any():
        return rows[:0]
    last_sign = st.last_sign[rows]
    last_step = st.last_step[rows]
    count = st.count[rows]
    fresh = cand & (n - last_step > filt.timeout_steps)
    alt = cand & ~fresh & (s != last_sign)
    count[fresh] = 1
    count[alt] += 1
    ev = fresh | alt
    last_sign[ev] = s[ev]
    last_step[ev] = n
    st.count[rows] = count
    st.last_sign[rows] = last_sign
    st.last_step[rows] = last_step
    fire = ev & (count >= filt.confirm_half_periods)
    hit = fire.any(axis=1)
    if not hit.any():
        return rows[:0]
    ratio = np.where(fire[hit], np.abs(y[hit]) / thr, -np.inf)
    done = rows[hit]
    st.detected[done] = True
    st.detect_step[done] = n
    st.band[done] = np.argmax(ratio, axis=1)
    return done


def _empty_state(b: int, filt: BaselineFilters, start_step: Any) -> BaselineState:
    nb, ns = filt.sos.shape[:2]
    start = np.zeros(b, dtype=np.int64) if start_step is None else np.broadcast_to(
        np.asarray(start_step, dtype=np.int64), (b,)
    ).copy()
    return BaselineState(
        z=np.zeros((b, nb, ns, 2)),
        y=np.zeros((b, nb)),
        count=np.zeros((b, nb), dtype=np.int64),
        last_sign=np.zeros((b, nb), dtype=np.int8),
        last_step=np.full((b, nb), _NEVER, dtype=np.int64),
        start_step=start,
        detected=np.zeros(b, dtype=bool),
        detect_step=np.full(b, -1, dtype=np.int64),
        band=np.full(b, -1, dtype=np.int64),
    )


# --------------------------------------------------------------------------------------------
# per-step evaluation


def baseline_init(
    n_batch: int,
    filt: BaselineFilters,
    r0: Any = None,
    start_step: Any = None,
) -> BaselineState:
    """Monitors of ``n_batch`` scenarios, before their first sample.

    Parameters
    ----------
    n_batch
        Number of scenarios B.
    filt
        Designed monitor (:func:`baseline_filters`).
    r0 : float or array_like, shape (B,), optional
        First residual sample [mm]: the filters start at the steady state of this constant
        (no transient).  Default 0 (zero state).
    start_step : int or array_like of int, shape (B,), optional
        First time index at which crossings are counted (default 0).

    Returns
    -------
    BaselineState
    """
    st = _empty_state(int(n_batch), filt, start_step)
    if r0 is not None:
        r0 = np.broadcast_to(np.asarray(r0, dtype=float), (int(n_batch),))
        st.z[...] = r0[:, None, None, None] * filt.zi[None]
    return st


def baseline_update(
    st: BaselineState, r: Any, step_index: int, filt: BaselineFilters
) -> np.ndarray:
    """Advance the monitors by one residual sample, in place.

    The filters of every scenario are updated (second-order-section cascade, transposed direct
    form II); crossings are counted for scenarios with ``step_index >= start_step`` that have
    not yet confirmed an OFC.

    Parameters
    ----------
    st
        State from :func:`baseline_init`.
    r : float or array_like, shape (B,)
        Residual samples r_n [mm].
    step_index
        Time index n (recorded as ``detect_step``).
    filt
        Designed monitor.

    Returns
    -------
    ndarray of bool, shape (B,)
        Scenarios that confirm an OFC at this step.
    """
    b = st.detected.shape[0]
    x = np.broadcast_to(np.asarray(r, dtype=float)[..., None], (b, filt.sos.shape[0])).copy()
    for k in range(filt.sos.shape[1]):
        c = filt.sos[:, k, :]  # (n_bands, 6)
        z1, z2 = st.z[:, :, k, 0], st.z[:, :, k, 1]
        y = c[:, 0] * x + z1
        st.z[:, :, k, 0] = c[:, 1] * x - c[:, 4] * y + z2
        st.z[:, :, k, 1] = c[:, 2] * x - c[:, 5] * y
        x = y
    st.y[...] = x
    newly = np.zeros(b, dtype=bool)
    rows = np.flatnonzero(~st.detected & (st.start_step <= step_index))
    if rows.size:
        newly[_count_step(st, x[rows], rows, int(step_index), filt)] = True
    return newly


# --------------------------------------------------------------------------------------------
# batch evaluation


def _result(st: BaselineState, filt: BaselineFilters) -> BaselineResult:
    freq = np.full(st.band.shape, np.nan)
    ok = st.band >= 0
    freq[ok] = filt.centre_hz[st.band[ok]]
    return BaselineResult(
        detected=st.detected.copy(),
        detect_step=st.detect_step.copy(),
        band=st.band.copy(),
        band_freq_hz=freq,
    )


def baseline_detect(
    r: np.ndarray,
    ts_s: float,
    params: BaselineParams,
    start_step: Any = None,
    *,
    max_chunk_elements: int = 2**22,
) -> BaselineResult:
    """Run the monitor over residual histories (offline, vectorised over the batch).

    The filters run over the whole history (``scipy.signal.sosfilt`` along time, starting at
    the steady state of ``r[:, 0]``); crossings are counted from ``start_step`` on.  Same
    result as :func:`baseline_update` step by step (to round-off of the filters).

    Parameters
    ----------
    r : array_like, shape (B, T) or (T,)
        Residual histories r_n [mm], sampled at ``ts_s``.
    ts_s
        Sampling period [s].
    params
        Monitor tuning.
    start_step : int or array_like of int, shape (B,), optional
        First time index at which crossings are counted (default 0), e.g. to skip the
        initial transient of a simulation.
    max_chunk_elements
        Scenarios are processed in chunks of at most this many filtered samples
        (rows x T x n_bands), to bound memory.

    Returns
    -------
    BaselineResult
        Arrays of shape (B,); a 1-D ``r`` is one scenario (B = 1).
    """
    r = np.atleast_2d(np.asarray(r, dtype=float))
    if r.ndim != 2:
        raise ValueError(f"r must have shape (B, T), got {r.shape}")
    filt = baseline_filters(params, ts_s)
    b, t = r.shape
    nb = filt.sos.shape[0]
    st = _empty_state(b, filt, start_step)
    if t == 0 or b == 0:
        return _result(st, filt)
    chunk = max(1, int(max_chunk_elements) // max(1, t * nb))
    for c0 in range(0, b, chunk):
        rows_all = np.arange(c0, min(b, c0 + chunk))
        rc = r[rows_all]
        y = np.empty((rows_all.size, t, nb))
        for k in range(nb):
            zi = filt.zi[k][:, None, :] * rc[None, :, 0, None]  # (n_sections, rows, 2)
            y[:, :, k] = signal.sosfilt(filt.sos[k], rc, axis=-1, zi=zi)[0]
        exceed = np.abs(y) > filt.threshold_mm
        exceed &= (np.arange(t)[None, :] >= st.start_step[rows_all, None])[:, :, None]
        steps = np.flatnonzero(exceed.any(axis=(0, 2)))
        for n in steps:
            live = ~st.detected[rows_all] & exceed[:, n].any(axis=1)
            if not live.any():
                if st.detected[rows_all].all():
                    break
                continue
            idx = np.flatnonzero(live)
            _count_step(st, y[idx, n], rows_all[idx], int(n), filt)
    return _result(st, filt)


# --------------------------------------------------------------------------------------------
# configuration


def _number_list(
    value: Any, *, key: str, source: str | None, lo: float, hi: float, min_len: int = 1
) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) < min_len:
        raise ConfigError(
            f"expected a list of at least {min_len} numbers, got {value!r}", source=source, key=key
        )
    return tuple(
        check_number(v, key=f"{key}[{i}]", source=source, lo=lo, hi=hi)
        for i, v in enumerate(value)
    )


def baseline_from_table(
    table: Mapping[str, Any], *, source: str | None = None, prefix: str = "baseline."
) -> BaselineParams:
    """Build and validate a :class:`BaselineParams` from the ``[baseline]`` TOML table.

    ``band_edges_hz`` and ``threshold_mm`` are required; the scalar keys default to the
    :class:`BaselineParams` defaults.

    Raises
    ------
    ConfigError, UnknownKeyError, MissingKeyError, RangeError
        Unknown key (with a "did you mean" suggestion), missing key, wrong type or out-of-range
        value, naming ``source`` and the dotted key.
    """
    fields = BaselineParams._fields
    check_keys(table, fields, required=("band_edges_hz", "threshold_mm"), source=source,
               prefix=prefix)
    ekey = f"{prefix}band_edges_hz"
    edges = _number_list(table["band_edges_hz"], key=ekey, source=source, lo=1e-6, hi=1e6,
                         min_len=2)
    if not all(a > b for a, b in zip(edges, edges[1:])):
        raise RangeError(f"edges must be strictly decreasing (highest first), got {list(edges)}",
                         source=source, key=ekey)
    tkey = f"{prefix}threshold_mm"
    thr_raw = table["threshold_mm"]
    thr: float | tuple[float, ...]
    if isinstance(thr_raw, (list, tuple)):
        thr = _number_list(thr_raw, key=tkey, source=source, lo=1e-12, hi=1e6)
        if len(thr) != len(edges) - 1:
            raise RangeError(
                f"expected {len(edges) - 1} thresholds (one per band), got {len(thr)}",
                source=source, key=tkey,
            )
    else:
        thr = check_number(thr_raw, key=tkey, source=source, lo=1e-12, hi=1e6)
    scal = build_record(
        _BaselineScalars,
        {k: v for k, v in table.items() if k in _BaselineScalars._fields},
        source=source,
        prefix=prefix,
    )
    return BaselineParams(band_edges_hz=edges, threshold_mm=thr, **scal._asdict())


def load_baseline(path: str | Path | None = None) -> BaselineParams:
    """Read the baseline monitor tuning (default: the shipped ``configs/baseline.toml``).

    The file must contain exactly one table, ``[baseline]``.
    """
    path = Path(path) if path is not None else default_config_path("baseline.toml")
    doc = load_toml(path)
    check_keys(doc, ("baseline",), required=("baseline",), source=str(path))
    if not isinstance(doc["baseline"], dict):
        raise ConfigError("expected a table", source=str(path), key="baseline")
    return baseline_from_table(doc["baseline"], source=str(path))


def baseline_to_toml(
    p: BaselineParams, header: str = "Baseline OFC monitor (written by clearance)"
) -> str:
    """TOML text of ``p`` (table ``[baseline]``); ``load`` of it gives ``p`` back."""

    def floats(v: float | Sequence[float]) -> float | list[float]:
        return [float(x) for x in v] if isinstance(v, (list, tuple)) else float(v)

    table = {
        "band_edges_hz": floats(p.band_edges_hz),
        "threshold_mm": floats(p.threshold_mm),
        "confirm_half_periods": int(p.confirm_half_periods),
        "timeout_factor": float(p.timeout_factor),
        "filter_order": int(p.filter_order),
    }
    return dict_to_toml({"baseline": table}, header=header)
