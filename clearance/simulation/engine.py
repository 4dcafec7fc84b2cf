"""Batch simulation of the closed loop with the FDD chain.

One call simulates B scenarios.  Two interchangeable execution paths share the same
preparation (trim, seeds, constants) and the same per-step physics functions:

* ``backend="kernel"`` (default): the fused numba kernel of :mod:`clearance.simulation.kernel`;
* ``backend="numpy"``: numpy over the batch with a Python time loop (the reference path and
  the "numpy-vectorised" baseline of ``clearance bench``).

Signal chain of one 10 ms step n (t_n = n·Ts), docs/design.md §1:

1. airframe derivatives at (state_n, rod x_n, engine thrust) give the load factor nz_n;
2. manoeuvre inputs at t_n; control law → elevator command → rod command u_n [mm]
   (clipped to the stops); auto-thrust → engine thrust applied from the next step;
3. OFC: u_eff = u_n + f_n (liquid) or offset + f_n (solid), f_n = A·sin(2πf(t_n − t_f) + φ),
   t_f rounded up to the sample grid; a solid OFC without offset oscillates around u at t_f;
4. Dryden gusts at t_n; hinge-load condition (q̄, α_t) at state_n, held over the step;
5. actuator: ``n_substeps`` explicit-midpoint sub-steps of eq. (2) over [t_n, t_{n+1}];
6. airframe: Heun step with the elevator at x_n (stage 1) and x_{n+1} (stage 2);
7. sensor: y_{n+1} = x_{n+1} + σ·noise(n+1) (counter-based: a function of the scenario);
8. FDD at t_{n+1}: LPV gain k_n = k(ρ2 at t_n) with sign(ẋ) = sign(u_n − y_n) (in eq. 2 the
   rod moves towards the command), residual r_{n+1} (eq. 10/11, exact discretisation),
   Narendra θ_{n+1} = ξ_{n+1} + α|r_{n+1}| (eq. 13), decision (eq. 14), DFT bank
   (eq. 18–20) started at the first alarm, identification.

The detector's scheduling parameters are the *measured* V_cas and h and the *estimated* m
and X_cg: the true values plus the scenario's ``errors`` (ρ1 of the paper).  The aircraft
sensors of the control law are ideal.

Open-loop mode (``mode="open_loop"``): the actuator and the FDD chain alone, with the rod
command prescribed as u(t) = x_trim + ``open_loop_gain_mm``·stick(t) (the manoeuvre's stick
signal, e.g. a ``profile``) and the hinge load held at the trim condition (gusts move α_t).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from clearance.errors import FlightPointError, SimulationError
from clearance.fdd.dft import DftGrid, dft_bank_init, dft_bank_update, dft_grid_from_params
from clearance.fdd.evaluation import narendra_constants, narendra_step
from clearance.fdd.lpv import lpv_coefficients_at, lpv_gain
from clearance.fdd.params import FddParams
from clearance.fdd.residual import residual_constants, residual_step_pair
from clearance.models.actuator import actuator_step
from clearance.models.aircraft import (
    TrimPoint,
    airframe_derivs,
    fcs_initial_state,
    fcs_schedule,
    fcs_step_scheduled,
    hinge_condition,
    trim,
)
from clearance.models.atmosphere import FT_TO_M, KT_TO_MS, tas_to_cas
from clearance.models.turbulence import (
    discrete_gust,
    dryden_coefficients,
    dryden_initial_state,
    dryden_step,
    gust_design_velocity,
)
from clearance.rng import (
    STREAM_SENSOR,
    STREAM_TURBULENCE,
    normal_pair,
    scenario_keys,
    sensor_normal,
)
from clearance.simulation.kernel import REC_CHANNELS
from clearance.simulation.maneuvers import (
    NO_FAULT,
    SOLID,
    apply_fault,
    maneuver_inputs,
    profile_value,
)
from clearance.simulation.plant import Plant
from clearance.simulation.result import SimulationResult, TimeHistory
from clearance.simulation.scenario import ScenarioBatch

#: Counter-space stream for the stationary initial state of the turbulence filters.
STREAM_TURBULENCE_INIT = 2
#: Default rod command per unit stick in open-loop mode [mm].
OPEN_LOOP_GAIN_MM = 10.0
#: Default scenarios per kernel block (the SIMD-friendly inner loop).
BLOCK_SIZE = 64

#: The recorded channels of a history: the kernel's list (one list for both paths).
REC_NAMES = REC_CHANNELS
#: Channels that are inputs of step n (the others are states at t_{n+1}).
_INPUT_CHANNELS = ("stick", "u_mm", "u_eff_mm", "fault_mm", "k_lpv", "nz", "ug_ms", "wg_ms")


class Setup(NamedTuple):
    """Everything both execution paths need, computed once per call (arrays (B,))."""

    ts: float
    n_steps: np.ndarray
    T: int
    n_f: np.ndarray
    has_fault: np.ndarray
    t_detec: np.ndarray
    win_steps: np.ndarray
    tp: TrimPoint
    x0: np.ndarray
    rod_per_rad: float
    qbar_hinge0: np.ndarray
    alpha_t0: np.ndarray
    fcs0: tuple
    fcs_sched: tuple
    dry_c: tuple
    dry0: tuple
    v0: np.ndarray
    alpha0: np.ndarray
    gust_onset: np.ndarray
    gust_rate: np.ndarray
    gust_amp_u: np.ndarray
    gust_amp_w: np.ndarray
    noise_key: np.ndarray
    wind_key: np.ndarray
    m_est: np.ndarray
    xcg_est: np.ndarray
    grid: DftGrid
    rc: tuple
    nc: tuple
    stop_id: np.ndarray


def step_counts(duration_s: np.ndarray, ts_s: float) -> np.ndarray:
    """Number of FDD steps of each scenario (durations rounded to the sample grid)."""
    return np.maximum(np.round(np.asarray(duration_s) / ts_s).astype(np.int64), 1)


def onset_steps(batch: ScenarioBatch, ts_s: float) -> np.ndarray:
    """First step index n with t_n ≥ t_f (a huge number for fault-free scenarios)."""
    big = np.iinfo(np.int64).max // 4
    n_f = np.ceil(batch.fault.onset_s / ts_s - 1e-9).astype(np.int64)
    return np.where(batch.fault.kind == NO_FAULT, big, n_f)


def wind_equilibrium_state(tp: TrimPoint, dry_c, dry0: tuple, gust_onset: np.ndarray,
                           gust_rate: np.ndarray, gust_amp_u: np.ndarray,
                           gust_amp_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Initial inertial speed and angle of attack in equilibrium with the initial wind.

    The trim is computed in still air; the wind at t = 0 (the Dryden filters start in their
    stationary state, and a discrete gust may already be acting) is ``(ug0, wg0)``.  The
    aerodynamic model sees ``V_a = V + ug`` and ``alpha_a = alpha + wg / V``
    (:func:`clearance.models.aircraft.airframe_derivs`), so the inertial state

        V0 = V_trim - ug0,      alpha0 = alpha_trim - wg0 / V0,      theta0 = theta_trim,

    with the trim's q = 0, elevator and thrust, gives the trimmed aerodynamic forces and
    moment exactly; the body-axis accelerations vanish, so it is an equilibrium for the wind
    frozen at its initial value: the aircraft rides the air mass it starts in (it climbs
    inertially with an updraft) and t = 0 is not special.  (Starting from the still-air trim
    instead is a gust *step* at t = 0 - up to ~28 m/s in severe turbulence - that saturates
    the actuator and fakes an alarm.)

    Returns
    -------
    v0, alpha0 : ndarray, shape (B,)
        [m/s], [rad].
    """
    ug0 = np.asarray(dry0[0], float) + discrete_gust(0.0, gust_onset, gust_rate, gust_amp_u)
    wg0 = (np.asarray(dry_c.c_w1) * dry0[1] + np.asarray(dry_c.c_w2) * dry0[2]
           + discrete_gust(0.0, gust_onset, gust_rate, gust_amp_w))
    v0 = np.asarray(tp.v_tas_ms, float) - ug0
    return v0, np.asarray(tp.alpha_rad, float) - wg0 / v0


