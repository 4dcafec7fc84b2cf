"""Fixtures shared by the whole suite: the shipped plant and FDD configuration (immutable
records, loaded once per session), and the results files of the quick campaign and of a tiny
tuning campaign.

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

from clearance.fdd.params import load_fdd
from clearance.simulation.plant import load_plant


@pytest.fixture(scope="session")
def plant():
    """The shipped plant (``configs/plant.toml`` and its parts)."""
    return load_plant()


@pytest.fixture(scope="session")
def fdd():
    """The shipped FDD design (``configs/fdd.toml``)."""
    return load_fdd()


ROOT = Path(__file__).resolve().parents[1]
#: The residual amplitude [mm] the campaigns' requirement curve A_req(f) is stated with
#: (campaigns/cruise-clearance.toml, [faults.a_req]): fixed, not the design's A_id.
A_REF_MM = 0.8
#: The shipped clearance's derived threshold J_th (configs/fdd.toml, [cleared]), at which the
#: exported worst cases of the identification tests were found.
CLEARED_J_TH = 0.7359785258445526
QUICK = ROOT / "campaigns" / "quick.toml"
GOLDEN = ROOT / "tests" / "golden" / "table1_quick.json"
CRUISE = ROOT / "campaigns" / "cruise-clearance.toml"
CRUISE_GOLDEN = ROOT / "tests" / "golden" / "table1_cruise.json"
#: The full cruise clearance's results (``.ci/run`` writes it; the ``cruise`` tests read it)
CRUISE_RESULTS = ROOT / "results" / "cruise-clearance.h5"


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
def tuning_results(tmp_path_factory) -> Path:
    """A complete results file of a tiny tuning campaign (a few seconds once compiled): the
    tiny tuning campaign of tests/tuning/test_tuning_campaign.py, whose library holds one
    fault-free scenario and no growth, so the first verification finds the library
    optimistic and the campaign iterates; the paper design is verified too."""
    from clearance.tuning.campaign import load_tuning_campaign, run_tuning
    from tests.tuning.test_tuning_campaign import tiny_tuning

    d = tmp_path_factory.mktemp("tuning")
    camp = tiny_tuning(d, name="report-tuning.toml", paper="true", baseline=8)
    out = d / "report-tuning.h5"
    with open(os.devnull, "w") as devnull:
        run_tuning(load_tuning_campaign(camp), out, quiet=True, stream=devnull)
    return out
