"""The residual library: tune (α, β, γ, J_th) without re-simulating (docs/design.md §7).

The FDD chain only watches the plant, so the residual r(t) of a scenario does not depend on
the evaluation parameters.  A library holds the residual histories of a set of scenarios
(a space-filling sample plus the worst cases found so far); the evaluation signal θ, the
decision and the DFT identification of any tuning are recomputed from it exactly as the
simulator computes them (same recursions, same order of operations), vectorised over the
library and looped over the tunings of a population.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable, Sequence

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

#: Roles of a library scenario (``ResidualLibrary.role``): which criteria it counts for.
#: ROLE_ANY: by its fault (fault-free: J_f; faulty: J_d and ϑ_det); ROLE_J_F, ROLE_J_D,
#: ROLE_THETA: only that criterion (the scenario comes from that criterion's search space:
#: J_d's runs end one detection window after t_f, too early for the identification, and
#: ϑ_det's may have turbulence, which eq. (16) excludes).
ROLE_ANY, ROLE_J_F, ROLE_J_D, ROLE_THETA = 0, 1, 2, 3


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
    role : (L,) optional ROLE_* of each scenario (None: all ROLE_ANY).
    """

    residuals: np.ndarray
    n_steps: np.ndarray
    n_f: np.ndarray
    win_steps: np.ndarray
    t_detec_s: np.ndarray
    case: np.ndarray
    ts_s: float
    role: np.ndarray | None = None

    @property
    def size(self) -> int:
        return int(self.residuals.shape[0])

    def roles(self) -> np.ndarray:
        """(L,) role of every scenario (ROLE_ANY where none is set)."""
        if self.role is None:
            return np.zeros(self.size, np.int64)
        return np.asarray(self.role, np.int64)

    def masks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(J_f, J_d, ϑ_det) membership of every scenario, three (L,) bool arrays."""
        r = self.roles()
        ff = self.case < 0
        jf = ff & ((r == ROLE_ANY) | (r == ROLE_J_F))
        jd = ~ff & ((r == ROLE_ANY) | (r == ROLE_J_D))
        th = ~ff & ((r == ROLE_ANY) | (r == ROLE_THETA))
        return jf, jd, th

    @staticmethod
    def concatenate(libs: Sequence[ResidualLibrary]) -> ResidualLibrary:
        """Join libraries (residual arrays padded with zeros to the longest)."""
        T = max(lb.residuals.shape[1] for lb in libs)
        res = np.concatenate([np.pad(lb.residuals, ((0, 0), (0, T - lb.residuals.shape[1])))
                              for lb in libs])
        cat = {f.name: np.concatenate([getattr(lb, f.name) for lb in libs])
               for f in dataclasses.fields(ResidualLibrary)
               if f.name not in ("residuals", "ts_s", "role")}
        role = None
        if any(lb.role is not None for lb in libs):
            role = np.concatenate([lb.roles() for lb in libs])
        return ResidualLibrary(residuals=res, ts_s=libs[0].ts_s, role=role, **cat)

    def take(self, idx: np.ndarray) -> ResidualLibrary:
        """The scenarios ``idx`` (a sub-library)."""
        idx = np.asarray(idx)
        kw = {f.name: getattr(self, f.name)[idx] for f in dataclasses.fields(ResidualLibrary)
              if f.name not in ("ts_s", "role")}
        return ResidualLibrary(ts_s=self.ts_s, role=None if self.role is None
                               else np.asarray(self.role)[idx], **kw)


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

    J_f : max θ over the J_f scenarios (eq. 15); J_d : min over the J_d scenarios of max θ
    over [t_f, t_f + t_detec] (eq. 16); gap = J_d − J_f; gap_normalized = (J_d − J_f)/J_d
    (invariant to scaling (α, β), see :mod:`clearance.tuning.nsga`); threshold : the J_th
    used for the decisions (J_f + κ·gap, or the given one); theta_det : (P, C) worst ϑ_det
    per fault case over the ϑ_det scenarios (missed identification = MISSED_THETA_DET);
    theta_det_worst : max over the cases; td_worst : (P,) worst detection delay t_d − t_f
    over the faulty scenarios [s] (inf if an alarm is missed); tdn_worst : (P,) the same
    normalised by t_detec, (t_d − t_f)/t_detec (a missed alarm = MISSED_THETA_DET);
    worst_f, worst_d : (P,) library indices of the worst scenarios.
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
    tdn_worst: np.ndarray | None = None

    def row(self, p: int) -> dict:
        """Tuning ``p`` as a dict of plain floats (theta_det as a list)."""
        return {"J_f": float(self.J_f[p]), "J_d": float(self.J_d[p]),
                "gap": float(self.gap[p]), "gap_normalized": float(self.gap_normalized[p]),
                "threshold": float(self.threshold[p]),
                "theta_det": [float(v) for v in self.theta_det[p]],
                "theta_det_worst": float(self.theta_det_worst[p]),
                "td_worst_s": float(self.td_worst[p]),
                "tdn_worst": (float(self.tdn_worst[p]) if self.tdn_worst is not None
                              else None)}


def _constants(X: np.ndarray, ts_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    c = [narendra_constants(float(a), float(b), float(g), ts_s) for a, b, g in X]
    return (np.array([k.e_g for k in c]), np.array([k.b_d_s for k in c]),
            np.array([k.alpha for k in c]))


def _worst_scenario(stat: np.ndarray, mask: np.ndarray, pick: Callable[..., np.ndarray],
                    empty: float) -> tuple[np.ndarray, np.ndarray]:
    """Per tuning (row of ``stat`` (P, N)), the scenario among ``mask`` that ``pick``
    (``np.argmax`` / ``np.argmin``) selects and its value; ``(-1, empty)`` without one."""
    P = stat.shape[0]
    if not mask.any():
        return np.full(P, -1, np.int64), np.full(P, empty)
    idx = np.flatnonzero(mask)
    w = idx[pick(stat[:, idx], axis=1)]
    return w, stat[np.arange(P), w]


def evaluate_tunings(lib: ResidualLibrary, X: np.ndarray, fdd: FddParams, *, kappa: float = 0.5,
                     n_cases: int | None = None, grid: DftGrid | None = None,
                     thresholds: np.ndarray | None = None) -> TuningEvaluation:
    """Evaluate a population of tunings X (P, 3) = (α, β, γ [1/s]) on the library.

    The threshold of each tuning follows from its own gap: J_th = J_f + κ(J_d − J_f)
    (docs/design.md §5), unless ``thresholds`` (P,) are given (e.g. the paper's J_th = 0.7); the
    decision (θ ≥ J_th, eq. 14) starts the DFT bank of the faulty scenarios, whose
    identification gives ϑ_det (eq. 21).

    Vectorised: one compiled pass over the residuals computes θ of all P tunings at once
    (the recursion of :func:`library_theta`, which is the simulator's), the running maxima
    over the run and over the detection window; a second pass finds the first crossing of
    each faulty scenario; the DFT bank (the kernel's own update) runs once per distinct
    (scenario, start).
    """
    X = np.atleast_2d(np.asarray(X, float))
    P = X.shape[0]
    grid = grid or dft_grid_from_params(fdd)
    m_f, m_d, m_t = lib.masks()
    faulty = lib.case >= 0
    C = int(n_cases if n_cases is not None else (lib.case.max() + 1 if faulty.any() else 0))
    e_g, b_d, al = _constants(X, lib.ts_s)
    res = np.ascontiguousarray(lib.residuals, float)
    n_steps = np.asarray(lib.n_steps, np.int64)
    n_f = np.asarray(lib.n_f, np.int64)
    win = np.asarray(lib.win_steps, np.int64)
    mx, mw = _stats(res, n_steps, n_f, win, e_g, b_d, al)
    wf, jf = _worst_scenario(mx, m_f, np.argmax, 0.0)  # J_f: the largest max θ (eq. 15)
    wd, jd = _worst_scenario(mw, m_d, np.argmin, np.inf)  # J_d: the smallest window max (16)
    if thresholds is not None:
        thr = np.broadcast_to(np.asarray(thresholds, float), (P,)).copy()
    else:
        thr = np.where(np.isfinite(jd), jf + kappa * (jd - jf), jf)
    rows = np.flatnonzero(faulty & (m_d | m_t))
    starts = np.full((P, lib.size), -1, np.int64)
    if rows.size:
        starts[:, rows] = _first_cross(res, n_steps, rows, e_g, b_d, al, thr)
    st_t = np.where(m_t[None, :], starts, -1)
    id_step = identify_offline(res, st_t, n_steps, grid, fdd.window)
    theta_det = np.full((P, C), np.nan)
    for c in range(C):
        sel = m_t & (lib.case == c)
        if not sel.any():
            continue
        ok = id_step[:, sel] >= 0
        val = (id_step[:, sel] - n_f[sel][None, :]) * lib.ts_s / lib.t_detec_s[sel][None, :]
        theta_det[:, c] = np.where(ok, val, MISSED_THETA_DET).max(axis=1)
    sel = faulty & (m_d | m_t)
    if sel.any():
        d = (starts[:, sel] - n_f[sel][None, :]) * lib.ts_s
        hit = starts[:, sel] >= 0
        tdw = np.where(hit, d, np.inf).max(axis=1)
        tdn = np.where(hit, d / lib.t_detec_s[sel][None, :], MISSED_THETA_DET).max(axis=1)
    else:
        tdw = np.zeros(P)
        tdn = np.zeros(P)
    gap = jd - jf
    with np.errstate(divide="ignore", invalid="ignore"):
        gn = np.where(jd > 0, gap / jd, -np.inf)
    if C:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a case without scenarios: NaN
            tw = np.nanmax(theta_det, axis=1)
    else:
        tw = np.zeros(P)
    return TuningEvaluation(
        J_f=jf, J_d=jd, gap=gap, gap_normalized=gn, threshold=thr, theta_det=theta_det,
        theta_det_worst=tw, td_worst=tdw, worst_f=wf, worst_d=wd, tdn_worst=tdn,
    )


def evaluate_tunings_reference(lib: ResidualLibrary, X: np.ndarray, fdd: FddParams, *,
                               kappa: float = 0.5) -> tuple[np.ndarray, np.ndarray,
                                                            np.ndarray]:
    """(J_f, J_d, first crossing (P, L)) from :func:`library_theta` (numpy): the oracle of the
    compiled passes in the tests."""
    X = np.atleast_2d(np.asarray(X, float))
    m_f, m_d, _ = lib.masks()
    run, win = _steps_mask(lib), _window_mask(lib)
    out_f, out_d, starts = [], [], []
    for a, b, g in X:
        th = library_theta(lib, a, b, g)
        mx = np.where(run, th, -np.inf).max(axis=1)
        mw = np.where(win, th, -np.inf).max(axis=1)
        jf = mx[m_f].max() if m_f.any() else 0.0
        jd = mw[m_d].min() if m_d.any() else np.inf
        thr = jf + kappa * (jd - jf) if np.isfinite(jd) else jf
        fire = run & (th >= thr)
        starts.append(np.where(fire.any(axis=1), fire.argmax(axis=1), -1))
        out_f.append(jf)
        out_d.append(jd)
    return np.array(out_f), np.array(out_d), np.array(starts)


def _stats(res, n_steps, n_f, win, e_g, b_d, al):
    from clearance._jit import jitted

    return jitted(_stats_loop, parallel=True, top=True)(res, n_steps, n_f, win, e_g, b_d, al)


def _first_cross(res, n_steps, rows, e_g, b_d, al, thr):
    from clearance._jit import jitted

    return jitted(_first_cross_loop, parallel=True, top=True)(
        res, n_steps, np.asarray(rows, np.int64), e_g, b_d, al, np.asarray(thr, float))


def _stats_loop(residuals, n_steps, n_f, win, e_g, b_d, alpha):
    """max θ over the run (m = 1..n_steps) and over the window [n_f, n_f + win] of every
    (tuning, scenario): (P, L) each.  θ_m = ξ_m + α|r_m|, ξ_m = e_g ξ_{m−1} + b_d |r_{m−1}|:
    the kernel's update, operation for operation."""
    L = residuals.shape[0]
    P = e_g.shape[0]
    mx = np.full((P, L), -np.inf)
    mw = np.full((P, L), -np.inf)
    for l in prange(L):
        xi = np.zeros(P)
        bx = np.full(P, -np.inf)
        bw = np.full(P, -np.inf)
        nf = n_f[l]
        ne = nf + win[l]
        for m in range(1, n_steps[l] + 1):
            ra = abs(residuals[l, m - 1])
            rn = abs(residuals[l, m])
            inw = (m >= nf) & (m <= ne)
            for p in range(P):
                x = e_g[p] * xi[p] + b_d[p] * ra
                xi[p] = x
                th = x + alpha[p] * rn
                bx[p] = max(bx[p], th)
                if inw:
                    bw[p] = max(bw[p], th)
        for p in range(P):
            mx[p, l] = bx[p]
            mw[p, l] = bw[p]
    return mx, mw


def _first_cross_loop(residuals, n_steps, rows, e_g, b_d, alpha, thr):
    """First step m in 1..n_steps with θ_m ≥ J_th of each (tuning, scenario ``rows[k]``),
    (P, K), -1 if none (the decision of eq. 14)."""
    K = rows.shape[0]
    P = e_g.shape[0]
    out = np.full((P, K), -1, np.int64)
    for k in prange(K):
        l = rows[k]
        xi = np.zeros(P)
        first = np.full(P, -1, np.int64)
        left = P
        for m in range(1, n_steps[l] + 1):
            ra = abs(residuals[l, m - 1])
            rn = abs(residuals[l, m])
            for p in range(P):
                x = e_g[p] * xi[p] + b_d[p] * ra
                xi[p] = x
                if first[p] < 0 and x + alpha[p] * rn >= thr[p]:
                    first[p] = m
                    left -= 1
            if left == 0:
                break
        for p in range(P):
            out[p, k] = first[p]
    return out


def identify_offline(residuals: np.ndarray, starts: np.ndarray, n_steps: np.ndarray,
                     grid: DftGrid, window: str) -> np.ndarray:
    """Identification step of each (tuning, scenario) whose bank starts at ``starts``.

    The bank is the kernel's own (:func:`clearance.simulation.kernel._dft_update`, compiled),
    fed r_start, r_start+1, ... exactly as in the simulator.  Returns (P, L) steps, -1 if
    not identified (or not started).  Pairs with the same (scenario, start) are computed
    once (in parallel).
    """
    P, L = starts.shape
    out = np.full((P, L), -1, np.int64)
    pi, li = np.nonzero(starts >= 0)
    if pi.size == 0:
        return out
    st = starts[pi, li].astype(np.int64)
    width = int(residuals.shape[1]) + 1
    code = li.astype(np.int64) * width + st
    uniq, inv = np.unique(code, return_inverse=True)
    keys = np.column_stack([uniq // width, uniq % width]).astype(np.int64)
    ids = _identify_pairs(residuals, keys, n_steps, grid, window)
    out[pi, li] = ids[inv.reshape(-1)]
    return out


def _identify_pairs(residuals, keys, n_steps, grid, window):
    from clearance._jit import jitted
    from clearance.simulation.kernel_driver import dft_table

    fn = jitted(_identify_loop, parallel=True, top=True)
    g = grid
    return fn(np.ascontiguousarray(residuals, float), keys, np.asarray(n_steps, np.int64),
              np.asarray(g.w_re, float), np.asarray(g.w_im, float),
              np.asarray(g.wn_re, float), np.asarray(g.wn_im, float),
              np.asarray(g.n_samples, np.int64), dft_table(g),
              np.asarray(g.min_count, np.int64), window == "sliding")


def _identify_loop(residuals, keys, n_steps, w_re, w_im, wn_re, wn_im, n_win, tab, min_count,
                   sliding):
    K = keys.shape[0]
    M = n_win.shape[0]
    nmax = 1
    for m in range(M):
        nmax = max(nmax, n_win[m])
    out = np.full(K, -1, np.int64)
    for k in prange(K):
        y_re = np.zeros((1, M))
        y_im = np.zeros((1, M))
        s_re = np.ones((1, M))
        s_im = np.zeros((1, M))
        cnt = np.zeros((1, M), np.int64)
        n_seen = np.zeros(1, np.int64)
        buf = np.zeros((1, nmax if (sliding or tab[1, 0] > 0.5) else 1))
        aux = np.zeros((1, DFT_AUX_ROWS, M))  # the selective rule's state (kernel._dft_update)
        li = keys[k, 0]
        st = keys[k, 1]
        for m1 in range(st, n_steps[li] + 1):
            best = _dft_update(0, residuals[li, m1], y_re, y_im, s_re, s_im, cnt, n_seen, buf,
                               nmax, w_re, w_im, wn_re, wn_im, n_win, tab, min_count, sliding,
                               aux)
            if best >= 0:
                out[k] = m1
                break
    return out


prange = range  # the compiled loops get numba.prange (clearance._jit.jitted(parallel=True))

from clearance.simulation.kernel import DFT_AUX_ROWS, _dft_update  # noqa: E402  (the kernel's bank)