def trim_points(P, env, batch: ScenarioBatch) -> TrimPoint:
    """:func:`~clearance.models.aircraft.trim` of the batch's flight points, each distinct
    point once: a search's candidate runs its S noise draws at one flight point, so a batch
    holds each point S times.  The vectorised Newton freezes a point once it has converged
    and solves each point's Jacobian apart, so a point's trim does not depend on the others
    in its call and the result is bit for bit the full batch's (the batch-independence tests
    of tests/simulation).  An infeasible point is reported as the full batch's call reports
    it (that call is made again on the error path only)."""
    cols = (batch.vcas_kt, batch.altitude_ft, batch.mass_kg, batch.xcg_frac_mac)
    pts = np.stack([np.asarray(c, float) for c in cols], axis=1)
    _, first, inv = np.unique(pts, axis=0, return_index=True, return_inverse=True)
    if first.size == batch.size:
        return trim(P, env, *cols)
    try:
        tu = trim(P, env, *(pts[first, k] for k in range(4)))
    except FlightPointError:
        return trim(P, env, *cols)  # raises, naming the batch's first infeasible point
    inv = np.asarray(inv).reshape(-1)
    return TrimPoint(*(np.asarray(a)[inv] for a in tu))


def prepare(batch: ScenarioBatch, plant: Plant, fdd: FddParams, campaign_seed: int = 0) -> Setup:
    """Trim every scenario and derive seeds, constants and per-scenario arrays.

    Raises
    ------
    FlightPointError
        A flight point outside Π or that cannot be trimmed.
    """
    B = batch.size
    ts = float(fdd.ts_s)
    Pa, Pact = plant.aircraft, plant.actuator
    n_steps = step_counts(batch.duration_s, ts)
    n_f = onset_steps(batch, ts)
    fault = batch.fault
    has_fault = fault.kind != NO_FAULT
    with np.errstate(divide="ignore"):
        t_detec = np.where(has_fault, 3.0 / np.maximum(fault.frequency_hz, 1e-12), np.nan)
    win_steps = np.where(has_fault, np.ceil(np.nan_to_num(t_detec) / ts - 1e-9), 0).astype(
        np.int64)
    tp = trim_points(Pa, plant.envelope, batch)
    rod_per_rad = 1000.0 * Pact.lever_arm_m
    x0 = tp.de_rad * rod_per_rad
    zeros = np.zeros(B)
    qbar_h, alpha_t = hinge_condition(Pa, tp.v_tas_ms, tp.alpha_rad, zeros, tp.h_m, zeros, zeros)
    dry_c = dryden_coefficients(tp.v_tas_ms, tp.h_m, batch.wind_intensity, ts)
    wind_key = scenario_keys(campaign_seed, batch.wind_seed, purpose=STREAM_TURBULENCE)
    with np.errstate(over="ignore"):
        n0, n1 = normal_pair(wind_key, STREAM_TURBULENCE_INIT, np.uint64(0))
        n2, _ = normal_pair(wind_key, STREAM_TURBULENCE_INIT, np.uint64(1))
    dry0 = dryden_initial_state(dry_c, n0, n1, n2)
    g = batch.gust
    u_ds = gust_design_velocity(tp.h_m, g.length_m, g.alleviation)
    gust_rate = tp.v_tas_ms / (2.0 * g.length_m)
    gust_amp_u = u_ds * g.longitudinal
    gust_amp_w = u_ds * g.vertical
    v0, alpha0 = wind_equilibrium_state(tp, dry_c, dry0, g.onset_s, gust_rate, gust_amp_u,
                                        gust_amp_w)
    return Setup(
        ts=ts, n_steps=n_steps, T=int(n_steps.max()), n_f=n_f, has_fault=has_fault,
        t_detec=t_detec, win_steps=win_steps, tp=tp, x0=x0, rod_per_rad=rod_per_rad,
        qbar_hinge0=np.asarray(qbar_h, float), alpha_t0=np.asarray(alpha_t, float),
        fcs0=fcs_initial_state(Pa, tp),
        fcs_sched=tuple(np.broadcast_to(np.asarray(a, float), (B,)).copy()
                        for a in fcs_schedule(Pa, tp.qbar_pa, tp.h_m, ts)),
        dry_c=tuple(dry_c[:8]), dry0=tuple(dry0), v0=v0, alpha0=alpha0,
        gust_onset=np.asarray(g.onset_s, float), gust_rate=gust_rate, gust_amp_u=gust_amp_u,
        gust_amp_w=gust_amp_w,
        noise_key=scenario_keys(campaign_seed, batch.noise_seed, purpose=STREAM_SENSOR),
        wind_key=wind_key,
        m_est=batch.mass_kg + batch.err_mass_kg,
        xcg_est=batch.xcg_frac_mac + batch.err_xcg_frac_mac,
        grid=dft_grid_from_params(fdd),
        rc=residual_constants(fdd.a_per_s, fdd.k0_per_s, ts, fdd.saturation_gate_mm),
        nc=narendra_constants(fdd.alpha, fdd.beta, fdd.gamma_per_s, ts),
        stop_id=np.asarray(batch.stop_at_identification, bool) & has_fault,
    )


