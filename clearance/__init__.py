"""clearance: worst-case clearance and tuning of an OFC monitor (Varga & Ossmann).

``clearance.open_results(path)`` is the typed reader of a results file
(:mod:`clearance.results`); the layers are described in README.md, "Architecture".
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from clearance._version import __version__  # neither imports numpy
from clearance.errors import (
    ClearanceError,
    ConfigError,
    FlightPointError,
    SimulationError,
    StorageError,
)
from clearance.simd import numpy_simd_pinned, pin_numpy  # imports no numpy

pin_numpy()  # before anything imports numpy


if TYPE_CHECKING:  # pragma: no cover
    from clearance.results import Results

__all__ = [
    "ClearanceError",
    "ConfigError",
    "FlightPointError",
    "SimulationError",
    "StorageError",
    "__version__",
    "numpy_simd_pinned",
    "open_results",
]


def open_results(path: str | os.PathLike[str]) -> Results:
    """:func:`clearance.results.open_results`: the typed reader of a results file (imported
    on first use, so that ``import clearance`` stays light)."""
    from clearance.results import open_results as _open

    return _open(path)
