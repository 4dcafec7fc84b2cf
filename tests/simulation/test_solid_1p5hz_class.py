"""The measurements behind the README's and configs/fdd.toml's statements on the 1 mm solid
OFC at 1.5 Hz (slow: ``python -m pytest -m slow tests/simulation/test_solid_1p5hz_class.py -s``
prints them).

1. A pure 1.5 Hz residual is identified within three periods (2 s), all 24 phases, from
   0.589 mm (paper rule, partial sums), 0.597 mm (paper rule, full windows), 0.621 mm
   (selective rule), with A_id = 0.8 mm: the threshold is A_id J_n lowered by the window gain,
   not A_id.
2. In closed loop (2000 random level-cruise runs, light turbulence, random phase and onset)
   the residual's 1.5 Hz component over [t_f, t_f + 2 s] is 0.52-1.09 mm (1 % quantile to
   max, median 0.73); with the shipped configs/fdd.toml of 2026-12-25 (A_id 0.7 mm, staggered
   windows, the first-window deferral and its clear-dominance exemption) right bin 100 %
   (selective) against 88.7 % (the paper's rule at the same A_id); ϑ > 1 in 0.2 % (median
   0.545) against 0.1 % (median 0.435).  (With the rule and A_id 0.8 mm of 2026-12-15: 99.30 %
   against 90.65 %, ϑ > 1 in 5.55 % against 0.1 %.)
3. Solid 0.5 Hz and liquid 0.3 Hz 1 mm OFCs of the same class: the right bin's share with the
   selective rule (100 % and 100 %) against the paper rule (full windows: 0 % and 0 %; 0 % and
   28.7 % at A_id 0.8 mm).
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.fdd.dft import dft_bank_init, dft_bank_update, dft_grid
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

TS = 0.01
FLIGHTS = [(300, 30000, 130000, 0.30), (230, 12000, 105000, 0.18), (330, 20000, 145000, 0.34),
           (290, 30000, 125000, 0.25), (260, 20000, 140000, 0.30), (250, 35000, 120000, 0.22)]


def _pure_threshold(**kw) -> float:
    """Smallest amplitude [mm] of a 1.5 Hz residual identified within 2 s for 24 phases."""
    g = dft_grid(0.15, 10.0, TS, 0.8, **kw)
    ph = np.linspace(0, 2 * np.pi, 24, endpoint=False)

    def ok(a: float) -> bool:
        r = a * np.sin(2 * np.pi * 1.5 * np.arange(200)[None] * TS + ph[:, None])
        st = dft_bank_init(24, g)
        for i in range(200):
            dft_bank_update(st, r[:, i], np.ones(24, bool), i, g)
        return bool(st.identified.all())

    lo, hi = 0.01, 3.0
    for _ in range(25):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


def _class_batch(n: int, seed: int, kind: str = "solid", f_hz: float = 1.5) -> ScenarioBatch:
    rng = np.random.default_rng(seed)
    sc = []
    for i in range(n):
        v, h, m, x = FLIGHTS[i % len(FLIGHTS)]
        onset = float(rng.uniform(4, 8))
        d = {"flight": {"vcas_kt": v, "altitude_ft": h, "mass_kg": m, "xcg_frac_mac": x},
             "maneuver": {"kind": "level"},
             "wind": {"kind": "dryden", "intensity": "light", "seed": int(rng.integers(1 << 30))},
             "fault": {"kind": kind, "amplitude_mm": 1.0, "frequency_hz": f_hz,
                       "phase_deg": float(rng.uniform(0, 360)), "onset_s": onset},
             "run": {"duration_s": onset + 3.0 / f_hz + 3.0,
                     "seed": int(rng.integers(1 << 30))}}
        sc.append(parse_scenario(d, source=f"{kind}-{f_hz}[{i}]"))
    return ScenarioBatch.from_scenarios(sc)


@pytest.mark.slow
def test_pure_1p5hz_residual_threshold() -> None:
    vals = {name: _pure_threshold(**kw) for name, kw in (
        ("paper, partial sums", dict(identification="paper", min_fill=0.0)),
        ("paper, full windows", dict(identification="paper", min_fill=1.0)),
        ("selective", {}))}
    print(vals)
    assert vals["paper, partial sums"] == pytest.approx(0.589, abs=0.002)
    assert vals["paper, full windows"] == pytest.approx(0.597, abs=0.002)
    assert vals["selective"] == pytest.approx(0.621, abs=0.002)


@pytest.mark.slow
def test_solid_1p5hz_class_in_closed_loop() -> None:
    n = 2000
    batch = _class_batch(n, seed=0)
    plant, fdd = load_plant(), load_fdd()
    out = {}
    for rule in ("selective", "paper"):
        r = simulate(batch, plant, fdd._replace(identification=rule),
                     record_residuals=rule == "selective")
        th = np.where(r.identified & ~r.false_identification, r.theta_det, np.inf)
        out[rule] = dict(p_gt_1=float((th > 1).mean()), right=float(r.frequency_correct.mean()),
                         theta_median=float(np.median(th)))
        if rule == "selective":
            amps = []
            for i in range(n):
                n0 = int(round(r.t_fault_s[i] / TS))
                seg = r.residuals[i, n0:n0 + 200]
                t = np.arange(seg.size) * TS
                X = np.column_stack([np.sin(2 * np.pi * 1.5 * t), np.cos(2 * np.pi * 1.5 * t),
                                     np.ones_like(t), t])
                c, *_ = np.linalg.lstsq(X, seg, rcond=None)
                amps.append(np.hypot(c[0], c[1]))
            out["residual_1p5hz_mm"] = (float(np.quantile(amps, 0.01)),
                                        float(np.median(amps)), float(np.max(amps)))
    print(out)
    lo, med, hi = out["residual_1p5hz_mm"]  # 1 % quantile, median, max
    assert 0.45 < lo < 0.6 and 0.7 < med < 0.77 and 0.95 < hi < 1.15
    # the dominance test (configs/fdd.toml: dft_dominance = 1) defers some windows of this
    # class (1.5 Hz lies 20 % above the 1.25 Hz bin edge): 5.55 % late with the restart
    # windows and A_id 0.8 mm (5.40 % with dft_dominance_confirmed = 0, 1.8 % without the
    # test); 0.2 % with the shipped file of 2026-12-25
    assert out["selective"]["p_gt_1"] < 0.06 and out["paper"]["p_gt_1"] < 0.005
    assert out["selective"]["right"] > 0.985 and out["paper"]["right"] < 0.95


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "f_hz", "sel_min", "paper_max"),
                         [("solid", 0.5, 0.97, 0.05), ("liquid", 0.3, 0.97, 0.4)])
def test_slow_ofcs_right_bin(kind: str, f_hz: float, sel_min: float, paper_max: float) -> None:
    """1 mm solid 0.5 Hz and liquid 0.3 Hz OFCs (300 runs each, same class as above): the
    share named in the right bin, selective rule against the paper rule (full windows)."""
    batch = _class_batch(300, seed=1, kind=kind, f_hz=f_hz)
    plant, fdd = load_plant(), load_fdd()
    right = {rule: float(simulate(batch, plant, fdd._replace(identification=rule))
                         .frequency_correct.mean()) for rule in ("selective", "paper")}
    print(kind, f_hz, right)
    assert right["selective"] >= sel_min and right["paper"] <= paper_max
