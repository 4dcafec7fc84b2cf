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

import types
from typing import Any

_CACHE: dict[tuple[int, bool], Any] = {}


def _is_package_function(obj: Any) -> bool:
    return isinstance(obj, types.FunctionType) and (obj.__module__ or "").startswith("clearance")


def jitted(fn: types.FunctionType, *, fastmath: bool = False, parallel: bool = False,
           top: bool = False) -> Any:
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
        A kernel called from Python: not inlined, compiled eagerly on first call.
    """
    import numba

    key = (id(fn), fastmath, parallel, top)
    if key in _CACHE:
        return _CACHE[key]
    ns = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        obj = ns.get(name)
        if _is_package_function(obj) and obj is not fn:
            ns[name] = jitted(obj, fastmath=fastmath)
    if parallel:
        ns["prange"] = numba.prange
    clone = types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__module__ = fn.__module__
    clone.__qualname__ = fn.__qualname__
    if top:
        out = numba.njit(fastmath=fastmath, parallel=parallel, cache=False, nogil=True)(clone)
    else:
        out = numba.njit(fastmath=fastmath, cache=False)(clone)
    _CACHE[key] = out
    return out
