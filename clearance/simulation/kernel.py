"""The fused compiled kernel: all scenarios of a block through all time steps in one loop.

Layout (docs/design.md §10): structure of arrays, a block of scenarios innermost and the time loop
outermost, ``prange`` over blocks.  Each step runs two passes over the block: a branch-free
pass through the plant and the residual/evaluation chain (the same ufunc-only functions as
the numpy path, compiled and inlined), and a pass over the scenarios whose DFT bank is
running.  No (batch × time) array exists unless time histories are asked for, and then only
for those scenarios.  The random streams are counter-based (:mod:`clearance.rng`), so a
scenario's result does not depend on its block, its position, the block size or the thread
count.
"""

from __future__ import annotations

import numpy as np
from numba.np.unsafe.ndarray import to_fixed_tuple

from clearance._vrng import fill_normal_pairs, sin_cycles
from clearance.fdd.evaluation import narendra_step
from clearance.fdd.lpv import lpv_coefficients_at, lpv_gain
from clearance.fdd.residual import residual_step_pair
from clearance.models.actuator import actuator_substep
from clearance.models.aircraft import (
    FCS_SCHEDULE_SIZE,
    FCS_STATE_SIZE,
    airframe_derivs,
    fcs_step_scheduled,
    hinge_condition,
)
from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, tas_to_cas
from clearance.models.turbulence import DRYDEN_STATE_SIZE, discrete_gust, dryden_step
from clearance.rng import STREAM_SENSOR, STREAM_TURBULENCE
from clearance.simulation.maneuvers import (
    MANEUVER_CONSTANTS,
    apply_fault,
    maneuver_constants,
    maneuver_inputs_at,
)

#: Rows of the per-scenario float inputs ``fin`` (shape (NFIN, B)).
FIN_ROWS = (
    "v0", "alpha0", "theta0", "h0", "x0", "de_trim", "thrust_trim", "vcas_trim", "qbar_trim",
    "mass", "xcg", "m_est", "xcg_est", "err_vcas_kt", "err_h_ft", "man_start", "man_p1",
    "man_p2", "man_p3", "f_amp", "f_freq", "f_phase", "f_offset", "f_hold", "rod_per_rad",
    "qbar_hinge0", "alpha_t0", "g_onset", "g_rate", "g_amp_u", "g_amp_w",
)
#: Rows of the per-scenario integer inputs ``iin`` (shape (NIIN, B)).
IIN_ROWS = ("man_kind", "f_kind", "n_f", "win", "n_steps", "hist_slot")
#: Rows of the float outputs ``fout``.
FOUT_ROWS = ("max_theta", "max_theta_win")
#: Rows of the integer outputs ``iout``.
IOUT_ROWS = ("t_det_step", "id_step", "id_bin", "div_step")
#: Recorded history channels, in order (shape (H, NREC, T+1)).
REC_ROWS = ("stick", "u_mm", "u_eff_mm", "x_mm", "y_mm", "fault_mm", "r_mm", "theta", "k_lpv",
            "v_tas_ms", "alpha_rad", "q_rad_s", "pitch_rad", "h_m", "nz", "ug_ms", "wg_ms")

NFIN, NIIN = len(FIN_ROWS), len(IIN_ROWS)
#: Leading fields of DrydenCoefficients that dryden_step reads.
DRYDEN_COEF_SIZE = 8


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


def run_blocks(Pa, Pact, Pl, rc, nc, alpha_n, threshold, sigma, quant, ts, open_loop,
               ol_gain_mm, fin, iin, fcs0, fsch, dry0, dryc, bp_t, bp_v, nkey, wkey, T, w_re, w_im,
               wn_re, wn_im, n_win, thr2, min_count, sliding, block, rec, rec_y, rres, fout, iout):
    """Advance every scenario through T steps: ``prange`` over blocks of ``block`` scenarios.

    Parameters are the prepared arrays of :mod:`clearance.simulation.kernel_driver`; outputs
    are written into ``fout`` (NFOUT, B), ``iout`` (NIOUT, B) and, for the scenarios whose
    ``hist_slot`` >= 0, into ``rec`` (H, NREC, T+1) and ``rec_y`` (H, M, T+1).
    """
    B = fin.shape[1]
    nblk = (B + block - 1) // block
    for bk in prange(nblk):  # noqa: F821 (numba.prange, injected by clearance._jit)
        i0 = bk * block
        nb = min(B, i0 + block) - i0
        run_block(i0, nb, Pa, Pact, Pl, rc, nc, alpha_n, threshold, sigma, quant, ts,
                  open_loop, ol_gain_mm, fin, iin, fcs0, fsch, dry0, dryc, bp_t, bp_v, nkey, wkey,
                  T,
                  w_re, w_im, wn_re, wn_im, n_win, thr2, min_count, sliding, rec, rec_y, rres,
                  fout, iout)


