"""Fixtures shared by the whole suite: the shipped plant and FDD configuration (immutable
records, loaded once per session)."""

from __future__ import annotations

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
