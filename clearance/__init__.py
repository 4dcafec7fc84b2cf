"""clearance: worst-case clearance and tuning of an OFC monitor (Varga & Ossmann).

``clearance.open_results(path)`` is the typed reader of a results file
(:mod:`clearance.results`); the layers are described in README.md, "Architecture".
"""

from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING

from clearance._version import __version__  # neither imports numpy
from clearance.errors import (
    ClearanceError,
    ConfigError,
    FlightPointError,
    SimulationError,
    StorageError,
)


def _numpy_simd_pin() -> str:
    """The value of ``NPY_DISABLE_CPU_FEATURES`` that keeps numpy's ufuncs off their AVX-512
    kernels, in the feature names of the installed numpy (read from its metadata, without
    importing it).  numpy dispatches float64 ``exp``, ``sin``, ``cos``, ``log`` ... to
    AVX-512 kernels where the CPU has them, and those differ from the AVX2 ones in the last
    bits; a search's trajectory amplifies that into another worst case.  Measured on
    2026-12-24: the quick campaign's solid 0.5 Hz row came out at t_id - t_f 1.67 s on an
    AVX-512 machine and 1.29 s (its golden) on one without, with the same packages; on the
    AVX-512 machine with this pin, 1.29 s (README, "Reproducible on any x86-64 CPU")."""
    try:
        from importlib.metadata import version

        major, minor = (int(x) for x in version("numpy").split(".")[:2])
    except Exception:  # pragma: no cover - numpy not installed or odd version string
        return ""
    if (major, minor) >= (2, 4):
        return "X86_V4 AVX512_ICL AVX512_SPR"
    return "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"


# Before numpy is imported (the pin only takes effect then; a value the user set is kept, and
# child processes such as joblib's workers inherit it).
if "numpy" not in sys.modules and _numpy_simd_pin():
    os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", _numpy_simd_pin())


def numpy_simd_pinned() -> bool:
    """Whether numpy runs without its AVX-512 kernels, as the goldens were computed (False
    when numpy was imported before :mod:`clearance` on an AVX-512 CPU without
    ``NPY_DISABLE_CPU_FEATURES``)."""
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core import _multiarray_umath as mu
    feats = getattr(mu, "__cpu_features__", {})
    wide = [t for t in getattr(mu, "__cpu_dispatch__", []) if t == "X86_V4" or "512" in t]
    return not any(feats.get(t, False) for t in wide)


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
