"""Why the selective identification is late for some solid OFCs: the lower-bin dominance test.

Draws random solid (or liquid) OFCs of the shipped cruise campaign's band class (level flight
in the cruise box, light or moderate turbulence, frequency log-uniform over the band,
amplitude uniform in [1, 1 + spread] x A_req(f), onset 2-5 s, runs of onset + 5 t_detec),
simulates them with the shipped FDD design at the cruise clearance's derived threshold, and
again with the dominance test on r_id alone (``dft_dominance_signal = "residual"``), without
the edge deferral (``dft_edge_deferral = 0``), with two neighbouring bins also told apart by
their ratios instead of the lower one's gate and the dominance test on r_id
(``dft_neighbour_rule = "ratio"``, the rule before all three) and with the dominance test
switched off
(``dft_dominance = dft_dominance_confirmed = 0``), on the same runs (same points, wind and
noise).  It prints, per rule, the share of runs with
ϑ_det > 1, the worst ϑ_det and the share named in a wrong bin, and for the shipped rule's
late runs the drift of the identification residual r_id over the first 3 s after the onset
(least-squares slope) against that of the runs identified in time.  For the runs the rule
without the dominance test names in a wrong bin it also gives the harmonic content of r_id:
a least-squares fit of a quadratic trend plus the first five harmonics of the OFC frequency
over four periods from the onset, the 2nd-5th harmonic amplitudes against the fundamental's.

    python scripts/solid_identification_study.py [--kind solid] [--n 3000] [--seed 11]
        [--spread 0.2] [--threshold 0.704498437394672]

The default threshold is the one the shipped cruise clearance derived (results of
``clearance run campaigns/cruise-clearance.toml``).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.config import load_toml
from clearance.fdd.params import load_fdd
from clearance.models.atmosphere import cas_to_tas, mach_from_tas
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

ROOT = Path(__file__).resolve().parents[1]
KT, FT = 0.514444, 0.3048


def _band(kind: str) -> tuple[list[float], list[float], tuple[float, float]]:
    camp = load_toml(ROOT / "campaigns" / "cruise-clearance.toml")
    f = next(q for q in camp["faults"] if q["kind"] == kind
             and isinstance(q["frequency_hz"], list))
    return f["a_req"]["frequency_hz"], f["a_req"]["amplitude_mm"], tuple(f["frequency_hz"])


def cruise_point(rng: np.random.Generator) -> tuple[float, float]:
    """A random (CAS [kt], altitude [ft]) of the cruise box below M 0.815 (the envelope's
    M_MO 0.82 with a margin), drawn again until it is."""
    while True:
        v, alt = float(rng.uniform(250, 340)), float(rng.uniform(25000, 39000))
        if float(mach_from_tas(cas_to_tas(np.array(v * KT), np.array(alt * FT)),
                               np.array(alt * FT))) < 0.815:
            return v, alt


def level_flight(rng: np.random.Generator, v: float, alt: float) -> dict:
    """The ``[flight]`` (random mass and centre of gravity of the box) and ``[maneuver]``
    tables of a level-flight scenario at (v, alt)."""
    return {"flight": {"vcas_kt": v, "altitude_ft": alt,
                       "mass_kg": float(rng.uniform(1e5, 1.5e5)),
                       "xcg_frac_mac": float(rng.uniform(0.15, 0.35))},
            "maneuver": {"kind": "level"}}


def _batch(kind: str, n: int, seed: int, spread: float) -> ScenarioBatch:
    hz, mm, (f_lo, f_hi) = _band(kind)
    rng = np.random.default_rng(seed)
    scen = []
    while len(scen) < n:
        v, alt = cruise_point(rng)
        f = float(np.exp(rng.uniform(math.log(f_lo), math.log(f_hi))))
        amp = min(5.0, float(np.interp(f, hz, mm)) * (1.0 + spread * rng.uniform()))
        onset = float(rng.uniform(2, 5))
        scen.append(parse_scenario({
            **level_flight(rng, v, alt),
            "wind": {"kind": "dryden", "intensity": str(rng.choice(["light", "moderate"])),
                     "seed": int(rng.integers(1 << 30))},
            "fault": {"kind": kind, "amplitude_mm": amp, "frequency_hz": f,
                      "phase_deg": float(rng.uniform(0, 360)), "onset_s": onset},
            "run": {"duration_s": 5.0 + 15.0 / f + 0.5, "seed": int(rng.integers(1 << 62))},
        }, source=f"{kind}[{len(scen)}]"))
    return ScenarioBatch.from_scenarios(scen)


def _slopes(res, ts: float) -> np.ndarray:
    """Least-squares slope of r_id over the 3 s after each run's onset [mm/s]."""
    out = np.zeros(res.t_fault_s.size)
    m = int(round(3.0 / ts))
    t = np.arange(m) * ts
    tc = t - t.mean()
    for i, tf in enumerate(res.t_fault_s):
        k = int(round(tf / ts))
        seg = res.residuals_id[i, k:k + m]
        out[i] = float(np.dot(tc[:seg.size], seg - seg.mean()) / np.dot(tc[:seg.size],
                                                                          tc[:seg.size]))
    return out


