"""The package version (one place; :mod:`clearance` re-exports it)."""

__version__ = "0.1.0"