class RawOutputs(NamedTuple):
    """What an execution path returns, before it is turned into a SimulationResult."""

    max_theta: np.ndarray
    max_theta_win: np.ndarray
    t_det_step: np.ndarray
    id_step: np.ndarray
    id_bin: np.ndarray
    div_step: np.ndarray
    rec: np.ndarray | None  # (H, NREC, T+1)
    rec_y: np.ndarray | None  # (H, M, T+1)
    residuals: np.ndarray | None = None  # (B, T+1), r_0 .. r_T of every scenario
    residuals_id: np.ndarray | None = None  # (B, T+1), the identification residual r_id
    rod_measured: np.ndarray | None = None  # (B, T+1), the measured rod position y


def simulate(
    batch: ScenarioBatch,
    plant: Plant,
    fdd: FddParams,
    *,
    campaign_seed: int = 0,
    history: Sequence[int] = (),
    backend: str = "kernel",
    mode: str = "closed_loop",
    open_loop_gain_mm: float = OPEN_LOOP_GAIN_MM,
    threads: int | None = None,
    block: int = BLOCK_SIZE,
    record_residuals: bool = False,
    profile: dict | None = None,
    fastmath: bool = False,
    record_rod: bool = False,
) -> SimulationResult:
    """Simulate a batch of scenarios with the FDD chain.

    Parameters
    ----------
    batch
        B scenarios (:class:`ScenarioBatch`).
    plant, fdd
        Plant models and FDD parameters.
    campaign_seed
        Mixed with each scenario's seeds (through ``SeedSequence``) into the keys of its
        counter-based noise and turbulence streams.
    history
        Indices of the scenarios whose time histories are recorded (only those).
    backend
        ``"kernel"`` (compiled, default) or ``"numpy"`` (reference path).
    mode
        ``"closed_loop"`` (aircraft, control law, actuator, FDD) or ``"open_loop"``
        (actuator and FDD with a prescribed rod command, see the module docstring).
    threads
        Threads of the kernel (default: numba's default, all cores).
    block
        Scenarios per kernel block.
    record_residuals
        Keep the residual r(t) of every scenario (``result.residuals``, shape (B, T+1), zero
        after a scenario's end) and the identification residual r_id(t) that feeds its DFT
        bank (``result.residuals_id``, the same shape; r_id is r without the saturation
        gate, :func:`clearance.fdd.residual.residual_step_pair`): the residual library of
        the tuning stage (neither depends on α, β, γ, J_th or the identification rule).
    record_rod
        With ``record_residuals``: keep also the measured rod position y(t) that the residual
        generator reads (sensor noise and quantisation included; ``result.rod_measured``,
        shape (B, T+1), y_0 .. y_T, zero after a scenario's end), e.g. to study an
        identification on other signals offline (``scripts/identification_replay.py``).
    profile
        A dict: the kernel's profiling build runs and fills it with the CPU cycles per phase
        of a step (``clearance bench --profile``; kernel backend only).
    fastmath
        The kernel's fast-math build (LLVM fast-math flags; tests/simulation/test_fastmath.py
        compares its decisions with the strict default's).

    Returns
    -------
    SimulationResult
        Per-scenario summaries (arrays (B,)) and the requested histories.
    """
    if backend not in ("kernel", "numpy"):
        raise SimulationError(f"unknown backend {backend!r}, expected 'kernel' or 'numpy'")
    if mode not in ("closed_loop", "open_loop"):
        raise SimulationError(f"unknown mode {mode!r}, expected 'closed_loop' or 'open_loop'")
    B = batch.size
    hist_idx = np.asarray(list(history), dtype=np.int64)
    if hist_idx.size and (hist_idx.min() < 0 or hist_idx.max() >= B):
        raise SimulationError(f"history indices must lie in [0, {B - 1}]")
    if len(set(hist_idx.tolist())) != hist_idx.size:
        raise SimulationError("history indices must be distinct")
    if record_rod and not record_residuals:
        raise SimulationError("record_rod needs record_residuals")
    if record_residuals and np.any(batch.stop_at_identification):
        raise SimulationError("record_residuals needs whole runs: the batch has runs that stop "
                              "at their identification (stop_at_identification)")
    setup = prepare(batch, plant, fdd, campaign_seed)
    ol = mode == "open_loop"
    if backend == "numpy":
        raw = _run_numpy(batch, plant, fdd, setup, hist_idx, ol, open_loop_gain_mm,
                         record_residuals, record_rod)
    else:
        from clearance.simulation.kernel_driver import run_kernel

        raw = RawOutputs(**run_kernel(batch, plant, fdd, setup, hist_idx, ol, open_loop_gain_mm,
                                      threads=threads, block=block,
                                      record_residuals=record_residuals, profile=profile,
                                      fastmath=fastmath, record_rod=record_rod))
    return _finish(batch, fdd, setup, raw, hist_idx)


