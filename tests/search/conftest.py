"""Shared fixtures of the search tests: small search spaces (the shipped plant and FDD come
from ``tests/conftest.py``)."""

from __future__ import annotations

import pytest

from clearance.search.space import SearchSpace
from tests.search.helpers import cruise_spec, faulty_spec


@pytest.fixture(scope="session")
def space(plant):
    return SearchSpace(cruise_spec(), plant.envelope)


@pytest.fixture(scope="session")
def fspace(plant):
    return SearchSpace(faulty_spec(), plant.envelope)
