"""numpy's SIMD dispatch pinned below AVX-512, for results that are the same on any x86-64
CPU (README, "Reproducible on any x86-64 CPU").  :mod:`clearance` calls :func:`pin_numpy`
first, before anything imports numpy; this module never imports numpy at module level."""

from __future__ import annotations

import os
import sys


def numpy_simd_pin() -> str:
    """The value of ``NPY_DISABLE_CPU_FEATURES`` that keeps numpy's ufuncs off their AVX-512
    kernels, in the feature names of the installed numpy (read from its metadata, without
    importing it).  numpy dispatches float64 ``exp``, ``sin``, ``cos``, ``log`` ... to
    AVX-512 kernels where the CPU has them, and those differ from the AVX2 ones in the last
    bits; a search's trajectory amplifies that into another worst case.  Measured on
    2026-12-24: the quick campaign's solid 0.5 Hz row came out at t_id - t_f 1.67 s on an
    AVX-512 machine and 1.29 s (its golden) on one without, with the same packages; on the
    AVX-512 machine with this pin, 1.29 s."""
    try:
        from importlib.metadata import version

        major, minor = (int(x) for x in version("numpy").split(".")[:2])
    except Exception:  # pragma: no cover - numpy not installed or odd version string
        return ""
    if (major, minor) >= (2, 4):
        return "X86_V4 AVX512_ICL AVX512_SPR"
    return "AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"


def pin_numpy() -> None:
    """Set ``NPY_DISABLE_CPU_FEATURES`` to :func:`numpy_simd_pin` if numpy is not imported yet
    (the pin only takes effect then); a value the user set is kept, and child processes such
    as joblib's workers inherit it."""
    if "numpy" not in sys.modules:
        pin = numpy_simd_pin()
        if pin:
            os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", pin)


def numpy_simd_pinned() -> bool:
    """Whether numpy runs without its AVX-512 kernels, as the goldens were computed (False
    when numpy was imported before :mod:`clearance` on an AVX-512 CPU without
    ``NPY_DISABLE_CPU_FEATURES``, or with it set to something else)."""
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:  # pragma: no cover - numpy < 2
        from numpy.core import _multiarray_umath as mu
    feats = getattr(mu, "__cpu_features__", {})
    wide = [t for t in getattr(mu, "__cpu_dispatch__", []) if t == "X86_V4" or "512" in t]
    return not any(feats.get(t, False) for t in wide)
