"""Packing of a prepared batch into the kernel's arrays, compilation and the call."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from clearance._jit import jitted
from clearance.simulation import kernel as K
from clearance.simulation.maneuvers import FaultBatch, ManeuverBatch

_LOCK = threading.Lock()

#: LLVM fast-math flags of the kernel's fast build: contraction into FMA, reassociation,
#: reciprocals, approximate functions, no signed zeros -- but not ``nnan``/``ninf``, which
#: would let LLVM fold away the divergence check (``isfinite``), the NaN guards and the
#: -inf start of the in-window maximum.  tests/simulation/test_fastmath.py shows that this
#: build takes the strict build's decisions.
FASTMATH_FLAGS = frozenset({"contract", "reassoc", "arcp", "afn", "nsz"})


def compiled_kernel(fastmath: bool = False, profiling: bool = False):
    """The compiled :func:`clearance.simulation.kernel.run_block` (compiled once per process
    and build; on disk, each build in its own cache folder).

    ``fastmath`` compiles with :data:`FASTMATH_FLAGS` (tests/simulation/test_fastmath.py
    compares its decisions with the strict build's); ``profiling`` with the per-phase cycle
    counters of :data:`clearance.simulation.kernel.PHASES` (``clearance bench --profile``).
    """
    consts = (("PROFILING", True),) if profiling else ()
    with _LOCK:
        return jitted(K.run_block, fastmath=FASTMATH_FLAGS if fastmath else False, top=True,
                      consts=consts)


def n_threads(threads: int | None = None) -> int:
    """Threads of a kernel call: ``threads``, else numba's (``NUMBA_NUM_THREADS``, all cores)."""
    import numba

    return max(1, int(threads) if threads is not None else numba.get_num_threads())


#: Compiled builds that have run once in this process (:func:`run_threads`).
_WARM: set[int] = set()


def run_threads(fn, args, nblk: int, threads: int | None = None, build: Any = None) -> None:
    """``fn(b, *args)`` for the blocks b = 0 .. nblk-1 on ``threads`` threads, a block at a
    time from a shared queue (a block's result does not depend on the thread that runs it).

    The first call of a compiled ``build`` in the process runs block 0 alone first (it
    compiles or loads the build, never in two threads at once); later calls start every block
    in the pool.  Running block 0 alone on every call serialised small batches: a population
    of 96 noise-free J_f runs (two blocks) took 82 ms on 2 threads against 87 ms on one, and
    55 ms without it (48.7 ms with the blocks balanced, :func:`balanced_block`; medians of 7,
    identical results).
    """
    nt = min(n_threads(threads), nblk)
    if nt <= 1:
        for b in range(nblk):
            fn(b, *args)
        return
    from concurrent.futures import ThreadPoolExecutor

    first = 0
    if build is None or id(build) not in _WARM:
        fn(0, *args)  # compiles or loads the build here, never in two threads at once
        first = 1
        if build is not None:
            _WARM.add(id(build))
    ex = ThreadPoolExecutor(nt)
    try:
        for f in [ex.submit(fn, b, *args) for b in range(first, nblk)]:
            f.result()
    finally:  # an interrupt (Ctrl-C) drops the blocks not started yet
        ex.shutdown(wait=True, cancel_futures=True)


#: Lanes of a balanced block are a multiple of this (the kernel's SIMD width in float64 on
#: AVX-512, twice AVX2's).
BLOCK_QUANTUM = 8


def balanced_block(B: int, block: int, threads: int) -> int:
    """The block size for ``B`` scenarios on ``threads`` threads: ``block``, unless the batch
    has fewer than two blocks per thread; then about ``B / threads`` scenarios (rounded up to
    :data:`BLOCK_QUANTUM`), so that no thread waits for one that got the only full block (96
    scenarios on 2 threads: two blocks of 48 instead of 64 + 32).  A scenario's result does not
    depend on its block (``tests/simulation/test_kernel.py``)."""
    nt = max(1, int(threads))
    blk = int(block)
    if nt <= 1 or -(-B // blk) >= 2 * nt:
        return blk
    per = -(-B // nt)
    return max(1, min(blk, -(-per // BLOCK_QUANTUM) * BLOCK_QUANTUM))


def block_runner(fn, B: int, block: int):
    """``fn`` of one block number: the kernel's ``run_block(bk, i0, nb, *args)`` for blocks
    of ``block`` of the B scenarios."""

    def run(bk, *args):
        i0 = bk * block
        fn(bk, i0, min(B, i0 + block) - i0, *args)

    return run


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
             "n_steps": S.n_steps, "hist_slot": slot, "stop_id": S.stop_id.astype(np.int64)}
    iin = np.empty((K.NIIN, B), np.int64)
    for k, name in enumerate(K.IIN_ROWS):
        iin[k] = irows[name]
    return fin, iin


def kernel_args(batch, plant, fdd, S, hist_idx, open_loop: bool, ol_gain: float, *,
                block: int = 64, record_residuals: bool = False, profiling: bool = False,
                record_rod: bool = False):
    """The kernel's five arguments (:class:`~clearance.simulation.kernel.KernelPlant`,
    ``KernelFdd``, ``KernelInputs``, ``KernelRun``, ``KernelOutputs``) for a prepared batch;
    the outputs allocated (histories only for ``hist_idx``)."""
    B = batch.size
    fin, iin = pack(batch, plant, fdd, S, hist_idx, open_loop)

    def rows(parts):
        return np.ascontiguousarray(np.vstack([np.broadcast_to(a, (B,)) for a in parts]))

    g = S.grid
    H, M, T = hist_idx.size, len(g.freq_hz), S.T
    kplant = K.KernelPlant(plant.aircraft, plant.actuator, plant.lpv,
                           float(plant.sensor.rod_noise_std_mm),
                           float(plant.sensor.rod_quantization_mm))
    kfdd = K.KernelFdd(S.rc, S.nc, float(fdd.alpha), float(fdd.threshold),
                       *bank_arrays(g), fdd.window == "sliding")
    kin = K.KernelInputs(fin, iin, rows(S.fcs0), rows(S.fcs_sched), rows(S.dry0), rows(S.dry_c),
                         np.ascontiguousarray(batch.maneuver.bp_t_s, dtype=float),
                         np.ascontiguousarray(batch.maneuver.bp_v, dtype=float),
                         S.noise_key, S.wind_key)
    krun = K.KernelRun(float(S.ts), int(T), bool(open_loop), float(ol_gain), int(block))
    NR = len(K.REC_CHANNELS)
    nblk = (B + int(block) - 1) // int(block)
    # no (batch x time) or even (time) arrays unless histories are asked for
    kout = K.KernelOutputs(
        fout=np.zeros((len(K.FOUT_ROWS), B)),
        iout=np.zeros((len(K.IOUT_ROWS), B), np.int64),
        rec=np.zeros((H, NR, T + 1)) if H else np.zeros((1, NR, 1)),
        rec_y=np.zeros((H, M, T + 1)) if H else np.zeros((1, M, 1)),
        rres=(np.zeros(((3 if record_rod else 2) * B, T + 1)) if record_residuals
              else np.zeros((1, 1))),
        prof=np.zeros((nblk if profiling else 1, len(K.PHASES)), np.uint64),
    )
    return kplant, kfdd, kin, krun, kout


def run_kernel(batch, plant, fdd, S, hist_idx, open_loop: bool, ol_gain: float, *,
               threads: int | None = None, block: int = 64, fastmath: bool = False,
               record_residuals: bool = False, profile: dict | None = None,
               record_rod: bool = False) -> dict:
    """Run the compiled kernel on a prepared batch; returns the fields of engine.RawOutputs.

    With a dict ``profile``, the profiling build runs and ``profile`` receives the CPU
    cycles per phase of a step, summed over the blocks (:data:`kernel.PHASES`).
    """
    H = hist_idx.size
    block = balanced_block(batch.size, block, n_threads(threads))
    args = kernel_args(batch, plant, fdd, S, hist_idx, open_loop, ol_gain, block=block,
                       record_residuals=record_residuals, profiling=profile is not None,
                       record_rod=record_rod)
    out = args[-1]
    fn = compiled_kernel(fastmath, profiling=profile is not None)
    B, blk = batch.size, int(block)
    run_threads(block_runner(fn, B, blk), args, (B + blk - 1) // blk, threads, build=fn)
    if profile is not None:
        profile.update(zip(K.PHASES, (int(c) for c in out.prof.sum(axis=0))))
    fo, io = out.fout, out.iout
    return dict(
        max_theta=fo[K.FO_MAX_THETA], max_theta_win=fo[K.FO_MAX_THETA_WIN],
        t_det_step=io[K.IO_T_DET_STEP], id_step=io[K.IO_ID_STEP], id_bin=io[K.IO_ID_BIN],
        div_step=io[K.IO_DIV_STEP], rec=out.rec[:H] if H else None,
        rec_y=out.rec_y[:H] if H else None,
        residuals=out.rres[:B] if record_residuals else None,
        residuals_id=out.rres[B:2 * B] if record_residuals else None,
        rod_measured=out.rres[2 * B:] if record_rod else None,
    )


def dft_table(g: Any) -> np.ndarray:
    """The DFT constants of the kernel's ``_dft_update``, shape (len(DFT_TABLE_ROWS), M hop):
    squared thresholds, the rule flag and the selective rule's lag, gate bounds, C_Y, gate
    energy floor, dominance factor, 1/(1 - W), the neighbour rule's flag and upper-edge
    bound, the edge deferral and its bound, the dominance signal's flag, the rod veto, the
    windows per N and the first-window deferral with its bound, and each column's start
    offset, per column of the bank (:func:`clearance.fdd.dft.bank_columns`; the bins
    themselves for ``hop = 1``; see :mod:`clearance.fdd.dft`)."""
    from clearance.fdd.dft import bank_columns

    c, offset = bank_columns(g) if g.selective else (g, np.zeros(len(g.freq_hz), np.int64))
    M = len(c.freq_hz)
    tab = np.zeros((len(K.DFT_TABLE_ROWS), M))
    tab[K.T_THR2] = np.asarray(c.threshold_mm, float) ** 2
    tab[K.T_OFFSET] = offset
    tab[K.T_HOP] = float(getattr(g, "hop", 1)) if g.selective else 1.0
    if g.selective:
        tab[K.T_SELECTIVE] = 1.0
        tab[K.T_LAG] = c.lag
        tab[K.T_GATE_LO], tab[K.T_GATE_HI] = c.gate_lo, c.gate_hi
        tab[K.T_CY_RE], tab[K.T_CY_IM] = c.cy_re, c.cy_im
        tab[K.T_GATE_QMIN] = c.gate_qmin
        tab[K.T_DOMINANCE] = g.dominance
        tab[K.T_DOMINANCE_CONFIRMED] = g.dominance_confirmed
        tab[K.T_NEIGHBOUR] = 1.0 if g.neighbour_gate else 0.0
        tab[K.T_EDGE_HI] = c.edge_hi
        tab[K.T_DEFERRAL] = g.deferral
        tab[K.T_DEFER_LO] = c.defer_lo
        tab[K.T_DOMINANCE_ROD] = 1.0 if g.dominance_rod else 0.0
        tab[K.T_ROD_VETO] = getattr(g, "rod_veto", 0.0)
        tab[K.T_ROD_VETO_MISFIT] = getattr(g, "rod_veto_misfit", 1.0)
        tab[K.T_FIRST_DEFERRAL] = getattr(g, "first_deferral", 0.0)
        tab[K.T_FIRST_CLEAR] = getattr(g, "first_clear", 0.0)
        tab[K.T_ROD_RESCUE] = getattr(g, "rod_rescue", 0.0)
        tab[K.T_FIRST_DEFERRAL_ROD] = getattr(g, "first_deferral_rod", 0.0)
        if getattr(c, "defer1y_lo", None) is not None:
            tab[K.T_DEFER1Y_LO] = c.defer1y_lo
        if getattr(c, "defer1_lo", None) is not None:
            tab[K.T_DEFER1_LO] = c.defer1_lo
        tab[K.T_INV_RE], tab[K.T_INV_IM] = c.inv_re, c.inv_im
    return np.ascontiguousarray(tab)


def bank_arrays(g: Any) -> tuple:
    """The bank's per-column arrays of the kernel's ``_dft_update`` for grid ``g``: ``W``
    (re, im), ``W^-N`` (re, im), the window lengths, :func:`dft_table` and the minimum
    counts, over the bank's columns (:func:`clearance.fdd.dft.bank_columns`)."""
    from clearance.fdd.dft import bank_columns

    c = bank_columns(g)[0] if g.selective else g
    return (np.asarray(c.w_re, float), np.asarray(c.w_im, float),
            np.asarray(c.wn_re, float), np.asarray(c.wn_im, float),
            np.asarray(c.n_samples, np.int64), dft_table(g),
            np.asarray(c.min_count, np.int64))