def run_block(i0, nb, Pa, Pact, Pl, rc, nc, alpha_n, threshold, sigma, quant, ts, open_loop,
              ol_gain_mm, fin, iin, fcs0, fsch, dry0, dryc, bp_t, bp_v, nkey, wkey, T, w_re, w_im,
              wn_re, wn_im, n_win, thr2, min_count, sliding, rec, rec_y, rres, fout, iout):
    """Scenarios i0 .. i0+nb-1 through all T steps (one thread).

    Each step runs in phases, each a loop over the block: (1) inputs, control law, fault and
    load condition; (2) the actuator sub-steps, sub-step loop outside and the block inside so
    that the arithmetic vectorises; (3) the airframe update; (4) sensor, residual and
    evaluation; (5) bookkeeping, decision and the DFT bank for the scenarios where it runs.
    """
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
    live = np.ones(nb, np.bool_)
    fcs = np.empty((FCS_STATE_SIZE, nb))
    dry = np.empty((DRYDEN_STATE_SIZE, nb))
    y_re = np.zeros((nb, M))
    y_im = np.zeros((nb, M))
    s_re = np.ones((nb, M))
    s_im = np.zeros((nb, M))
    cnt = np.zeros((nb, M), np.int64)
    started = np.zeros(nb, np.bool_)
    active = np.zeros(nb, np.bool_)
    n_seen = np.zeros(nb, np.int64)
    buf = np.zeros((nb, nmax if (sliding or thr2[1, 0] > 0.5) else 1))
    dft_aux = np.zeros((nb, DFT_AUX_ROWS, M))  # selective rule: gate sums, window sum, scratch
    any_hist = False
    any_profile = False
    fill_normal_pairs(nkey, i0, nb, STREAM_SENSOR, np.uint64(0), f_buf, b_buf, zs, spare)
    keep_r = rres.shape[1] > 1  # residual histories of every scenario (residual library)
    for j in range(nb):
        i = i0 + j
        V[j] = fin[0, i]
        al[j] = fin[1, i]
        th[j] = fin[2, i]
        h[j] = fin[3, i]
        x[j] = fin[4, i]
        thrust[j] = fin[6, i]
        offset[j] = fin[22, i]
        mc = maneuver_constants(fin[16, i], fin[17, i], fin[18, i])
        for k in range(MANEUVER_CONSTANTS):
            man_c[k, j] = mc[k]
        if open_loop:  # the trim condition throughout: set once, not per step
            qb_a[j] = fin[25, i]
            k1[5, j] = np.nan  # no aircraft in open-loop mode
            k1[4, j] = h[j]  # scheduling altitude
            vcas_a[j] = fin[7, i]
        for k in range(FCS_STATE_SIZE):
            fcs[k, j] = fcs0[k, i]
        for k in range(DRYDEN_STATE_SIZE):
            dry[k, j] = dry0[k, i]
        # sensor draw 0 is the cosine half of pair 0, draw 1 its sine half (rng.sensor_normal)
        y[j] = x[j] + sigma * zs[j]
        if quant > 0.0:
            y[j] = quant * np.round(y[j] / quant)
        fout[0, i] = 0.0
        fout[1, i] = -np.inf
        for k in range(4):
            iout[k, i] = -1
        if iin[0, i] == 7:
            any_profile = True
        hs = iin[5, i]
        if hs >= 0:
            any_hist = True
            rec[hs, 3, 0] = x[j]
            rec[hs, 4, 0] = y[j]
            rec[hs, 1, 0] = x[j]
            rec[hs, 2, 0] = x[j]
            rec[hs, 9, 0] = V[j]
            rec[hs, 10, 0] = al[j]
            rec[hs, 12, 0] = th[j]
            rec[hs, 13, 0] = h[j]
    n_live = nb

    for n in range(T):
        if n_live == 0:
            break
        t = n * ts
        un = np.uint64(n)
        # ---- phase 1: inputs, control law, fault, load condition ---------------------
        fill_normal_pairs(wkey, i0, nb, STREAM_TURBULENCE, un, f_buf, b_buf, zu_a, zw_a)
        if any_profile:
            for j in range(nb):
                i = i0 + j
                prof_a[j] = 0.0
                if iin[0, i] == 7:
                    prof_a[j] = _profile_at(bp_t, bp_v, prof_cur, j, i, t - fin[15, i])
        # turbulence and manoeuvre inputs (branch-free over the block)
        for j in range(nb):
            i = i0 + j
            ds, ug, wg = dryden_step((dry[0, j], dry[1, j], dry[2, j]),
                                     to_fixed_tuple(dryc[:, i], DRYDEN_COEF_SIZE),
                                     zu_a[j], zw_a[j])
            dry[0, j] = ds[0]
            dry[1, j] = ds[1]
            dry[2, j] = ds[2]
            gust[0, j] = ug + discrete_gust(t, fin[27, i], fin[28, i], fin[29, i])
            gust[1, j] = wg + discrete_gust(t, fin[27, i], fin[28, i], fin[30, i])
        for j in range(nb):
            i = i0 + j
            stick, fpa_mode, gamma_cmd, phi, dvcas = maneuver_inputs_at(
                iin[0, i], fin[15, i], fin[16, i], fin[17, i], man_c[0, j], man_c[1, j],
                man_c[2, j], man_c[3, j], man_c[4, j], prof_a[j], t)
            stick_a[j] = stick
            man_a[0, j] = fpa_mode
            man_a[1, j] = gamma_cmd
            man_a[2, j] = dvcas
            phi_a[j] = phi
        if open_loop:
            for j in range(nb):
                i = i0 + j
                u = fin[4, i] + ol_gain_mm * stick_a[j]
                u_a[j] = min(max(u, Pact.rod_min_mm), Pact.rod_max_mm)
                at_a[j] = fin[26, i] + gust[1, j] / V[j]
        else:
            for j in range(nb):
                i = i0 + j
                rpr = fin[24, i]
                ug = gust[0, j]
                wg = gust[1, j]
                d = airframe_derivs(Pa, V[j], al[j], q[j], th[j], h[j], x[j] / rpr, thrust[j],
                                    fin[9, i], fin[10, i], ug, wg, phi_a[j])
                for k in range(6):
                    k1[k, j] = d[k]
                vcas = tas_to_cas(V[j] + ug, h[j])  # air data: the air-relative speed
                vcas_a[j] = vcas
                fs, de_cmd, thrust_next = fcs_step_scheduled(
                    Pa, to_fixed_tuple(fsch[:, i], FCS_SCHEDULE_SIZE),
                    to_fixed_tuple(fcs[:, j], FCS_STATE_SIZE), fin[5, i], fin[6, i],
                    fin[7, i], V[j], al[j], q[j], th[j], h[j], d[5], vcas, stick_a[j],
                    man_a[0, j], man_a[1, j], phi_a[j], man_a[2, j], ts)
                for k in range(FCS_STATE_SIZE):
                    fcs[k, j] = fs[k]
                thr_next[j] = thrust_next
                u = de_cmd * rpr
                u_a[j] = min(max(u, Pact.rod_min_mm), Pact.rod_max_mm)
                qb, at = hinge_condition(Pa, V[j], al[j], q[j], h[j], ug, wg)
                qb_a[j] = qb
                at_a[j] = at
        # OFC (branch-free; the sinusoid from the cycle fraction, exact range reduction)
        for j in range(nb):
            i = i0 + j
            nf = iin[2, i]
            act = 1.0 * (n >= nf)
            first = 1.0 * (n == nf) * (iin[1, i] == 2) * (fin[23, i] > 0.0)
            offset[j] = offset[j] + first * (u_a[j] - offset[j])
            cyc = fin[20, i] * ((n - nf) * ts) + fin[21, i] * (0.5 / np.pi)
            sv = fin[19, i] * sin_cycles(cyc - np.floor(cyc))
            f = sv if act > 0.0 else 0.0  # a select: before the onset nothing (even NaN) leaks
            f_a[j] = f
            ue_a[j] = apply_fault(iin[1, i], u_a[j], f, act, offset[j])
            xn[j] = x[j]
        if any_hist:
            for j in range(nb):
                i = i0 + j
                hs = iin[5, i]
                if hs >= 0:
                    rec[hs, 0, n] = stick_a[j]
                    rec[hs, 1, n] = u_a[j]
                    rec[hs, 2, n] = ue_a[j]
                    rec[hs, 5, n] = f_a[j]
                    rec[hs, 14, n] = k1[5, j]
                    rec[hs, 15, n] = gust[0, j]
                    rec[hs, 16, n] = gust[1, j]
        # ---- phase 2: actuator sub-steps (vectorisable over the block) -----------------
        for _ in range(nsub):
            for j in range(nb):
                xn[j] = actuator_substep(Pact, xn[j], ue_a[j], qb_a[j], at_a[j], hsub)
        # ---- phase 3: airframe (Heun, elevator at x_n then x_{n+1}) --------------------
        if not open_loop:
            for j in range(nb):
                i = i0 + j
                rpr = fin[24, i]
                sp0 = V[j] + ts * k1[0, j]
                sp1 = al[j] + ts * k1[1, j]
                sp2 = q[j] + ts * k1[2, j]
                sp3 = th[j] + ts * k1[3, j]
                sp4 = h[j] + ts * k1[4, j]
                k2 = airframe_derivs(Pa, sp0, sp1, sp2, sp3, sp4, xn[j] / rpr, thrust[j],
                                     fin[9, i], fin[10, i], gust[0, j], gust[1, j], phi_a[j])
                V[j] = V[j] + 0.5 * ts * (k1[0, j] + k2[0])
                al[j] = al[j] + 0.5 * ts * (k1[1, j] + k2[1])
                q[j] = q[j] + 0.5 * ts * (k1[2, j] + k2[2])
                th[j] = th[j] + 0.5 * ts * (k1[3, j] + k2[3])
                h_new = h[j] + 0.5 * ts * (k1[4, j] + k2[4])
                # scheduling uses V_cas and h at t_n: keep h_n until phase 4
                k1[4, j] = h[j]
                h[j] = h_new
                thrust[j] = thr_next[j]
        # ---- phase 4a: sensor noise (draw n+1: a new pair when n+1 is even) ------------
        if (n + 1) % 2 == 0:
            fill_normal_pairs(nkey, i0, nb, STREAM_SENSOR, np.uint64((n + 1) // 2), f_buf, b_buf,
                              zs, spare)
        else:
            for j in range(nb):
                zs[j] = spare[j]
        # ---- phase 4b: measurement, LPV gain, residual, evaluation (vectorisable) -------
        # the scheduling point (V_cas, h at t_n with their errors); in open-loop mode it is
        # the trim point throughout (set before the loop), so the coefficients are computed
        # once
        if n == 0 or not open_loop:
            for j in range(nb):
                i = i0 + j
                vkt = vcas_a[j] / KT_TO_MS + fin[13, i]
                hft = k1[4, j] / FT_TO_M + fin[14, i]
                c0, c1, c2 = lpv_coefficients_at(Pl, vkt, hft, fin[11, i], fin[12, i])
                lc0[j] = c0
                lc1[j] = c1
                lc2[j] = c2
        for j in range(nb):
            i = i0 + j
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
            if keep_r and n < iin[4, i]:
                rres[i, n + 1] = r_new
            x[j] = xn[j]
            y[j] = y_new
            kl_a[j] = kl
        if any_hist:
            for j in range(nb):
                hs = iin[5, i0 + j]
                if hs >= 0:
                    rec[hs, 8, n] = kl_a[j]
        # ---- phase 5: bookkeeping and decision (branch-free), then the DFT bank ---------
        m1 = n + 1
        n_bad = 0
        n_live = 0
        n_act = 0
        for j in range(nb):
            i = i0 + j
            lv = live[j] & (m1 <= iin[4, i])
            total = V[j] + al[j] + q[j] + th[j] + h[j] + x[j] + r[j] + xi[j]
            ok = np.isfinite(total)  # a sum is finite only if every term is
            bad = lv & ~ok
            lv = lv & ok
            bad_a[j] = bad
            n_bad += bad
            live[j] = lv
            n_live += lv
            te = theta_e[j]
            mt = fout[0, i]
            fout[0, i] = max(mt, te) if lv else mt
            nf = iin[2, i]
            inwin = lv & (m1 >= nf) & (m1 <= nf + iin[3, i])
            mw = fout[1, i]
            fout[1, i] = max(mw, te) if inwin else mw
            fire = lv & (te >= threshold)
            first_alarm = fire & ~alarm[j]
            iout[0, i] = m1 if first_alarm else iout[0, i]
            alarm[j] = alarm[j] | fire
            start = first_alarm & ~started[j]
            started[j] = started[j] | start
            ac = (active[j] | start) & lv
            active[j] = ac
            n_act += ac
        if n_bad > 0:
            for j in range(nb):
                if bad_a[j]:
                    i = i0 + j
                    iout[3, i] = m1
                    V[j] = fin[0, i]
                    al[j] = fin[1, i]
                    q[j] = 0.0
                    th[j] = fin[2, i]
                    h[j] = fin[3, i]
                    x[j] = fin[4, i]
                    y[j] = x[j]
                    r[j] = 0.0
                    rid[j] = 0.0
                    xi[j] = 0.0
                    theta_e[j] = 0.0
                    for k in range(FCS_STATE_SIZE):
                        fcs[k, j] = fcs0[k, i]
                    thrust[j] = fin[6, i]
        if n_act > 0:
            for j in range(nb):
                if active[j]:
                    i = i0 + j
                    # thr2 is the (DFT_TABLE_ROWS, M) table of kernel_driver.dft_table
                    best_m = _dft_update(j, rid[j], y_re, y_im, s_re, s_im, cnt, n_seen, buf,
                                         nmax, w_re, w_im, wn_re, wn_im, n_win, thr2,
                                         min_count, sliding, dft_aux)
                    if best_m >= 0:
                        active[j] = False
                        iout[1, i] = m1
                        iout[2, i] = best_m
        if any_hist:
            for j in range(nb):
                i = i0 + j
                hs = iin[5, i]
                if hs >= 0 and m1 <= iin[4, i]:
                    rec[hs, 3, m1] = x[j]
                    rec[hs, 4, m1] = y[j]
                    rec[hs, 6, m1] = r[j]
                    rec[hs, 7, m1] = theta_e[j]
                    rec[hs, 9, m1] = V[j]
                    rec[hs, 10, m1] = al[j]
                    rec[hs, 11, m1] = q[j]
                    rec[hs, 12, m1] = th[j]
                    rec[hs, 13, m1] = h[j]
                    for m in range(M):
                        rec_y[hs, m, m1] = np.hypot(y_re[j, m], y_im[j, m])


#: Rows of the DFT constants table passed to :func:`_dft_update` (see kernel_driver.dft_table).
DFT_TABLE_ROWS = ("thr2", "selective", "lag", "gate_lo", "gate_hi", "cy_re", "cy_im",
                  "gate_qmin", "dominance", "inv_re", "inv_im")
#: Rows of the selective rule's per-bin state ``aux`` of :func:`_dft_update`: the gate sums P
#: and Q, the window sum of r, the number of gate terms, three scratch rows of this step for
#: the dominance test (the bin's candidate ratio, its rho^2, its partial window's rho^2) and
#: whether one of the bin's full windows passed (the confirmation that waives the test).
DFT_AUX_ROWS = 8


def _dft_update(j, rr, y_re, y_im, s_re, s_im, cnt, n_seen, buf, nmax, w_re, w_im, wn_re,
                wn_im, n_win, tab, min_count, sliding, aux):
    """One sample into scenario j's DFT bank (eq. 18, 20); the identified bin or -1.

    Same order of operations as :func:`clearance.fdd.dft.dft_bank_update`.  ``tab`` is the
    (len(DFT_TABLE_ROWS), M) table of constants (squared thresholds, the selective rule's
    lag, gate bounds, constant response C_Y, gate energy floor, dominance factor and
    1/(1 - W)); ``aux`` (nb, DFT_AUX_ROWS, M) the selective rule's state (gate sums P, Q, the
    window sum, the number of gate terms, and this step's scratch rows); ``buf`` its ring
    buffer of running sums.
    """
    M = n_win.shape[0]
    ns = n_seen[j]
    best = 0.0
    best_m = -1
    selective = tab[1, 0] > 0.5
    dominance = tab[8, 0]
    c0 = 0.0
    if selective:  # buf holds the running sum C_k = r_0 + ... + r_k since the bank start
        c_prev = buf[j, (ns - 1) % nmax] if ns > 0 else 0.0
        c0 = c_prev + rr
    for m in range(M):
        yr = y_re[j, m]
        yi = y_im[j, m]
        sr = s_re[j, m]
        si = s_im[j, m]
        restart = False
        if sliding:
            r_old = 0.0
            if ns >= n_win[m]:
                r_old = buf[j, (ns - n_win[m]) % nmax]
            so_r = sr * wn_re[m] - si * wn_im[m]
            so_i = sr * wn_im[m] + si * wn_re[m]
            yr += rr * sr - r_old * so_r
            yi += rr * si - r_old * so_i
            c = min(ns + 1, n_win[m])
        else:
            c = cnt[j, m]
            restart = c >= n_win[m]
            if restart:
                yr = 0.0
                yi = 0.0
                sr = 1.0
                si = 0.0
                c = 0
            yr += rr * sr
            yi += rr * si
            c += 1
        sr2 = sr * w_re[m] - si * w_im[m]
        si2 = sr * w_im[m] + si * w_re[m]
        if sliding:
            inv = 1.0 / np.hypot(sr2, si2)
            sr2 *= inv
            si2 *= inv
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
            lag = int(tab[2, m])
            if ns >= 5 * lag:
                c1 = buf[j, (ns - lag) % nmax]
                c2 = buf[j, (ns - 2 * lag) % nmax]
                c3 = buf[j, (ns - 3 * lag) % nmax]
                c4 = buf[j, (ns - 4 * lag) % nmax]
                c5 = buf[j, (ns - 5 * lag) % nmax]
                e0 = ((c0 - 3.0 * c1) + 3.0 * c2) - c3
                e1 = ((c1 - 3.0 * c2) + 3.0 * c3) - c4
                e2 = ((c2 - 3.0 * c3) + 3.0 * c4) - c5
                pp += e1 * (e0 + e2)
                qq += e1 * e1
                nt += 1.0
            sm += rr
            aux[j, 0, m] = pp
            aux[j, 1, m] = qq
            aux[j, 2, m] = sm
            aux[j, 3, m] = nt
            ratio = 0.0
            own = 0.0
            if (c >= n_win[m] and qq > tab[7, m] * nt and nt > 0.0 and pp >= tab[4, m] * qq
                    and pp <= tab[3, m] * qq):
                mean = sm / n_win[m]
                pr = yr - mean * tab[5, m]
                pi_ = yi - mean * tab[6, m]
                p2 = pr * pr + pi_ * pi_
                ratio = p2 / tab[0, m]
                hn = 0.5 * n_win[m]
                own = p2 / (hn * hn)
            if dominance > 0.0:
                # scratch for the dominance pass below (as clearance.fdd.dft._dominant): the
                # candidate ratio, its rho^2 and the partial window's rho^2
                rho2 = 0.0
                if c < n_win[m]:
                    k = float(c)
                    mean_k = sm / max(k, 1.0)
                    om_r = 1.0 - sr2
                    om_i = -si2
                    ck_r = om_r * tab[9, m] - om_i * tab[10, m]
                    ck_i = om_r * tab[10, m] + om_i * tab[9, m]
                    qr = yr - mean_k * ck_r
                    qi = yi - mean_k * ck_i
                    half = 0.5 * k
                    rho2 = (qr * qr + qi * qi) / (half * half)
                aux[j, 4, m] = ratio
                # a bin that passed in one of its earlier windows is confirmed (no dominance
                # test: its rho^2 counts as infinite); row 7 remembers that it passed
                prev = aux[j, 7, m]
                aux[j, 5, m] = np.inf if prev > 0.5 else own
                aux[j, 6, m] = rho2
                if c >= n_win[m] and ratio > 1.0:
                    aux[j, 7, m] = 1.0
            elif ratio > 1.0 and ratio > best:
                best = ratio
                best_m = m
        else:
            ratio = (yr * yr + yi * yi) / tab[0, m]
            if c >= min_count[m] and ratio > 1.0 and ratio > best:
                best = ratio
                best_m = m
    if selective and dominance > 0.0:
        # lower-bin dominance (clearance.fdd.dft._dominant): from the lowest bin up, ``run``
        # is the largest partial-window rho^2 of the bins below m; ties go to the lowest m,
        # as numpy's argmax
        lam2 = dominance * dominance
        run = 0.0
        for mm in range(M):
            m = M - 1 - mm
            ratio = aux[j, 4, m]
            if ratio > 1.0 and aux[j, 5, m] >= lam2 * run and ratio >= best:
                best = ratio
                best_m = m
            run = max(run, aux[j, 6, m])
    if sliding:
        buf[j, ns % nmax] = rr
    elif selective:
        buf[j, ns % nmax] = c0
    n_seen[j] = ns + 1
    return best_m