def _run_numpy(batch: ScenarioBatch, plant: Plant, fdd: FddParams, S: Setup,
               hist_idx: np.ndarray, open_loop: bool, ol_gain: float,
               record_residuals: bool = False, record_rod: bool = False) -> RawOutputs:
    """numpy over the batch, Python loop over time (reference path)."""
    B = batch.size
    ts = S.ts
    Pa, Pact, Pl, Ps = plant.aircraft, plant.actuator, plant.lpv, plant.sensor
    V, alpha, q, theta, h, mass, xcg, fcs, x, thrust, dry = _initial_plant_state(S, batch)
    rpr = S.rod_per_rad
    sigma, quant = Ps.rod_noise_std_mm, Ps.rod_quantization_mm
    y = _measure(S, x, 0, sigma, quant)
    bank = dft_bank_init(B, S.grid, fdd.window)
    r, rid, xi = np.zeros(B), np.zeros(B), np.zeros(B)  # rid: no saturation gate
    man, fault, offset = batch.maneuver, batch.fault, batch.fault.offset_mm.copy()
    n_steps, n_f = S.n_steps, S.n_f

    alarm, diverged = np.zeros(B, bool), np.zeros(B, bool)
    t_det_step, div_step = np.full(B, -1, np.int64), np.full(B, -1, np.int64)
    max_theta, max_theta_win = np.zeros(B), np.full(B, -np.inf)
    H, T = hist_idx.size, S.T
    rec, rec_y, rres = _history_arrays(S, hist_idx, B, record_residuals, record_rod, (
        ("x_mm", x), ("y_mm", y), ("u_mm", x), ("u_eff_mm", x), ("v_tas_ms", V),
        ("alpha_rad", alpha), ("pitch_rad", theta), ("h_m", h)))
    if record_rod:
        rres[2 * B:, 0] = y

    prof_cur = np.zeros(B, np.int64)  # profile cursors (segment index per scenario)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for n in range(T):
            t = n * ts
            live = (n < n_steps) & ~diverged & ~(S.stop_id & bank.identified
                                                 & (bank.id_step >= n_f))
            dry, ug, wg, (stick, fpa_mode, gamma_cmd, phi, dvcas) = _wind_and_pilot(
                S, man, dry, prof_cur, n, t)
            if open_loop:
                u = S.x0 + ol_gain * stick
                nz = np.full(B, np.nan)  # no aircraft in open-loop mode
                vcas = S.tp.vcas_ms
            else:
                k1, vcas, fcs, thrust_next, u = _control_law(
                    Pa, S, fcs, (V, alpha, q, theta, h), x, thrust, mass, xcg, ug, wg,
                    (stick, fpa_mode, gamma_cmd, phi, dvcas))
                nz = k1[5]
            u = np.minimum(np.maximum(u, Pact.rod_min_mm), Pact.rod_max_mm)
            offset, f, u_eff = _fault_input(fault, u, offset, n, n_f, ts)
            x_new = _actuator(plant, S, x, u_eff, open_loop, V, alpha, q, h, ug, wg)
            h_old = h
            if not open_loop:
                V, alpha, q, theta, h = _heun_corrector(Pa, (V, alpha, q, theta, h), k1,
                                                        x_new / rpr, thrust, mass, xcg, ug, wg,
                                                        phi, ts)
                thrust = thrust_next
            y_new = _measure(S, x_new, n + 1, sigma, quant)
            k, r, rid, xi, theta_e = _fdd_chain(Pl, S, batch, fdd, vcas, h_old, u, y, y_new, r,
                                                rid, xi)
            if rres is not None:
                rres[:B, n + 1] = np.where(n < n_steps, r, 0.0)
                rres[B:2 * B, n + 1] = np.where(n < n_steps, rid, 0.0)
                if record_rod:
                    rres[2 * B:, n + 1] = np.where(n < n_steps, y_new, 0.0)
            x, y = x_new, y_new

            bad = live & ~_all_finite(V, alpha, q, theta, h, x, r, xi)
            if bad.any():
                diverged |= bad
                div_step = np.where(bad, n + 1, div_step)
                live = live & ~bad
                V, alpha, q, theta, h, x, y, r, rid, xi, theta_e = _freeze_diverged(
                    bad, S, V, alpha, q, theta, h, x, y, r, rid, xi, theta_e)

            m1 = n + 1
            max_theta, max_theta_win, t_det_step = _decide(
                S, fdd, live, m1, theta_e, alarm, max_theta, max_theta_win, t_det_step)
            dft_bank_update(bank, rid, alarm & live, m1, S.grid, fdd.window, rod=y)

            if H:
                _record(rec, hist_idx, n, None, (
                    ("stick", stick), ("u_mm", u), ("u_eff_mm", u_eff), ("fault_mm", f),
                    ("k_lpv", k), ("nz", nz), ("ug_ms", ug), ("wg_ms", wg)), B)
                _record_end_of_step(rec, rec_y, hist_idx, m1, n_steps, bank, (
                    ("x_mm", x), ("y_mm", y), ("r_mm", r), ("theta", theta_e), ("v_tas_ms", V),
                    ("alpha_rad", alpha), ("q_rad_s", q), ("pitch_rad", theta), ("h_m", h)))

    ident = bank.identified & (bank.id_step <= n_steps) & ~diverged
    return RawOutputs(max_theta=max_theta, max_theta_win=max_theta_win, t_det_step=t_det_step,
                      id_step=np.where(ident, bank.id_step, -1),
                      id_bin=np.where(ident, bank.id_bin, -1), div_step=div_step, rec=rec,
                      rec_y=rec_y, residuals=None if rres is None else rres[:B],
                      residuals_id=None if rres is None else rres[B:2 * B],
                      rod_measured=rres[2 * B:] if record_rod else None)


