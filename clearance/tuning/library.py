"""The residual library: tune (α, β, γ, J_th) without re-simulating (DESIGN §7).

The FDD chain only watches the plant, so the residual r(t) of a scenario does not depend on
the evaluation parameters.  A library holds the residual histories of a set of scenarios
(a space-filling sample plus the worst cases found so far); the evaluation signal θ, the
decision and the DFT identification of any tuning are recomputed from it exactly as the
simulator computes them (same recursions, same order of operations), vectorised over the
library and looped over the tunings of a population.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
from scipy.signal import lfilter

from clearance.fdd.dft import DftGrid, dft_grid_from_params
from clearance.fdd.evaluation import narendra_constants
from clearance.fdd.params import FddParams
from clearance.simulation.engine import prepare, simulate
from clearance.simulation.plant import Plant
from clearance.simulation.scenario import ScenarioBatch

#: ϑ_det assigned to a missed identification (a violation, finite so objectives stay finite).
MISSED_THETA_DET = 10.0


@dataclasses.dataclass(frozen=True)
class ResidualLibrary:
    """Residual histories of L scenarios and what the criteria need about them.

    Attributes
    ----------
    residuals : (L, T+1) r_0 .. r_T [mm], zero after a scenario's end.
    n_steps : (L,) steps of each scenario.
    n_f : (L,) fault-onset step (huge without a fault).
    win_steps : (L,) steps of t_detec = three periods (0 without a fault).
    t_detec_s : (L,) three periods [s] (NaN without a fault).
    case : (L,) -1 for the fault-free scenarios (J_f), else the index of the fault case
        (J_d and ϑ_det of that case).
    ts_s : sample time [s].
    """

    residuals: np.ndarray
    n_steps: np.ndarray
    n_f: np.ndarray
    win_steps: np.ndarray
    t_detec_s: np.ndarray
    case: np.ndarray
    ts_s: float

    @property
    def size(self) -> int:
        return int(self.residuals.shape[0])

    @staticmethod
    def concatenate(libs: Sequence[ResidualLibrary]) -> ResidualLibrary:
        """Join libraries (residual arrays padded with zeros to the longest)."""
        T = max(lb.residuals.shape[1] for lb in libs)
        res = np.concatenate([np.pad(lb.residuals, ((0, 0), (0, T - lb.residuals.shape[1])))
                              for lb in libs])
        cat = {f.name: np.concatenate([getattr(lb, f.name) for lb in libs])
               for f in dataclasses.fields(ResidualLibrary)
               if f.name not in ("residuals", "ts_s")}
        return ResidualLibrary(residuals=res, ts_s=libs[0].ts_s, **cat)


def build_library(batch: ScenarioBatch, case: np.ndarray, plant: Plant, fdd: FddParams, *,
                  campaign_seed: int = 0, threads: int | None = None) -> ResidualLibrary:
    """Simulate a batch once with residual recording and wrap it as a library.

    ``case`` (B,): -1 for fault-free scenarios, else a fault-case index.
    """
    res = simulate(batch, plant, fdd, campaign_seed=campaign_seed, record_residuals=True,
                   threads=threads)
    S = prepare(batch, plant, fdd, campaign_seed)
    if res.diverged.any():
        bad = np.flatnonzero(res.diverged)
        raise ValueError(f"library scenarios {bad.tolist()} diverged; remove them first")
    return ResidualLibrary(
        residuals=res.residuals, n_steps=S.n_steps.copy(), n_f=S.n_f.copy(),
        win_steps=S.win_steps.copy(), t_detec_s=np.asarray(S.t_detec, float),
        case=np.asarray(case, np.int64).copy(), ts_s=S.ts,
    )


def library_theta(lib: ResidualLibrary, alpha: float, beta: float, gamma_per_s: float
                  ) -> np.ndarray:
    """θ(t) of every library scenario for one (α, β, γ), shape (L, T+1).

    ξ_{m} = e^{−γTs} ξ_{m−1} + β(1 − e^{−γTs})/γ · |r_{m−1}| (the exact ZOH discretisation
    of eq. 13, :func:`clearance.fdd.evaluation.narendra_constants`), θ_m = ξ_m + α|r_m|.
    """
    nc = narendra_constants(alpha, beta, gamma_per_s, lib.ts_s)
    ar = np.abs(lib.residuals)
    xi = lfilter([0.0, nc.b_d_s], [1.0, -nc.e_g], ar, axis=1)
    return xi + alpha * ar


def _steps_mask(lib: ResidualLibrary) -> np.ndarray:
    T1 = lib.residuals.shape[1]
    m = np.arange(T1)[None, :]
    return (m >= 1) & (m <= lib.n_steps[:, None])


def _window_mask(lib: ResidualLibrary) -> np.ndarray:
    T1 = lib.residuals.shape[1]
    m = np.arange(T1)[None, :]
    return (m >= lib.n_f[:, None]) & (m <= (lib.n_f + lib.win_steps)[:, None]) & \
        (m <= lib.n_steps[:, None])


@dataclasses.dataclass(frozen=True)
class TuningEvaluation:
    """Criteria of P tunings on a library, arrays (P,) unless stated.

    J_f : max θ over the fault-free scenarios (eq. 15); J_d : min over the faulty scenarios
    of max θ over [t_f, t_f + t_detec] (eq. 16); gap = J_d − J_f; gap_normalized =
    (J_d − J_f)/J_d; threshold : J_th = J_f + κ·gap; theta_det : (P, C) worst ϑ_det per fault
    case (missed identification = MISSED_THETA_DET); theta_det_worst : max over the cases;
    td_worst : (P,) worst detection delay t_d − t_f over the faulty scenarios [s] (inf if an
    alarm is missed); worst_f, worst_d : (P,) library indices of the worst scenarios.
    """

    J_f: np.ndarray
    J_d: np.ndarray
    gap: np.ndarray
    gap_normalized: np.ndarray
    threshold: np.ndarray
    theta_det: np.ndarray
    theta_det_worst: np.ndarray
    td_worst: np.ndarray
    worst_f: np.ndarray
    worst_d: np.ndarray


def evaluate_tunings(lib: ResidualLibrary, X: np.ndarray, fdd: FddParams, *, kappa: float = 0.5,
                     n_cases: int | None = None, grid: DftGrid | None = None
                     ) -> TuningEvaluation:
    """Evaluate a population of tunings X (P, 3) = (α, β, γ [1/s]) on the library.

    The threshold of each tuning follows from its own gap: J_th = J_f + κ(J_d − J_f)
    (DESIGN §5); the decision (θ ≥ J_th, eq. 14) starts the DFT bank of the faulty
    scenarios, whose identification gives ϑ_det (eq. 21).
    """
    X = np.atleast_2d(np.asarray(X, float))
    P = X.shape[0]
    grid = grid or dft_grid_from_params(fdd)
    run = _steps_mask(lib)
    win = _window_mask(lib)
    fault_free = lib.case < 0
    faulty = ~fault_free
    C = int(n_cases if n_cases is not None else (lib.case.max() + 1 if faulty.any() else 0))
    out = {k: np.full(P, np.nan) for k in ("J_f", "J_d", "thr", "tdw")}
    wf = np.full(P, -1, np.int64)
    wd = np.full(P, -1, np.int64)
    starts = np.full((P, lib.size), -1, np.int64)
    thetas_max_win = np.full((P, lib.size), np.nan)
    for p in range(P):
        th = library_theta(lib, *X[p])
        mx = np.where(run, th, -np.inf).max(axis=1)
        mw = np.where(win, th, np.inf)
        mwmax = np.where(win, th, -np.inf).max(axis=1)
        thetas_max_win[p] = mwmax
        jf = mx[fault_free].max() if fault_free.any() else 0.0
        jd = mwmax[faulty].min() if faulty.any() else np.inf
        out["J_f"][p], out["J_d"][p] = jf, jd
        if fault_free.any():
            wf[p] = np.flatnonzero(fault_free)[np.argmax(mx[fault_free])]
        if faulty.any():
            wd[p] = np.flatnonzero(faulty)[np.argmin(mwmax[faulty])]
        thr = jf + kappa * (jd - jf) if np.isfinite(jd) else jf
        out["thr"][p] = thr
        fire = run & (th >= thr)
        first = np.where(fire.any(axis=1), fire.argmax(axis=1), -1)
        starts[p] = np.where(faulty, first, -1)
        del mw
    id_step = identify_offline(lib.residuals, starts, lib.n_steps, grid, fdd.window)
    theta_det = np.full((P, C), np.nan)
    td = np.where(starts >= 0, (starts - lib.n_f[None, :]) * lib.ts_s, np.inf)
    for c in range(C):
        sel = lib.case == c
        if not sel.any():
            continue
        ok = id_step[:, sel] >= 0
        val = (id_step[:, sel] - lib.n_f[sel][None, :]) * lib.ts_s / lib.t_detec_s[sel][None, :]
        theta_det[:, c] = np.where(ok, val, MISSED_THETA_DET).max(axis=1)
    tdw = np.where(faulty[None, :], td, -np.inf).max(axis=1) if faulty.any() else np.zeros(P)
    jf, jd = out["J_f"], out["J_d"]
    gap = jd - jf
    with np.errstate(divide="ignore", invalid="ignore"):
        gn = np.where(jd > 0, gap / jd, -np.inf)
    return TuningEvaluation(
        J_f=jf, J_d=jd, gap=gap, gap_normalized=gn, threshold=out["thr"],
        theta_det=theta_det,
        theta_det_worst=np.nanmax(theta_det, axis=1) if C else np.zeros(P),
        td_worst=tdw, worst_f=wf, worst_d=wd,
    )


def identify_offline(residuals: np.ndarray, starts: np.ndarray, n_steps: np.ndarray,
                     grid: DftGrid, window: str) -> np.ndarray:
    """Identification step of each (tuning, scenario) whose bank starts at ``starts``.

    The bank is the kernel's own (:func:`clearance.simulation.kernel._dft_update`, compiled),
    fed r_start, r_start+1, ... exactly as in the simulator.  Returns (P, L) steps, -1 if
    not identified (or not started).  Pairs with the same (scenario, start) are computed
    once.
    """
    P, L = starts.shape
    out = np.full((P, L), -1, np.int64)
    pairs = {}
    for p in range(P):
        for l in np.flatnonzero(starts[p] >= 0):
            pairs.setdefault((int(l), int(starts[p, l])), []).append(p)
    if not pairs:
        return out
    keys = np.array(list(pairs.keys()), np.int64)
    ids = _identify_pairs(residuals, keys, n_steps, grid, window)
    for (l, s), step in zip(pairs.keys(), ids):
        for p in pairs[(l, s)]:
            out[p, l] = step
    return out


def _identify_pairs(residuals, keys, n_steps, grid, window):
    from clearance._jit import jitted

    fn = jitted(_identify_loop, top=True)
    g = grid
    return fn(residuals, keys, np.asarray(n_steps, np.int64), np.asarray(g.w_re, float),
              np.asarray(g.w_im, float), np.asarray(g.wn_re, float), np.asarray(g.wn_im, float),
              np.asarray(g.n_samples, np.int64), np.asarray(g.threshold_mm, float) ** 2,
              np.asarray(g.min_count, np.int64), window == "sliding")


def _identify_loop(residuals, keys, n_steps, w_re, w_im, wn_re, wn_im, n_win, thr2, min_count,
                   sliding):
    K = keys.shape[0]
    M = n_win.shape[0]
    nmax = 1
    for m in range(M):
        nmax = max(nmax, n_win[m])
    out = np.full(K, -1, np.int64)
    y_re = np.zeros((1, M))
    y_im = np.zeros((1, M))
    s_re = np.ones((1, M))
    s_im = np.zeros((1, M))
    cnt = np.zeros((1, M), np.int64)
    n_seen = np.zeros(1, np.int64)
    buf = np.zeros((1, nmax if sliding else 1))
    for k in range(K):
        li = keys[k, 0]
        st = keys[k, 1]
        for m in range(M):
            y_re[0, m] = 0.0
            y_im[0, m] = 0.0
            s_re[0, m] = 1.0
            s_im[0, m] = 0.0
            cnt[0, m] = 0
        n_seen[0] = 0
        buf[0, :] = 0.0
        for m1 in range(st, n_steps[li] + 1):
            best = _dft_update(0, residuals[li, m1], y_re, y_im, s_re, s_im, cnt, n_seen, buf,
                               nmax, w_re, w_im, wn_re, wn_im, n_win, thr2, min_count, sliding)
            if best >= 0:
                out[k] = m1
                break
    return out


from clearance.simulation.kernel import _dft_update  # noqa: E402  (the kernel's own bank)
