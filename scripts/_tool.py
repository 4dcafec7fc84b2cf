"""What the measurement scripts around a stored criterion share: their common arguments and
the loading of the criterion (``scripts/worst_case_scan.py``, ``scripts/estimate_scatter.py``,
``scripts/disturbance_share.py``) and the choice of stages.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from clearance.errors import ClearanceError
from clearance.results import stored_criterion


def parse_stored(ap: argparse.ArgumentParser, argv: list[str] | None, seed: int
                 ) -> tuple[argparse.Namespace, Any] | tuple[None, None]:
    """Add ``RESULTS CRITERION [--seed] [--n-jobs] [--json]`` to ``ap``, parse ``argv`` and
    load the criterion (:func:`clearance.results.stored_criterion`): (arguments, (worst case,
    campaign, criterion configuration, stages)), or (None, None) after a one-line error on
    stderr (the caller exits 2)."""
    ap.add_argument("results")
    ap.add_argument("criterion")
    ap.add_argument("--seed", type=int, default=seed)
    ap.add_argument("--n-jobs", type=int, default=1)
    ap.add_argument("--json", default=None, metavar="OUT.json")
    a = ap.parse_args(argv)
    try:
        return a, stored_criterion(a.results, a.criterion)
    except ClearanceError as exc:  # one line, never a traceback
        print(f"error: {exc}", file=sys.stderr)
        return None, None


def parse_stages(ap: argparse.ArgumentParser, argv: list[str] | None, seed: int
                 ) -> tuple[argparse.Namespace, Any, list[str], Any] | None:
    """:func:`parse_stored` with ``--stages NAME ...`` (the stages whose best point the
    script re-draws; default: every re-evaluation stage of the criterion): (arguments, (worst
    case, campaign, criterion configuration, stages), the stage names, the campaign's FDD at
    the stored threshold), or None after a one-line error on stderr (the caller exits 2)."""
    from clearance.campaign import reeval_source

    ap.add_argument("--stages", nargs="*", default=None,
                    help="stages whose best point is re-drawn (default: the re-evaluations)")
    a, got = parse_stored(ap, argv, seed)
    if a is None:
        return None
    w, camp, _cc, stages = got
    names = a.stages or [s for s in stages if reeval_source(s) is not None]
    missing = [s for s in names if s not in stages or stages[s].best_x is None]
    if missing or not names:
        print(f"error: {a.results}: {a.criterion} has no stage with a best point named "
              f"{missing or names}", file=sys.stderr)
        return None
    return a, got, names, camp.fdd._replace(threshold=float(w.threshold))


def finish(a: argparse.Namespace, out: dict[str, Any]) -> int:
    """Write ``out`` to ``--json`` when given; the exit code 0."""
    if a.json:
        import json
        from pathlib import Path

        Path(a.json).write_text(json.dumps(out, indent=2), encoding="utf-8")
    return 0
