"""The slow reference path: per-scenario ``solve_ivp`` for the continuous parts, the FDD in a
Python loop.

This is the model written the way a user would write it without this project, kept as an
oracle for the compiled kernel and as the baseline of ``clearance bench``.  Per scenario and
per 10 ms step: the discrete inputs (manoeuvre, control law, turbulence, OFC, sensor noise --
the same counter-based random numbers as the other paths) are computed in Python, then the
continuous airframe and actuator (states V, α, q, θ, h, x) are integrated over the step by
:func:`scipy.integrate.solve_ivp` with the inputs held, the hinge load following the state
continuously; then the FDD chain runs on scalars, with its own scalar DFT bank.

Differences to the kernel are the kernel's discretisation errors (Heun for the airframe,
explicit-midpoint sub-steps for the actuator, the hinge load held over the step).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from scipy.integrate import solve_ivp

from clearance.fdd.dft import GATE_MARGIN, OUTER_GATE_MARGIN
from clearance.fdd.evaluation import narendra_step
from clearance.fdd.lpv import lpv_coefficients_at, lpv_gain
from clearance.fdd.params import FddParams
from clearance.fdd.residual import residual_step_pair
from clearance.models.actuator import actuator_rhs
from clearance.models.aircraft import airframe_derivs, fcs_step_scheduled, hinge_condition
from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, tas_to_cas
from clearance.models.turbulence import discrete_gust, dryden_step
from clearance.rng import STREAM_SENSOR, STREAM_TURBULENCE, normal_pair, sensor_normal
from clearance.simulation.maneuvers import (
    SOLID,
    apply_fault,
    maneuver_inputs,
    profile_value,
)
from clearance.simulation.plant import Plant
from clearance.simulation.scenario import ScenarioBatch


class ScalarDftBank:
    """The recursive DFT bank of one scenario, written plainly with complex numbers.

    ``selective``: the frequency-selective rule of :mod:`clearance.fdd.dft`, evaluated here
    directly from the stored window at its end (mean removed sample by sample, the DFT sum
    and the gate's second differences recomputed), not recursively.  ``lower_hz``,
    ``upper_hz``: the bin edges (needed by the selective rule).  ``dominance_rod``: the
    dominance test reads the stored rod positions too (``dft_dominance_signal =
    "residual_or_rod"``).  ``rod_veto``: the rod veto factor k (``dft_rod_veto``): a candidate
    whose gate recomputed on the stored rod positions fails, with ``1 - rho_y^2 < k (1 -
    rho_r^2)``, ``rho^2 = P^2/(Q S)``, and ``1 - rho_y^2 < rod_veto_misfit``, is dropped.
    ``hop`` (``dft_hop``, selective rule): a bin judges the window of its last N samples
    whenever ``k >= N`` samples have been seen and ``(k - N)`` is a multiple of ``N / hop``
    (no columns here: the window is taken from the stored samples); the dominance test reads
    each lower bin's longest window still partial, and the edge deferral and
    ``first_deferral`` (a window whose gate has fewer than N terms) wait for a step where the
    bin below judges a window too.  ``first_clear`` (``dft_first_clear``): a candidate that
    passes the dominance test with this factor is not held by ``first_deferral``.
    ``rod_rescue`` (``dft_rod_rescue``, with ``rod_veto``): a full window whose gate fails on
    r but passes on the stored rod positions, with ``1 - rho_y^2 < rod_rescue (1 - rho_r^2)``,
    passes the gate.  ``first_deferral_rod`` (``dft_first_deferral_rod``): ``first_deferral``
    also holds a window whose gate on the rod positions reads the frequency less than this far
    above the lower edge.
    """

    def __init__(self, freq_hz, n_samples, threshold_mm, min_count, ts_s, window,
                 selective=False, lower_hz=(), upper_hz=(), gate_qmin=(), lag=(),
                 dominance=0.0, dominance_confirmed=0.0, neighbour_gate=False, deferral=0.0,
                 dominance_rod=False, rod_veto=0.0, rod_veto_misfit=1.0, hop=1,
                 first_deferral=0.0, first_clear=0.0, rod_rescue=0.0,
                 first_deferral_rod=0.0):
        self.w = [cmath.exp(-2j * math.pi * f * ts_s) for f in freq_hz]
        self.rod_rescue = float(rod_rescue)
        self.first_deferral_rod = float(first_deferral_rod)
        self.first_clear = float(first_clear)
        self.hop = int(hop) if selective else 1
        self.first_deferral = float(first_deferral)
        self.selective = bool(selective)
        self.dominance = float(dominance)
        self.dominance_confirmed = float(dominance_confirmed)
        self.neighbour_gate = bool(neighbour_gate)
        self.deferral = float(deferral)
        self.dominance_rod = bool(dominance_rod)
        self.rod_veto = float(rod_veto)
        self.rod_veto_misfit = float(rod_veto_misfit)
        self.rod_history: list[float] = []
        self.qmin = [float(v) for v in gate_qmin]
        self.lag = [int(v) for v in lag]
        # the gate's edges, widened by GATE_MARGIN, the band's outer ones by OUTER_GATE_MARGIN
        # (clearance.fdd.dft: the lowest bin's lower and the highest bin's upper edge)
        m = len(lower_hz)
        lows = [float(v) * (1.0 - (OUTER_GATE_MARGIN if i == m - 1 else GATE_MARGIN))
                for i, v in enumerate(lower_hz)]
        ups = [float(v) * (1.0 + (OUTER_GATE_MARGIN if i == 0 else GATE_MARGIN))
               for i, v in enumerate(upper_hz)]
        self.bounds = [(2.0 * math.cos(2.0 * math.pi * hi * L * ts_s),
                        2.0 * math.cos(2.0 * math.pi * lo * L * ts_s))
                       for lo, hi, L in zip(lows, ups, self.lag)]
        # the neighbour rule: the gate's P/Q at the bin's own upper edge (not widened)
        self.edge = [2.0 * math.cos(2.0 * math.pi * float(v) * L * ts_s)
                     for v, L in zip(upper_hz, self.lag)]
        # the edge deferral: P/Q at delta above the bin's lower edge
        self.defer = [2.0 * math.cos(2.0 * math.pi * float(v) * (1.0 + self.deferral) * L * ts_s)
                      for v, L in zip(lower_hz, self.lag)]
        self.defer1 = [2.0 * math.cos(2.0 * math.pi * float(v) * (1.0 + self.first_deferral) * L
                                      * ts_s) for v, L in zip(lower_hz, self.lag)]
        self.defer1y = [2.0 * math.cos(2.0 * math.pi * float(v) * (1.0 + self.first_deferral_rod)
                                       * L * ts_s) for v, L in zip(lower_hz, self.lag)]
        self.n = [int(v) for v in n_samples]
        self.thr = [float(v) for v in threshold_mm]
        self.min_count = [int(v) for v in min_count]
        self.window = window
        self.Y = [0j] * len(self.n)
        self.s = [1 + 0j] * len(self.n)
        self.count = [0] * len(self.n)
        self.passed = [False] * len(self.n)
        self.history: list[float] = []

    def update(self, r: float, y: float = 0.0) -> int:
        """Add one sample r (and the measured rod position y, read by the ``dominance_rod``
        test only); return the identified bin or -1 (eq. 18, 20)."""
        self.history.append(r)
        self.rod_history.append(y)
        counts = []
        for m in range(len(self.n)):
            if self.window == "sliding":
                N = self.n[m]
                seg = self.history[-N:]
                k0 = len(self.history) - len(seg)
                self.Y[m] = sum(v * self.w[m] ** (k0 + k) for k, v in enumerate(seg))
                counts.append(len(seg))
            else:
                if self.count[m] >= self.n[m]:
                    self.Y[m], self.s[m], self.count[m] = 0j, 1 + 0j, 0
                self.Y[m] += r * self.s[m]
                self.s[m] *= self.w[m]
                self.count[m] += 1
                counts.append(self.count[m])
        best, best_m = 0.0, -1
        cand = [0.0] * len(self.n)  # selective rule: this step's candidates
        above = [False] * len(self.n)  # ... and whether the gate's frequency is above upper_m
        near = [False] * len(self.n)  # ... or less than delta above lower_m
        few = [False] * len(self.n)  # ... or a gate of fewer than N terms, near lower_m
        # a window of bin m ends now, and the length of its longest partial window (0: none)
        k_seen = len(self.history)
        ends, partial = [], []
        for m in range(len(self.n)):
            N, H = self.n[m], self.n[m] // self.hop
            e = k_seen >= N and (k_seen - N) % H == 0
            ends.append(e)
            partial.append(0 if e else k_seen if k_seen < N else N - H + k_seen % H)
        for m in range(len(self.n)):
            c = counts[m]
            if self.selective:
                ratio = 0.0
                N = self.n[m]
                if ends[m]:
                    seg = self.history[-N:]
                    mean = sum(seg) / N
                    y = sum((v - mean) * self.w[m] ** k for k, v in enumerate(seg))
                    # gate: second differences (lag L) of the sums of L consecutive samples,
                    # e(k) centred on the window's samples k (taps back to the bank start)
                    L = self.lag[m]
                    h = self.history
                    t0 = len(h) - N

                    def sums(h, L=L, t0=t0):
                        """The gate's P, Q and S = sum (e_k + e_{k-2L})^2 over signal h."""

                        def box(k):  # h_{k-L+1} + ... + h_k
                            return math.fsum(h[max(k - L + 1, 0):k + 1])

                        def e(k):
                            return box(k) - 2.0 * box(k - L) + box(k - 2 * L)

                        ks = [k for k in range(t0, len(h)) if k >= 5 * L]
                        return (sum(e(k - L) * (e(k) + e(k - 2 * L)) for k in ks),
                                sum(e(k - L) ** 2 for k in ks),
                                sum((e(k) + e(k - 2 * L)) ** 2 for k in ks), len(ks))

                    P, Q, S, nk = sums(h)
                    lo_b, hi_b = self.bounds[m]
                    rod_sums = (sums(self.rod_history)
                                if self.rod_rescue > 0.0 or self.first_deferral_rod > 0.0
                                else None)
                    if nk and Q > self.qmin[m] * nk and lo_b * Q <= P <= hi_b * Q:
                        ratio = abs(y) ** 2 / self.thr[m] ** 2
                        if self.rod_veto > 0.0 and ratio > 1.0:
                            # the rod veto: y's gate fails and y is the better sinusoid fit
                            Py, Qy, Sy, _ = sums(self.rod_history)
                            gate_y = Qy > self.qmin[m] * nk and lo_b * Qy <= Py <= hi_b * Qy
                            fit_y = 1.0 - Py * Py / (Qy * Sy) if Qy * Sy > 0.0 else 1.0
                            if (not gate_y and fit_y < self.rod_veto * (1.0 - P * P / (Q * S))
                                    and fit_y < self.rod_veto_misfit):
                                ratio = 0.0
                    elif self.rod_rescue > 0.0 and nk:
                        # the rod rescue: y's gate passes and y is the clearly better fit
                        Py, Qy, Sy, _ = rod_sums
                        gate_y = Qy > self.qmin[m] * nk and lo_b * Qy <= Py <= hi_b * Qy
                        fit_y = 1.0 - Py * Py / (Qy * Sy) if Qy * Sy > 0.0 else 1.0
                        fit_r = 1.0 - P * P / (Q * S) if Q * S > 0.0 else 0.0
                        if gate_y and fit_y < self.rod_rescue * fit_r:
                            ratio = abs(y) ** 2 / self.thr[m] ** 2
                    above[m] = P < self.edge[m] * Q
                    near[m] = P >= self.defer[m] * Q
                    near1 = P >= self.defer1[m] * Q or (
                        self.first_deferral_rod > 0.0
                        and rod_sums[0] >= self.defer1y[m] * rod_sums[1])
                    few[m] = self.first_deferral > 0.0 and nk < N and near1
                    if self.dominance > 0.0:
                        # confirmed (passed in one of the bin's earlier windows): the test
                        # with lambda_c (0: none)
                        prev = self.passed[m]
                        self.passed[m] = prev or ratio > 1.0
                        lam = self.dominance_confirmed if prev else self.dominance
                        if ratio > 1.0 and lam > 0.0 and not self._dominant(m, y, partial,
                                                                            lam):
                            ratio = 0.0
                        if (few[m] and ratio > 1.0 and self.first_clear > 0.0
                                and self._dominant(m, y, partial, self.first_clear)):
                            few[m] = False  # item 9: it dominates clearly
                cand[m] = ratio
                continue
            ratio = abs(self.Y[m]) ** 2 / self.thr[m] ** 2
            if c >= self.min_count[m] and ratio > 1.0 and ratio > best:
                best, best_m = ratio, m
        if self.selective:
            if self.deferral > 0.0 or self.first_deferral > 0.0:
                # next to its lower edge a bin waits for a window end of the bin below
                for m in range(len(self.n) - 1):
                    wait = (self.deferral > 0.0 and near[m]) or few[m]
                    if cand[m] > 1.0 and wait and not ends[m + 1]:
                        cand[m] = 0.0
            if self.neighbour_gate:
                # two neighbours passing: the lower one's gate says which side of the edge
                passed = [v > 1.0 for v in cand]
                for m in range(len(self.n) - 1):
                    if passed[m] and passed[m + 1]:
                        cand[m + 1 if above[m + 1] else m] = 0.0
            for m, ratio in enumerate(cand):
                if ratio > 1.0 and ratio > best:
                    best, best_m = ratio, m
        return best_m

    def _rho(self, hist: list[float], m: int, K: int) -> float:
        """``|Y'|/(K/2)`` of bin m over the last K samples of ``hist``, mean removed."""
        seg = hist[-K:]
        mean = sum(seg) / K
        return abs(sum((v - mean) * self.w[m] ** k for k, v in enumerate(seg))) / (0.5 * K)

    def _dominant(self, m: int, y: complex, partial: list[int], lam: float) -> bool:
        """Lower-bin dominance, recomputed from the stored partial windows of the bins below
        m: ``|Y'_m|/(N_m/2) >= lam |Y'_K|/(K/2)`` for each of them with a partial window of K
        samples (``partial``; 0: none, a window of that bin ends now); with ``dominance_rod``
        it also passes where that holds on the rod positions."""
        own = abs(y) / (0.5 * self.n[m])
        lower = [(m2, partial[m2]) for m2 in range(m + 1, len(self.n)) if partial[m2] > 0]
        ref = max((self._rho(self.history, m2, K) for m2, K in lower), default=0.0)
        if not own < lam * ref * (1.0 - 1e-12):
            return True
        if self.dominance_rod:
            ref_y = max((self._rho(self.rod_history, m2, K) for m2, K in lower), default=0.0)
            own_y = self._rho(self.rod_history, m, self.n[m])
            return not own_y < lam * ref_y * (1.0 - 1e-12)
        return False


def simulate_reference(batch: ScenarioBatch, plant: Plant, fdd: FddParams, *,
                       campaign_seed: int = 0, rtol: float = 1e-8, atol: float = 1e-10,
                       method: str = "RK45"):
    """Simulate each scenario of the batch with solve_ivp + a Python FDD loop.

    Returns
    -------
    engine.RawOutputs
        Same fields as the fast paths (no time histories).
    """
    from clearance.simulation.engine import RawOutputs, prepare

    S = prepare(batch, plant, fdd, campaign_seed)
    B = batch.size
    out = {k: np.full(B, -1, np.int64) for k in ("t_det_step", "id_step", "id_bin", "div_step")}
    max_theta = np.zeros(B)
    max_theta_win = np.full(B, -np.inf)
    for i in range(B):
        res = _one(batch, plant, fdd, S, i, rtol, atol, method)
        max_theta[i], max_theta_win[i] = res[0], res[1]
        for k, v in zip(("t_det_step", "id_step", "id_bin", "div_step"), res[2:]):
            out[k][i] = v
    return RawOutputs(max_theta=max_theta, max_theta_win=max_theta_win, rec=None, rec_y=None,
                      **out)


def _one(batch, plant, fdd, S, i, rtol, atol, method):
    Pa, Pact, Pl, Ps = plant.aircraft, plant.actuator, plant.lpv, plant.sensor
    ts = S.ts
    tp = S.tp
    g = S.grid
    fl = lambda a: float(np.asarray(a)[i])  # noqa: E731
    mass, xcg = fl(batch.mass_kg), fl(batch.xcg_frac_mac)
    state = np.array([fl(S.v0), fl(S.alpha0), 0.0, fl(tp.theta_rad), fl(tp.h_m),
                      fl(S.x0)])
    fcs = tuple(fl(a) for a in S.fcs0)
    sched = tuple(fl(a) for a in S.fcs_sched)
    dry = tuple(fl(a) for a in S.dry0)
    dry_c = tuple(fl(a) for a in S.dry_c)
    thrust = fl(tp.thrust_n)
    rpr = S.rod_per_rad
    nkey, wkey = S.noise_key[i], S.wind_key[i]
    sigma, quant = Ps.rod_noise_std_mm, Ps.rod_quantization_mm

    def measure(xr, n):
        with np.errstate(over="ignore"):
            v = xr + sigma * float(sensor_normal(nkey, STREAM_SENSOR, n))
        return quant * round(v / quant) if quant > 0.0 else v

    y = measure(state[5], 0)
    man, fault = batch.maneuver, batch.fault
    kind, start = int(man.kind[i]), fl(man.start_s)
    p1, p2, p3 = fl(man.p1), fl(man.p2), fl(man.p3)
    fk, n_f = int(fault.kind[i]), int(S.n_f[i])
    offset = fl(fault.offset_mm)
    bank = ScalarDftBank(g.freq_hz, g.n_samples, g.threshold_mm, g.min_count, ts, fdd.window,
                         g.selective, g.lower_hz, g.upper_hz, g.gate_qmin, g.lag, g.dominance,
                         g.dominance_confirmed, g.neighbour_gate, g.deferral,
                         g.dominance_rod, g.rod_veto, g.rod_veto_misfit, g.hop,
                         g.first_deferral, getattr(g, "first_clear", 0.0),
                         getattr(g, "rod_rescue", 0.0), getattr(g, "first_deferral_rod", 0.0))
    r = rid = xi = 0.0
    alarm, started, active = False, False, False
    t_det = id_step = id_bin = div_step = -1
    max_theta, max_win = 0.0, -math.inf
    n_steps, win = int(S.n_steps[i]), int(S.win_steps[i])
    prof_cur = np.zeros(1, np.int64)  # profile cursor (segment index)
    for n in range(n_steps):
        t = n * ts
        dry, ug, wg = _scalar_wind(S, i, wkey, dry, dry_c, n, t)
        prof = float(profile_value(np.float64(t - start), man.bp_t_s[i:i + 1],
                                   man.bp_v[i:i + 1], prof_cur)[0])
        stick, fpa_mode, gamma_cmd, phi, dvcas = (float(v) for v in maneuver_inputs(
            kind, start, p1, p2, p3, prof, t))
        V, al, q, th, h, x = state
        nz = float(airframe_derivs(Pa, V, al, q, th, h, x / rpr, thrust, mass, xcg, ug, wg,
                                   phi)[5])
        vcas = float(tas_to_cas(V + ug, h))  # air data: the air-relative speed
        fcs, de_cmd, thrust_next = fcs_step_scheduled(
            Pa, sched, fcs, fl(tp.de_rad), fl(tp.thrust_n), fl(tp.vcas_ms), V, al, q,
            th, h, nz, vcas, stick, fpa_mode, gamma_cmd, phi, dvcas, ts)
        u = min(max(float(de_cmd) * rpr, Pact.rod_min_mm), Pact.rod_max_mm)
        if n == n_f and fk == SOLID and fl(fault.offset_hold) > 0:
            offset = u
        u_eff = _scalar_fault_input(fault, i, fk, u, offset, n, n_f, ts)
        h_old = state[4]
        state = _integrate_step(plant, state, u_eff, ug, wg, phi, thrust, mass, xcg, rpr, ts,
                                method, rtol, atol)
        thrust = float(thrust_next)
        y_new = measure(state[5], n + 1)
        c0, c1, c2 = lpv_coefficients_at(Pl, vcas / KT_TO_MS + fl(batch.err_vcas_kt),
                                         h_old / FT_TO_M + fl(batch.err_altitude_ft),
                                         fl(S.m_est), fl(S.xcg_est))
        k = float(lpv_gain(c0, c1, c2, y, np.sign(u - y)))
        r, rid, xi, theta = _scalar_fdd_chain(fdd, S, r, rid, xi, y, y_new, u, k)
        y = y_new
        m1 = n + 1
        if not (np.all(np.isfinite(state)) and math.isfinite(r) and math.isfinite(xi)):
            div_step = m1
            break
        max_theta = max(max_theta, theta)
        if n_f <= m1 <= n_f + win:
            max_win = max(max_win, theta)
        if theta >= fdd.threshold and not alarm:
            alarm, t_det = True, m1
        if alarm and not started:
            started = active = True
        if active:
            b = bank.update(rid, y)
            if b >= 0:
                active, id_step, id_bin = False, m1, b
                if S.stop_id[i] and m1 >= n_f:  # the run ends at its identification
                    break
    return max_theta, max_win, t_det, id_step, id_bin, div_step


def _at(a, i: int) -> float:
    """Element i of a per-scenario array, as a float."""
    return float(np.asarray(a)[i])


def _scalar_wind(S, i: int, wkey, dry: tuple, dry_c: tuple, n: int,
                 t: float) -> tuple:
    """Scenario i's wind at step n: (the new Dryden state, u_g, w_g) with the discrete
    gusts, on floats."""
    with np.errstate(over="ignore"):
        zu, zw = normal_pair(wkey, STREAM_TURBULENCE, np.uint64(n))
    dry, ug, wg = dryden_step(dry, dry_c, float(zu), float(zw))
    onset, rate = _at(S.gust_onset, i), _at(S.gust_rate, i)
    ug = ug + float(discrete_gust(t, onset, rate, _at(S.gust_amp_u, i)))
    wg = wg + float(discrete_gust(t, onset, rate, _at(S.gust_amp_w, i)))
    return dry, ug, wg


def _scalar_fault_input(fault, i: int, fk: int, u: float, offset: float, n: int, n_f: int,
                        ts: float) -> float:
    """Scenario i's effective command u_eff at step n with its OFC (active from n_f)."""
    act = 1.0 if n >= n_f else 0.0
    f = act * _at(fault.amplitude_mm, i) * math.sin(
        2.0 * math.pi * _at(fault.frequency_hz, i) * (n - n_f) * ts + _at(fault.phase_rad, i))
    return float(apply_fault(fk, u, f, act, offset))


def _integrate_step(plant, state: np.ndarray, u_eff: float, ug: float, wg: float, phi: float,
                    thrust: float, mass: float, xcg: float, rpr: float, ts: float, method: str,
                    rtol: float, atol: float) -> np.ndarray:
    """The airframe and the actuator (eq. 2) over one step by ``solve_ivp`` from ``state``
    (V, alpha, q, theta, h, x); the new state, the rod clipped to its stops."""
    Pa, Pact = plant.aircraft, plant.actuator

    def rhs(_t, s):
        d = airframe_derivs(Pa, s[0], s[1], s[2], s[3], s[4], s[5] / rpr, thrust, mass, xcg,
                            ug, wg, phi)
        qb, at = hinge_condition(Pa, s[0], s[1], s[2], s[4], ug, wg)
        return [d[0], d[1], d[2], d[3], d[4], float(actuator_rhs(Pact, s[5], u_eff, qb, at))]

    sol = solve_ivp(rhs, (0.0, ts), state, method=method, rtol=rtol, atol=atol)
    state = sol.y[:, -1].copy()
    state[5] = min(max(state[5], Pact.rod_min_mm), Pact.rod_max_mm)
    return state


def _scalar_fdd_chain(fdd, S, r: float, rid: float, xi: float, y: float, y_new: float,
                      u: float, k: float) -> tuple[float, float, float, float]:
    """The residual pair (eq. 10/11) and Narendra's evaluation (eq. 13) of one step, on
    floats: (r, r_id, xi, theta)."""
    r_old = abs(r)
    r, rid = (float(v) for v in residual_step_pair(r, rid, y, y_new, u, k, S.rc))
    xi = float(narendra_step(xi, r_old, S.nc)[0])
    return r, rid, xi, xi + fdd.alpha * abs(r)
