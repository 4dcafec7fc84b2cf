"""The fused compiled kernel: all scenarios of a block through all time steps in one loop.

Layout (DESIGN §10): structure of arrays, a block of scenarios innermost and the time loop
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

from clearance.fdd.evaluation import narendra_step
from clearance.fdd.lpv import lpv_coefficients_at, lpv_gain
from clearance.fdd.residual import residual_step
from clearance.models.actuator import actuator_step
from clearance.models.aircraft import FCS_STATE_SIZE, airframe_derivs, fcs_step, hinge_condition
from clearance.models.atmosphere import tas_to_cas
from clearance.models.turbulence import DRYDEN_STATE_SIZE, dryden_step
from clearance.rng import STREAM_SENSOR, STREAM_TURBULENCE, normal_pair
from clearance.simulation.maneuvers import apply_fault, maneuver_inputs

#: Rows of the per-scenario float inputs ``fin`` (shape (NFIN, B)).
FIN_ROWS = (
    "v0", "alpha0", "theta0", "h0", "x0", "de_trim", "thrust_trim", "vcas_trim", "qbar_trim",
    "mass", "xcg", "m_est", "xcg_est", "err_vcas_kt", "err_h_ft", "man_start", "man_p1",
    "man_p2", "man_p3", "f_amp", "f_freq", "f_phase", "f_offset", "f_hold", "rod_per_rad",
    "qbar_hinge0", "alpha_t0",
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


def _profile_at(bp_t, bp_v, i, t_rel):
    """Piecewise-linear stick profile of scenario i at t_rel (scalar)."""
    val = bp_v[i, 0]
    for j in range(bp_t.shape[1] - 1):
        dtj = bp_t[i, j + 1] - bp_t[i, j]
        w = (t_rel - bp_t[i, j]) / max(dtj, 1e-12)
        w = min(max(w, 0.0), 1.0)
        val += (bp_v[i, j + 1] - bp_v[i, j]) * w
    return val


def run_blocks(Pa, Pact, Pl, rc, nc, alpha_n, threshold, sigma, quant, ts, open_loop,
               ol_gain_mm, fin, iin, fcs0, dry0, dryc, bp_t, bp_v, nkey, wkey, T, w_re, w_im,
               wn_re, wn_im, n_win, thr2, min_count, sliding, block, rec, rec_y, fout, iout):
    """Advance every scenario through T steps (compiled with numba, ``prange`` over blocks).

    Parameters are the prepared arrays of :func:`clearance.simulation.engine.prepare`;
    outputs are written into ``fout`` (NFOUT, B), ``iout`` (NIOUT, B) and, for the scenarios
    whose ``hist_slot`` ≥ 0, into ``rec`` (H, NREC, T+1) and ``rec_y`` (H, M, T+1).
    """
    B = fin.shape[1]
    M = n_win.shape[0]
    nmax = 1
    for m in range(M):
        nmax = max(nmax, n_win[m])
    nblk = (B + block - 1) // block
    for bk in prange(nblk):  # noqa: F821 (numba.prange, injected by clearance._jit)
        i0 = bk * block
        nb = min(B, i0 + block) - i0
        V = np.empty(nb)
        al = np.empty(nb)
        q = np.zeros(nb)
        th = np.empty(nb)
        h = np.empty(nb)
        x = np.empty(nb)
        y = np.empty(nb)
        thrust = np.empty(nb)
        r = np.zeros(nb)
        xi = np.zeros(nb)
        theta_e = np.zeros(nb)
        offset = np.empty(nb)
        alarm = np.zeros(nb, np.bool_)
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
        buf = np.zeros((nb, nmax if sliding else 1))
        for j in range(nb):
            i = i0 + j
            V[j] = fin[0, i]
            al[j] = fin[1, i]
            th[j] = fin[2, i]
            h[j] = fin[3, i]
            x[j] = fin[4, i]
            thrust[j] = fin[6, i]
            offset[j] = fin[22, i]
            for k in range(FCS_STATE_SIZE):
                fcs[k, j] = fcs0[k, i]
            for k in range(DRYDEN_STATE_SIZE):
                dry[k, j] = dry0[k, i]
            z0, _ = normal_pair(nkey[i], STREAM_SENSOR, np.uint64(0))
            y[j] = x[j] + sigma * z0
            if quant > 0.0:
                y[j] = quant * np.round(y[j] / quant)
            fout[0, i] = 0.0
            fout[1, i] = -np.inf
            for k in range(4):
                iout[k, i] = -1
            hs = iin[5, i]
            if hs >= 0:
                rec[hs, 3, 0] = x[j]
                rec[hs, 4, 0] = y[j]
                rec[hs, 1, 0] = x[j]
                rec[hs, 2, 0] = x[j]
                rec[hs, 9, 0] = V[j]
                rec[hs, 10, 0] = al[j]
                rec[hs, 12, 0] = th[j]
                rec[hs, 13, 0] = h[j]

        for n in range(T):
            t = n * ts
            un = np.uint64(n)
            # ---- pass 1: plant, residual and evaluation (branch-free per scenario) ----
            for j in range(nb):
                i = i0 + j
                zu, zw = normal_pair(wkey[i], STREAM_TURBULENCE, un)
                ds, ug, wg = dryden_step(to_fixed_tuple(dry[:, j], DRYDEN_STATE_SIZE),
                                         to_fixed_tuple(dryc[:, i], DRYDEN_COEF_SIZE), zu, zw)
                for k in range(DRYDEN_STATE_SIZE):
                    dry[k, j] = ds[k]
                mk = iin[0, i]
                prof = _profile_at(bp_t, bp_v, i, t - fin[15, i])
                stick, fpa_mode, gamma_cmd, phi, dvcas = maneuver_inputs(
                    mk, fin[15, i], fin[16, i], fin[17, i], fin[18, i], prof, t)
                rpr = fin[24, i]
                de = x[j] / rpr
                k1 = airframe_derivs(Pa, V[j], al[j], q[j], th[j], h[j], de, thrust[j],
                                     fin[9, i], fin[10, i], ug, wg, phi)
                nz = k1[5]
                vcas = tas_to_cas(V[j], h[j])
                if open_loop:
                    u = fin[4, i] + ol_gain_mm * stick
                    thrust_next = thrust[j]
                else:
                    fs, de_cmd, thrust_next = fcs_step(
                        Pa, to_fixed_tuple(fcs[:, j], FCS_STATE_SIZE), fin[5, i], fin[6, i],
                        fin[7, i], fin[8, i], V[j], al[j], q[j], th[j], h[j], nz, vcas, stick,
                        fpa_mode, gamma_cmd, phi, dvcas, ts)
                    for k in range(FCS_STATE_SIZE):
                        fcs[k, j] = fs[k]
                    u = de_cmd * rpr
                u = min(max(u, Pact.rod_min_mm), Pact.rod_max_mm)
                nf = iin[2, i]
                act = 1.0 * (n >= nf)
                first = (n == nf) and (iin[1, i] == 2) and (fin[23, i] > 0.0)
                if first:
                    offset[j] = u
                f = act * fin[19, i] * np.sin(2.0 * np.pi * fin[20, i] * (n - nf) * ts
                                              + fin[21, i])
                u_eff = apply_fault(iin[1, i], u, f, act, offset[j])
                if open_loop:
                    qb = fin[25, i]
                    at = fin[26, i] + wg / V[j]
                else:
                    qb, at = hinge_condition(Pa, V[j], al[j], q[j], h[j], ug, wg)
                x_new = actuator_step(Pact, x[j], u_eff, qb, at, ts)
                if not open_loop:
                    sp0 = V[j] + ts * k1[0]
                    sp1 = al[j] + ts * k1[1]
                    sp2 = q[j] + ts * k1[2]
                    sp3 = th[j] + ts * k1[3]
                    sp4 = h[j] + ts * k1[4]
                    k2 = airframe_derivs(Pa, sp0, sp1, sp2, sp3, sp4, x_new / rpr, thrust[j],
                                         fin[9, i], fin[10, i], ug, wg, phi)
                    h_old = h[j]
                    V[j] = V[j] + 0.5 * ts * (k1[0] + k2[0])
                    al[j] = al[j] + 0.5 * ts * (k1[1] + k2[1])
                    q[j] = q[j] + 0.5 * ts * (k1[2] + k2[2])
                    th[j] = th[j] + 0.5 * ts * (k1[3] + k2[3])
                    h[j] = h[j] + 0.5 * ts * (k1[4] + k2[4])
                    thrust[j] = thrust_next
                else:
                    h_old = h[j]
                z, _ = normal_pair(nkey[i], STREAM_SENSOR, un + np.uint64(1))
                y_new = x_new + sigma * z
                if quant > 0.0:
                    y_new = quant * np.round(y_new / quant)
                vkt = vcas / 0.514444 + fin[13, i]
                hft = h_old / 0.3048 + fin[14, i]
                c0, c1, c2 = lpv_coefficients_at(Pl, vkt, hft, fin[11, i], fin[12, i])
                kl = lpv_gain(c0, c1, c2, y[j], np.sign(u - y[j]))
                r_abs_old = abs(r[j])
                r_new = residual_step(r[j], y[j], y_new, u, kl, rc)
                xi_new, _ = narendra_step(xi[j], r_abs_old, nc)
                r[j] = r_new
                xi[j] = xi_new
                theta_e[j] = xi_new + alpha_n * abs(r_new)
                x[j] = x_new
                y[j] = y_new
                hs = iin[5, i]
                if hs >= 0:
                    rec[hs, 0, n] = stick
                    rec[hs, 1, n] = u
                    rec[hs, 2, n] = u_eff
                    rec[hs, 5, n] = f
                    rec[hs, 8, n] = kl
                    rec[hs, 14, n] = nz
                    rec[hs, 15, n] = ug
                    rec[hs, 16, n] = wg

            # ---- pass 2: bookkeeping, decision and the DFT bank ----------------------
            m1 = n + 1
            for j in range(nb):
                i = i0 + j
                if not live[j]:
                    continue
                if m1 > iin[4, i]:
                    live[j] = False
                    continue
                ok = (np.isfinite(V[j]) and np.isfinite(al[j]) and np.isfinite(q[j])
                      and np.isfinite(th[j]) and np.isfinite(h[j]) and np.isfinite(x[j])
                      and np.isfinite(r[j]) and np.isfinite(xi[j]))
                if not ok:
                    live[j] = False
                    iout[3, i] = m1
                    V[j] = fin[0, i]
                    al[j] = fin[1, i]
                    q[j] = 0.0
                    th[j] = fin[2, i]
                    h[j] = fin[3, i]
                    x[j] = fin[4, i]
                    y[j] = x[j]
                    r[j] = 0.0
                    xi[j] = 0.0
                    theta_e[j] = 0.0
                    continue
                te = theta_e[j]
                if te > fout[0, i]:
                    fout[0, i] = te
                nf = iin[2, i]
                if m1 >= nf and m1 <= nf + iin[3, i] and te > fout[1, i]:
                    fout[1, i] = te
                if te >= threshold and not alarm[j]:
                    alarm[j] = True
                    iout[0, i] = m1
                if alarm[j] and not started[j] and iout[1, i] < 0:
                    started[j] = True
                    active[j] = True
                if active[j]:
                    rr = r[j]
                    ns = n_seen[j]
                    best = 0.0
                    best_m = -1
                    for m in range(M):
                        yr = y_re[j, m]
                        yi = y_im[j, m]
                        sr = s_re[j, m]
                        si = s_im[j, m]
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
                            if c >= n_win[m]:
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
                        ratio = (yr * yr + yi * yi) / thr2[m]
                        if c >= min_count[m] and ratio > 1.0 and ratio > best:
                            best = ratio
                            best_m = m
                    if sliding:
                        buf[j, ns % nmax] = rr
                    n_seen[j] = ns + 1
                    if best_m >= 0:
                        active[j] = False
                        iout[1, i] = m1
                        iout[2, i] = best_m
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
