"""Shared fixtures of the search tests: the shipped plant and FDD, small search spaces."""

from __future__ import annotations

import pytest

from clearance.fdd.params import load_fdd
from clearance.search.space import SearchSpace
from clearance.simulation.plant import load_plant
from tests.search.helpers import cruise_spec, faulty_spec


@pytest.fixture(scope="session")
def plant():
    return load_plant()


@pytest.fixture(scope="session")
def fdd():
    return load_fdd()


@pytest.fixture(scope="session")
def space(plant):
    return SearchSpace(cruise_spec(), plant.envelope)


@pytest.fixture(scope="session")
def fspace(plant):
    return SearchSpace(faulty_spec(), plant.envelope)
