"""What the measurement scripts around a stored criterion share: their common arguments and
the loading of the criterion (``scripts/worst_case_scan.py``, ``scripts/estimate_scatter.py``).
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


def finish(a: argparse.Namespace, out: dict[str, Any]) -> int:
    """Write ``out`` to ``--json`` when given; the exit code 0."""
    if a.json:
        import json
        from pathlib import Path

        Path(a.json).write_text(json.dumps(out, indent=2), encoding="utf-8")
    return 0
