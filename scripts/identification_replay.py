"""Offline replay of the selective identification rule on recorded closed-loop runs, and of
variants of it, to study the rule without re-simulating.

The simulator records the identification residual r_id, the measured rod position y and the
alarm step of every run (``simulate(..., record_residuals=True, record_rod=True)``); the DFT
bank starts at the alarm and sees nothing else, so any rule that reads those signals can be
replayed on them.  :func:`replay` implements the restart-window selective rule of
``clearance/fdd/dft.py`` window by window (a matrix of windows times the DFT basis, cumulative
sums for the gate, no recursion), an implementation independent of the bank's recursive one;
with the shipped options it names the same bin at the same step as the compiled kernel on
every run (checked by ``tests/fdd/test_identification_replay.py`` and printed as
``agrees with the kernel`` below).

Variants (:class:`Rule`):

- ``dominance``, ``dominance_confirmed``: the lower-bin dominance factors lambda, lambda_c
  (``dft_dominance``, ``dft_dominance_confirmed``; 0 switches the test off);
- ``neighbour``: ``dft_neighbour_rule``, how two neighbouring bins passing at the same step
  are told apart (``"gate"``: the lower bin's gate; ``"ratio"``: the larger ratio, the rule
  before it);
- ``deferral``: ``dft_edge_deferral`` delta (0: none): a bin whose gate puts the frequency
  less than delta above its lower edge waits for a window end of the bin below;
- ``signal = "residual_or_rod"``: ``dft_dominance_signal = "residual_or_rod"`` (the shipped
  rule): a bin passes the dominance test where it passes it on r_id or on y; the gate and
  the amplitude test stay on r_id;
- ``gate = "residual_or_rod"`` (with ``signal = "residual_or_rod"``): the frequency gate
  passes where it passes on r_id or on y (the neighbour and deferral decisions then read the
  signal whose gate passed, r_id first).  Tried on 2026-12-24 and rejected: over 3000 solid
  runs (``--kind solid --n 3000 --seed 61``) it removed the late runs (0.03 % -> 0, worst
  theta_det 1.024 -> 0.899, wrong bins 0.70 % -> 0.47 %), but over 3000 liquid runs
  (``--kind liquid --seed 62``) it named 0.83 % in a wrong bin against 0.03 %: a liquid OFC's
  y carries the loop's rod motion too, whose gate opens in a neighbour bin of the tone;
- ``gate_order`` (2 shipped), ``gate_divisor`` (``dft_gate_divisor``, 6 shipped): the gate's
  difference order and lag ``L = round(N / gate_divisor)``; order 3 differences the boxed
  signal once more (``b_k - 3 b_{k-L} + 3 b_{k-2L} - b_{k-3L}``: a quadratic drift gives 0,
  a sinusoid still ``P/Q = 2 cos(2 pi f L Ts)``) and needs taps 6 L back, so it takes the
  lag N/8 (a quarter of a first window keeps gate terms, against N/6 with order 2 and lag N/6);
  its energy floor carries the extra factor of the filter's gain at the lower edge.  Tried
  on 2026-12-24 and rejected (the same 3000-run recordings as the line above, shipped rule
  otherwise; late / worst theta_det / wrong bin): solid order 3 with N/8 0.53 % / 1.873 /
  2.03 % and order 2 with N/8 0.03 % / 1.024 / 1.23 % against the shipped 0.03 % / 1.024 /
  0.70 %; liquid 0.23 % / 1.425 / 1.13 % and 0 / 0.906 / 0.03 % against 0 / 0.906 / 0.03 %;
- ``gate_history = True``: the gate's taps reach before the bank start (the running sums of
  r_id kept from the run's start, so that a first window has all N gate terms instead of its
  last N - 5L, about N/6); ``first_divisor`` D > 0: a bin's first window judged with the gate
  lag ``round(N / D)`` (and that lag's bounds and energy floor), its later windows with the
  shipped N/6.  Both tried on 2026-12-24 for the cruise clearance's late solid worst cases
  (r_id's gate in a bin's first window) and rejected (the recordings above, J_th 0.71; late /
  worst theta_det / wrong bin): taps before the alarm, solid 0.03 % / 1.008 / 1.37 %, liquid
  0.03 % / 1.310 / 1.83 %; first-window lag N/9, solid 0.03 % / 1.024 / 0.93 %, liquid 0 /
  0.906 / 0.13 %; N/12, solid 0.30 % / 1.427 / 3.93 %, liquid 0.03 % / 1.412 / 1.00 %
  (shipped: solid 0.03 % / 1.024 / 0.70 %, liquid 0 / 0.906 / 0.03 %).  The samples before
  the alarm carry the pre-onset residual (manoeuvre, turbulence) into the estimate, and a
  shorter lag weakens the second difference against noise; on the exported worst cases of
  the cruise clearance of commit 41c8ffc (J_th 0.7271) the lag N/9-N/16 names the solid
  band's (2.374 Hz) at theta_det 0.665 instead of 1.298, but leaves solid 0.5 Hz at 1.123;
  on those of the clearance of commit ab263b6 (J_th 0.7335; known cases of the shipped
  campaign since) the lag N/9 names solid 0.5, 1.5 and 7 Hz
  at their first window (0.550, 0.475, 0.653 against 1.083, 3.675, 1.120) and leaves the
  solid band (9.93 Hz) at 1.522 (``--scenario WC.toml`` replays every rule on the worst
  case, recorded to its end);
- ``gate = "residual_or_rod_first"``: the gate passes on r_id or y in a bin's first window,
  on r_id alone later; ``gate = "purest"``: per bin and window, the gate (and the neighbour
  and deferral decisions) of y where y's window holds more than ``select_factor`` times
  r_id's share of its energy in the bin (|Y'|^2 / (N/2)^2 against twice the window's
  variance), else r_id's.  Tried on 2026-12-24 and rejected (the same recordings, late /
  worst theta_det / wrong bin): y's gate in first windows, solid 0 / 0.899 / 0.47 %, liquid
  0 / 0.906 / 0.83 % (as y's gate in every window: the liquid wrong bins come from first
  windows); the purer signal's gate with factor 1, solid 0 / 0.899 / 0.37 %, liquid
  0.03 % / 1.412 / 0.90 %; factor 2, solid 0 / 0.899 / 0.60 %, liquid 0 / 0.906 / 0.17 %;
  factor 4, solid 0.03 % / 1.024 / 0.67 %, liquid as shipped.  On the worst cases of the
  cruise clearance of commit 41c8ffc (``--scenario``) factor 1 names solid 0.5 Hz at
  theta_det 0.590 and the solid band at 0.665 (shipped 1.123 and 1.298), factor 2 only the
  band (0.665), factor 4 neither; none changes solid 1.5 Hz, 1 mm (4.035, below A_req(f));
  on the shipped clearance's, factor 1 names solid 1.5 Hz at 0.475 (3.675) and leaves
  solid 0.5 and 7 Hz and the band at 1.083, 1.120 and 1.522;
- ``gate = "veto"`` (``dft_rod_veto``, not shipped; ``veto_k`` = 0.25, ``veto_abs`` = 0.005, the
  misfit floor ``dft_rod_veto_misfit``; ``veto_own``, ``veto_quiet``: the further conditions
  measured below): r_id's gate, and a bin
  that passes is dropped where y's gate fails and ``1 - rho_y^2 < veto_k (1 - rho_r^2)``,
  ``rho^2 = P^2/(Q S)`` with ``S = sum (e_k + e_{k-2L})^2`` (``clearance/fdd/dft.py`` item 7,
  where the measurements are); ``veto_reach`` > 0 limits it to y's frequency at most that far
  beyond an edge.  Measured and rejected on 2026-12-25 (the figures in that item):
  ``gate = "both"`` (both gates must pass), ``gate = "coherent"`` (per window the gate of the
  better-fitting signal), ``gate = "drift"`` (the gate of the signal with the smaller lower-bin
  content, ``select_factor`` times), ``neighbour = "terms"`` (the neighbour decision read from
  the gate with more terms: the upper bin's in the lower bin's first window) and a larger
  edge deferral (``deferral = 0.1``: solid 0.93 % wrong against 0.97 %, worst theta_det
  1.372).  With the veto
  at k = 0.25 and the misfit floor 0.005 the cruise clearance made liquid 0.5 Hz late (item 7
  of ``clearance/fdd/dft.py``); two further conditions keep that worst case and the one
  before it from being vetoed (y's magnitude in the bin 0.155 and 0.080 against r_id's
  0.917 and 0.915; y's lower-bin content 0.0007 and 0.0004 against 0.067 and 0.067), and
  were measured on the four recordings (wrong bin, solid seeds 71 / 81; the liquid sets
  unchanged by both): ``veto_own = 0.25`` (y's rho_l^2 at least a quarter of r_id's) 0.50 % /
  0.27 %, ``veto_quiet`` (y's lower-bin content below r_id's, without the misfit floor)
  0.17 % with seed 81 -- so y's magnitude takes back most of what the veto gains and the
  quiet condition does not stop the clearance's case;
- ``hop`` = d > 1 and ``first_deferral`` = delta_1 (``dft_hop``, ``dft_first_deferral``; item 8
  of ``clearance/fdd/dft.py``, where the figures are): :func:`replay_overlapping` judges each
  bin's windows every N/d samples, from cumulative sums over the run (an implementation
  independent of the bank's columns, its reference in ``tests/fdd/test_dft_hop.py``); measured
  on 2026-12-25 on the four recordings: d = 4 with the veto (k = 0.25, no misfit floor) and
  delta_1 = 0.25 names every run in its bin within theta_det 0.942, the restart windows 0.97 %
  of the solid runs of seed 71 in a wrong bin;
- ``first_clear`` = kappa (``dft_first_clear``; item 9 of ``clearance/fdd/dft.py``): the
  first-window deferral does not hold a candidate whose window dominates every lower bin's
  partial window by kappa on r_id or y; measured on the four recordings with A_id = 0.7 mm:
  kappa = 1.5 names every run in its bin within theta_det 0.863 (solid, seed 71; 0.928
  without it);
- ``signal = "select"``: per bin and window, the frequency gate and the dominance test read
  the measured rod position y instead of r_id when y's lower-bin content (the largest
  normalised magnitude of the lower bins' partial windows, as in the dominance test) is below
  ``select_factor`` times r_id's; the amplitude test stays on r_id.  The idea: under a solid
  OFC the rod follows the oscillation and not the command, so r_id carries the control law's
  whole command (its drift defers the right bin, its reaction to the onset opens a higher
  bin's gate), while y is the OFC alone; under a liquid OFC r_id is the clean one.

    python scripts/identification_replay.py [--kind solid] [--n 3000] [--seed 11]
        [--spread 0.2] [--threshold 0.71] [--traces FILE.npz] [--select 0.05 0.5 1]
    python scripts/identification_replay.py --scenario WC.toml [--windows 8]

With ``--scenario`` (e.g. a worst case written by ``clearance export-scenario``, simulated
with the FDD and plant files its ``[files]`` table names, to its full duration) it prints,
for every bin and each of its first windows after the alarm, what the shipped rule's tests
see at that window end: the amplitude test's ratio |Y'|^2 / J_th,freq^2 (passes above 1),
the gate's frequency estimate from P/Q (``arccos(P/(2Q)) / (2 pi L Ts)``; the gate passes
inside the bin's edges, widened by 2 % at shared edges) and the dominance test's
rho_l^2 against the largest rho_m^2 of the lower bins' partial windows, on r_id and on y;
before that, the identification step, bin and theta_det of the run under every rule of
:func:`variants`.

The runs are those of ``scripts/solid_identification_study.py`` (the cruise band class in
level flight, light or moderate turbulence, amplitude in [1, 1 + spread] A_req(f)); with
``--traces`` they are simulated once and stored there, later calls read them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import NamedTuple

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.fdd.dft import OUTER_GATE_MARGIN, DftGrid, bin_of_frequency, dft_grid_from_params
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant

sys.path.insert(0, str(Path(__file__).resolve().parent))
from solid_identification_study import _batch, class_arguments  # noqa: E402  (same class)

KEYS = ("rid", "rod", "det", "n_steps", "t_fault_s", "t_detec_s", "f_hz", "id_step", "id_bin")


class Rule(NamedTuple):
    """A variant of the selective rule (module docstring); the defaults are the rule on
    restart windows that ``configs/fdd.toml`` shipped before 2026-12-25 (no rod veto, no
    staggered windows), :data:`SHIPPED` is the shipped one."""

    dominance: float = 1.0
    dominance_confirmed: float = 0.4
    signal: str = "residual_or_rod"  # "r" (dft_dominance_signal "residual"), "residual_or_rod"
    # (shipped) or "select"
    select_factor: float = 1.0
    neighbour: str = "gate"  # dft_neighbour_rule: "gate" (shipped) or "ratio"
    deferral: float = 0.05  # dft_edge_deferral delta (0: none)
    gate: str = "residual"  # the gate's signal: "residual" (shipped: r_id's), "veto" (r_id's,
    # vetoed by y's; ``dft_rod_veto``, not shipped) or "residual_or_rod"
    gate_order: int = 2  # the gate's difference order: 2 (shipped) or 3
    gate_divisor: float = 6.0  # dft_gate_divisor: the gate's lag round(N / divisor)
    gate_history: bool = False  # the gate's taps reach before the bank start (shipped: not)
    first_divisor: float = 0.0  # the gate's lag divisor in a bin's first window (0: the same)
    veto_k: float = 0.25  # gate "veto": y vetoes where 1 - rho_y^2 < veto_k (1 - rho_r^2)
    # (``dft_rod_veto``; 0.25 measured in the cruise clearance)
    veto_abs: float = 0.005  # gate "veto": and only where 1 - rho_y^2 < veto_abs (0: any;
    # ``dft_rod_veto_misfit``; 0.005 measured in the cruise clearance)
    veto_own: float = 0.0  # gate "veto": and only where y's rho_l^2 >= veto_own r_id's
    veto_quiet: bool = False  # gate "veto": and only where y's lower-bin content is below
    # r_id's
    veto_reach: float = 0.0  # gate "veto": only where y's frequency lies at most this far
    # (relative) beyond one of the bin's edges (0: anywhere)
    hop: int = 1  # overlapping windows: each bin judges windows of N samples every N / hop
    # samples (1: the shipped restart windows; :func:`replay_overlapping`)
    first_deferral: float = 0.0  # in a window whose gate has fewer than N terms, a bin whose
    # gate reads less than this far above its lower edge waits for a window end shared with
    # the bin below (0: none; :func:`replay_overlapping`)
    first_clear: float = 0.0  # ... unless its window dominates every lower bin's partial
    # window by this factor on r_id or y (0: never; ``dft_first_clear``)
    rescue_k: float = 0.0  # gate "veto": a window whose r_id gate fails passes where y's gate
    # passes and 1 - rho_y^2 < rescue_k (1 - rho_r^2) (0: never; :func:`replay_overlapping`)
    veto_margin: float = -1.0  # gate "veto": y's gate widened by this relative margin at the
    # shared edges (< 0: GATE_MARGIN, as r_id's)
    first_deferral_y: float = 0.0  # the first-window deferral also where y's gate reads the
    # frequency less than this far above the lower edge (gate "veto" only; 0: not; True: as
    # first_deferral)
    neighbour_wait: float = 0.0  # at a shared window end where both pass, both wait while bin
    # l + 1's gate has fewer than neighbour_wait N_{l+1} terms (0: never)
    neighbour_k: float = 0.0  # the neighbour decision on y's gate of bin l + 1 where y's
    # misfit in bin l's window is below neighbour_k times r_id's (0: r_id's always)


#: The rule on restart windows (``dft_hop = 1``, no rod veto), shipped until 2026-12-25.
RESTART = Rule()
#: The shipped rule (``configs/fdd.toml``): staggered windows every N/4, the first-window
#: deferral 0.25 with the clear-dominance exemption 1.5 (since 2026-12-25) and the rod veto
#: k = 0.25 without the misfit floor, with the rod rescue 0.25 and the first-window deferral on
#: y's gate within 10 % of the edge (item 10 of ``clearance/fdd/dft.py``, since 2026-12-25).
SHIPPED = Rule(hop=4, gate="veto", veto_k=0.5, veto_abs=0.0, first_deferral=0.25,
               first_clear=1.5, rescue_k=0.25, first_deferral_y=0.1)


def record(batch, plant, fdd) -> dict:
    """Simulate ``batch`` on the kernel and keep what a replay needs (arrays over runs)."""
    res = simulate(batch, plant, fdd, record_residuals=True, record_rod=True)
    ts = fdd.ts_s
    det = np.where(np.isfinite(res.t_detect_s), np.round(res.t_detect_s / ts), -1)
    ident = res.identified
    return dict(
        rid=res.residuals_id, rod=res.rod_measured, det=det.astype(np.int64),
        n_steps=np.round(res.duration_s / ts).astype(np.int64), t_fault_s=res.t_fault_s,
        t_detec_s=res.t_detec_s, f_hz=np.asarray(batch.fault.frequency_hz, float),
        id_step=np.where(ident, np.round(res.t_identify_s / ts), -1).astype(np.int64),
        id_bin=np.asarray(res.id_bin, np.int64),
    )


def _window_dft(seg: np.ndarray, w: float) -> np.ndarray:
    """Mean-removed DFT at angle ``w`` per sample of windows ``seg`` (..., K): (...,)."""
    x = seg - seg.mean(axis=-1, keepdims=True)
    return x @ np.exp(-1j * w * np.arange(seg.shape[-1]))


#: The gate's difference at lag L of the boxed signal b, per order: e_k = sum_i a_i b_{k-iL}.
_DIFFERENCE = {2: (1.0, -2.0, 1.0), 3: (1.0, -3.0, 3.0, -1.0)}


def _gate_sums(c: np.ndarray, h: int, q_win: int, n: int, lag: int, order: int = 2,
               history: bool = False, coherence: bool = False):
    """The gate's sums P and Q over each window and their number of terms, (B', Q), (B', Q),
    (1, Q).

    ``c`` (B', h + J) holds the running sums of the signal, aligned so that ``c[:, h + k]`` is
    the sum of samples 0..k since the bank start (k < 0: zero); terms k >= (order + 3) L only
    (``order``: the difference's, 2 shipped; :class:`Rule`)."""
    k = np.arange(q_win * n)
    coef = _DIFFERENCE[order]

    def box(i):
        return c[:, h + i] - c[:, h + i - lag]

    def diff(j):
        out = coef[0] * box(k - j * lag)
        for i, a in enumerate(coef[1:], start=1):
            out = out + a * box(k - (j + i) * lag)
        return out

    e0, e1, e2 = diff(0), diff(1), diff(2)
    on = k >= (0 if history else (order + 3) * lag)
    pp = np.where(on, e1 * (e0 + e2), 0.0).reshape(-1, q_win, n).sum(-1)
    qq = np.where(on, e1 * e1, 0.0).reshape(-1, q_win, n).sum(-1)
    if coherence:
        ss = np.where(on, (e0 + e2) ** 2, 0.0).reshape(-1, q_win, n).sum(-1)
        return pp, qq, on.reshape(q_win, n).sum(-1)[None, :], ss
    return pp, qq, on.reshape(q_win, n).sum(-1)[None, :]


def _gate(c: np.ndarray, h: int, q_win: int, n: int, lag: int, grid: DftGrid, ell: int,
          deferral: float = 0.0, order: int = 2, history: bool = False):
    """The frequency gate of bin ``ell`` over its windows: True where it passes, and True
    where its frequency lies above the bin's upper edge (the neighbour rule), less than the
    deferral above its lower edge, or above its lower edge (the ``"terms"`` neighbour
    variant), all (B', Q), and the number of gate terms per window; ``c`` as in
    :func:`_gate_sums`."""
    pp, qq, nt = _gate_sums(c, h, q_win, n, lag, order, history)
    # each further difference multiplies the filter's gain by 2 sin(pi f L Ts), least at the
    # lower edge
    qmin = grid.gate_qmin[ell] * (2.0 * np.sin(np.pi * grid.lower_hz[ell] * lag * grid.ts_s)
                                  ) ** (2 * (order - 2))
    wl = 2.0 * np.pi * grid.lower_hz[ell] * lag * grid.ts_s
    passes = ((qq > qmin * nt) & (nt > 0) & (pp >= grid.gate_hi[ell] * qq)
              & (pp <= grid.gate_lo[ell] * qq))
    return (passes, pp < grid.edge_hi[ell] * qq, pp >= 2.0 * np.cos(wl * (1.0 + deferral)) * qq,
            pp < 2.0 * np.cos(wl) * qq, np.broadcast_to(nt, pp.shape))


def _fit(csum: dict, h: int, q_win: int, n: int, lag: int, rule) -> dict:
    """rho^2 = P^2 / (Q S) of each signal's gate over each window (the rod veto's fit), by
    signal name: arrays (B', Q)."""
    out = {}
    for k, c in csum.items():
        pp, qq, _, ss = _gate_sums(c, h, q_win, n, lag, rule.gate_order, rule.gate_history,
                                   coherence=True)
        out[k] = pp * pp / np.maximum(qq * ss, 1e-300)
    return out


def _below(x: np.ndarray, h: int, ell: int, n: int, q_win: int, grid: DftGrid) -> np.ndarray:
    """The dominance test's largest rho_m^2 over the lower bins m > ell whose window is
    partial at the end of each window of bin ``ell`` (B', Q)."""
    out = np.zeros((x.shape[0], q_win))
    for m in range(ell + 1, len(grid.freq_hz)):
        nm = int(grid.n_samples[m])
        wm = 2.0 * np.pi * grid.freq_hz[m] * grid.ts_s
        for q in range(q_win):
            e = (q + 1) * n
            kk = e % nm
            if kk:
                z = _window_dft(x[:, h + e - kk:h + e], wm)
                out[:, q] = np.maximum(out[:, q], (z.real ** 2 + z.imag ** 2) / (kk / 2) ** 2)
    return out


def _name_first(cands: dict, rows: np.ndarray, det: np.ndarray, id_step: np.ndarray,
                id_bin: np.ndarray) -> None:
    """Per run of ``rows``, the earliest passing window end over the bins of ``cands`` (bin ->
    (passes (B', Q), ratio (B', Q), window ends (Q,), ...)), ties to the larger ratio, then to
    the higher bin; written into ``id_step`` (the alarm step ``det`` plus the end) and
    ``id_bin``."""
    big = np.iinfo(np.int64).max
    best_e = np.full(rows.size, big)
    best_bin = np.full(rows.size, -1)
    best_ratio = np.zeros(rows.size)
    for ell, (ok, ratio, end, *_) in cands.items():
        first = np.where(ok.any(axis=1), ok.argmax(axis=1), -1)
        has = first >= 0
        e = np.where(has, end[np.maximum(first, 0)], big)
        rat = np.where(has, ratio[np.arange(rows.size), np.maximum(first, 0)], 0.0)
        better = has & ((e < best_e) | ((e == best_e) & (rat > best_ratio)))
        best_e = np.where(better, e, best_e)
        best_bin = np.where(better, ell, best_bin)
        best_ratio = np.where(better, rat, best_ratio)
    found = best_bin >= 0
    id_step[rows[found]] = det[rows[found]] + best_e[found]
    id_bin[rows[found]] = best_bin[found]


def replay(tr: dict, grid: DftGrid, rule: Rule = RESTART, chunk: int = 256,
           first_grid: DftGrid | None = None):
    """Identification step and bin of every run under ``rule`` (module docstring).

    ``grid`` carries the rule's gate lag (``rule.gate_divisor``: :func:`rule_grid`).
    Returns ``(id_step, id_bin)``, arrays (B,) of int64, -1 where nothing is identified
    within the run.  A rule with ``hop > 1`` or a ``first_deferral`` goes to
    :func:`replay_overlapping`."""
    if rule.hop > 1 or rule.first_deferral > 0:
        return replay_overlapping(tr, grid, rule)
    nbins = len(grid.freq_hz)
    thr2 = grid.threshold_mm ** 2
    det, n_steps = tr["det"], tr["n_steps"]
    n_runs = det.size
    h = int(max(5, rule.gate_order + 3) * grid.lag.max()) + 1
    span = int((n_steps - np.where(det >= 0, det, n_steps)).max()) + 1
    id_step = np.full(n_runs, -1, np.int64)
    id_bin = np.full(n_runs, -1, np.int64)
    use_rod = rule.signal in ("select", "residual_or_rod")
    for c0 in range(0, n_runs, chunk):
        rows = np.arange(c0, min(n_runs, c0 + chunk))
        rows = rows[det[rows] >= 0]
        if rows.size == 0:
            continue
        sigs = {"r": np.zeros((rows.size, h + span))}
        if use_rod:
            sigs["y"] = np.zeros((rows.size, h + span))
        length = np.zeros(rows.size, np.int64)
        for j, i in enumerate(rows):
            s0 = det[i]
            length[j] = n_steps[i] - s0 + 1
            sigs["r"][j, h:h + length[j]] = tr["rid"][i, s0:s0 + length[j]]
            if use_rod:
                sigs["y"][j, h:h + length[j]] = tr["rod"][i, s0:s0 + length[j]]
            if rule.gate_history:
                # the samples before the alarm, back to the run's start (zero before it)
                m = min(h, int(s0))
                sigs["r"][j, h - m:h] = tr["rid"][i, s0 - m:s0]
                if use_rod:
                    sigs["y"][j, h - m:h] = tr["rod"][i, s0 - m:s0]
        csum = {k: np.cumsum(v, axis=1) for k, v in sigs.items()}
        cands = {}  # per bin: (passes, ratio, window ends, gate frequency above upper edge)
        for ell in range(nbins):
            n, lag = int(grid.n_samples[ell]), int(grid.lag[ell])
            q_win = span // n
            if q_win == 0:
                continue
            w = 2.0 * np.pi * grid.freq_hz[ell] * grid.ts_s
            z = {k: _window_dft(v[:, h:h + q_win * n].reshape(-1, q_win, n), w)
                 for k, v in sigs.items()}
            own = {k: (v.real ** 2 + v.imag ** 2) / (n / 2) ** 2 for k, v in z.items()}
            gate = {k: _gate(csum[k], h, q_win, n, lag, grid, ell, rule.deferral, rule.gate_order,
                             rule.gate_history)
                    for k in sigs}
            if first_grid is not None:
                # a bin's first window judged with the gate lag of ``first_grid``
                lag1 = int(first_grid.lag[ell])
                for k in sigs:
                    g1 = _gate(csum[k], h, 1, n, lag1, first_grid, ell, rule.deferral,
                               rule.gate_order, rule.gate_history)
                    gate[k] = tuple(np.concatenate([a[:, :1], b[:, 1:]], axis=1)
                                    for a, b in zip(g1, gate[k]))
            end = (np.arange(q_win) + 1) * n - 1
            amp = ((z["r"].real ** 2 + z["r"].imag ** 2) > thr2[ell]) & (
                end[None, :] < length[:, None])
            if rule.dominance > 0.0 or use_rod:
                below = {k: _below(sigs[k], h, ell, n, q_win, grid) for k in sigs}
            if rule.signal == "residual_or_rod" and rule.gate == "purest":
                # the gate of the signal whose window holds the larger share of its
                # (mean-removed) energy in the bin: |Y'|^2 / (N/2)^2 against 2 var
                pur = {}
                for k, v in sigs.items():
                    seg = v[:, h:h + q_win * n].reshape(-1, q_win, n)
                    pur[k] = own[k] / np.maximum(2.0 * seg.var(axis=-1), 1e-300)
                pick = pur["y"] > rule.select_factor * pur["r"]
                g_ok, g_above, g_near, g_low, g_nt = (np.where(pick, a, b)
                                                      for a, b in zip(gate["y"], gate["r"]))
            elif rule.signal == "residual_or_rod" and rule.gate == "coherent":
                # per bin and window the gate of the signal whose e-filtered window is the
                # better single-sinusoid fit: rho^2 = P^2 / (Q S), S = sum (e_k + e_{k-2L})^2
                coh = _fit(csum, h, q_win, n, lag, rule)
                pick = coh["y"] > rule.select_factor * coh["r"]
                g_ok, g_above, g_near, g_low, g_nt = (np.where(pick, a, b)
                                                      for a, b in zip(gate["y"], gate["r"]))
            elif rule.signal == "residual_or_rod" and rule.gate == "drift":
                # the gate of the signal with the smaller lower-bin content (the dominance
                # test's largest rho_m^2 of the lower bins' partial windows): y where it is
                # below select_factor times r_id's
                pick = below["y"] < rule.select_factor * below["r"]
                g_ok, g_above, g_near, g_low, g_nt = (np.where(pick, a, b)
                                                      for a, b in zip(gate["y"], gate["r"]))
            elif rule.signal == "residual_or_rod" and rule.gate == "veto":
                # r_id's gate, vetoed where y's gate fails and y's e-filtered window is the
                # better single-sinusoid fit (rho^2 as in "coherent")
                coh = _fit(csum, h, q_win, n, lag, rule)
                g_ok, g_above, g_near, g_low, g_nt = gate["r"]
                veto = ~gate["y"][0] & ((1.0 - coh["y"]) < rule.veto_k * (1.0 - coh["r"]))
                if rule.veto_abs > 0.0:
                    veto &= (1.0 - coh["y"]) < rule.veto_abs
                if rule.veto_own > 0.0:
                    # and y's own normalised magnitude in the bin at least veto_own times r_id's
                    veto &= own["y"] >= rule.veto_own * own["r"]
                if rule.veto_quiet:
                    # and y's lower-bin content (the dominance test's) below r_id's
                    veto &= below["y"] < below["r"]
                if rule.veto_reach > 0.0:
                    # y's frequency just beyond an edge: P/Q between the bounds at the edge
                    # (widened by GATE_MARGIN) and at the edge moved out by veto_reach
                    pp_, qq_, *_ = _gate_sums(csum["y"], h, q_win, n, lag, rule.gate_order,
                                              rule.gate_history, coherence=True)
                    wl = 2.0 * np.pi * lag * grid.ts_s
                    lo_far = 2.0 * np.cos(wl * grid.lower_hz[ell] * (1.0 - rule.veto_reach))
                    hi_far = 2.0 * np.cos(min(np.pi, wl * grid.upper_hz[ell]
                                              * (1.0 + rule.veto_reach)))
                    near = (((pp_ > grid.gate_lo[ell] * qq_) & (pp_ <= lo_far * qq_))
                            | ((pp_ < grid.gate_hi[ell] * qq_) & (pp_ >= hi_far * qq_)))
                    veto &= near
                g_ok = g_ok & ~veto
            elif rule.signal == "residual_or_rod" and rule.gate == "both":
                # the gate must pass on r_id and on y; the decisions read r_id's
                g_ok = gate["r"][0] & gate["y"][0]
                _, g_above, g_near, g_low, g_nt = gate["r"]
            elif rule.signal == "residual_or_rod" and rule.gate in ("residual_or_rod",
                                                                 "residual_or_rod_first"):
                gr, gy = gate["r"], gate["y"]
                if rule.gate == "residual_or_rod_first":  # y's gate in first windows only
                    gy = tuple(np.where(np.arange(q_win)[None, :] == 0, a, False) for a in gy)
                g_ok = gr[0] | gy[0]
                g_above = np.where(gr[0], gr[1], gy[1])
                g_near = np.where(gr[0], gr[2], gy[2])
                g_low = np.where(gr[0], gr[3], gy[3])
                g_nt = np.where(gr[0], gr[4], gy[4])
            elif rule.signal == "residual_or_rod":
                g_ok, g_above, g_near, g_low, g_nt = gate["r"]
            elif use_rod:
                pick = below["y"] < rule.select_factor * below["r"]
                g_ok = np.where(pick, gate["y"][0], gate["r"][0])
                g_above = np.where(pick, gate["y"][1], gate["r"][1])
                g_near = np.where(pick, gate["y"][2], gate["r"][2])
                g_low = np.where(pick, gate["y"][3], gate["r"][3])
                g_nt = np.where(pick, gate["y"][4], gate["r"][4])
                o, b = (np.where(pick, own["y"], own["r"]), np.where(pick, below["y"],
                                                                       below["r"]))
            else:
                g_ok, g_above, g_near, g_low, g_nt = gate["r"]
                if rule.dominance > 0.0:
                    o, b = own["r"], below["r"]
            ok = amp & g_ok
            if rule.dominance > 0.0:
                confirmed = np.zeros_like(ok)
                confirmed[:, 1:] = np.logical_or.accumulate(ok[:, :-1], axis=1)
                lam2 = np.where(confirmed, rule.dominance_confirmed ** 2, rule.dominance ** 2)
                if rule.signal == "residual_or_rod":
                    ok &= (own["r"] >= lam2 * below["r"]) | (own["y"] >= lam2 * below["y"])
                else:
                    ok &= o >= lam2 * b
            ratio = (z["r"].real ** 2 + z["r"].imag ** 2) / thr2[ell]
            if rule.deferral > 0.0 and ell < nbins - 1:
                # next to its lower edge a bin waits for a window end of the bin below (q odd)
                ok &= ~(g_near & (np.arange(q_win) % 2 == 0)[None, :])
            cands[ell] = (ok, ratio, end, g_above, g_low, g_nt)
        if rule.neighbour in ("gate", "terms"):
            # two neighbours passing at the same step (a window end of both: window q of the
            # lower bin ends with window 2q + 1 of the upper one): the lower one's gate decides
            before = {ell: c[0].copy() for ell, c in cands.items()}
            for ell in range(nbins - 1):
                if ell not in cands or ell + 1 not in cands:
                    continue
                q = np.arange(before[ell + 1].shape[1])
                qa = 2 * q + 1
                v = qa < before[ell].shape[1]
                q, qa = q[v], qa[v]
                both = before[ell][:, qa] & before[ell + 1][:, q]
                above = cands[ell + 1][3][:, q]
                if rule.neighbour == "terms":
                    # the gate with more terms decides: in the lower bin's first window the
                    # upper bin's (its frequency above its lower edge, the shared one)
                    up = cands[ell][5][:, qa] > cands[ell + 1][5][:, q]
                    above = np.where(up, cands[ell][4][:, qa], above)
                cands[ell][0][:, qa] &= ~(both & ~above)
                cands[ell + 1][0][:, q] &= ~(both & above)
        _name_first(cands, rows, det, id_step, id_bin)
    return id_step, id_bin


def _phasor_sums(x: np.ndarray, w: float) -> np.ndarray:
    """Cumulative sums of ``x_k e^{-i w k}`` with a leading zero column: (B', T + 1)."""
    out = np.zeros((x.shape[0], x.shape[1] + 1), complex)
    np.cumsum(x * np.exp(-1j * w * np.arange(x.shape[1]))[None, :], axis=1, out=out[:, 1:])
    return out


def _sums(x: np.ndarray) -> np.ndarray:
    """Cumulative sums along the last axis with a leading zero column: (B', T + 1)."""
    out = np.zeros((x.shape[0], x.shape[1] + 1))
    np.cumsum(x, axis=1, out=out[:, 1:])
    return out


def _window_power(cw: np.ndarray, cs: np.ndarray, a: np.ndarray, e: np.ndarray,
                  w: float) -> np.ndarray:
    """|mean-removed DFT|^2 at angle ``w`` over the samples ``a..e`` of every run, from the
    cumulative sums of :func:`_phasor_sums` and :func:`_sums` (``a``, ``e``: (Q,)): (B', Q).

    ``sum_{k=a}^{e} (x_k - mu) e^{-i w (k - a)}`` has the magnitude of
    ``S_e - S_{a-1} - mu e^{-i w a} C_K`` with ``C_K = sum_{j<K} e^{-i w j}``, K = e - a + 1."""
    kk = (e - a + 1).astype(float)
    mu = (cs[:, e + 1] - cs[:, a]) / kk
    ck = (1.0 - np.exp(-1j * w * kk)) / (1.0 - np.exp(-1j * w))
    z = cw[:, e + 1] - cw[:, a] - mu * (np.exp(-1j * w * a) * ck)
    return z.real ** 2 + z.imag ** 2


def _gate_term_sums(c: np.ndarray, h: int, span: int, lag: int) -> tuple[np.ndarray, ...]:
    """Cumulative sums (leading zero column) over k since the bank start of the gate's terms
    ``e_{k-L} (e_k + e_{k-2L})``, ``e_{k-L}^2``, ``(e_k + e_{k-2L})^2`` and of their count
    (terms k >= 5L only, as in the bank); ``c`` as in :func:`_gate_sums`."""
    k = np.arange(span)

    def box(i):
        return c[:, h + i] - c[:, h + i - lag]

    def diff(j):
        return box(k - j * lag) - 2.0 * box(k - (j + 1) * lag) + box(k - (j + 2) * lag)

    e0, e1, e2 = diff(0), diff(1), diff(2)
    on = k >= 5 * lag
    return (_sums(np.where(on, e1 * (e0 + e2), 0.0)), _sums(np.where(on, e1 * e1, 0.0)),
            _sums(np.where(on, (e0 + e2) ** 2, 0.0)), _sums(on[None, :].astype(float)))


def replay_overlapping(tr: dict, grid: DftGrid, rule: Rule = SHIPPED, chunk: int = 128):
    """Identification step and bin of every run under ``rule`` on overlapping windows.

    Bin l judges the windows ``[i H, i H + N)`` after the bank start, ``H = N / rule.hop``
    (``rule.hop`` staggered restart banks; ``hop = 1`` is the shipped rule and names the same
    bin at the same step as :func:`replay`).  Every window is judged as a window of the
    shipped rule (amplitude, gate with its taps back to the bank start, so that the window
    ending at ``N + i H`` has ``min(N, N - 5L + i H)`` gate terms; lower-bin dominance on r_id
    or y, with the confirmed factor once an earlier window of the bin passed the amplitude and
    gate tests; the rod veto with ``gate = "veto"``).  The dominance test reads, per lower bin
    m, the longest of its windows still partial at that step (the bank start's while m has no
    full window yet, else the one started ``N_m - H_m + ((e + 1) mod H_m)`` samples ago); at a
    step where bin m completes a window it is a candidate itself, not a partial window.  Bin
    l + 1's window ends are those of bin l with ``i >= hop`` and ``hop + i`` even (shared
    ends): there the neighbour decision applies, and the edge deferral waits for them (with
    ``rule.first_deferral`` also in windows whose gate has fewer than N terms).  Sums from
    cumulative sums over the run (round-off ~1e-13 of the signal), an implementation
    independent of the kernel's recursion.  Supported: ``signal = "residual_or_rod"``,
    ``neighbour = "gate"``, ``gate`` ``"residual"`` or ``"veto"`` (without ``veto_own``,
    ``veto_quiet``, ``veto_reach``), gate order 2 without history; else ValueError.

    Returns ``(id_step, id_bin)``, arrays (B,) of int64, -1 where nothing is identified."""
    if (rule.signal != "residual_or_rod" or rule.neighbour != "gate"
            or rule.gate not in ("residual", "veto") or rule.gate_order != 2
            or rule.gate_history or rule.first_divisor > 0 or rule.veto_own > 0
            or rule.veto_quiet or rule.veto_reach > 0 or rule.hop < 1):
        raise ValueError(f"replay_overlapping does not implement {rule}")
    hop = int(rule.hop)
    nbins = len(grid.freq_hz)
    if any(int(n) % hop for n in grid.n_samples):
        raise ValueError(f"hop {hop} does not divide every window length {grid.n_samples}")
    thr2 = grid.threshold_mm ** 2
    det, n_steps = tr["det"], tr["n_steps"]
    n_runs = det.size
    h = int(5 * grid.lag.max()) + 1
    span = int((n_steps - np.where(det >= 0, det, n_steps)).max()) + 1
    id_step = np.full(n_runs, -1, np.int64)
    id_bin = np.full(n_runs, -1, np.int64)
    veto_on = rule.gate == "veto"
    for c0 in range(0, n_runs, chunk):
        rows = np.arange(c0, min(n_runs, c0 + chunk))
        rows = rows[det[rows] >= 0]
        if rows.size == 0:
            continue
        sig = {"r": np.zeros((rows.size, h + span)), "y": np.zeros((rows.size, h + span))}
        length = np.zeros(rows.size, np.int64)
        for j, i in enumerate(rows):
            s0 = det[i]
            length[j] = n_steps[i] - s0 + 1
            sig["r"][j, h:h + length[j]] = tr["rid"][i, s0:s0 + length[j]]
            sig["y"][j, h:h + length[j]] = tr["rod"][i, s0:s0 + length[j]]
        csum = {k: np.cumsum(v, axis=1) for k, v in sig.items()}
        cs = {k: _sums(v[:, h:]) for k, v in sig.items()}
        cw = {(k, m): _phasor_sums(v[:, h:], 2.0 * np.pi * grid.freq_hz[m] * grid.ts_s)
              for k, v in sig.items() for m in range(nbins)}
        cands = {}  # per bin: (passes, ratio, window ends, gate frequency above upper edge)
        for ell in range(nbins):
            n, lag = int(grid.n_samples[ell]), int(grid.lag[ell])
            hh = n // hop
            if span < n:
                continue
            q_win = (span - n) // hh + 1
            a = np.arange(q_win) * hh
            e = a + n - 1
            w = 2.0 * np.pi * grid.freq_hz[ell] * grid.ts_s
            own = {k: _window_power(cw[k, ell], cs[k], a, e, w) / (n / 2) ** 2 for k in sig}
            amp = (own["r"] * (n / 2) ** 2 > thr2[ell]) & (e[None, :] < length[:, None])
            gsum = {k: tuple(t[:, e + 1] - t[:, a] for t in _gate_term_sums(csum[k], h, span, lag))
                    for k in (("r", "y") if veto_on else ("r",))}
            pp, qq, ss, nt = gsum["r"]

            def gate_passes(pp_, qq_, nt_, ell=ell):
                return ((qq_ > grid.gate_qmin[ell] * nt_) & (nt_ > 0)
                        & (pp_ >= grid.gate_hi[ell] * qq_) & (pp_ <= grid.gate_lo[ell] * qq_))

            g_ok = gate_passes(pp, qq, nt)
            if veto_on:
                py, qy, sy, _ = gsum["y"]
                misfit_r = 1.0 - pp * pp / np.maximum(qq * ss, 1e-300)
                misfit_y = 1.0 - py * py / np.maximum(qy * sy, 1e-300)
                if rule.veto_margin >= 0.0:
                    lo_e = grid.lower_hz[ell] * (1.0 - (rule.veto_margin if ell < nbins - 1
                                                        else OUTER_GATE_MARGIN))
                    hi_e = grid.upper_hz[ell] * (1.0 + (rule.veto_margin if ell > 0
                                                        else OUTER_GATE_MARGIN))
                    g_lo = 2.0 * np.cos(2.0 * np.pi * lo_e * lag * grid.ts_s)
                    g_hi = 2.0 * np.cos(2.0 * np.pi * hi_e * lag * grid.ts_s)
                    y_in = ((qy > grid.gate_qmin[ell] * nt) & (nt > 0) & (py >= g_hi * qy)
                            & (py <= g_lo * qy))
                else:
                    y_in = gate_passes(py, qy, nt)
                veto = ~y_in & (misfit_y < rule.veto_k * misfit_r)
                if rule.veto_abs > 0.0:
                    veto &= misfit_y < rule.veto_abs
                g_ok &= ~veto
                if rule.rescue_k > 0.0:
                    g_ok |= y_in & (misfit_y < rule.rescue_k * misfit_r)
            below = {k: np.zeros((rows.size, q_win)) for k in sig}
            for m in range(ell + 1, nbins):
                nm = int(grid.n_samples[m])
                hm = nm // hop
                wm = 2.0 * np.pi * grid.freq_hz[m] * grid.ts_s
                kk = np.where(e + 1 < nm, e + 1, nm - hm + (e + 1) % hm)
                use = ~((e + 1 >= nm) & ((e + 1) % hm == 0))
                if not use.any():
                    continue
                for k in sig:
                    v = _window_power(cw[k, m], cs[k], (e - kk + 1)[use], e[use], wm)
                    below[k][:, use] = np.maximum(below[k][:, use], v / (kk[use] / 2.0) ** 2)
            ok = amp & g_ok
            confirmed = np.zeros_like(ok)
            confirmed[:, 1:] = np.logical_or.accumulate(ok[:, :-1], axis=1)
            lam2 = np.where(confirmed, rule.dominance_confirmed ** 2, rule.dominance ** 2)
            if rule.dominance > 0.0:
                ok &= (own["r"] >= lam2 * below["r"]) | (own["y"] >= lam2 * below["y"])
            ratio = own["r"] * (n / 2) ** 2 / thr2[ell]
            if ell < nbins - 1:
                idx = np.arange(q_win)
                shared = ((idx >= hop) & ((hop + idx) % 2 == 0))[None, :]
                wl = 2.0 * np.pi * grid.lower_hz[ell] * lag * grid.ts_s
                if rule.deferral > 0.0:
                    ok &= ~((pp >= 2.0 * np.cos(wl * (1.0 + rule.deferral)) * qq) & ~shared)
                if rule.first_deferral > 0.0:
                    near = pp >= 2.0 * np.cos(wl * (1.0 + rule.first_deferral)) * qq
                    if rule.first_deferral_y and veto_on:
                        reach = (rule.first_deferral if rule.first_deferral_y is True
                                 else float(rule.first_deferral_y))
                        near |= gsum["y"][0] >= 2.0 * np.cos(wl * (1.0 + reach)) * gsum["y"][1]
                    if rule.first_clear > 0.0 and rule.dominance > 0.0:
                        k2 = rule.first_clear ** 2
                        near &= ~((own["r"] >= k2 * below["r"]) | (own["y"] >= k2 * below["y"]))
                    ok &= ~(near & (nt < n) & ~shared)
            above_y = (gsum["y"][0] < grid.edge_hi[ell] * gsum["y"][1]) if veto_on else None
            fit = (misfit_r, misfit_y) if veto_on else None
            cands[ell] = (ok, ratio, e, pp < grid.edge_hi[ell] * qq, above_y, fit,
                          nt < rule.neighbour_wait * n)
        before = {ell: c[0].copy() for ell, c in cands.items()}
        for ell in range(nbins - 1):  # window i of bin l ends with window j of bin l + 1
            if ell not in cands or ell + 1 not in cands:
                continue
            j = np.arange(before[ell + 1].shape[1])
            i = hop + 2 * j
            v = i < before[ell].shape[1]
            j, i = j[v], i[v]
            both = before[ell][:, i] & before[ell + 1][:, j]
            above = cands[ell + 1][3][:, j]
            if rule.neighbour_k > 0.0 and veto_on:
                mr, my = cands[ell][5]
                use_y = my[:, i] < rule.neighbour_k * mr[:, i]
                above = np.where(use_y, cands[ell + 1][4][:, j], above)
            few = cands[ell + 1][6][:, j]
            cands[ell][0][:, i] &= ~(both & (~above | few))
            cands[ell + 1][0][:, j] &= ~(both & (above | few))
        _name_first(cands, rows, det, id_step, id_bin)
    return id_step, id_bin


def rule_grid(fdd, rule: Rule) -> DftGrid:
    """The DFT grid of ``fdd`` with the gate lag of ``rule`` (``rule.gate_divisor``)."""
    return dft_grid_from_params(fdd._replace(dft_gate_divisor=float(rule.gate_divisor)))


def variants(select=(0.05, 0.5, 1.0)) -> dict:
    """The rules the replay compares, by name (the shipped one first; module docstring)."""
    rules = {"shipped rule": SHIPPED,
             "restart windows (shipped before 2026-12-25)": RESTART,
             "first deferral without the exemption (shipped before)": SHIPPED._replace(
                 first_clear=0.0),
             "rod veto k = 0.25, misfit floor 0.005": Rule(gate="veto"),
             "rod veto k = 0.25, no misfit floor": Rule(gate="veto", veto_abs=0.0),
             "rod veto k = 1, no misfit floor": Rule(gate="veto", veto_k=1.0, veto_abs=0.0),
             "rod veto within 25 % of an edge": Rule(gate="veto", veto_abs=0.0, veto_reach=0.25),
             "windows every N/2": Rule(hop=2),
             "windows every N/4": Rule(hop=4),
             "every N/2, rod veto, first deferral 0.15": Rule(
                 hop=2, gate="veto", veto_abs=0.0, first_deferral=0.15),
             "dominance on r_id alone": Rule(signal="r"),
             "gate on r_id or y": Rule(gate="residual_or_rod"),
             "gate on r_id or y, first windows": Rule(gate="residual_or_rod_first"),
             "gate lag N/8": Rule(gate_divisor=8.0),
             "third difference, lag N/8": Rule(gate_order=3, gate_divisor=8.0),
             "gate taps before the alarm": Rule(gate_history=True),
             "first-window gate lag N/9": Rule(first_divisor=9.0),
             "first-window gate lag N/12": Rule(first_divisor=12.0),
             "gate on the purer signal x1": Rule(gate="purest"),
             "gate on the purer signal x2": Rule(gate="purest", select_factor=2.0),
             "gate on the purer signal x4": Rule(gate="purest", select_factor=4.0),
             "no edge deferral": Rule(deferral=0.0),
             "neighbours by ratio": Rule(signal="r", neighbour="ratio", deferral=0.0),
             "no dominance test": Rule(0.0, 0.0, signal="r")}
    rules.update({f"rod-selected, factor {c:g}": Rule(signal="select", select_factor=c)
                  for c in select})
    return rules


def run_rule(tr: dict, fdd, rule: Rule):
    """:func:`replay` (:func:`replay_overlapping` for ``hop > 1`` or a ``first_deferral``) of
    ``rule`` with the grids it needs (its gate lags) from ``fdd``."""
    if rule.hop > 1 or rule.first_deferral > 0:
        return replay_overlapping(tr, rule_grid(fdd, rule), rule)
    first = (rule_grid(fdd, rule._replace(gate_divisor=rule.first_divisor))
             if rule.first_divisor > 0 else None)
    return replay(tr, rule_grid(fdd, rule), rule, first_grid=first)


def summary(tr: dict, grid: DftGrid, id_step: np.ndarray, id_bin: np.ndarray) -> dict:
    """Share of runs with theta_det > 1 (missed included), worst theta_det and share named in
    a wrong bin (missed included), as ``clearance simulate`` counts them."""
    ident = id_bin >= 0
    theta = np.where(ident, (id_step * grid.ts_s - tr["t_fault_s"]) / tr["t_detec_s"], np.inf)
    lo, hi = bin_of_frequency(grid, tr["f_hz"])
    right = ident & (lo >= 0) & (id_bin >= lo) & (id_bin <= hi)
    return dict(late=float(np.mean(theta > 1.0)), worst=float(theta.max()),
                wrong=float(np.mean(~right)))


def windows(path: Path, n_windows: int = 8) -> None:
    """Print the tests of the scenario's rule at each window end of one scenario (module
    docstring, ``--scenario``): with ``dft_hop`` = d the windows end every N/d samples."""
    import dataclasses

    from clearance.simulation.scenario import ScenarioBatch, load_scenario

    sc = load_scenario(path)
    sc = dataclasses.replace(sc, run={**sc.run, "stop_at_identification": False})
    fdd = load_fdd(sc.config_path("fdd"))
    grid = dft_grid_from_params(fdd)
    res = simulate(ScenarioBatch.from_scenarios([sc]), load_plant(sc.config_path("plant")),
                   fdd, record_residuals=True, record_rod=True)
    ts = fdd.ts_s
    print(f"{path}: OFC {sc.fault.get('kind')} {float(sc.fault.get('frequency_hz', 0)):g} Hz, "
          f"t_f {res.t_fault_s[0]:.2f} s, alarm {res.t_detect_s[0]:.2f} s, identified "
          f"{res.t_identify_s[0]:.2f} s in bin {int(res.id_bin[0])}, theta_det "
          f"{res.theta_det[0]:.3f} (t_detec {res.t_detec_s[0]:.3f} s)")
    if not np.isfinite(res.t_detect_s[0]):
        return
    tr = record(ScenarioBatch.from_scenarios([sc]), load_plant(sc.config_path("plant")), fdd)
    for name, rule in variants().items():
        step, b = run_rule(tr, fdd, rule)
        th = (step[0] * ts - tr["t_fault_s"][0]) / tr["t_detec_s"][0] if step[0] >= 0 else np.inf
        print(f"  {name:32s} identified {step[0] * ts:7.2f} s in bin {int(b[0])}: theta_det "
              f"{th:.3f}")
    det = int(round(res.t_detect_s[0] / ts))
    h = int(5 * grid.lag.max()) + 1
    sig = {k: np.concatenate([np.zeros(h), np.asarray(v, float)[0, det:]])[None, :]
           for k, v in (("r", res.residuals_id), ("y", res.rod_measured))}
    span = sig["r"].shape[1] - h
    hop = int(grid.hop)
    thr2 = grid.threshold_mm ** 2
    cs = {k: _sums(v[:, h:]) for k, v in sig.items()}
    cw = {(k, m): _phasor_sums(v[:, h:], 2.0 * np.pi * grid.freq_hz[m] * ts)
          for k, v in sig.items() for m in range(len(grid.freq_hz))}
    for ell in range(len(grid.freq_hz)):
        n, lag = int(grid.n_samples[ell]), int(grid.lag[ell])
        if span < n:
            continue
        q_win = min((span - n) // (n // hop) + 1, n_windows)
        a = np.arange(q_win) * (n // hop)
        e = a + n - 1
        w = 2.0 * np.pi * grid.freq_hz[ell] * ts
        own = {k: _window_power(cw[k, ell], cs[k], a, e, w)[0] / (n / 2) ** 2 for k in sig}
        below = {k: np.zeros(q_win) for k in sig}
        for m in range(ell + 1, len(grid.freq_hz)):
            nm = int(grid.n_samples[m])
            hm = nm // hop
            kk = np.where(e + 1 < nm, e + 1, nm - hm + (e + 1) % hm)
            use = ~((e + 1 >= nm) & ((e + 1) % hm == 0))
            if use.any():
                wm = 2.0 * np.pi * grid.freq_hz[m] * ts
                for k in sig:
                    v = _window_power(cw[k, m], cs[k], (e - kk + 1)[use], e[use], wm)[0]
                    below[k][use] = np.maximum(below[k][use], v / (kk[use] / 2.0) ** 2)
        pp, qq, _, _ = (t[0, e + 1] - t[0, a]
                        for t in _gate_term_sums(np.cumsum(sig["r"], axis=1), h, span, lag))
        f_gate = np.arccos(np.clip(pp / np.maximum(qq, 1e-300) / 2.0, -1.0, 1.0)) / (
            2.0 * np.pi * lag * ts)
        amp = own["r"] * (n / 2) ** 2 / thr2[ell]
        print(f"bin {ell}: {grid.freq_hz[ell]:g} Hz [{grid.lower_hz[ell]:g}, "
              f"{grid.upper_hz[ell]:g}], N = {n}, a window every {n // hop} samples")
        for q in range(q_win):
            print(f"  window {q} ends {(det + e[q]) * ts:6.2f} s: amplitude "
                  f"{amp[q]:6.3f}  gate {f_gate[q]:7.4f} Hz  dominance r_id {own['r'][q]:.3f}"
                  f" / {below['r'][q]:.3f}  y {own['y'][q]:.3f} / {below['y'][q]:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    class_arguments(ap, 0.7100)
    ap.add_argument("--traces", type=Path, help="npz file of recorded runs (made if missing)")
    ap.add_argument("--select", type=float, nargs="*", default=[0.05, 0.5, 1.0],
                    help="select_factor values of the rod-selecting variant")
    ap.add_argument("--scenario", type=Path,
                    help="print the rule's tests at each window end of this scenario")
    ap.add_argument("--windows", type=int, default=8, help="windows per bin (--scenario)")
    a = ap.parse_args()
    if a.scenario is not None:
        windows(a.scenario, a.windows)
        return
    fdd = load_fdd()._replace(threshold=a.threshold)
    grid = dft_grid_from_params(fdd)
    if a.traces is not None and a.traces.exists():
        with np.load(a.traces) as z:
            tr = {k: z[k] for k in KEYS}
    else:
        tr = record(_batch(a.kind, a.n, a.seed, a.spread), load_plant(), fdd)
        if a.traces is not None:
            np.savez(a.traces, **tr)
    print(f"{tr['det'].size} {a.kind} OFCs of the band class, A in [1, {1 + a.spread:g}] "
          f"A_req(f), J_th = {a.threshold:.6g}")
    rules = variants(a.select)
    for name, rule in rules.items():
        t0 = time.perf_counter()
        step, b = run_rule(tr, fdd, rule)
        s = summary(tr, grid, step, b)
        extra = ""
        if rule == SHIPPED:
            same = np.mean((step == tr["id_step"]) & (b == tr["id_bin"]))
            extra = f"  (agrees with the kernel on {100 * same:.2f} % of the runs)"
        print(f"  {name:32s} theta_det > 1: {100 * s['late']:.2f} %  worst {s['worst']:.3f}"
              f"  wrong bin: {100 * s['wrong']:.2f} %  [{time.perf_counter() - t0:.0f} s]"
              f"{extra}")


if __name__ == "__main__":
    main()
