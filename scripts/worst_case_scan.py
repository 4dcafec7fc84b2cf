"""Which variables make a stored worst case: one-at-a-time scans with many noise draws.

Reads a finished results file (through :class:`clearance.results.Results`), takes the stored
worst case of a criterion and, for every search variable in turn, moves that variable alone
over ``--levels`` values of its range (every value of an integer variable with at most that
many), all other coordinates at the worst case.  Each point is evaluated with the campaign's
criterion (its order statistic (q, c), plant, FDD at the stored J_th) but with ``--draws``
noise draws of the script's own, so that one estimate scatters little (J_d: about 0.3 %
with 64 draws) and a variable that only changes the noise draw shows as a flat row.  Points
outside the envelope Π are not simulated (``nan``).

    python scripts/worst_case_scan.py results/cruise-clearance.h5 J_d [--draws 64]
        [--levels 9] [--n-jobs 2] [--json OUT.json]

Prints the value at the worst case, then one row per variable: its range, the worst case's
coordinate, the values along the scan, and the relative range max/min - 1 of the row.  It is
a measurement tool (the structure of a criterion, to choose search methods and budgets); it
writes nothing into the results file.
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

from _tool import finish, parse_stored  # noqa: E402

from clearance.search.criteria import CriterionEvaluator, noise_seed_set  # noqa: E402
from clearance.search.parallel import BatchRunner  # noqa: E402


def scan_points(space: Any, x0: np.ndarray, levels: int) -> tuple[np.ndarray, list[tuple]]:
    """The worst case and, per variable j, ``levels`` points moving x_j alone: (points
    (n, n_var), owner (variable index or -1, coordinate) per point)."""
    rows, owner = [np.array(x0, float)], [(-1, float("nan"))]
    for j in range(space.n_var):
        lo, hi = float(space.xl[j]), float(space.xu[j])
        if space.integrality[j] and hi - lo + 1 <= levels:
            vals = np.arange(lo, hi + 1)
        elif space.integrality[j]:
            vals = np.unique(np.round(np.linspace(lo, hi, levels)))
        else:
            vals = np.linspace(lo, hi, levels)
        for v in vals:
            y = np.array(x0, float)
            y[j] = v
            rows.append(y)
            owner.append((j, float(v)))
    return np.array(rows), owner


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=64, help="noise draws per point")
    ap.add_argument("--levels", type=int, default=9, help="values per variable")
    a, got = parse_stored(ap, argv, seed=5)
    if a is None:
        return 2
    w, camp, cc, stages = got
    c = cc.stage_criterion(w.stage)
    c = dataclasses.replace(c, noise_seeds=noise_seed_set(
        np.random.SeedSequence([int(a.seed), 0x7363616E]), int(a.draws)))
    fdd = camp.fdd._replace(threshold=float(w.threshold))
    sp = c.space
    X, owner = scan_points(sp, w.x, int(a.levels))
    inside = sp.margin(X) <= 0.0
    vals = np.full(X.shape[0], np.nan)
    backend = "serial" if a.n_jobs == 1 else "loky"
    with BatchRunner(camp.plant, backend=backend, n_jobs=a.n_jobs) as runner:
        e = CriterionEvaluator(c, camp.plant, fdd, runner)(X[inside])
    vals[inside] = e.values
    out: dict[str, Any] = {"criterion": a.criterion, "stored_value": w.value,
                           "draws": int(a.draws), "rank": int(c.rank),
                           "at_worst_case": float(vals[0]), "variables": {}}
    print(f"{a.criterion}: stored {w.value:.6g} (stage {w.stage}); at the worst case with "
          f"{a.draws} fresh draws (rank {c.rank}): {vals[0]:.6g}")
    for j, name in enumerate(sp.names):
        idx = [i for i, (jj, _) in enumerate(owner) if jj == j]
        xs = [owner[i][1] for i in idx]
        v = vals[idx]
        fin = v[np.isfinite(v)]
        rel = float(fin.max() / fin.min() - 1.0) if fin.size and fin.min() > 0 else None
        out["variables"][name] = {"range": [float(sp.xl[j]), float(sp.xu[j])],
                                  "worst_case": float(w.x[j]), "at": xs,
                                  "values": [None if not np.isfinite(u) else float(u)
                                             for u in v], "relative_range": rel}
        cells = " ".join(f"{x:.4g}:{u:.4f}" for x, u in zip(xs, v))
        rr = "—" if rel is None else f"{100 * rel:.1f} %"
        print(f"  {name:24s} [{sp.xl[j]:.4g}, {sp.xu[j]:.4g}] at {w.x[j]:.4g}  range {rr:>7s}"
              f"  {cells}")
    return finish(a, out)


if __name__ == "__main__":
    sys.exit(main())
