"""Packing of a prepared batch into the kernel's arrays, compilation and the call."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from clearance._jit import jitted
from clearance.simulation import kernel as K
from clearance.simulation.maneuvers import FaultBatch, ManeuverBatch

_LOCK = threading.Lock()


def compiled_kernel(fastmath: bool = False):
    """The compiled :func:`clearance.simulation.kernel.run_blocks` (compiled once per process)."""
    with _LOCK:
        return jitted(K.run_blocks, fastmath=fastmath, parallel=True, top=True)


def pack(batch, plant, fdd, S, hist_idx, open_loop: bool):
    """Per-scenario arrays in the kernel's structure-of-arrays layout."""
    B = batch.size
    man: ManeuverBatch = batch.maneuver
    fault: FaultBatch = batch.fault
    tp = S.tp
    rows = {
        "v0": S.v0, "alpha0": S.alpha0, "theta0": tp.theta_rad, "h0": tp.h_m,
        "x0": S.x0, "de_trim": tp.de_rad, "thrust_trim": tp.thrust_n, "vcas_trim": tp.vcas_ms,
        "qbar_trim": tp.qbar_pa, "mass": batch.mass_kg, "xcg": batch.xcg_frac_mac,
        "m_est": S.m_est, "xcg_est": S.xcg_est, "err_vcas_kt": batch.err_vcas_kt,
        "err_h_ft": batch.err_altitude_ft, "man_start": man.start_s, "man_p1": man.p1,
        "man_p2": man.p2, "man_p3": man.p3, "f_amp": fault.amplitude_mm,
        "f_freq": fault.frequency_hz, "f_phase": fault.phase_rad, "f_offset": fault.offset_mm,
        "f_hold": fault.offset_hold, "rod_per_rad": np.full(B, S.rod_per_rad),
        "qbar_hinge0": S.qbar_hinge0, "alpha_t0": S.alpha_t0, "g_onset": S.gust_onset,
        "g_rate": S.gust_rate, "g_amp_u": S.gust_amp_u, "g_amp_w": S.gust_amp_w,
    }
    fin = np.empty((K.NFIN, B))
    for k, name in enumerate(K.FIN_ROWS):
        fin[k] = rows[name]
    slot = np.full(B, -1, np.int64)
    slot[hist_idx] = np.arange(hist_idx.size)
    irows = {"man_kind": man.kind, "f_kind": fault.kind, "n_f": S.n_f, "win": S.win_steps,
             "n_steps": S.n_steps, "hist_slot": slot}
    iin = np.empty((K.NIIN, B), np.int64)
    for k, name in enumerate(K.IIN_ROWS):
        iin[k] = irows[name]
    return fin, iin


def run_kernel(batch, plant, fdd, S, hist_idx, open_loop: bool, ol_gain: float, *,
               threads: int | None = None, block: int = 64, fastmath: bool = False,
               record_residuals: bool = False):
    """Run the compiled kernel on a prepared batch; returns engine.RawOutputs."""
    import numba

    from clearance.simulation.engine import REC_NAMES, RawOutputs

    B = batch.size
    fin, iin = pack(batch, plant, fdd, S, hist_idx, open_loop)
    fcs0 = np.ascontiguousarray(np.vstack([np.broadcast_to(a, (B,)) for a in S.fcs0]))
    dry0 = np.ascontiguousarray(np.vstack([np.broadcast_to(a, (B,)) for a in S.dry0]))
    fsch = np.ascontiguousarray(np.vstack([np.broadcast_to(a, (B,)) for a in S.fcs_sched]))
    dryc = np.ascontiguousarray(np.vstack([np.broadcast_to(a, (B,)) for a in S.dry_c]))
    g = S.grid
    H, M, T = hist_idx.size, len(g.freq_hz), S.T
    # no (batch x time) or even (time) arrays unless histories are asked for
    rec = np.zeros((H, len(REC_NAMES), T + 1)) if H else np.zeros((1, len(REC_NAMES), 1))
    rec_y = np.zeros((H, M, T + 1)) if H else np.zeros((1, M, 1))
    rres = np.zeros((B, T + 1)) if record_residuals else np.zeros((1, 1))
    fout = np.zeros((len(K.FOUT_ROWS), B))
    iout = np.zeros((len(K.IOUT_ROWS), B), np.int64)
    fn = compiled_kernel(fastmath)
    old = numba.get_num_threads()
    if threads is not None:
        numba.set_num_threads(int(threads))
    try:
        fn(plant.aircraft, plant.actuator, plant.lpv, S.rc, S.nc, float(fdd.alpha),
           float(fdd.threshold), float(plant.sensor.rod_noise_std_mm),
           float(plant.sensor.rod_quantization_mm), float(S.ts), bool(open_loop),
           float(ol_gain), fin, iin, fcs0, fsch, dry0, dryc,
           np.ascontiguousarray(batch.maneuver.bp_t_s, dtype=float),
           np.ascontiguousarray(batch.maneuver.bp_v, dtype=float),
           S.noise_key, S.wind_key, int(T),
           np.asarray(g.w_re, float), np.asarray(g.w_im, float),
           np.asarray(g.wn_re, float), np.asarray(g.wn_im, float),
           np.asarray(g.n_samples, np.int64), dft_table(g),
           np.asarray(g.min_count, np.int64), fdd.window == "sliding", int(block),
           rec, rec_y, rres, fout, iout)
    finally:
        if threads is not None:
            numba.set_num_threads(old)
    return RawOutputs(
        max_theta=fout[0], max_theta_win=fout[1], t_det_step=iout[0], id_step=iout[1],
        id_bin=iout[2], div_step=iout[3], rec=rec[:H] if H else None,
        rec_y=rec_y[:H] if H else None, residuals=rres if record_residuals else None,
    )


def dft_table(g: Any) -> np.ndarray:
    """The DFT constants of the kernel's ``_dft_update``, shape (len(DFT_TABLE_ROWS), M):
    squared thresholds, the rule flag and the selective rule's lag, gate bounds, C_Y, gate
    energy floor, dominance factor and 1/(1 - W) (see
    :mod:`clearance.fdd.dft`)."""
    M = len(g.freq_hz)
    tab = np.zeros((len(K.DFT_TABLE_ROWS), M))
    tab[0] = np.asarray(g.threshold_mm, float) ** 2
    if g.selective:
        tab[1] = 1.0
        tab[2] = g.lag
        tab[3], tab[4] = g.gate_lo, g.gate_hi
        tab[5], tab[6] = g.cy_re, g.cy_im
        tab[7] = g.gate_qmin
        tab[8] = g.dominance
        tab[9], tab[10] = g.inv_re, g.inv_im
    return np.ascontiguousarray(tab)