def _history_arrays(S: Setup, hist_idx: np.ndarray, B: int, record_residuals: bool,
                    record_rod: bool, initial: tuple) -> tuple:
    """The recorded histories (H, NREC, T+1) with their ``initial`` values at step 0, the
    DFT bank's |Y_m| (H, M, T+1) and the residuals r and r_id, (2B, T+1) (r in rows [0, B),
    r_id in [B, 2B); with ``record_rod`` (3B, T+1), the measured rod position y in [2B, 3B)),
    when asked for (else None)."""
    H, M, T = hist_idx.size, len(S.grid.freq_hz), S.T
    rec = np.zeros((H, len(REC_NAMES), T + 1)) if H else None
    rec_y = np.zeros((H, M, T + 1)) if H else None
    rres = np.zeros(((3 if record_rod else 2) * B, T + 1)) if record_residuals else None
    if H:
        _record(rec, hist_idx, 0, None, initial, B)
    return rec, rec_y, rres


def _actuator(plant: Plant, S: Setup, x: np.ndarray, u_eff: np.ndarray, open_loop: bool,
              V: np.ndarray, alpha: np.ndarray, q: np.ndarray, h: np.ndarray, ug: np.ndarray,
              wg: np.ndarray) -> np.ndarray:
    """The rod position after one step of the actuator (eq. 2) under the hinge condition of
    the airframe (the trim's in open loop, with the gust's angle of attack)."""
    if open_loop:
        qb, at = S.qbar_hinge0, S.alpha_t0 + wg / V
    else:
        qb, at = hinge_condition(plant.aircraft, V, alpha, q, h, ug, wg)
    return actuator_step(plant.actuator, x, u_eff, qb, at, S.ts)


