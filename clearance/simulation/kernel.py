"""The fused compiled kernel: all scenarios of a block through all time steps in one loop.

Layout (docs/design.md §10): structure of arrays, a block of scenarios innermost and the time loop
outermost, threads over blocks.  Each step runs two passes over the block: a branch-free
pass through the plant and the residual/evaluation chain (the same ufunc-only functions as
the numpy path, compiled and inlined), and a pass over the scenarios whose DFT bank is
running.  No (batch × time) array exists unless time histories are asked for, and then only
for those scenarios.  The random streams are counter-based (:mod:`clearance.rng`), so a
scenario's result does not depend on its block, its position, the block size or the thread
count.

The boundary has names: the kernel takes five records (:class:`KernelPlant`,
:class:`KernelFdd`, :class:`KernelInputs`, :class:`KernelRun`, :class:`KernelOutputs`), and
every row of its structure-of-arrays inputs and outputs has a constant (``F_*`` rows of
``fin``, ``I_*`` of ``iin``, ``FO_*``/``IO_*`` of the outputs, ``CH_*`` of the recorded
channels, ``T_*`` of the DFT table, ``P_*`` of the profiled phases).  The driver
(:mod:`clearance.simulation.kernel_driver`) runs :func:`run_block` on the blocks from
several threads: the compiled kernel releases the GIL, and a block's result does not depend
on the thread.  :func:`run_block` is the compiled entry, with every physics function inlined
into it (one compilation).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from llvmlite import ir as llvm_ir
from numba.core import cgutils, types
from numba.extending import intrinsic

from clearance._vrng import fill_normal_pairs, sin_cycles
from clearance.fdd.evaluation import NarendraConstants, narendra_step
from clearance.fdd.lpv import LpvCoefficients, lpv_coefficients_at, lpv_gain
from clearance.fdd.residual import ResidualConstants, residual_step_pair
from clearance.models.actuator import ActuatorParams, actuator_substep
from clearance.models.aircraft import (
    FCS_SCHEDULE_SIZE,
    FCS_STATE_SIZE,
    AircraftParams,
    airframe_derivs,
    fcs_step_scheduled,
    hinge_condition,
)
from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, tas_to_cas
from clearance.models.turbulence import DRYDEN_STATE_SIZE, discrete_gust, dryden_step
from clearance.rng import STREAM_SENSOR, STREAM_TURBULENCE
from clearance.simulation.maneuvers import (
    MANEUVER_CONSTANTS,
    SOLID,
    apply_fault,
    maneuver_constants,
    maneuver_inputs_at,
)
from clearance.simulation.maneuvers import PROFILE as PROFILE_KIND

#: Rows of the per-scenario float inputs ``KernelInputs.fin`` (shape (NFIN, B)).
FIN_ROWS = (
    "v0", "alpha0", "theta0", "h0", "x0", "de_trim", "thrust_trim", "vcas_trim", "qbar_trim",
    "mass", "xcg", "m_est", "xcg_est", "err_vcas_kt", "err_h_ft", "man_start", "man_p1",
    "man_p2", "man_p3", "f_amp", "f_freq", "f_phase", "f_offset", "f_hold", "rod_per_rad",
    "qbar_hinge0", "alpha_t0", "g_onset", "g_rate", "g_amp_u", "g_amp_w",
)
# named rows of ``fin``, in the order of FIN_ROWS (tests/simulation/test_kernel.py checks it)
(F_V0, F_ALPHA0, F_THETA0, F_H0, F_X0, F_DE_TRIM, F_THRUST_TRIM, F_VCAS_TRIM, F_QBAR_TRIM,
 F_MASS, F_XCG, F_M_EST, F_XCG_EST, F_ERR_VCAS_KT, F_ERR_H_FT, F_MAN_START, F_MAN_P1,
 F_MAN_P2, F_MAN_P3, F_F_AMP, F_F_FREQ, F_F_PHASE, F_F_OFFSET, F_F_HOLD, F_ROD_PER_RAD,
 F_QBAR_HINGE0, F_ALPHA_T0, F_G_ONSET, F_G_RATE, F_G_AMP_U, F_G_AMP_W) = range(len(FIN_ROWS))
#: Rows of the per-scenario integer inputs ``KernelInputs.iin`` (shape (NIIN, B)).
IIN_ROWS = ("man_kind", "f_kind", "n_f", "win", "n_steps", "hist_slot", "stop_id")
I_MAN_KIND, I_F_KIND, I_N_F, I_WIN, I_N_STEPS, I_HIST_SLOT, I_STOP_ID = range(len(IIN_ROWS))
#: Rows of the float outputs ``KernelOutputs.fout`` (shape (NFOUT, B)).
FOUT_ROWS = ("max_theta", "max_theta_win")
FO_MAX_THETA, FO_MAX_THETA_WIN = range(len(FOUT_ROWS))
#: Rows of the integer outputs ``KernelOutputs.iout`` (shape (NIOUT, B)).
IOUT_ROWS = ("t_det_step", "id_step", "id_bin", "div_step")
IO_T_DET_STEP, IO_ID_STEP, IO_ID_BIN, IO_DIV_STEP = range(len(IOUT_ROWS))
#: The recorded history channels, in order (``KernelOutputs.rec``, shape (H, NREC, T+1)): the
#: one list of them (:mod:`clearance.simulation.engine` names its histories from it).
REC_CHANNELS = ("stick", "u_mm", "u_eff_mm", "x_mm", "y_mm", "fault_mm", "r_mm", "theta",
                "k_lpv", "v_tas_ms", "alpha_rad", "q_rad_s", "pitch_rad", "h_m", "nz", "ug_ms",
                "wg_ms")
(CH_STICK, CH_U_MM, CH_U_EFF_MM, CH_X_MM, CH_Y_MM, CH_FAULT_MM, CH_R_MM, CH_THETA, CH_K_LPV,
 CH_V_TAS_MS, CH_ALPHA_RAD, CH_Q_RAD_S, CH_PITCH_RAD, CH_H_M, CH_NZ, CH_UG_MS,
 CH_WG_MS) = range(len(REC_CHANNELS))
#: Rows of the DFT constants table ``KernelFdd.tab`` (see kernel_driver.dft_table).
DFT_TABLE_ROWS = ("thr2", "selective", "lag", "gate_lo", "gate_hi", "cy_re", "cy_im",
                  "gate_qmin", "dominance", "inv_re", "inv_im", "dominance_confirmed",
                  "neighbour", "edge_hi", "deferral", "defer_lo", "dominance_rod", "rod_veto",
                  "rod_veto_misfit", "hop", "first_deferral", "defer1_lo", "offset",
                  "first_clear", "rod_rescue", "first_deferral_rod", "defer1y_lo")
(T_THR2, T_SELECTIVE, T_LAG, T_GATE_LO, T_GATE_HI, T_CY_RE, T_CY_IM,
 T_GATE_QMIN, T_DOMINANCE, T_INV_RE, T_INV_IM, T_DOMINANCE_CONFIRMED,
 T_NEIGHBOUR, T_EDGE_HI, T_DEFERRAL, T_DEFER_LO, T_DOMINANCE_ROD,
 T_ROD_VETO, T_ROD_VETO_MISFIT, T_HOP, T_FIRST_DEFERRAL, T_DEFER1_LO,
 T_OFFSET, T_FIRST_CLEAR, T_ROD_RESCUE, T_FIRST_DEFERRAL_ROD,
 T_DEFER1Y_LO) = range(len(DFT_TABLE_ROWS))
#: Rows of the selective rule's per-bin state ``aux`` of :func:`_dft_update`: the gate sums P
#: and Q, the window sum of r, the number of gate terms, this step's candidate ratio (a scratch
#: row of the dominance test), whether one of the bin's full windows passed (the
#: confirmation that waives the test) and, for ``dft_dominance_signal = "residual_or_rod"``, the
#: DFT sum of the measured rod position y (real, imaginary; the phasor of r's) and its window sum;
#: for ``dft_rod_veto`` > 0 the gate sums of y, P_y and Q_y, and the sums S = sum (e_k +
#: e_{k-2L})^2 of r and of y (rows 9-12).
DFT_AUX_ROWS = 13
#: Phases of one step, as timed by the profiling build (``clearance bench --profile``):
#: ``KernelOutputs.prof`` (nblocks, NPHASE) holds the CPU cycles each block spent in each.
PHASES = ("rng_wind", "wind", "maneuver", "control_law", "fault", "actuator", "airframe",
          "rng_sensor", "fdd_chain", "decision", "dft_bank", "record")
(P_RNG_WIND, P_WIND, P_MANEUVER, P_CONTROL_LAW, P_FAULT, P_ACTUATOR, P_AIRFRAME, P_RNG_SENSOR,
 P_FDD_CHAIN, P_DECISION, P_DFT_BANK, P_RECORD) = range(len(PHASES))

NFIN, NIIN = len(FIN_ROWS), len(IIN_ROWS)
#: Exponent bits of a float64 (all ones: inf or NaN).
_EXP_MASK = np.uint64(0x7FF0000000000000)
#: Leading fields of DrydenCoefficients that dryden_step reads.
DRYDEN_COEF_SIZE = 8
# The time loop passes these records to the models as tuple literals of scalar reads (a
# ``to_fixed_tuple`` of a strided column kept LLVM from vectorising the control-law loop).
assert DRYDEN_COEF_SIZE == 8 and FCS_SCHEDULE_SIZE == 9 and FCS_STATE_SIZE == 5
#: Compile-time switch of the per-phase cycle counters; the profiling build compiles the
#: kernel with it True (:func:`clearance.simulation.kernel_driver.compiled_kernel`), every
#: other build has the counters removed as dead code.
PROFILING = False


class KernelPlant(NamedTuple):
    """The plant as the kernel sees it."""

    aircraft: AircraftParams
    actuator: ActuatorParams
    lpv: LpvCoefficients
    sensor_std_mm: float
    sensor_quant_mm: float


class KernelFdd(NamedTuple):
    """The FDD chain's constants: residual generator, Narendra evaluation, decision, DFT bank
    (arrays (M,) over the bins of the eq. 19 grid, ``tab`` (len(DFT_TABLE_ROWS), M))."""

    rc: ResidualConstants
    nc: NarendraConstants
    alpha: float
    threshold: float
    w_re: np.ndarray
    w_im: np.ndarray
    wn_re: np.ndarray
    wn_im: np.ndarray
    n_win: np.ndarray
    tab: np.ndarray
    min_count: np.ndarray
    sliding: bool


class KernelInputs(NamedTuple):
    """Per-scenario inputs, structure of arrays (the scenario index last)."""

    fin: np.ndarray  # (NFIN, B) float rows FIN_ROWS
    iin: np.ndarray  # (NIIN, B) int64 rows IIN_ROWS
    fcs0: np.ndarray  # (FCS_STATE_SIZE, B) initial control-law state
    fsch: np.ndarray  # (FCS_SCHEDULE_SIZE, B) scheduled control-law gains
    dry0: np.ndarray  # (DRYDEN_STATE_SIZE, B) initial Dryden filter state
    dryc: np.ndarray  # (DRYDEN_COEF_SIZE, B) Dryden filter coefficients
    bp_t: np.ndarray  # (B, P) profile breakpoints [s]
    bp_v: np.ndarray  # (B, P) profile stick values
    nkey: np.ndarray  # (B,) uint64 sensor-noise keys
    wkey: np.ndarray  # (B,) uint64 turbulence keys


class KernelRun(NamedTuple):
    """How to run: step, number of steps, mode, blocking."""

    ts: float
    T: int
    open_loop: bool
    ol_gain_mm: float
    block: int


class KernelOutputs(NamedTuple):
    """Arrays the kernel writes into."""

    fout: np.ndarray  # (len(FOUT_ROWS), B)
    iout: np.ndarray  # (len(IOUT_ROWS), B) int64
    rec: np.ndarray  # (H, NREC, T+1) histories of the scenarios with hist_slot >= 0
    rec_y: np.ndarray  # (H, M, T+1) |Y_m| of those
    rres: np.ndarray  # (2B, T+1): r of every scenario, then its r_id (and, (3B, T+1), its
    # measured rod position y); or (1, 1)
    prof: np.ndarray  # (nblocks, NPHASE) uint64 cycles per phase (profiling build), or (1, 1)


@intrinsic
def _cycles(typingctx):
    """The CPU's cycle counter (``llvm.readcyclecounter``), for the profiling build."""
    sig = types.uint64()

    def codegen(context, builder, signature, args):
        fnty = llvm_ir.FunctionType(llvm_ir.IntType(64), [])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
        return builder.call(fn, [])

    return sig, codegen


