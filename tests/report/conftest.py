"""Shared fixtures of the report tests: the reports of the quick campaign's and of a tiny
tuning campaign's results files (``quick_results`` and ``tuning_results``, in
``tests/conftest.py``).  Nothing here writes into the repository.
"""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def quick_report(quick_results, tmp_path_factory) -> dict:
    """The full report (baseline included) of the quick campaign, built once: the baseline
    comparison stored by the campaign layer into a copy of the results file."""
    import shutil

    from clearance.campaign.baseline import store_baseline
    from clearance.report import build_report

    d = tmp_path_factory.mktemp("report")
    res = d / "quick.h5"
    shutil.copy(quick_results, res)
    store_baseline(res, points=96)
    return build_report(res, d / "quick")


@pytest.fixture(scope="session")
def tuning_report(tuning_results, tmp_path_factory) -> dict:
    """The full report (baseline included) of the tiny tuning campaign, built once."""
    from clearance.report import build_report

    out = tmp_path_factory.mktemp("report") / "tuning"
    return build_report(tuning_results, out)
