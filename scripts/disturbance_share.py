"""Which disturbance makes a bound: re-draw a stage's best point with parts of it switched off.

Reads a finished results file (through :func:`clearance.results.stored_criterion`) and, for
each chosen stage of a criterion (default: every re-evaluation stage ``<search>.reeval``),
takes the stage's most critical point and evaluates it with the stage's own draws (its
criterion: the same seeds, order statistic (q, c) and ``fresh_wind``) four times:

* as stored (everything on; this reproduces the stage's value);
* without turbulence and discrete gust (``wind.intensity`` none, the gust removed);
* without sensor noise (the plant's ``rod_noise_std_mm`` = 0, quantisation kept);
* without either.

Prints per stage the bound and the median of the draws in each case.  A bound that keeps its
value with the turbulence off and falls to a fraction of it without the noise is the sensor
noise's share of θ, which every point of the class has: the searched variables then move it
little (README, *Re-evaluation of the best candidates*).

    python scripts/disturbance_share.py results/cruise-clearance.h5 J_f
        [--stages de.r2.reeval grid.reeval] [--n-jobs 2] [--json OUT.json]

A measurement tool; it writes nothing into the results file.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for _p in (ROOT, ROOT / "scripts"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from _tool import finish, parse_stages  # noqa: E402

CASES = ("as stored", "no turbulence or gust", "no sensor noise", "neither")


def _calm(batch: Any) -> Any:
    """The batch without Dryden turbulence and without discrete gust."""
    g = batch.gust
    return dataclasses.replace(
        batch, wind_intensity=np.zeros_like(batch.wind_intensity),
        gust=g._replace(vertical=np.zeros_like(g.vertical),
                        longitudinal=np.zeros_like(g.longitudinal),
                        onset_s=np.full(batch.size, 1e9)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parsed = parse_stages(ap, argv, seed=0)
    if parsed is None:
        return 2
    a, (w, camp, cc, stages), names, fdd = parsed
    from clearance.search.criteria import quiet_plant
    from clearance.search.parallel import BatchRunner

    plant = camp.plant
    quiet = quiet_plant(plant)
    out: dict[str, Any] = {"criterion": a.criterion, "stages": {}}
    backend = "serial" if a.n_jobs == 1 else "loky"
    with BatchRunner(plant, backend=backend, n_jobs=a.n_jobs) as r_on, \
            BatchRunner(quiet, backend=backend, n_jobs=a.n_jobs) as r_quiet:
        for name in names:
            c = cc.stage_criterion(name)
            b = c.batch(np.asarray(stages[name].best_x, float)[None, :])
            rec: dict[str, Any] = {"stored": stages[name].value}
            for case, runner, batch in zip(CASES, (r_on, r_on, r_quiet, r_quiet),
                                           (b, _calm(b), b, _calm(b))):
                sv = c.scenario_values(runner(batch, fdd))
                val, _ = c.reduce(sv.reshape(1, -1))
                rec[case] = {"bound": float(val[0]), "median": float(np.median(sv))}
            out["stages"][name] = rec
            print(f"{a.criterion} {name}: stored {rec['stored']:.6g}; " + "; ".join(
                f"{k} {rec[k]['bound']:.4g} (median {rec[k]['median']:.4g})" for k in CASES))
    return finish(a, out)


if __name__ == "__main__":
    raise SystemExit(main())