def _harmonics(res, idx: np.ndarray, freq: np.ndarray, ts: float) -> np.ndarray:
    """Amplitudes of harmonics 1..5 of each run ``idx`` of r_id (module docstring), (n, 5)."""
    out = np.zeros((idx.size, 5))
    for j, i in enumerate(idx):
        k = int(round(res.t_fault_s[i] / ts))
        seg = res.residuals_id[i, k:k + int(round(4.0 / freq[i] / ts))]
        t = np.arange(seg.size) * ts
        cols = [np.ones_like(t), t, t * t]
        for h in range(1, 6):
            w = 2.0 * np.pi * h * freq[i] * t
            cols += [np.cos(w), np.sin(w)]
        c = np.linalg.lstsq(np.vstack(cols).T, seg, rcond=None)[0]
        out[j] = np.hypot(c[3::2], c[4::2])
    return out


def class_arguments(ap: argparse.ArgumentParser, threshold: float) -> None:
    """The run class's options (module docstring), shared with identification_replay.py."""
    ap.add_argument("--kind", default="solid", choices=("solid", "liquid"))
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--spread", type=float, default=0.2)
    ap.add_argument("--threshold", type=float, default=threshold)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    class_arguments(ap, 0.704498437394672)
    a = ap.parse_args()
    plant = load_plant()
    fdd = load_fdd()._replace(threshold=a.threshold)
    batch = _batch(a.kind, a.n, a.seed, a.spread)
    print(f"{a.n} {a.kind} OFCs of the band class, A in [1, {1 + a.spread:g}] A_req(f), "
          f"J_th = {a.threshold:.6g}")
    on_r = fdd._replace(dft_dominance_signal="residual")
    for name, f in (("shipped rule", fdd),
                    ("dominance on r_id alone", on_r),
                    ("no edge deferral", fdd._replace(dft_edge_deferral=0.0)),
                    ("neighbours by ratio", on_r._replace(dft_neighbour_rule="ratio",
                                                          dft_edge_deferral=0.0)),
                    ("no dominance test", fdd._replace(dft_dominance=0.0,
                                                       dft_dominance_confirmed=0.0))):
        res = simulate(batch, plant, f, record_residuals=True)
        th = np.where(np.isfinite(res.theta_det), res.theta_det, np.inf)
        print(f"  {name:23s} theta_det > 1: {100 * np.mean(th > 1):.2f} %  worst "
              f"{th.max():.3f}  wrong bin: {100 * np.mean(~res.frequency_correct):.2f} %")
        if name == "no dominance test" and (~res.frequency_correct).any():
            wrong = np.flatnonzero(~res.frequency_correct)
            h = _harmonics(res, wrong, batch.fault.frequency_hz, fdd.ts_s)
            rel = h[:, 1:].max(axis=1) / h[:, 0]
            print(f"    its {wrong.size} wrong-bin runs: fundamental of r_id "
                  f"{np.median(h[:, 0]):.2f} mm (median), largest of harmonics 2-5 / "
                  f"fundamental: median {np.median(rel):.3f}, 90 % {np.quantile(rel, 0.9):.3f}, "
                  f"max {rel.max():.3f}")
            from clearance.fdd.dft import dft_grid_from_params

            grid = dft_grid_from_params(f)
            named = res.id_bin[wrong]
            ok = named >= 0
            cyc = (batch.fault.frequency_hz[wrong][ok]
                   * grid.n_samples[named[ok]] * f.ts_s)
            higher = grid.freq_hz[named[ok]] > batch.fault.frequency_hz[wrong][ok]
            print(f"    named a higher bin in {int(higher.sum())} of {int(ok.sum())}; periods of "
                  f"the OFC in the named bin's window: median {np.median(cyc):.2f}, 90 % "
                  f"{np.quantile(cyc, 0.9):.2f}, max {cyc.max():.2f}")
        if name == "shipped rule":
            s = np.abs(_slopes(res, fdd.ts_s))
            late = th > 1
            if late.any():
                print(f"    |slope of r_id| over 3 s after onset: late runs median "
                      f"{np.median(s[late]):.2f} mm/s, in-time runs median "
                      f"{np.median(s[~late]):.2f} mm/s (90 % quantile "
                      f"{np.quantile(s[~late], 0.9):.2f})")


if __name__ == "__main__":
    main()
