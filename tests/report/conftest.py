"""Shared fixtures of the report tests: the quick campaign's results file and its report, and
a tiny tuning campaign's results file and its report.

``quick_results`` is ``results/quick.h5`` when it exists, is complete and was written by the
current ``campaigns/quick.toml`` (CI's ``.ci/run`` creates it before pytest); otherwise the
quick campaign is run once per session into a temporary directory (about 15 s once the
simulation kernel is compiled).  ``tuning_results`` is always run afresh (the tiny campaign
of ``tests/test_campaign.py`` with a small ``[tuning]`` table, a few seconds).  Nothing here
writes into the repository.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
QUICK = ROOT / "campaigns" / "quick.toml"
GOLDEN = ROOT / "tests" / "golden" / "table1_quick.json"


def _usable(path: Path) -> bool:
    from clearance.errors import StorageError
    from clearance.io.storage import open_results

    if not path.exists():
        return False
    try:
        with open_results(path, "r", kind="campaign", allow_incomplete=True) as rf:
            a = rf.read_attrs("/")
    except StorageError:
        return False
    return a.get("status") == "complete" and a.get("campaign_toml") == QUICK.read_text(
        encoding="utf-8"
    )


@pytest.fixture(scope="session")
def quick_results(tmp_path_factory) -> Path:
    """A complete results file of campaigns/quick.toml."""
    p = ROOT / "results" / "quick.h5"
    if _usable(p):
        return p
    from clearance.campaign import load_campaign, run_campaign

    out = tmp_path_factory.mktemp("quick") / "quick.h5"
    with open(os.devnull, "w") as devnull:
        run_campaign(load_campaign(QUICK), out, quiet=True, stream=devnull)
    return out


@pytest.fixture(scope="session")
def quick_report(quick_results, tmp_path_factory) -> dict:
    """The full report (baseline included) of the quick campaign, built once."""
    from clearance.report import build_report

    out = tmp_path_factory.mktemp("report") / "quick"
    return build_report(quick_results, out, baseline_points=96)


#: The [tuning] table of the tiny tuning campaign of the report tests (appended to the tiny
#: clearance campaign of tests/test_campaign.py): one fault-free library scenario and no
#: growth, so the first verification finds the library optimistic and the campaign iterates;
#: the paper design is verified too.
TUNING_TABLE = """
[search.grow]
method = "differential_evolution"
population = 6
generations = 1

[tuning]
population = 8
generations = 4
grow_every = 0
grow_search = "grow"
grow_points = 1
max_iterations = 3
keep_tolerance = 0.01
paper = true

[tuning.library]
samples = { J_f = 1, J_d = 2, theta_det = 2 }
"""


@pytest.fixture(scope="session")
def tuning_results(tmp_path_factory) -> Path:
    """A complete results file of a tiny tuning campaign (a few seconds once compiled)."""
    from clearance.tuning.campaign import load_tuning_campaign, run_tuning
    from tests.test_campaign import TINY

    d = tmp_path_factory.mktemp("tuning")
    text = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16)
    camp = d / "report-tuning.toml"
    camp.write_text(
        text.replace('name = "tiny"', 'name = "report-tuning"') + TUNING_TABLE, encoding="utf-8"
    )
    out = d / "report-tuning.h5"
    with open(os.devnull, "w") as devnull:
        run_tuning(load_tuning_campaign(camp), out, quiet=True, stream=devnull)
    return out


@pytest.fixture(scope="session")
def tuning_report(tuning_results, tmp_path_factory) -> dict:
    """The full report (baseline included) of the tiny tuning campaign, built once."""
    from clearance.report import build_report

    out = tmp_path_factory.mktemp("report") / "tuning"
    return build_report(tuning_results, out, baseline_points=8)