def _initial_plant_state(S: Setup, batch: ScenarioBatch) -> tuple:
    """The plant at its trim, copies: (V, alpha, q, theta, h, mass, xcg, FCS state, rod x,
    thrust, Dryden state)."""
    tp = S.tp
    V, alpha, theta, h = (S.v0.copy(), S.alpha0.copy(), tp.theta_rad.copy(),
                          tp.h_m.copy())
    q = np.zeros(batch.size)
    mass, xcg = batch.mass_kg.astype(float), batch.xcg_frac_mac.astype(float)
    fcs = tuple(a.copy() for a in S.fcs0)
    x = S.x0.copy()
    thrust = tp.thrust_n.copy()
    dry = tuple(a.copy() for a in S.dry0)
    return V, alpha, q, theta, h, mass, xcg, fcs, x, thrust, dry


def _all_finite(*arrays: np.ndarray) -> np.ndarray:
    """Where every one of the (B,) ``arrays`` is finite (a diverged scenario is not)."""
    ok = np.isfinite(arrays[0])
    for a in arrays[1:]:
        ok = ok & np.isfinite(a)
    return ok


def _record_end_of_step(rec: np.ndarray, rec_y: np.ndarray, hist_idx: np.ndarray, m1: int,
                        n_steps: np.ndarray, bank, values: tuple) -> None:
    """The states after step m1 - 1 into the histories, and |Y_m| of the DFT bank, for the
    scenarios not yet at their end."""
    keep = m1 <= n_steps[hist_idx]
    _record(rec, hist_idx, m1, keep, values, 0)
    hop = bank.Y_re.shape[1] // rec_y.shape[1]  # a bin's first column (dft_hop)
    rec_y[:, :, m1] = np.where(keep[:, None],
                               np.hypot(bank.Y_re[hist_idx][:, ::hop],
                                        bank.Y_im[hist_idx][:, ::hop]),
                               rec_y[:, :, m1])


def _control_law(Pa, S: Setup, fcs: tuple, s0: tuple, x: np.ndarray, thrust: np.ndarray,
                 mass: np.ndarray, xcg: np.ndarray, ug: np.ndarray, wg: np.ndarray,
                 inputs: tuple) -> tuple:
    """The closed loop's predictor slope and control law at the start of a step: (k1 of
    :func:`airframe_derivs` at the states ``s0`` = (V, alpha, q, theta, h), the measured
    calibrated airspeed, the new FCS state, the next thrust, the rod command u [mm])."""
    V, alpha, q, theta, h = s0
    stick, fpa_mode, gamma_cmd, phi, dvcas = inputs
    tp = S.tp
    k1 = airframe_derivs(Pa, V, alpha, q, theta, h, x / S.rod_per_rad, thrust, mass, xcg, ug,
                         wg, phi)
    vcas = tas_to_cas(V + ug, h)  # the air data measure the air-relative speed
    fcs, de_cmd, thrust_next = fcs_step_scheduled(
        Pa, S.fcs_sched, fcs, tp.de_rad, tp.thrust_n, tp.vcas_ms, V, alpha, q, theta,
        h, k1[5], vcas, stick, fpa_mode, gamma_cmd, phi, dvcas, S.ts)
    return k1, vcas, fcs, thrust_next, de_cmd * S.rod_per_rad


def _fdd_chain(Pl, S: Setup, batch: ScenarioBatch, fdd: FddParams, vcas: np.ndarray,
               h_old: np.ndarray, u: np.ndarray, y: np.ndarray, y_new: np.ndarray,
               r: np.ndarray, rid: np.ndarray, xi: np.ndarray) -> tuple:
    """One step of the FDD chain: the LPV gain scheduled by the measured (erroneous) flight
    point, the residual pair (eq. 10/11), Narendra's evaluation (eq. 13).  Returns (k, r,
    r_id, xi, theta)."""
    vkt = vcas / KT_TO_MS + batch.err_vcas_kt
    hft = h_old / FT_TO_M + batch.err_altitude_ft
    c0, c1, c2 = lpv_coefficients_at(Pl, vkt, hft, S.m_est, S.xcg_est)
    k = lpv_gain(c0, c1, c2, y, np.sign(u - y))
    r_abs_old = np.abs(r)
    r, rid = residual_step_pair(r, rid, y, y_new, u, k, S.rc)
    xi, _ = narendra_step(xi, r_abs_old, S.nc)
    theta_e = xi + fdd.alpha * np.abs(r)  # θ_{n+1} = ξ_{n+1} + α|r_{n+1}| (eq. 13)
    return k, r, rid, xi, theta_e


