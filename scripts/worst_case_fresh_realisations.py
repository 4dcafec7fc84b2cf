"""How much of a stored worst case is its wind realisation: re-simulate it with fresh ones.

Takes a scenario written by ``clearance export-scenario RESULTS.h5 J_f -o wc.toml`` (with its
FDD and plant files beside it), keeps everything but the seeds, and simulates it with W fresh
turbulence realisations x S fresh sensor-noise draws each.  Prints the campaign objective per
realisation (the worst of the S draws: the 0.7 quantile at 90 % confidence from 8 draws, as
the shipped campaigns bound it) and the single runs' max theta, against the stored value.

    clearance export-scenario results/cruise-clearance.h5 J_f -o wc.toml
    python scripts/worst_case_fresh_realisations.py wc.toml [--wind 200] [--noise 8]
"""

from __future__ import annotations

import argparse
import copy
import re

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.config import load_toml
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.plant import load_plant
from clearance.simulation.scenario import ScenarioBatch, load_scenario, parse_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--wind", type=int, default=200, help="fresh turbulence realisations")
    ap.add_argument("--noise", type=int, default=8, help="fresh noise draws per realisation")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    sc0 = load_scenario(a.scenario)
    plant = load_plant(str(sc0.config_path("plant")))
    fdd = load_fdd(str(sc0.config_path("fdd")))
    data = load_toml(a.scenario)
    data.pop("files", None)
    with open(a.scenario, encoding="utf-8") as fh:
        m = re.search(r"value ([0-9.eE+-]+)", fh.readline())
    stored = float(m.group(1)) if m else float("nan")
    rng = np.random.default_rng(a.seed)
    scen = []
    for w in range(a.wind):
        wind_seed = int(rng.integers(1 << 30))
        for s in range(a.noise):
            d = copy.deepcopy(data)
            d["wind"]["seed"] = wind_seed
            d["run"]["seed"] = int(rng.integers(1 << 62))
            scen.append(parse_scenario(d, source=f"{a.scenario}[{w}/{s}]"))
    res = simulate(ScenarioBatch.from_scenarios(scen), plant, fdd)
    mt = np.asarray(res.max_theta).reshape(a.wind, a.noise)
    obj = mt.max(axis=1)
    print(f"stored value {stored:.6g}; {a.wind} fresh wind realisations x {a.noise} fresh noise "
          f"draws at the same point:")
    print(f"  objective (worst of {a.noise}): 5 % {np.quantile(obj, 0.05):.4f}, median "
          f"{np.median(obj):.4f}, 95 % {np.quantile(obj, 0.95):.4f}, max {obj.max():.4f}; "
          f"above the stored value: {int((obj >= stored).sum())} of {a.wind}")
    print(f"  single runs' max theta: median {np.median(mt):.4f}, max {mt.max():.4f}")


if __name__ == "__main__":
    main()
