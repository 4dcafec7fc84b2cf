"""What the rod veto's factor k costs slow liquid OFCs: the same closed-loop runs at two k.

Under a liquid OFC the measured rod position y carries the command's motion as well as the
OFC, so y's gate can read a frequency outside a bin that r_id's gate reads inside it, and a
larger k (``dft_rod_veto``, ``clearance/fdd/dft.py`` items 7 and 11) lets y veto more such
windows.  This study draws liquid OFCs at a frequency log-uniform in ``[--f-lo, --f-hi]`` Hz,
of amplitude ``--amplitude-mm`` (a fixed value) or, without it, uniform in [1, 1.2] x
A_req(f) of ``campaigns/cruise-clearance.toml``; level flight at random points of the cruise
box below M 0.815 in moderate turbulence, random phase and onset (2-5 s), runs of onset +
5 t_detec + 0.5 s that stop at the identification; and simulates them with the shipped
``configs/fdd.toml`` at the cruise clearance's derived threshold for each k of ``--k``,
printing per k the runs late (ϑ_det > 1), the worst ϑ_det, its median, 99 % and 99.9 %
quantiles and the runs named in a wrong bin.

    python scripts/rod_veto_study.py [--n 8000] [--seed 51] [--f-lo 0.3] [--f-hi 0.7]
        [--amplitude-mm 1.0] [--k 0.25 0.5]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, parse_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from edge_identification_study import _a_req  # noqa: E402  (the campaign's A_req(f))
from solid_identification_study import cruise_point, level_flight  # noqa: E402

THRESHOLD = 0.7359785258445526


def _batch(n: int, seed: int, f_lo: float, f_hi: float, amplitude_mm: float | None):
    hz, mm = _a_req("liquid")
    rng = np.random.default_rng(seed)
    scen = []
    while len(scen) < n:
        v, alt = cruise_point(rng)
        f = float(np.exp(rng.uniform(np.log(f_lo), np.log(f_hi))))
        amp = (amplitude_mm if amplitude_mm is not None
               else float(np.interp(f, hz, mm)) * float(rng.uniform(1.0, 1.2)))
        onset = float(rng.uniform(2, 5))
        scen.append(parse_scenario({
            **level_flight(rng, v, alt),
            "wind": {"kind": "dryden", "intensity": "moderate",
                     "seed": int(rng.integers(1 << 30))},
            "fault": {"kind": "liquid", "amplitude_mm": amp, "frequency_hz": f,
                      "phase_deg": float(rng.uniform(0, 360)), "onset_s": onset},
            "run": {"duration_s": onset + 5 * 3.0 / f + 0.5,
                    "seed": int(rng.integers(1 << 62)), "stop_at_identification": True},
        }, source=f"liquid[{len(scen)}]"))
    return ScenarioBatch.from_scenarios(scen)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=8000)
    ap.add_argument("--seed", type=int, default=51)
    ap.add_argument("--f-lo", type=float, default=0.3)
    ap.add_argument("--f-hi", type=float, default=0.7)
    ap.add_argument("--amplitude-mm", type=float, default=None,
                    help="a fixed OFC amplitude (default: 1-1.2 A_req(f))")
    ap.add_argument("--k", type=float, nargs="+", default=[0.25, 0.5])
    a = ap.parse_args(argv)
    batch = _batch(a.n, a.seed, a.f_lo, a.f_hi, a.amplitude_mm)
    plant = load_plant()
    amp = (f"{a.amplitude_mm:g} mm" if a.amplitude_mm is not None
           else "A in [1, 1.2] A_req(f)")
    print(f"{a.n} liquid OFCs at {a.f_lo:g}-{a.f_hi:g} Hz, {amp}, moderate turbulence, "
          f"J_th = {THRESHOLD:.6g}")
    for k in a.k:
        fdd = load_fdd()._replace(threshold=THRESHOLD, dft_rod_veto=float(k))
        r = simulate(batch, plant, fdd)
        th = np.where(np.isfinite(r.theta_det), r.theta_det, np.inf)
        q = np.quantile(th, [0.5, 0.99, 0.999])
        print(f"dft_rod_veto = {k:g}: late {int((th > 1).sum())}, worst {th.max():.3f}, "
              f"median / 99 % / 99.9 % {q[0]:.3f} / {q[1]:.3f} / {q[2]:.3f}, wrong bin "
              f"{int((~np.asarray(r.frequency_correct, bool)).sum())}", flush=True)


if __name__ == "__main__":
    main()
