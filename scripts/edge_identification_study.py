"""How the selective identification does next to the DFT grid's inner bin edges.

The band validation of the cruise clearance draws the OFC frequency log-uniformly over the band,
so the frequencies within a few percent of a bin edge, where the gate's frequency estimate
decides between two bins, are a small part of it.  This study draws only those: OFCs of one
kind (solid or liquid) at a frequency uniform within +-``--width`` (relative) of one of the
inner edges of the shipped grid (0.3125, 0.625, 1.25, 2.5 and 5 Hz, chosen at random), amplitude
uniform in [1, 1 + spread] x A_req(f) of ``campaigns/cruise-clearance.toml``, level flight at
random points of the cruise box below M 0.815, moderate turbulence, random phase and onset
(2-5 s), runs of onset + 5 t_detec + 0.5 s that stop at the identification.  It simulates them
with the shipped ``configs/fdd.toml`` at the cruise clearance's derived threshold, and on the
same runs (same points, wind and noise) without the rod rescue and the deferral on y's gate
(item 10 of ``clearance/fdd/dft.py``: ``dft_rod_rescue = dft_first_deferral_rod = 0``) and
without the clear-dominance exemption as well (item 9, ``dft_first_clear = 0``), and prints
per rule the share late (ϑ_det > 1, a miss included),
the worst and median ϑ_det and the share named in a wrong bin (``frequency_correct`` false:
the edges are widened by 2 %, so a frequency within 2 % of an edge is right in either bin),
over all runs and per edge and side, and the wrong runs by how far their frequency lies
outside the named bin (``frequency_offset``, relative to the bin's nearer edge), the figure
a campaign's ``[frequency_error] edge_tolerance`` is compared with.  ``--shipped-only``
simulates the shipped rule alone.

    python scripts/edge_identification_study.py [--kind solid] [--n 20000] [--seed 12]
        [--width 0.05] [--spread 0.2] [--threshold 0.7359785258445526] [--shipped-only]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.config import load_toml
from clearance.fdd.dft import dft_grid_from_params
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from solid_identification_study import cruise_point, level_flight  # noqa: E402  (same class)

ROOT = Path(__file__).resolve().parents[1]


def _a_req(kind: str) -> tuple[list[float], list[float]]:
    camp = load_toml(ROOT / "campaigns" / "cruise-clearance.toml")
    f = next(q for q in camp["faults"] if q["kind"] == kind
             and isinstance(q["frequency_hz"], list))
    return f["a_req"]["frequency_hz"], f["a_req"]["amplitude_mm"]


def _batch(kind: str, n: int, seed: int, width: float, spread: float, edges: np.ndarray):
    hz, mm = _a_req(kind)
    rng = np.random.default_rng(seed)
    scen, f_hz, edge = [], [], []
    while len(scen) < n:
        v, alt = cruise_point(rng)
        e = float(edges[int(rng.integers(edges.size))])
        f = e * float(rng.uniform(1.0 - width, 1.0 + width))
        amp = min(5.0, float(np.interp(f, hz, mm)) * float(rng.uniform(1.0, 1.0 + spread)))
        onset = float(rng.uniform(2, 5))
        scen.append(parse_scenario({
            **level_flight(rng, v, alt),
            "wind": {"kind": "dryden", "intensity": "moderate",
                     "seed": int(rng.integers(1 << 30))},
            "fault": {"kind": kind, "amplitude_mm": amp, "frequency_hz": f,
                      "phase_deg": float(rng.uniform(0, 360)), "onset_s": onset},
            "run": {"duration_s": onset + 5 * 3.0 / f + 0.5,
                    "seed": int(rng.integers(1 << 62)), "stop_at_identification": True},
        }, source=f"{kind}[{len(scen)}]"))
        f_hz.append(f)
        edge.append(e)
    return ScenarioBatch.from_scenarios(scen), np.array(f_hz), np.array(edge)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", default="solid", choices=("solid", "liquid"))
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--seed", type=int, default=12)
    ap.add_argument("--width", type=float, default=0.05)
    ap.add_argument("--spread", type=float, default=0.2)
    ap.add_argument("--threshold", type=float, default=0.7359785258445526)
    ap.add_argument("--shipped-only", action="store_true", help="the shipped rule alone")
    a = ap.parse_args(argv)
    fdd = load_fdd()._replace(threshold=a.threshold)
    grid = dft_grid_from_params(fdd)
    edges = np.asarray(grid.lower_hz[:-1], float)  # the inner edges, highest first
    batch, f_hz, edge = _batch(a.kind, a.n, a.seed, a.width, a.spread, edges)
    plant = load_plant()
    print(f"{a.n} {a.kind} OFCs within {100 * a.width:g} % of the edges "
          f"{', '.join(f'{e:g}' for e in edges[::-1])} Hz, A in [1, {1 + a.spread:g}] A_req(f), "
          f"moderate turbulence, J_th = {a.threshold:.6g}")
    rules = (("shipped", fdd),
             ("without item 10", fdd._replace(dft_rod_rescue=0.0, dft_first_deferral_rod=0.0)),
             ("without items 9 and 10", fdd._replace(dft_first_clear=0.0, dft_rod_rescue=0.0,
                                                     dft_first_deferral_rod=0.0)))
    if a.shipped_only:
        rules = rules[:1]
    for name, f in rules:
        res = simulate(batch, plant, f)
        th = np.where(np.isfinite(res.theta_det), res.theta_det, np.inf)
        wrong = ~np.asarray(res.frequency_correct, bool)
        late = th > 1.0
        print(f"{name} (dft_first_clear = {f.dft_first_clear:g}, dft_rod_rescue = "
              f"{f.dft_rod_rescue:g}, dft_first_deferral_rod = {f.dft_first_deferral_rod:g}): "
              f"late {100 * late.mean():.3f} % "
              f"({int(late.sum())}), worst {th.max():.3f}, median {np.median(th):.3f}, wrong "
              f"bin {100 * wrong.mean():.3f} % ({int(wrong.sum())})")
        for e in edges[::-1]:
            for side, sel in (("below", (edge == e) & (f_hz < e)),
                              ("above", (edge == e) & (f_hz >= e))):
                if sel.any():
                    print(f"  {e:g} Hz {side}: {int(sel.sum())} runs, late {int(late[sel].sum())}, "
                          f"wrong bin {int(wrong[sel].sum())}, worst {th[sel].max():.3f}")
        off = np.asarray(res.frequency_offset, float)
        off = np.where(np.isfinite(off), off, np.inf)
        br = (0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.10, 0.12, np.inf)
        parts = [f"{100 * lo:g}-{100 * hi:g} %: {int(((off > lo) & (off <= hi)).sum())}"
                 for lo, hi in zip(br[:-1], br[1:])]
        print("  wrong runs by their frequency's offset outside the named bin: "
              + ", ".join(parts).replace("-inf %", " % and more")
              + (f"; largest finite {100 * off[np.isfinite(off) & wrong].max():.3g} %"
                 if (np.isfinite(off) & wrong).any() else ""))


if __name__ == "__main__":
    main()