def _decide(S: Setup, fdd: FddParams, live: np.ndarray, m1: int, theta_e: np.ndarray,
            alarm: np.ndarray, max_theta: np.ndarray, max_theta_win: np.ndarray,
            t_det_step: np.ndarray) -> tuple:
    """The threshold decision (eq. 14) at step m1: ``alarm`` in place; returns (max θ, max θ
    over the detection window, the first alarm step)."""
    n_f = S.n_f
    max_theta = np.where(live, np.maximum(max_theta, theta_e), max_theta)
    in_win = live & (m1 >= n_f) & (m1 <= n_f + S.win_steps)
    max_theta_win = np.where(in_win, np.maximum(max_theta_win, theta_e), max_theta_win)
    fire = live & (theta_e >= fdd.threshold)
    t_det_step = np.where(fire & ~alarm, m1, t_det_step)
    alarm |= fire
    return max_theta, max_theta_win, t_det_step


_CHANNEL = {name: k for k, name in enumerate(REC_NAMES)}


def _record(rec: np.ndarray, hist_idx: np.ndarray, step: int, keep: np.ndarray | None,
            values: tuple, size: int) -> None:
    """Record ``(channel, value)`` pairs (values broadcast to the batch ``size``) of the
    scenarios ``hist_idx`` at ``step`` of the (H, NREC, T+1) histories; with ``keep`` (H,),
    only where it holds (past a scenario's end the history keeps its value)."""
    for name, val in values:
        if keep is None:
            rec[:, _CHANNEL[name], step] = np.broadcast_to(val, (size,))[hist_idx]
        else:
            rec[:, _CHANNEL[name], step] = np.where(keep, val[hist_idx],
                                                    rec[:, _CHANNEL[name], step])


def _measure(S: Setup, xr: np.ndarray, n: int, sigma: float, quant: float) -> np.ndarray:
    """The rod position sensor at step n: ``xr`` plus its white noise (counter-based stream
    of :mod:`clearance.rng`), quantised when ``quant`` > 0."""
    z = sensor_normal(S.noise_key, STREAM_SENSOR, n)
    yv = xr + sigma * z
    if quant > 0.0:
        yv = quant * np.round(yv / quant)
    return yv


def _wind_and_pilot(S: Setup, man, dry: tuple, prof_cur: np.ndarray, n: int,
                    t: float) -> tuple:
    """Step n's wind (Dryden filter and discrete gusts) and manoeuvre inputs: (the new
    Dryden state, u_g, w_g, (stick, fpa_mode, gamma_cmd, phi, dvcas))."""
    zu, zw = normal_pair(S.wind_key, STREAM_TURBULENCE, np.uint64(n))
    dry, ug, wg = dryden_step(dry, S.dry_c, zu, zw)
    ug = ug + discrete_gust(t, S.gust_onset, S.gust_rate, S.gust_amp_u)
    wg = wg + discrete_gust(t, S.gust_onset, S.gust_rate, S.gust_amp_w)
    prof = profile_value(t - man.start_s, man.bp_t_s, man.bp_v, prof_cur)
    inputs = maneuver_inputs(man.kind, man.start_s, man.p1, man.p2, man.p3, prof, t)
    return dry, ug, wg, inputs


