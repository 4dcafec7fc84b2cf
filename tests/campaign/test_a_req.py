"""The requirement curve A_req(f) of the shipped campaigns against the closed-loop residual.

A_req(f) is the smallest OFC that must be identified at f.  The selective identification names
a sinusoidal residual of amplitude >= 1.256 A_id in its own bin within the bin's first window
at any phase (clearance/fdd/dft.py, its guarantees), so the curve is stated as A_req(f) >=
1.256 A_ref / g(f) with the requirement's reference amplitude A_ref = 0.8 mm, g(f) the
smallest residual amplitude per mm of OFC over the cruise box in level flight without wind:
for a liquid OFC g ~ |R_f(j 2 pi f)|, for a solid one the closed loop lowers it (0.66 at
1.5-2 Hz, 0.41 at 10 Hz; amplifies it below 0.6 Hz).  Here g is measured independently of
the DFT bank: the residual's Fourier coefficient at f over six whole periods (the mean
removed), two periods after the onset.  The campaigns' curves were set from 64 points per
frequency at 37 frequencies with a 3 % margin (docs/design.md, A_req); this test re-draws
fresh points at a few frequencies, including the solid curve's plateau and the band's top.
The requirement does not follow the design: A_ref is fixed, and the shipped design's A_id must
not exceed it (configs/fdd.toml ships 0.7 mm, which names the solid band's top-edge worst case
within three periods where 0.8 mm did not).
"""

from __future__ import annotations

import numpy as np
import pytest

from clearance.campaign import load_campaign
from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch, parse_scenario
from tests.conftest import A_REF_MM, ROOT

K_GUARANTEE = 1.256


def _band_specs():
    camp = load_campaign(ROOT / "campaigns" / "cruise-clearance.toml")
    out = {}
    for cc in camp.criteria:
        c = cc.criterion
        if c.kind == "detection_time" and c.space.spec.faults[0].band:
            out[c.space.spec.faults[0].kind] = c
    return camp, out


def _residual_gain(c, plant, fdd, kind: str, f: float, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X = c.space.from_unit(rng.random((6 * n, c.space.n_var)))
    X = X[c.space.margin(X) <= 0.0][:n]
    b = c.space.decode(X)
    sc = []
    for i in range(X.shape[0]):
        sc.append(parse_scenario({
            "flight": {"vcas_kt": float(b.vcas_kt[i]), "altitude_ft": float(b.altitude_ft[i]),
                       "mass_kg": float(b.mass_kg[i]), "xcg_frac_mac": float(b.xcg_frac_mac[i])},
            "maneuver": {"kind": "level"}, "wind": {"kind": "none"},
            "fault": {"kind": kind, "amplitude_mm": 1.0, "frequency_hz": f,
                      "phase_deg": float(rng.uniform(0.0, 360.0)), "onset_s": 2.0},
            "run": {"duration_s": 2.0 + 8.0 / f + 0.2, "seed": int(rng.integers(1 << 30))}}))
    res = simulate(ScenarioBatch.from_scenarios(sc), plant, fdd._replace(saturation_gate_mm=0.0),
                   record_residuals=True)
    ts = fdd.ts_s
    k0, m = int(round((2.0 + 2.0 / f) / ts)), int(round(6.0 / f / ts))
    seg = np.asarray(res.residuals, float)[:, k0:k0 + m]
    t = np.arange(k0, k0 + m) * ts
    z = ((seg - seg.mean(axis=1, keepdims=True)) * np.exp(-2j * np.pi * f * t)).sum(axis=1)
    return 2.0 * np.abs(z) / m


@pytest.mark.parametrize("kind,f", [("liquid", 1.5), ("liquid", 10.0), ("solid", 0.8),
                                    ("solid", 1.8), ("solid", 5.0), ("solid", 10.0)])
def test_a_req_reaches_the_identification_guarantee(plant, kind, f) -> None:
    camp, specs = _band_specs()
    c = specs[kind]
    g = _residual_gain(c, plant, camp.fdd, kind, f, n=8, seed=int(f * 1000) + len(kind))
    a_req = float(c.space.spec.faults[0].a_req(np.array([f]))[0])
    assert camp.fdd.a_id_mm <= A_REF_MM  # the design identifies at least what A_req assumes
    need = K_GUARANTEE * A_REF_MM / g.min()
    assert a_req >= need, (kind, f, a_req, need)
    # and not absurdly conservative: within 15 % of the need over these fresh points
    assert a_req <= 1.15 * need + 0.05, (kind, f, a_req, need)
