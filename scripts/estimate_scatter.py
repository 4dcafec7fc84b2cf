"""How much one estimate of a noisy bound scatters: re-draw the best point of each stage.

Reads a finished results file (through :class:`clearance.results.Results`) and, for each
chosen stage of a criterion (default: every re-evaluation stage ``<search>.reeval``), takes the
stage's most critical point and evaluates it again with ``--sets`` independent sets of draws,
each of the size and kind the stage used (its criterion: the same order statistic (q, c),
``fresh_wind`` when the stage had it).  Prints per stage the stored value, then the mean,
standard deviation, minimum and maximum of the fresh estimates.

It separates the two reasons two searches' values differ: the scatter of one estimate (the
standard deviation here) and a difference of the points (their means).  And it shows the
selection: a stage's stored value is the most critical of its K re-evaluations, so it sits
above its point's mean.

    python scripts/estimate_scatter.py results/cruise-clearance.h5 J_f [--sets 16]
        [--stages de.reeval de.r2.reeval] [--n-jobs 2] [--json OUT.json]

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

from clearance.search.criteria import CriterionEvaluator, noise_seed_set  # noqa: E402
from clearance.search.parallel import BatchRunner  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", type=int, default=16, help="independent sets of draws")
    parsed = parse_stages(ap, argv, seed=99)
    if parsed is None:
        return 2
    a, (w, camp, cc, stages), names, fdd = parsed
    out: dict[str, Any] = {"criterion": a.criterion, "sets": int(a.sets), "stages": {}}
    backend = "serial" if a.n_jobs == 1 else "loky"
    with BatchRunner(camp.plant, backend=backend, n_jobs=a.n_jobs) as runner:
        for name in names:
            c0 = cc.stage_criterion(name)
            x = np.asarray(stages[name].best_x, float)[None, :]
            vals = []
            for r in range(int(a.sets)):
                c = dataclasses.replace(c0, noise_seeds=noise_seed_set(
                    np.random.SeedSequence([int(a.seed), r]), len(c0.noise_seeds)))
                vals.append(float(CriterionEvaluator(c, camp.plant, fdd, runner)(x).values[0]))
            v = np.array(vals)
            rec = {"stored": stages[name].value, "draws": len(c0.noise_seeds),
                   "fresh_wind": bool(c0.fresh_wind), "mean": float(v.mean()),
                   "sd": float(v.std(ddof=1)) if v.size > 1 else None,
                   "min": float(v.min()), "max": float(v.max()), "values": vals}
            out["stages"][name] = rec
            sd = rec["sd"] or 0.0
            print(f"{a.criterion} {name:18s} stored {rec['stored']:.5f}  {a.sets} fresh sets "
                  f"of {rec['draws']}: mean {rec['mean']:.5f}, sd {sd:.5f} "
                  f"({100 * sd / abs(rec['mean']):.2f} %), {rec['min']:.5f}-{rec['max']:.5f}")
    return finish(a, out)


if __name__ == "__main__":
    sys.exit(main())