def _fault_input(fault, u: np.ndarray, offset: np.ndarray, n: int, n_f: np.ndarray,
                 ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The OFC at step n (active from n_f): (offset, held at onset for a solid OFC without
    one; the oscillation f; the effective command u_eff)."""
    act = 1.0 * (n >= n_f)
    first = (n == n_f) & (fault.kind == SOLID) & (fault.offset_hold > 0)
    offset = np.where(first, u, offset)
    f = np.where(act > 0.0, fault.amplitude_mm * np.sin(
        2.0 * np.pi * fault.frequency_hz * (n - n_f) * ts + fault.phase_rad), 0.0)
    return offset, f, apply_fault(fault.kind, u, f, act, offset)


def _heun_corrector(Pa, s0: tuple, k1: tuple, de_new: np.ndarray, thrust: np.ndarray,
                    mass: np.ndarray, xcg: np.ndarray, ug: np.ndarray, wg: np.ndarray,
                    phi: np.ndarray, ts: float) -> tuple:
    """Heun's step of the airframe states (V, alpha, q, theta, h) from ``s0`` with the
    predictor slope ``k1`` and the elevator ``de_new`` at the end of the step."""
    sp = tuple(s0[j] + ts * k1[j] for j in range(5))
    k2 = airframe_derivs(Pa, sp[0], sp[1], sp[2], sp[3], sp[4], de_new,
                         thrust, mass, xcg, ug, wg, phi)
    return tuple(s0[j] + 0.5 * ts * (k1[j] + k2[j]) for j in range(5))


def _freeze_diverged(bad: np.ndarray, S: Setup, V, alpha, q, theta, h, x, y, r, rid, xi,
                     theta_e) -> tuple:
    """The diverged scenarios ``bad`` frozen at their trim (no NaN propagates further): the
    states (V, alpha, q, theta, h, x, y, r, rid, xi, theta_e)."""
    tp = S.tp
    V = np.where(bad, S.v0, V)
    alpha = np.where(bad, S.alpha0, alpha)
    q = np.where(bad, 0.0, q)
    theta = np.where(bad, tp.theta_rad, theta)
    h = np.where(bad, tp.h_m, h)
    x = np.where(bad, S.x0, x)
    y = np.where(bad, x, y)
    r = np.where(bad, 0.0, r)
    rid = np.where(bad, 0.0, rid)
    xi = np.where(bad, 0.0, xi)
    theta_e = np.where(bad, 0.0, theta_e)
    return V, alpha, q, theta, h, x, y, r, rid, xi, theta_e


def _finish(batch: ScenarioBatch, fdd: FddParams, S: Setup, raw: RawOutputs,
            hist_idx: np.ndarray) -> SimulationResult:
    """Turn raw per-scenario outputs into a :class:`SimulationResult`."""
    ts = S.ts
    diverged = raw.div_step >= 0
    has_fault = S.has_fault
    ident = (raw.id_step >= 0) & ~diverged
    t_identify = np.where(ident, np.round(raw.id_step * ts, 9), np.nan)
    t_fault = np.where(has_fault, np.round(S.n_f * ts, 9), np.nan)
    with np.errstate(invalid="ignore"):
        theta_det = np.where(has_fault, np.where(ident, (t_identify - t_fault) / S.t_detec,
                                                 np.inf), np.nan)
    theta_det = np.where(diverged & has_fault, np.inf, theta_det)
    id_bin = np.where(ident, raw.id_bin, -1)
    freq = np.where(ident, S.grid.freq_hz[np.maximum(id_bin, 0)], np.nan)
    alarm = (raw.t_det_step >= 0) | diverged  # a diverged run is never a "no alarm"
    max_theta = np.where(diverged, np.inf, raw.max_theta)
    mtw = np.where(has_fault & ~diverged & np.isfinite(raw.max_theta_win), raw.max_theta_win,
                   np.nan)
    # the simulated length: a run with stop_at_identification ends at its identification
    n_end = np.where(S.stop_id & (raw.id_step >= S.n_f), np.minimum(raw.id_step, S.n_steps),
                     S.n_steps)
    histories = {}
    if raw.rec is not None:
        for j, i in enumerate(hist_idx.tolist()):
            Ti = int(n_end[i]) + 1
            ser = {name: raw.rec[j, k, :Ti].copy() for k, name in enumerate(REC_NAMES)}
            for name in _INPUT_CHANNELS:  # inputs of the last step repeat to length T+1
                ser[name][Ti - 1] = ser[name][Ti - 2] if Ti > 1 else ser[name][0]
            histories[int(i)] = TimeHistory(t_s=np.arange(Ti) * ts,
                                            abs_y=raw.rec_y[j, :, :Ti].T.copy(), **ser)
    return SimulationResult(
        alarm=alarm,
        t_detect_s=np.where(raw.t_det_step >= 0, np.round(raw.t_det_step * ts, 9), np.nan),
        identified=ident,
        t_identify_s=t_identify,
        id_bin=id_bin,
        frequency_hz=freq,
        max_theta=max_theta,
        max_theta_window=mtw,
        t_fault_s=t_fault,
        t_detec_s=S.t_detec,
        theta_det=theta_det,
        diverged=diverged,
        diverged_step=raw.div_step,
        threshold=float(fdd.threshold),
        grid_hz=np.asarray(S.grid.freq_hz, float),
        grid_threshold_mm=np.asarray(S.grid.threshold_mm, float),
        duration_s=np.where(n_end < S.n_steps, np.round(n_end * ts, 9), S.n_steps * ts),
        ts_s=ts,
        histories=histories,
        residuals=raw.residuals,
        residuals_id=raw.residuals_id,
        rod_measured=raw.rod_measured,
        fault_frequency_hz=np.where(has_fault, np.asarray(batch.fault.frequency_hz, float),
                                    np.nan),
        grid_lower_hz=np.asarray(S.grid.lower_hz, float),
        grid_upper_hz=np.asarray(S.grid.upper_hz, float),
    )


__all__ = ["simulate", "prepare", "Setup", "RawOutputs", "step_counts", "onset_steps"]
