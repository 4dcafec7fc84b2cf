"""Exception hierarchy of clearance.

Every error that the package raises on purpose derives from :class:`ClearanceError`
*and* from the matching built-in exception, so that callers can catch either
``ClearanceError`` (everything of ours) or the built-in (``ValueError``, ``KeyError``, ...).
The CLI turns any ``ClearanceError`` into a one-line message and exit code 2.
"""

from __future__ import annotations


class ClearanceError(Exception):
    """Root of all errors raised deliberately by clearance."""


class ConfigError(ClearanceError, ValueError):
    """A configuration or scenario file is invalid (unknown key, missing key, bad value).

    Parameters
    ----------
    message
        What is wrong and what was expected.
    source
        File (or table) the offending key came from, if known.
    key
        Dotted key path, e.g. ``"maneuver.amplitude"``.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        where = ""
        if source and key:
            where = f"{source}: [{key}] "
        elif source:
            where = f"{source}: "
        elif key:
            where = f"[{key}] "
        super().__init__(f"{where}{message}")


class UnknownKeyError(ConfigError, KeyError):
    """A key that the schema does not know (the message offers 'did you mean ...')."""

    def __str__(self) -> str:  # KeyError would otherwise repr() the message
        return self.args[0] if self.args else ""


class MissingKeyError(ConfigError, KeyError):
    """A required key is absent."""

    def __str__(self) -> str:
        return self.args[0] if self.args else ""


class RangeError(ConfigError):
    """A value lies outside its admissible range."""


class FlightPointError(ClearanceError, ValueError):
    """A flight point lies outside the envelope Pi, or cannot be trimmed."""


class SimulationError(ClearanceError, RuntimeError):
    """The simulation could not be carried out as requested."""


class StorageError(ClearanceError, OSError):
    """A results file is corrupt, foreign, of another schema version, or would be overwritten."""