@intrinsic
def _float_bits(typingctx, x):
    """The bits of a float64 as a uint64 (a bitcast: no arithmetic, no memory)."""
    sig = types.uint64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], llvm_ir.IntType(64))

    return sig, codegen


def _tick(pc, k, t0):
    """Add the cycles since ``t0`` to phase ``k`` of ``pc``; the new time stamp."""
    t1 = _cycles()
    pc[k] += t1 - t0
    return t1


def _profile_at(bp_t, bp_v, cur, j, i, t_rel):
    """Piecewise-linear stick profile of scenario i at t_rel (scalar), with a cursor.

    ``cur[j]`` is the segment of the previous step (0 at the start); it is advanced past the
    breakpoints t_rel has reached, so a step costs O(1) amortised however many breakpoints
    the profile has.  The arithmetic of :func:`clearance.simulation.maneuvers.profile_segment`
    (and so of the numpy path's ``profile_value``), bit for bit.
    """
    c = cur[j]
    last = bp_t.shape[1] - 2
    while c < last and t_rel >= bp_t[i, c + 1]:
        c += 1
    cur[j] = c
    t0, t1, v0, v1 = bp_t[i, c], bp_t[i, c + 1], bp_v[i, c], bp_v[i, c + 1]
    if t_rel <= t0:
        return v0
    if t_rel >= t1:
        return v1
    return v0 + (v1 - v0) * ((t_rel - t0) / (t1 - t0))


