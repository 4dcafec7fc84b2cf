"""clearance: worst-case clearance and tuning of an OFC monitor (Varga & Ossmann)."""

from __future__ import annotations

__version__ = "0.1.0"

from clearance.errors import (  # noqa: E402
    ClearanceError,
    ConfigError,
    FlightPointError,
    SimulationError,
    StorageError,
)

__all__ = [
    "ClearanceError",
    "ConfigError",
    "FlightPointError",
    "SimulationError",
    "StorageError",
    "__version__",
]
