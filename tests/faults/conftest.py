"""Fixtures of the fault-injection suite: one finished tiny campaign (the one of
tests/test_campaign.py, serial backend), shared read-only by the tests of the session."""

from __future__ import annotations

import os

import pytest

from clearance.campaign import load_campaign, run_campaign
from tests.test_campaign import tiny


@pytest.fixture(scope="session")
def finished(tmp_path_factory):
    """(campaign file, finished results file) of the tiny campaign."""
    d = tmp_path_factory.mktemp("faults-finished")
    camp = tiny(d)
    out = d / "tiny.h5"
    with open(os.devnull, "w") as devnull:
        run_campaign(load_campaign(camp), out, quiet=True, stream=devnull)
    return camp, out
