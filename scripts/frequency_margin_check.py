"""The frequency-error validation runs of a clearance results file, re-simulated and counted
at the simulator's 2 % edge margin.

A campaign's ``[frequency_error] edge_tolerance`` counts an OFC as named right when its
frequency lies at most that far outside the named bin; the stored validation values (and the
report's wrong-bin counts) are at that tolerance.  This script simulates the same validation
runs again (the stored points; their noise and wind seeds follow from the points) with the
criterion's tolerance removed, i.e. with the simulator's ``frequency_correct`` (edges widened
by 2 %), and prints per criterion the runs named in a wrong bin at that margin beside the
stored count.

    python scripts/frequency_margin_check.py results/cruise-clearance.h5 \\
        campaigns/cruise-clearance.toml
"""

from __future__ import annotations

import argparse
import dataclasses

import clearance  # noqa: F401  (before numpy: keeps it off its AVX-512 kernels, README)

# isort: split
import numpy as np

from clearance.campaign import load_campaign
from clearance.campaign.reader import open_read
from clearance.io import layout
from clearance.search.criteria import CriterionEvaluator
from clearance.search.parallel import BatchRunner
from clearance.search.stage import stage_rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results")
    ap.add_argument("campaign")
    a = ap.parse_args(argv)
    camp = load_campaign(a.campaign)
    rows = {}
    with open_read(a.results) as rf:
        thr = float(rf.read_attrs(layout.RESULTS)["threshold"])
        for cc in camp.criteria:
            c = cc.criterion
            if c.kind != "frequency_error":
                continue
            r = stage_rows(rf, layout.stage_group(c.name, layout.VALIDATION))
            if r is None:
                continue
            ok = r["feasible"] == 1
            rows[c.name] = (np.asarray(r["x"][ok], float).reshape(int(ok.sum()), -1),
                            np.asarray(r["seed_values"][ok], float))
    fdd = camp.fdd._replace(threshold=thr)
    print(f"{a.results}: J_th = {thr:.6g}")
    with BatchRunner(camp.plant, backend="threads", n_jobs=-1) as runner:
        for cc in camp.criteria:
            c = cc.criterion
            if c.name not in rows:
                continue
            X, stored = rows[c.name]
            ev = CriterionEvaluator(dataclasses.replace(c, edge_tolerance=None), camp.plant,
                                    fdd, runner)
            sv = np.concatenate([ev(X[i:i + 256]).seed_values for i in range(0, len(X), 256)])
            print(f"{c.name}: {sv.size} runs, named in a wrong bin at the 2 % margin "
                  f"{int((sv > 0.5).sum())}, beyond the campaign's tolerance "
                  f"({c.edge_tolerance if c.edge_tolerance is not None else 'none'}) "
                  f"{int((stored > 0.5).sum())}", flush=True)


if __name__ == "__main__":
    main()
