"""One source for two execution paths: numpy over the batch, and numba over scalars.

Per-step physics functions are written "ufunc-only" (arithmetic and numpy ufuncs, no
branching on values, no allocation), so the same Python function runs on numpy arrays of
shape (B,) -- the vectorised reference path -- and, compiled, on scalars inside the fused
kernel.  :func:`jitted` compiles such a function with numba; the functions it calls
(globals that are plain Python functions of this package) are compiled first and
substituted into a private copy of its globals, so nested calls resolve to compiled code
without any decorator on the source.
"""

from __future__ import annotations

import hashlib
import os
import types
from pathlib import Path
from typing import Any

_CACHE: dict[tuple, Any] = {}


def source_hash() -> str:
    """Hash of every source file of the package (the compiled kernel depends on all of them)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """On-disk cache of compiled kernels: ``$CLEARANCE_CACHE_DIR`` or the user cache folder,
    one sub-folder per source hash (numba's own staleness check only looks at the kernel's
    file, not at the physics it inlines)."""
    base = os.environ.get("CLEARANCE_CACHE_DIR")
    if base is None:
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "clearance")
    return Path(base) / "numba" / source_hash()


def _is_package_function(obj: Any) -> bool:
    return isinstance(obj, types.FunctionType) and (obj.__module__ or "").startswith("clearance")


def jitted(fn: types.FunctionType, *, fastmath: bool = False, parallel: bool = False,
           top: bool = False, inline: str = "always") -> Any:
    """numba ``njit`` version of a ufunc-only package function (cached per process).

    Parameters
    ----------
    fn
        A plain Python function of this package.
    fastmath
        Compile with LLVM fast-math flags (only where it cannot change a decision).
    parallel
        Compile ``prange`` loops for threads (top-level kernels only).
    top
        A kernel called from Python.  Its direct callees are compiled as separate functions
        (numba's parfor analysis cannot see through inlined tuple-returning functions); all
        deeper callees are inlined into them at the numba IR level, so that LLVM can
        vectorise the loops over a block of scenarios.
    inline
        numba ``inline`` option for a non-top function.
    """
    import numba

    key = (id(fn), fastmath, parallel, top, inline)
    if key in _CACHE:
        return _CACHE[key]
    ns = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        obj = ns.get(name)
        if _is_package_function(obj) and obj is not fn:
            ns[name] = jitted(obj, fastmath=fastmath, inline="never" if top else "always")
    if parallel:
        ns["prange"] = numba.prange
    clone = types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__module__ = fn.__module__
    clone.__qualname__ = fn.__qualname__
    if top:
        numba.config.CACHE_DIR = str(cache_dir())
        out = numba.njit(fastmath=fastmath, parallel=parallel, cache=True, nogil=True,
                         error_model="numpy")(clone)
    else:
        out = numba.njit(inline=inline, fastmath=fastmath, cache=False,
                         error_model="numpy")(clone)
    _CACHE[key] = out
    return out