def run_block(bk, i0, nb, plant, fdd, inp, run, out):
    """Scenarios i0 .. i0+nb-1 (block ``bk``) through all ``run.T`` steps (one thread; the
    driver runs the blocks on several threads, the compiled kernel releases the GIL).

    Parameters
    ----------
    bk, i0, nb : int
        Block number, its first scenario and its number of scenarios.
    plant : KernelPlant
    fdd : KernelFdd
    inp : KernelInputs
        B scenarios (prepared by :mod:`clearance.simulation.kernel_driver`).
    run : KernelRun
    out : KernelOutputs
        Written for the block's scenarios: ``fout`` (NFOUT, B), ``iout`` (NIOUT, B) and, for
        those whose ``hist_slot`` >= 0, ``rec`` (H, NREC, T+1) and ``rec_y`` (H, M, T+1);
        ``rres`` when it has T+1 columns; ``prof[bk]`` in the profiling build.

    Each step runs in phases, each a loop over the block: (1) inputs, control law, fault and
    load condition; (2) the actuator sub-steps, sub-step loop outside and the block inside so
    that the arithmetic vectorises; (3) the airframe update; (4) sensor, residual and
    evaluation; (5) bookkeeping, decision and the DFT bank for the scenarios where it runs;
    then the runs that have ended leave the block (their outputs written, the live lanes
    moved down with their state, :func:`_move_lane`), so that the loops run over the first
    ``na`` lanes, the live ones.
    """
    Pa, Pact, Pl = plant.aircraft, plant.actuator, plant.lpv
    sigma, quant = plant.sensor_std_mm, plant.sensor_quant_mm
    rc, nc, alpha_n, threshold = fdd.rc, fdd.nc, fdd.alpha, fdd.threshold
    n_win, thr2 = fdd.n_win, fdd.tab
    fin, iin, fcs0, fsch = inp.fin, inp.iin, inp.fcs0, inp.fsch
    dry0, dryc, bp_t, bp_v, nkey, wkey = inp.dry0, inp.dryc, inp.bp_t, inp.bp_v, inp.nkey, inp.wkey
    ts, T, open_loop, ol_gain_mm = run.ts, run.T, run.open_loop, run.ol_gain_mm
    fout, iout, rec, rec_y, rres = out.fout, out.iout, out.rec, out.rec_y, out.rres
    pc = np.zeros(len(PHASES), np.uint64)
    tk = _cycles() if PROFILING else np.uint64(0)
    M = n_win.shape[0]
    nmax = 1
    for m in range(M):
        nmax = max(nmax, n_win[m])
    nsub = Pact.n_substeps
    hsub = ts / nsub
    V = np.empty(nb)
    al = np.empty(nb)
    q = np.zeros(nb)
    th = np.empty(nb)
    h = np.empty(nb)
    x = np.empty(nb)
    y = np.empty(nb)
    thrust = np.empty(nb)
    r = np.zeros(nb)
    rid = np.zeros(nb)  # the identification residual (no saturation gate)
    xi = np.zeros(nb)
    theta_e = np.zeros(nb)
    offset = np.empty(nb)
    u_a = np.empty(nb)
    ue_a = np.empty(nb)
    qb_a = np.empty(nb)
    at_a = np.empty(nb)
    xn = np.empty(nb)
    vcas_a = np.empty(nb)
    k1 = np.empty((6, nb))
    gust = np.empty((2, nb))
    phi_a = np.empty(nb)
    spare = np.empty(nb)
    zs = np.empty(nb)
    kl_a = np.empty(nb)
    lc0 = np.empty(nb)  # LPV coefficients C0, C1, C2 (eq. 3) at the scheduling point
    lc1 = np.empty(nb)
    lc2 = np.empty(nb)
    zu_a = np.empty(nb)
    zw_a = np.empty(nb)
    f_buf = np.empty(nb)
    prof_a = np.zeros(nb)
    prof_cur = np.zeros(nb, np.int64)  # profile cursors (segment index per scenario)
    stick_a = np.empty(nb)
    man_a = np.empty((3, nb))
    man_c = np.empty((MANEUVER_CONSTANTS, nb))
    f_a = np.empty(nb)
    b_buf = np.empty(nb, np.uint64)
    thr_next = np.empty(nb)
    alarm = np.zeros(nb, np.bool_)
    bad_a = np.zeros(nb, np.bool_)
    # the decision loop's inputs and outputs, block-local (outputs written after the loop)
    mt_a = np.empty(nb)
    mw_a = np.empty(nb)
    tdet_a = np.empty(nb, np.int64)
    nf_a = np.empty(nb, np.int64)
    nw_a = np.empty(nb, np.int64)
    ns_a = np.empty(nb, np.int64)
    live = np.ones(nb, np.bool_)
    fcs = np.empty((FCS_STATE_SIZE, nb))
    dry = np.empty((DRYDEN_STATE_SIZE, nb))
    y_re = np.zeros((nb, M))
    y_im = np.zeros((nb, M))
    s_re = np.ones((nb, M))
    s_im = np.zeros((nb, M))
    cnt = np.zeros((nb, M), np.int64)
    for m in range(M):  # a staggered column starts its first window later (dft_hop)
        for j in range(nb):
            cnt[j, m] = -int(thr2[T_OFFSET, m])
    started = np.zeros(nb, np.bool_)
    active = np.zeros(nb, np.bool_)
    n_seen = np.zeros(nb, np.int64)
    # selective rule: the running sums of r, and with the rod veto those of y after them
    n_buf = nmax if (fdd.sliding or thr2[T_SELECTIVE, 0] > 0.5) else 1
    buf = np.zeros((nb, 2 * n_buf if thr2[T_ROD_VETO, 0] > 0.0 else n_buf))
    dft_aux = np.zeros((nb, DFT_AUX_ROWS, M))  # selective rule: gate sums, window sum, scratch
    any_hist = False
    any_profile = False
    any_gust = False
    fill_normal_pairs(nkey, i0, nb, STREAM_SENSOR, np.uint64(0), f_buf, b_buf, zs, spare)
    keep_r = rres.shape[1] > 1  # residual histories of every scenario (residual library)
    n_rows_r = fout.shape[1]  # rows [0, B): the decision residual r; [B, 2B): r_id
    keep_rod = keep_r and rres.shape[0] == 3 * n_rows_r  # rows [2B, 3B): measured y
    for j in range(nb):
        i = i0 + j
        V[j] = fin[F_V0, i]
        al[j] = fin[F_ALPHA0, i]
        th[j] = fin[F_THETA0, i]
        h[j] = fin[F_H0, i]
        x[j] = fin[F_X0, i]
        thrust[j] = fin[F_THRUST_TRIM, i]
        offset[j] = fin[F_F_OFFSET, i]
        mc = maneuver_constants(fin[F_MAN_P1, i], fin[F_MAN_P2, i], fin[F_MAN_P3, i])
        for k in range(MANEUVER_CONSTANTS):
            man_c[k, j] = mc[k]
        if open_loop:  # the trim condition throughout: set once, not per step
            qb_a[j] = fin[F_QBAR_HINGE0, i]
            k1[5, j] = np.nan  # no aircraft in open-loop mode
            k1[4, j] = h[j]  # scheduling altitude
            vcas_a[j] = fin[F_VCAS_TRIM, i]
        for k in range(FCS_STATE_SIZE):
            fcs[k, j] = fcs0[k, i]
        for k in range(DRYDEN_STATE_SIZE):
            dry[k, j] = dry0[k, i]
        # sensor draw 0 is the cosine half of pair 0, draw 1 its sine half (rng.sensor_normal)
        y[j] = x[j] + sigma * zs[j]
        if quant > 0.0:
            y[j] = quant * np.round(y[j] / quant)
        if keep_rod:
            rres[2 * n_rows_r + i, 0] = y[j]
        mt_a[j] = 0.0
        mw_a[j] = -np.inf
        tdet_a[j] = -1
        nf_a[j] = iin[I_N_F, i]
        nw_a[j] = iin[I_N_F, i] + iin[I_WIN, i]
        ns_a[j] = iin[I_N_STEPS, i]
        for k in range(len(IOUT_ROWS)):
            iout[k, i] = -1
        if iin[I_MAN_KIND, i] == PROFILE_KIND:
            any_profile = True
        if fin[F_G_AMP_U, i] != 0.0 or fin[F_G_AMP_W, i] != 0.0:
            any_gust = True
        hs = iin[I_HIST_SLOT, i]
        if hs >= 0:
            any_hist = True
            rec[hs, CH_X_MM, 0] = x[j]
            rec[hs, CH_Y_MM, 0] = y[j]
            rec[hs, CH_U_MM, 0] = x[j]
            rec[hs, CH_U_EFF_MM, 0] = x[j]
            rec[hs, CH_V_TAS_MS, 0] = V[j]
            rec[hs, CH_ALPHA_RAD, 0] = al[j]
            rec[hs, CH_PITCH_RAD, 0] = th[j]
            rec[hs, CH_H_M, 0] = h[j]
    n_live = nb
    na = nb  # lanes still in the block: the first na (see the compaction at a step's end)
    sid = np.arange(nb)  # lane j holds scenario i0 + sid[j]
    compact = not keep_r
    # the block's rows of the per-scenario inputs, copied: arrays the kernel allocates are
    # known to LLVM not to overlap, so the loops over the block that read these copies (and
    # not the caller's arrays) need no run-time overlap checks and vectorise
    fb = np.empty((NFIN, nb))
    ib = np.empty((NIIN, nb), np.int64)
    dcb = np.empty((DRYDEN_COEF_SIZE, nb))
    fsb = np.empty((FCS_SCHEDULE_SIZE, nb))
    nkb = nkey[i0:i0 + nb].copy()
    wkb = wkey[i0:i0 + nb].copy()
    for j in range(nb):
        for k in range(NFIN):
            fb[k, j] = fin[k, i0 + j]
        for k in range(NIIN):
            ib[k, j] = iin[k, i0 + j]
        for k in range(DRYDEN_COEF_SIZE):
            dcb[k, j] = dryc[k, i0 + j]
        for k in range(FCS_SCHEDULE_SIZE):
            fsb[k, j] = fsch[k, i0 + j]

    for n in range(T):
        if n_live == 0:
            break
        t = n * ts
        un = np.uint64(n)
        # ---- phase 1: inputs, control law, fault, load condition ---------------------
        if PROFILING:
            tk = _cycles()
        fill_normal_pairs(wkb, 0, na, STREAM_TURBULENCE, un, f_buf, b_buf, zu_a, zw_a)
        if PROFILING:
            tk = _tick(pc, P_RNG_WIND, tk)
        if any_profile:
            for j in range(na):
                i = i0 + sid[j]
                prof_a[j] = 0.0
                if ib[I_MAN_KIND, j] == PROFILE_KIND:
                    prof_a[j] = _profile_at(bp_t, bp_v, prof_cur, j, i, t - fb[F_MAN_START, j])
        # turbulence and manoeuvre inputs (branch-free over the block)
        for j in range(na):
            ds, ug, wg = dryden_step((dry[0, j], dry[1, j], dry[2, j]),
                                     (dcb[0, j], dcb[1, j], dcb[2, j], dcb[3, j], dcb[4, j],
                                      dcb[5, j], dcb[6, j], dcb[7, j]),
                                     zu_a[j], zw_a[j])
            dry[0, j] = ds[0]
            dry[1, j] = ds[1]
            dry[2, j] = ds[2]
            gust[0, j] = ug
            gust[1, j] = wg
        # the discrete gust's cosines only in a block that has a gust: with a zero amplitude
        # A, discrete_gust is (0.5 A)(1 - cos) with 1 - cos >= 0, i.e. 0.0 * A (bit for bit)
        if any_gust:
            for j in range(na):
                gust[0, j] = gust[0, j] + discrete_gust(t, fb[F_G_ONSET, j], fb[F_G_RATE, j],
                                                        fb[F_G_AMP_U, j])
                gust[1, j] = gust[1, j] + discrete_gust(t, fb[F_G_ONSET, j], fb[F_G_RATE, j],
                                                        fb[F_G_AMP_W, j])
        else:
            for j in range(na):
                gust[0, j] = gust[0, j] + 0.0 * fb[F_G_AMP_U, j]
                gust[1, j] = gust[1, j] + 0.0 * fb[F_G_AMP_W, j]
        if PROFILING:
            tk = _tick(pc, P_WIND, tk)
        if open_loop:  # the stick alone: the autopilot modes act on the aircraft only
            for j in range(na):
                stick_a[j] = maneuver_inputs_at(
                    ib[I_MAN_KIND, j], fb[F_MAN_START, j], fb[F_MAN_P1, j],
                    fb[F_MAN_P2, j], man_c[0, j], man_c[1, j], man_c[2, j], man_c[3, j],
                    man_c[4, j], prof_a[j], t)[0]
        else:
            for j in range(na):
                stick, fpa_mode, gamma_cmd, phi, dvcas = maneuver_inputs_at(
                    ib[I_MAN_KIND, j], fb[F_MAN_START, j], fb[F_MAN_P1, j],
                    fb[F_MAN_P2, j], man_c[0, j], man_c[1, j], man_c[2, j], man_c[3, j],
                    man_c[4, j], prof_a[j], t)
                stick_a[j] = stick
                man_a[0, j] = fpa_mode
                man_a[1, j] = gamma_cmd
                man_a[2, j] = dvcas
                phi_a[j] = phi
        if PROFILING:
            tk = _tick(pc, P_MANEUVER, tk)
        if open_loop:
            for j in range(na):
                u = fb[F_X0, j] + ol_gain_mm * stick_a[j]
                u_a[j] = min(max(u, Pact.rod_min_mm), Pact.rod_max_mm)
                at_a[j] = fb[F_ALPHA_T0, j] + gust[1, j] / V[j]
        else:
            # two loops, each simple enough for LLVM to vectorise (one loop holding the
            # models and the control law did not vectorise: too many arrays to check for
            # overlap); the values are the same, the law re-derives cos(theta), cos(phi)
            for j in range(na):
                # the state is read once: numba's arrays carry no aliasing information, so a
                # value re-read after a store is a new value to LLVM, and the ISA atmosphere
                # at h, sin/cos(theta) ... of the models below would be computed again;
                # from the same values, LLVM computes each once (same bits)
                Vj, alj, qj, thj, hj, phj = V[j], al[j], q[j], th[j], h[j], phi_a[j]
                ug = gust[0, j]
                wg = gust[1, j]
                d = airframe_derivs(Pa, Vj, alj, qj, thj, hj, x[j] / fb[F_ROD_PER_RAD, j],
                                    thrust[j], fb[F_MASS, j], fb[F_XCG, j], ug, wg, phj)
                k1[0, j] = d[0]
                k1[1, j] = d[1]
                k1[2, j] = d[2]
                k1[3, j] = d[3]
                k1[4, j] = d[4]
                k1[5, j] = d[5]
                vcas_a[j] = tas_to_cas(Vj + ug, hj)  # air data: the air-relative speed
                qb, at = hinge_condition(Pa, Vj, alj, qj, hj, ug, wg)
                qb_a[j] = qb
                at_a[j] = at
            for j in range(na):
                fs, de_cmd, thrust_next = fcs_step_scheduled(
                    Pa, (fsb[0, j], fsb[1, j], fsb[2, j], fsb[3, j], fsb[4, j], fsb[5, j],
                         fsb[6, j], fsb[7, j], fsb[8, j]),
                    (fcs[0, j], fcs[1, j], fcs[2, j], fcs[3, j], fcs[4, j]), fb[F_DE_TRIM, j],
                    fb[F_THRUST_TRIM, j], fb[F_VCAS_TRIM, j], V[j], al[j], q[j], th[j], h[j],
                    k1[5, j], vcas_a[j], stick_a[j], man_a[0, j], man_a[1, j], phi_a[j],
                    man_a[2, j], ts)
                fcs[0, j] = fs[0]
                fcs[1, j] = fs[1]
                fcs[2, j] = fs[2]
                fcs[3, j] = fs[3]
                fcs[4, j] = fs[4]
                thr_next[j] = thrust_next
                u = de_cmd * fb[F_ROD_PER_RAD, j]
                u_a[j] = min(max(u, Pact.rod_min_mm), Pact.rod_max_mm)
        if PROFILING:
            tk = _tick(pc, P_CONTROL_LAW, tk)
        # OFC (branch-free; the sinusoid from the cycle fraction, exact range reduction)
        for j in range(na):
            nf = ib[I_N_F, j]
            act = 1.0 * (n >= nf)
            first = 1.0 * (n == nf) * (ib[I_F_KIND, j] == SOLID) * (fb[F_F_HOLD, j] > 0.0)
            offset[j] = offset[j] + first * (u_a[j] - offset[j])
            cyc = fb[F_F_FREQ, j] * ((n - nf) * ts) + fb[F_F_PHASE, j] * (0.5 / np.pi)
            sv = fb[F_F_AMP, j] * sin_cycles(cyc - np.floor(cyc))
            f = sv if act > 0.0 else 0.0  # a select: before the onset nothing (even NaN) leaks
            f_a[j] = f
            ue_a[j] = apply_fault(ib[I_F_KIND, j], u_a[j], f, act, offset[j])
            xn[j] = x[j]
        if PROFILING:
            tk = _tick(pc, P_FAULT, tk)
        if any_hist:
            for j in range(na):
                hs = ib[I_HIST_SLOT, j]
                if hs >= 0:
                    rec[hs, CH_STICK, n] = stick_a[j]
                    rec[hs, CH_U_MM, n] = u_a[j]
                    rec[hs, CH_U_EFF_MM, n] = ue_a[j]
                    rec[hs, CH_FAULT_MM, n] = f_a[j]
                    rec[hs, CH_NZ, n] = k1[5, j]
                    rec[hs, CH_UG_MS, n] = gust[0, j]
                    rec[hs, CH_WG_MS, n] = gust[1, j]
            if PROFILING:
                tk = _tick(pc, P_RECORD, tk)
        # ---- phase 2: actuator sub-steps (vectorisable over the block) -----------------
        for _ in range(nsub):
            for j in range(na):
                xn[j] = actuator_substep(Pact, xn[j], ue_a[j], qb_a[j], at_a[j], hsub)
        if PROFILING:
            tk = _tick(pc, P_ACTUATOR, tk)
        # ---- phase 3: airframe (Heun, elevator at x_n then x_{n+1}) --------------------
        if not open_loop:
            for j in range(na):
                rpr = fb[F_ROD_PER_RAD, j]
                sp0 = V[j] + ts * k1[0, j]
                sp1 = al[j] + ts * k1[1, j]
                sp2 = q[j] + ts * k1[2, j]
                sp3 = th[j] + ts * k1[3, j]
                sp4 = h[j] + ts * k1[4, j]
                k2 = airframe_derivs(Pa, sp0, sp1, sp2, sp3, sp4, xn[j] / rpr, thrust[j],
                                     fb[F_MASS, j], fb[F_XCG, j], gust[0, j], gust[1, j],
                                     phi_a[j])
                V[j] = V[j] + 0.5 * ts * (k1[0, j] + k2[0])
                al[j] = al[j] + 0.5 * ts * (k1[1, j] + k2[1])
                q[j] = q[j] + 0.5 * ts * (k1[2, j] + k2[2])
                th[j] = th[j] + 0.5 * ts * (k1[3, j] + k2[3])
                h_new = h[j] + 0.5 * ts * (k1[4, j] + k2[4])
                # scheduling uses V_cas and h at t_n: keep h_n until phase 4
                k1[4, j] = h[j]
                h[j] = h_new
                thrust[j] = thr_next[j]
            if PROFILING:
                tk = _tick(pc, P_AIRFRAME, tk)
        # ---- phase 4a: sensor noise (draw n+1: a new pair when n+1 is even) ------------
        if (n + 1) % 2 == 0:
            fill_normal_pairs(nkb, 0, na, STREAM_SENSOR, np.uint64((n + 1) // 2), f_buf, b_buf,
                              zs, spare)
        else:
            for j in range(na):
                zs[j] = spare[j]
        if PROFILING:
            tk = _tick(pc, P_RNG_SENSOR, tk)
        # ---- phase 4b: measurement, LPV gain, residual, evaluation (vectorisable) -------
        # the scheduling point (V_cas, h at t_n with their errors); in open-loop mode it is
        # the trim point throughout (set before the loop), so the coefficients are computed
        # once
        if n == 0 or not open_loop:
            for j in range(na):
                vkt = vcas_a[j] / KT_TO_MS + fb[F_ERR_VCAS_KT, j]
                hft = k1[4, j] / FT_TO_M + fb[F_ERR_H_FT, j]
                c0, c1, c2 = lpv_coefficients_at(Pl, vkt, hft, fb[F_M_EST, j],
                                                 fb[F_XCG_EST, j])
                lc0[j] = c0
                lc1[j] = c1
                lc2[j] = c2
        for j in range(na):
            y_new = xn[j] + sigma * zs[j]
            if quant > 0.0:
                y_new = quant * np.round(y_new / quant)
            u = u_a[j]
            kl = lpv_gain(lc0[j], lc1[j], lc2[j], y[j], np.sign(u - y[j]))
            r_abs_old = abs(r[j])
            r_new, rid_new = residual_step_pair(r[j], rid[j], y[j], y_new, u, kl, rc)
            xi_new, _ = narendra_step(xi[j], r_abs_old, nc)
            r[j] = r_new
            rid[j] = rid_new
            xi[j] = xi_new
            theta_e[j] = xi_new + alpha_n * abs(r_new)
            x[j] = xn[j]
            y[j] = y_new
            kl_a[j] = kl
        if keep_r:  # apart: a conditional store in the loop above would keep it scalar
            for j in range(na):
                i = i0 + sid[j]
                if n < ib[I_N_STEPS, j]:
                    rres[i, n + 1] = r[j]
                    rres[n_rows_r + i, n + 1] = rid[j]
                    if keep_rod:
                        rres[2 * n_rows_r + i, n + 1] = y[j]
        if PROFILING:
            tk = _tick(pc, P_FDD_CHAIN, tk)
        if any_hist:
            for j in range(na):
                hs = ib[I_HIST_SLOT, j]
                if hs >= 0:
                    rec[hs, CH_K_LPV, n] = kl_a[j]
        # ---- phase 5: bookkeeping and decision (branch-free), then the DFT bank ---------
        m1 = n + 1
        n_bad = 0
        n_live = 0
        n_act = 0
        for j in range(na):
            lv = live[j] & (m1 <= ns_a[j])
            # a sum is finite only if every term is; tested on its bits (exponent not all
            # ones), which no fast-math flag of a float operation can fold away
            total = V[j] + al[j] + q[j] + th[j] + h[j] + x[j] + r[j] + xi[j]
            ok = (_float_bits(total) & _EXP_MASK) != _EXP_MASK
            bad = lv & ~ok
            lv = lv & ok
            bad_a[j] = bad
            n_bad += bad
            live[j] = lv
            n_live += lv
            te = theta_e[j]
            mt = mt_a[j]
            mt_a[j] = max(mt, te) if lv else mt
            inwin = lv & (m1 >= nf_a[j]) & (m1 <= nw_a[j])
            mw = mw_a[j]
            mw_a[j] = max(mw, te) if inwin else mw
            fire = lv & (te >= threshold)
            first_alarm = fire & ~alarm[j]
            tdet_a[j] = m1 if first_alarm else tdet_a[j]
            alarm[j] = alarm[j] | fire
            start = first_alarm & ~started[j]
            started[j] = started[j] | start
            ac = (active[j] | start) & lv
            active[j] = ac
            n_act += ac
        if n_bad > 0:
            for j in range(na):
                if bad_a[j]:
                    i = i0 + sid[j]
                    iout[IO_DIV_STEP, i] = m1
                    V[j] = fb[F_V0, j]
                    al[j] = fb[F_ALPHA0, j]
                    q[j] = 0.0
                    th[j] = fb[F_THETA0, j]
                    h[j] = fb[F_H0, j]
                    x[j] = fb[F_X0, j]
                    y[j] = x[j]
                    r[j] = 0.0
                    rid[j] = 0.0
                    xi[j] = 0.0
                    theta_e[j] = 0.0
                    for k in range(FCS_STATE_SIZE):
                        fcs[k, j] = fcs0[k, i]
                    thrust[j] = fb[F_THRUST_TRIM, j]
        if PROFILING:
            tk = _tick(pc, P_DECISION, tk)
        if n_act > 0:
            for j in range(na):
                if active[j]:
                    i = i0 + sid[j]
                    best_m = _dft_update(j, rid[j], y[j], y_re, y_im, s_re, s_im, cnt, n_seen,
                                         buf, nmax, fdd.w_re, fdd.w_im, fdd.wn_re, fdd.wn_im,
                                         n_win, thr2, fdd.min_count, fdd.sliding, dft_aux)
                    if best_m >= 0:
                        active[j] = False
                        iout[IO_ID_STEP, i] = m1
                        iout[IO_ID_BIN, i] = best_m
                        # the run ends at its identification (not at a false one, before
                        # the onset: that run goes on, as its summary reports its length)
                        if ib[I_STOP_ID, j] != 0 and m1 >= ib[I_N_F, j]:
                            live[j] = False
                            n_live -= 1
            if PROFILING:
                tk = _tick(pc, P_DFT_BANK, tk)
        if any_hist:
            for j in range(na):
                hs = ib[I_HIST_SLOT, j]
                if hs >= 0 and m1 <= ib[I_N_STEPS, j]:
                    rec[hs, CH_X_MM, m1] = x[j]
                    rec[hs, CH_Y_MM, m1] = y[j]
                    rec[hs, CH_R_MM, m1] = r[j]
                    rec[hs, CH_THETA, m1] = theta_e[j]
                    rec[hs, CH_V_TAS_MS, m1] = V[j]
                    rec[hs, CH_ALPHA_RAD, m1] = al[j]
                    rec[hs, CH_Q_RAD_S, m1] = q[j]
                    rec[hs, CH_PITCH_RAD, m1] = th[j]
                    rec[hs, CH_H_M, m1] = h[j]
                    hop = int(thr2[T_HOP, 0]) if thr2[T_SELECTIVE, 0] > 0.5 else 1
                    for m in range(rec_y.shape[1]):  # a bin's first column (dft_hop)
                        rec_y[hs, m, m1] = np.hypot(y_re[j, m * hop], y_im[j, m * hop])
            if PROFILING:
                tk = _tick(pc, P_RECORD, tk)
        # ---- lanes whose run has ended leave the block (stable compaction) -------------
        # a finished, stopped or diverged run's outputs are final: they are written now
        # and the live lanes move down, so every loop above runs over live runs only.  A
        # lane carries all its state with it and the strict build takes the same IEEE
        # operations in every lane, so no result depends on the move (the batch-, block-
        # and thread-independence tests).  Not while residuals are recorded (they are kept
        # to the run's end) and never for a lane whose history is recorded.
        if compact and n_live < na:
            w = 0
            for j in range(na):
                if live[j] or ib[I_HIST_SLOT, j] >= 0:
                    if w != j:
                        _move_lane(j, w, (V, al, q, th, h, x, y, thrust, r, rid, xi, theta_e,
                                          offset, mt_a, mw_a, spare, lc0, lc1, lc2, vcas_a,
                                          qb_a, at_a),
                                   (prof_cur, tdet_a, nf_a, nw_a, ns_a, n_seen, sid),
                                   (alarm, live, started, active), (nkb, wkb),
                                   (fcs, dry, man_c, fb, dcb, fsb, k1), (ib,),
                                   (y_re, y_im, s_re, s_im, buf), (cnt,), dft_aux)
                    w += 1
                else:
                    i = i0 + sid[j]
                    fout[FO_MAX_THETA, i] = mt_a[j]
                    fout[FO_MAX_THETA_WIN, i] = mw_a[j]
                    iout[IO_T_DET_STEP, i] = tdet_a[j]
            na = w
    for j in range(na):
        i = i0 + sid[j]
        fout[FO_MAX_THETA, i] = mt_a[j]
        fout[FO_MAX_THETA_WIN, i] = mw_a[j]
        iout[IO_T_DET_STEP, i] = tdet_a[j]
    if PROFILING:
        for k in range(len(PHASES)):
            out.prof[bk, k] = pc[k]


def _move_lane(src, dst, f1, i1, b1, u1, f2, i2, g2, c2, a3):
    """Copy lane ``src`` of a block into lane ``dst``: the lane arrays (…, nb) of the tuples
    ``f1`` (float), ``i1`` (int), ``b1`` (bool), ``u1`` (uint64), the (rows, nb) arrays ``f2``
    (float) and ``i2`` (int), the (nb, cols) arrays ``g2`` (float) and ``c2`` (int) and the
    (nb, rows, cols) array ``a3``.  One loop per kind: numba iterates a tuple only when its
    arrays share one type."""
    for a in f1:
        a[dst] = a[src]
    for a in i1:
        a[dst] = a[src]
    for a in b1:
        a[dst] = a[src]
    for a in u1:
        a[dst] = a[src]
    for a in f2:
        for k in range(a.shape[0]):
            a[k, dst] = a[k, src]
    for a in i2:
        for k in range(a.shape[0]):
            a[k, dst] = a[k, src]
    for a in g2:
        for k in range(a.shape[1]):
            a[dst, k] = a[src, k]
    for a in c2:
        for k in range(a.shape[1]):
            a[dst, k] = a[src, k]
    for k in range(a3.shape[1]):
        for m in range(a3.shape[2]):
            a3[dst, k, m] = a3[src, k, m]


def _dft_recursion(rr, r_old, yr, yi, sr, si, c, ns, n_win, w_re, w_im, wn_re, wn_im, sliding):
    """One sample rr into one bin of the DFT bank (eq. 18), on scalars: the bin's Y (yr, yi),
    rotating phasor s (sr, si) and sample count c; ``r_old`` the sample leaving a full
    sliding window.  Returns (yr, yi, sr, si, c, restarted): the block window restarts when
    full, the sliding window's phasor is renormalised."""
    restart = False
    if sliding:
        so_r = sr * wn_re - si * wn_im
        so_i = sr * wn_im + si * wn_re
        yr += rr * sr - r_old * so_r
        yi += rr * si - r_old * so_i
        c = min(ns + 1, n_win)
    else:
        restart = c >= n_win
        if restart:
            yr = 0.0
            yi = 0.0
            sr = 1.0
            si = 0.0
            c = 0
        yr += rr * sr
        yi += rr * si
        c += 1
    sr2 = sr * w_re - si * w_im
    si2 = sr * w_im + si * w_re
    if sliding:
        inv = 1.0 / np.hypot(sr2, si2)
        sr2 *= inv
        si2 *= inv
    return yr, yi, sr2, si2, c, restart


def _gate_differences(c0, c1, c2, c3, c4, c5):
    """Third differences e0, e1, e2 of the running sums C_k at lags 0..5 of the bin's lag
    (scalars): the boxed signal's second differences e_k, e_{k-L}, e_{k-2L}."""
    return (((c0 - 3.0 * c1) + 3.0 * c2) - c3, ((c1 - 3.0 * c2) + 3.0 * c3) - c4,
            ((c2 - 3.0 * c3) + 3.0 * c4) - c5)


def _gate_terms(pp, qq, nt, c0, c1, c2, c3, c4, c5):
    """The selective rule's gate sums P, Q and term count after one more term (scalars)."""
    e0, e1, e2 = _gate_differences(c0, c1, c2, c3, c4, c5)
    return pp + e1 * (e0 + e2), qq + e1 * e1, nt + 1.0


def _gate_terms_s(pp, qq, nt, ss, c0, c1, c2, c3, c4, c5):
    """:func:`_gate_terms` and the sum S = sum (e_k + e_{k-2L})^2 of the rod veto (scalars),
    from one set of differences."""
    e0, e1, e2 = _gate_differences(c0, c1, c2, c3, c4, c5)
    return pp + e1 * (e0 + e2), qq + e1 * e1, nt + 1.0, ss + (e0 + e2) * (e0 + e2)


def _rod_vetoed(pp, qq, nt, py, qy, sr, sy, qmin, gate_hi, gate_lo, k, misfit):
    """The rod veto (:func:`clearance.fdd.dft._rod_veto`, scalars): y's gate fails,
    ``(Q_y S_y - P_y^2) Q_r S_r < k (Q_r S_r - P_r^2) Q_y S_y`` and ``Q_y S_y - P_y^2 <
    misfit Q_y S_y``."""
    if _y_gate_passes(nt, py, qy, qmin, gate_hi, gate_lo):
        return False
    return (_y_fits_better(pp, qq, py, qy, sr, sy, k)
            and qy * sy - py * py < misfit * qy * sy)


def _y_gate_passes(nt, py, qy, qmin, gate_hi, gate_lo):
    """y's frequency gate (the bin's bounds on P_y / Q_y and the energy floor), scalars."""
    return qy > qmin * nt and nt > 0.0 and py >= gate_hi * qy and py <= gate_lo * qy


def _y_fits_better(pp, qq, py, qy, sr, sy, k):
    """``(Q_y S_y - P_y^2) Q_r S_r < k (Q_r S_r - P_r^2) Q_y S_y``: y's gated window is the
    better single-sinusoid fit by the factor k (items 7 and 10)."""
    qs_r = qq * sr
    qs_y = qy * sy
    return (qs_y - py * py) * qs_r < k * (qs_r - pp * pp) * qs_y


def _rod_rescued(pp, qq, nt, py, qy, sr, sy, qmin, gate_hi, gate_lo, k):
    """The rod rescue (:func:`clearance.fdd.dft._rescued`, scalars): y's gate passes and
    ``(Q_y S_y - P_y^2) Q_r S_r < k (Q_r S_r - P_r^2) Q_y S_y``."""
    return (_y_gate_passes(nt, py, qy, qmin, gate_hi, gate_lo)
            and _y_fits_better(pp, qq, py, qy, sr, sy, k))


def _window_ratio(yr, yi, sm, n_win, cy_re, cy_im, thr2):
    """The amplitude test's ratio of a full window without its gate (:func:`_selective_ratio`
    with the gate passed): mean-removed ``|Y'|^2`` over ``thr2``."""
    mean = sm / n_win
    pr = yr - mean * cy_re
    pi_ = yi - mean * cy_im
    return (pr * pr + pi_ * pi_) / thr2


def _selective_ratio(yr, yi, c, pp, qq, sm, nt, n_win, qmin, gate_hi, gate_lo, cy_re, cy_im,
                     thr2):
    """The selective rule's test of one bin (:func:`clearance.fdd.dft._selective`, scalars):
    rho^2 of Y (yr, yi) corrected by the window mean times the constant response C_Y, over
    the squared threshold ``thr2``, when the window is full (c >= n_win) and the gate sums
    P, Q pass (Q above its floor ``qmin`` per term, gate_hi Q <= P <= gate_lo Q); else 0."""
    ratio = 0.0
    if (c >= n_win and qq > qmin * nt and nt > 0.0
            and pp >= gate_hi * qq and pp <= gate_lo * qq):
        ratio = _window_ratio(yr, yi, sm, n_win, cy_re, cy_im, thr2)
    return ratio


def _dominance_factors(dominance, tab):
    """lambda^2, lambda_c^2 and whether the dominance test reads y too (table rows)."""
    lamc = tab[T_DOMINANCE_CONFIRMED, 0]
    return dominance * dominance, lamc * lamc, tab[T_DOMINANCE_ROD, 0] > 0.5


def _dominates(j, v, lim, run, run_y, rod, y_re, y_im, n_win, tab, aux):
    """The dominance test of column v's full window (:func:`_dominant_bin`): its mean-removed
    rho^2 against ``lim`` times the lower bins' largest partial rho^2 ``run`` on r_id, or, with
    ``rod``, the same on y against ``run_y``."""
    mean = aux[j, 2, v] / n_win[v]
    pr = y_re[j, v] - mean * tab[T_CY_RE, v]
    pi_ = y_im[j, v] - mean * tab[T_CY_IM, v]
    hn = 0.5 * n_win[v]
    own = (pr * pr + pi_ * pi_) / (hn * hn)
    ok = own >= lim * run
    if rod:
        mean = aux[j, 8, v] / n_win[v]
        pr = aux[j, 6, v] - mean * tab[T_CY_RE, v]
        pi_ = aux[j, 7, v] - mean * tab[T_CY_IM, v]
        ok = ok or (pr * pr + pi_ * pi_) / (hn * hn) >= lim * run_y
    return ok


def _partial_content(j, u, c, run, run_y, rod, y_re, y_im, s_re, s_im, tab, aux):
    """``run`` and ``run_y`` raised to column u's partial window of ``c`` samples (its
    mean-removed rho^2 with ``C_K = (1 - W^K)/(1 - W)`` from the phasor; of y with ``rod``)."""
    k = float(c)
    mean_k = aux[j, 2, u] / max(k, 1.0)
    om_r = 1.0 - s_re[j, u]
    om_i = -s_im[j, u]
    ck_r = om_r * tab[T_INV_RE, u] - om_i * tab[T_INV_IM, u]
    ck_i = om_r * tab[T_INV_IM, u] + om_i * tab[T_INV_RE, u]
    qr = y_re[j, u] - mean_k * ck_r
    qi = y_im[j, u] - mean_k * ck_i
    half = 0.5 * k
    run = max(run, (qr * qr + qi * qi) / (half * half))
    if rod:
        mean_k = aux[j, 8, u] / max(k, 1.0)
        qr = aux[j, 6, u] - mean_k * ck_r
        qi = aux[j, 7, u] - mean_k * ck_i
        run_y = max(run_y, (qr * qr + qi * qi) / (half * half))
    return run, run_y


def _dominant_bin(j, best, best_m, dominance, y_re, y_im, s_re, s_im, cnt, n_win, tab, aux):
    """Lower-bin dominance (:func:`clearance.fdd.dft._dominant`), the edge deferral
    (:func:`clearance.fdd.dft._deferred`, rows ``deferral``, ``defer_lo`` of ``tab``) and the
    neighbour decision (:func:`clearance.fdd.dft._neighbours`, row ``neighbour``) over this
    step's candidates (row 4 of ``aux``); the identified (ratio, bin) after them.

    Only at a step with a candidate (a full window that passed): from the lowest bin up,
    ``run`` is the largest partial-window rho^2 of the bins below m, from the bank's state
    after this update (``run_y`` the same of the rod position y, rows 6-8, with row
    ``dominance_rod``: a candidate then also passes if y's rho passes against ``run_y``);
    a candidate that fails is cleared in row 4.  Row 5 remembers that a
    bin passed: it is then confirmed and its test uses lambda_c (row ``dominance_confirmed``
    of ``tab``; 0: no test).  A candidate m < M - 1 whose gate sums put its frequency less
    than delta above its lower edge waits unless bin m+1's window ends at this step too.
    Then, where bins m and m+1 both remain, bin m+1's gate sums
    (rows 0, 1) decide between them (each pair judged on the candidates before the
    decision), and the largest remaining ratio wins; ties go to the lowest m, as numpy's
    argmax.
    """
    M = n_win.shape[0]
    lam2, lamc2, rod = _dominance_factors(dominance, tab)
    run = 0.0
    run_y = 0.0
    for mm in range(M):
        m = M - 1 - mm
        c = cnt[j, m]
        ratio = aux[j, 4, m]
        if ratio > 1.0:
            lim = lamc2 if aux[j, 5, m] > 0.5 else lam2
            if not _dominates(j, m, lim, run, run_y, rod, y_re, y_im, n_win, tab, aux):
                aux[j, 4, m] = 0.0
            aux[j, 5, m] = 1.0
        elif c < n_win[m]:
            run, run_y = _partial_content(j, m, c, run, run_y, rod, y_re, y_im, s_re, s_im,
                                          tab, aux)
    if tab[T_DEFERRAL, 0] > 0.0:
        for m in range(M - 1):
            if (aux[j, 4, m] > 1.0 and cnt[j, m + 1] < n_win[m + 1]
                    and aux[j, 0, m] >= tab[T_DEFER_LO, m] * aux[j, 1, m]):
                aux[j, 4, m] = 0.0
    if tab[T_NEIGHBOUR, 0] > 0.5:
        pre_next = aux[j, 4, M - 1] > 1.0
        for mm in range(1, M):
            m = M - 1 - mm
            pre = aux[j, 4, m] > 1.0
            if pre and pre_next:
                if aux[j, 0, m + 1] < tab[T_EDGE_HI, m + 1] * aux[j, 1, m + 1]:
                    aux[j, 4, m + 1] = 0.0
                else:
                    aux[j, 4, m] = 0.0
            pre_next = pre
    for mm in range(M):
        m = M - 1 - mm
        ratio = aux[j, 4, m]
        if ratio > 1.0 and ratio >= best:
            best = ratio
            best_m = m
    return best, best_m


def _ending_column(j, m, hop, cnt, n_win):
    """The column of bin m whose window ends at this step (count full), or -1 (dft_hop)."""
    for s in range(hop):
        v = m * hop + s
        if cnt[j, v] >= n_win[v]:
            return v
    return -1


def _dominant_bin_hop(j, dominance, y_re, y_im, s_re, s_im, cnt, n_win, tab, aux, hop):
    """:func:`_dominant_bin` with staggered windows (``dft_hop`` > 1;
    :func:`clearance.fdd.dft._hop_ratios`): per bin, the column whose window ends at this step
    is its candidate (its ratio in row 4), the dominance test reads each lower bin's longest
    partial window (none where one of its windows ends now), the confirmation flag is row 5
    of a bin's first column, and the edge and first-window deferrals and the neighbour
    decision read the candidate column's gate sums; a candidate that passes the dominance
    test with the factor ``dft_first_clear`` (row T_FIRST_CLEAR, item 9 of
    :mod:`clearance.fdd.dft`) is not held by the first-window deferral.  Row 4 of a bin's
    first column then holds the bin's candidate ratio; returns the identified (ratio, bin)."""
    M = n_win.shape[0] // hop
    lam2, lamc2, rod = _dominance_factors(dominance, tab)
    clear_f = tab[T_FIRST_CLEAR, 0]
    clear2 = clear_f * clear_f
    clear_bits = 0  # bit m: bin m's candidate dominates clearly (item 9)
    run = 0.0
    run_y = 0.0
    # candidates first (before any row 4 of a first column is overwritten)
    for m in range(M):
        v = _ending_column(j, m, hop, cnt, n_win)
        aux[j, 4, m * hop] = aux[j, 4, v] if v >= 0 else 0.0
    for mm in range(M):
        m = M - 1 - mm
        v = _ending_column(j, m, hop, cnt, n_win)
        ratio = aux[j, 4, m * hop]
        if ratio > 1.0 and dominance > 0.0:
            first = m * hop
            lim = lamc2 if aux[j, 5, first] > 0.5 else lam2
            if not _dominates(j, v, lim, run, run_y, rod, y_re, y_im, n_win, tab, aux):
                aux[j, 4, first] = 0.0
            elif clear2 > 0.0 and _dominates(j, v, clear2, run, run_y, rod, y_re, y_im, n_win,
                                             tab, aux):
                clear_bits |= 1 << m
            aux[j, 5, first] = 1.0
        elif v < 0:
            lp = -1
            kmax = 0
            for s in range(hop):
                u = m * hop + s
                c = cnt[j, u]
                if c > 0 and c < n_win[u] and c > kmax:
                    kmax = c
                    lp = u
            if lp >= 0:
                run, run_y = _partial_content(j, lp, kmax, run, run_y, rod, y_re, y_im, s_re,
                                              s_im, tab, aux)
    deferral = tab[T_DEFERRAL, 0]
    first_deferral = tab[T_FIRST_DEFERRAL, 0]
    if deferral > 0.0 or first_deferral > 0.0:
        for m in range(M - 1):
            if aux[j, 4, m * hop] > 1.0 and _ending_column(j, m + 1, hop, cnt, n_win) < 0:
                v = _ending_column(j, m, hop, cnt, n_win)
                pp = aux[j, 0, v]
                qq = aux[j, 1, v]
                wait = deferral > 0.0 and pp >= tab[T_DEFER_LO, v] * qq
                near1 = pp >= tab[T_DEFER1_LO, v] * qq or (
                    tab[T_FIRST_DEFERRAL_ROD, 0] > 0.0
                    and aux[j, 9, v] >= tab[T_DEFER1Y_LO, v] * aux[j, 10, v])  # item 10
                if (first_deferral > 0.0 and aux[j, 3, v] < n_win[v] and near1
                        and not (clear_bits >> m) & 1):
                    wait = True
                if wait:
                    aux[j, 4, m * hop] = 0.0
    if tab[T_NEIGHBOUR, 0] > 0.5:
        pre_next = aux[j, 4, (M - 1) * hop] > 1.0
        for mm in range(1, M):
            m = M - 1 - mm
            pre = aux[j, 4, m * hop] > 1.0
            if pre and pre_next:
                v = _ending_column(j, m + 1, hop, cnt, n_win)
                if aux[j, 0, v] < tab[T_EDGE_HI, v] * aux[j, 1, v]:
                    aux[j, 4, (m + 1) * hop] = 0.0
                else:
                    aux[j, 4, m * hop] = 0.0
            pre_next = pre
    best = 0.0
    best_m = -1
    for mm in range(M):
        m = M - 1 - mm
        ratio = aux[j, 4, m * hop]
        if ratio > 1.0 and ratio >= best:
            best = ratio
            best_m = m
    return best, best_m


def _dft_update(j, rr, ry, y_re, y_im, s_re, s_im, cnt, n_seen, buf, nmax, w_re, w_im, wn_re,
                wn_im, n_win, tab, min_count, sliding, aux):
    """One sample into scenario j's DFT bank (eq. 18, 20); the identified bin or -1.

    ``rr`` is the residual sample r_id, ``ry`` the measured rod position y (read only with the
    table's row ``dominance_rod``: the dominance test's second signal, aux rows 6-8).

    Same order of operations as :func:`clearance.fdd.dft.dft_bank_update`.  ``tab`` is the
    (len(DFT_TABLE_ROWS), M) table of constants (squared thresholds, the selective rule's
    lag, gate bounds, constant response C_Y, gate energy floor, dominance factor and
    1/(1 - W)); ``aux`` (nb, DFT_AUX_ROWS, M) the selective rule's state (gate sums P, Q, the
    window sum, the number of gate terms, and this step's scratch rows); ``buf`` its ring
    buffer of running sums.  Per bin: :func:`_dft_recursion`, then :func:`_gate_terms` and
    :func:`_selective_ratio` (selective rule) or the plain threshold test; then
    :func:`_dominant_bin`.
    """
    M = n_win.shape[0]
    ns = n_seen[j]
    best = 0.0
    best_m = -1
    selective = tab[T_SELECTIVE, 0] > 0.5
    dominance = tab[T_DOMINANCE, 0]
    # candidates go to _dominant_bin
    hop = int(tab[T_HOP, 0]) if selective else 1
    decide = (dominance > 0.0 or tab[T_NEIGHBOUR, 0] > 0.5 or tab[T_DEFERRAL, 0] > 0.0
              or hop > 1)
    rod = tab[T_DOMINANCE_ROD, 0] > 0.5
    n_cand = 0
    c0 = 0.0
    cy0 = 0.0
    veto = tab[T_ROD_VETO, 0] > 0.0
    if selective:  # buf holds the running sum C_k = r_0 + ... + r_k since the bank start
        c_prev = buf[j, (ns - 1) % nmax] if ns > 0 else 0.0
        c0 = c_prev + rr
        if veto:  # and, after it, that of y
            cy0 = (buf[j, nmax + (ns - 1) % nmax] if ns > 0 else 0.0) + ry
    for m in range(M):
        if hop > 1 and cnt[j, m] < 0:  # a staggered column before its first window
            cnt[j, m] += 1
            aux[j, 4, m] = 0.0
            continue
        r_old = 0.0
        if sliding and ns >= n_win[m]:
            r_old = buf[j, (ns - n_win[m]) % nmax]
        sr0 = s_re[j, m]  # the phasor this sample is weighted with (1 after a restart)
        si0 = s_im[j, m]
        yr, yi, sr2, si2, c, restart = _dft_recursion(
            rr, r_old, y_re[j, m], y_im[j, m], s_re[j, m], s_im[j, m], cnt[j, m], ns, n_win[m],
            w_re[m], w_im[m], wn_re[m], wn_im[m], sliding)
        y_re[j, m] = yr
        y_im[j, m] = yi
        s_re[j, m] = sr2
        s_im[j, m] = si2
        cnt[j, m] = c
        if selective:
            pp = aux[j, 0, m]
            qq = aux[j, 1, m]
            sm = aux[j, 2, m]
            nt = aux[j, 3, m]
            if restart:
                pp = 0.0
                qq = 0.0
                sm = 0.0
                nt = 0.0
            lag = int(tab[T_LAG, m])
            if veto:
                if restart:
                    for row in range(9, 13):
                        aux[j, row, m] = 0.0
                if ns >= 5 * lag:
                    pp, qq, nt, ss = _gate_terms_s(
                        pp, qq, nt, aux[j, 11, m], c0, buf[j, (ns - lag) % nmax],
                        buf[j, (ns - 2 * lag) % nmax], buf[j, (ns - 3 * lag) % nmax],
                        buf[j, (ns - 4 * lag) % nmax], buf[j, (ns - 5 * lag) % nmax])
                    aux[j, 11, m] = ss
                    py, qy, _nty, sy = _gate_terms_s(
                        aux[j, 9, m], aux[j, 10, m], 0.0, aux[j, 12, m], cy0,
                        buf[j, nmax + (ns - lag) % nmax], buf[j, nmax + (ns - 2 * lag) % nmax],
                        buf[j, nmax + (ns - 3 * lag) % nmax],
                        buf[j, nmax + (ns - 4 * lag) % nmax],
                        buf[j, nmax + (ns - 5 * lag) % nmax])
                    aux[j, 9, m] = py
                    aux[j, 10, m] = qy
                    aux[j, 12, m] = sy
            elif ns >= 5 * lag:
                pp, qq, nt = _gate_terms(
                    pp, qq, nt, c0, buf[j, (ns - lag) % nmax], buf[j, (ns - 2 * lag) % nmax],
                    buf[j, (ns - 3 * lag) % nmax], buf[j, (ns - 4 * lag) % nmax],
                    buf[j, (ns - 5 * lag) % nmax])
            sm += rr
            if rod:
                gr = aux[j, 6, m]
                gi = aux[j, 7, m]
                gs = aux[j, 8, m]
                if restart:
                    gr = 0.0
                    gi = 0.0
                    gs = 0.0
                    sr0 = 1.0
                    si0 = 0.0
                aux[j, 6, m] = gr + ry * sr0
                aux[j, 7, m] = gi + ry * si0
                aux[j, 8, m] = gs + ry
            aux[j, 0, m] = pp
            aux[j, 1, m] = qq
            aux[j, 2, m] = sm
            aux[j, 3, m] = nt
            ratio = _selective_ratio(yr, yi, c, pp, qq, sm, nt, n_win[m], tab[T_GATE_QMIN, m],
                                     tab[T_GATE_HI, m], tab[T_GATE_LO, m], tab[T_CY_RE, m],
                                     tab[T_CY_IM, m], tab[T_THR2, m])
            if veto and ratio > 1.0 and _rod_vetoed(
                    pp, qq, nt, aux[j, 9, m], aux[j, 10, m], aux[j, 11, m], aux[j, 12, m],
                    tab[T_GATE_QMIN, m], tab[T_GATE_HI, m], tab[T_GATE_LO, m],
                    tab[T_ROD_VETO, 0], tab[T_ROD_VETO_MISFIT, 0]):
                ratio = 0.0
            elif (veto and ratio <= 1.0 and c >= n_win[m] and tab[T_ROD_RESCUE, 0] > 0.0
                  and _rod_rescued(pp, qq, nt, aux[j, 9, m], aux[j, 10, m], aux[j, 11, m],
                                   aux[j, 12, m], tab[T_GATE_QMIN, m], tab[T_GATE_HI, m],
                                   tab[T_GATE_LO, m], tab[T_ROD_RESCUE, 0])):
                ratio = _window_ratio(yr, yi, sm, n_win[m], tab[T_CY_RE, m], tab[T_CY_IM, m],
                                      tab[T_THR2, m])  # item 10: y's gate for r_id's
            if decide:
                aux[j, 4, m] = ratio  # this step's candidate, decided in _dominant_bin
                n_cand += ratio > 1.0
            elif ratio > 1.0 and ratio > best:
                best = ratio
                best_m = m
        else:
            ratio = (yr * yr + yi * yi) / tab[T_THR2, m]
            if c >= min_count[m] and ratio > 1.0 and ratio > best:
                best = ratio
                best_m = m
    if selective and n_cand > 0:
        if hop > 1:
            best, best_m = _dominant_bin_hop(j, dominance, y_re, y_im, s_re, s_im, cnt,
                                             n_win, tab, aux, hop)
        else:
            best, best_m = _dominant_bin(j, best, best_m, dominance, y_re, y_im, s_re, s_im,
                                         cnt, n_win, tab, aux)
    if sliding:
        buf[j, ns % nmax] = rr
    elif selective:
        buf[j, ns % nmax] = c0
        if veto:
            buf[j, nmax + ns % nmax] = cy0
    n_seen[j] = ns + 1
    return best_m
