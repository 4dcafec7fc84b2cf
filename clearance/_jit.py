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


def _module_closure(fn: types.FunctionType) -> set[str]:
    """Modules whose source a compiled kernel depends on: the modules of ``fn`` and of every
    package function it calls, transitively (what :func:`jitted` compiles and inlines), plus
    the modules of the package's records and constants it reads (NamedTuple parameter types,
    row tables: any package object among the globals it names)."""
    import sys

    seen: set[int] = set()
    mods: set[str] = {__name__}
    todo = [fn]
    while todo:
        f = todo.pop()
        if id(f) in seen:
            continue
        seen.add(id(f))
        mods.add(f.__module__)
        for name in f.__code__.co_names:
            obj = f.__globals__.get(name)
            if _is_package_function(obj):
                todo.append(getattr(obj, "kernel_impl", obj))
            elif isinstance(obj, types.ModuleType) and obj.__name__.startswith("clearance"):
                mods.add(obj.__name__)
            elif getattr(obj, "__module__", "") and str(obj.__module__).startswith("clearance"):
                mods.add(str(obj.__module__))
        for const in f.__code__.co_consts:  # nested code objects (closures, comprehensions)
            if isinstance(const, types.CodeType):
                todo.append(types.FunctionType(const, f.__globals__))
    return {m for m in mods if m in sys.modules and getattr(sys.modules[m], "__file__", None)}


def source_hash(fn: types.FunctionType | None = None) -> str:
    """Hash of the sources a compiled kernel depends on (:func:`_module_closure` of ``fn``;
    every source file of the package when ``fn`` is None), with the numba version.

    Editing a module the kernel does not use (the report, the campaign layer, the CLI) does
    not change it, so it does not trigger a recompile.
    """
    import sys

    import numba

    root = Path(__file__).resolve().parent
    if fn is None:
        files = sorted(root.rglob("*.py"))
    else:
        files = sorted(Path(sys.modules[m].__file__).resolve() for m in _module_closure(fn))
    h = hashlib.sha256(numba.__version__.encode())
    for p in files:
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def cache_dir(fn: types.FunctionType | None = None, variant: str = "") -> Path:
    """On-disk cache of compiled kernels: ``$CLEARANCE_CACHE_DIR`` or the user cache folder,
    one sub-folder per source hash of the kernel ``fn`` (numba's own staleness check only
    looks at the kernel's file, not at the physics it inlines) and build ``variant``.

    numba's cache index does not tell a fast-math build (or one compiled with other
    constants) from the strict build of the same function: each variant has its own folder,
    so that one can never be loaded for the other.
    """
    base = os.environ.get("CLEARANCE_CACHE_DIR")
    if base is None:
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "clearance")
    return Path(base) / "numba" / (source_hash(fn) + (f"-{variant}" if variant else ""))


#: LLVM's loop vectoriser gives up on a loop that would need more than 8 run-time checks
#: that the arrays it writes do not overlap the ones it reads ("too many memory checks"):
#: the kernel's loops over a block touch 10-20 block arrays, so they stayed scalar.  The
#: checks are cheap next to the loop bodies (the models, the control law), and a
#: vectorised loop takes the same IEEE operations per lane as the scalar one (no fast-math
#: here), so the results are the same bits.
VECTORISER_OPTIONS = ("-runtime-memory-check-threshold=128",
                      "-vectorize-memory-check-threshold=1024")
_OPTIONS_SET: list[bool] = []


def _vectoriser_options() -> None:
    """Set :data:`VECTORISER_OPTIONS` in LLVM (once per process, before a compile)."""
    if not _OPTIONS_SET:
        import llvmlite.binding as llvm

        for opt in VECTORISER_OPTIONS:
            llvm.set_option("clearance", opt)
        _OPTIONS_SET.append(True)


def _is_package_function(obj: Any) -> bool:
    return isinstance(obj, types.FunctionType) and (obj.__module__ or "").startswith("clearance")


def jitted(fn: types.FunctionType, *, fastmath: bool | frozenset = False, parallel: bool = False,
           top: bool = False, inline: str = "always", consts: tuple = ()) -> Any:
    """numba ``njit`` version of a ufunc-only package function (cached per process).

    Parameters
    ----------
    fn
        A plain Python function of this package.
    fastmath
        Compile with LLVM fast-math flags (only where it cannot change a decision): True for
        all of them, or a frozenset of flag names (``{"contract", "afn", ...}``).
    parallel
        Compile ``prange`` loops for threads (top-level kernels only).
    top
        A kernel called from Python (cached on disk).  With ``parallel``, its direct callees
        are compiled as separate functions (numba's parfor analysis cannot see through
        inlined tuple-returning functions) and all deeper callees are inlined into them;
        without, every callee is inlined at the numba IR level.  Either way LLVM sees the
        loops over a block of scenarios whole and can vectorise them.
    inline
        numba ``inline`` option for a non-top function.
    consts
        ``(name, value)`` pairs that replace module globals of ``fn`` and of every function
        it compiles (compile-time switches such as the kernel's ``PROFILING``).
    """
    import numba

    key = (id(fn), fastmath, parallel, top, inline, consts)
    if key in _CACHE:
        return _CACHE[key]
    ns = dict(fn.__globals__)
    ns.update({k: v for k, v in consts if k in ns})
    for name in fn.__code__.co_names:
        obj = ns.get(name)
        if _is_package_function(obj) and obj is not fn:
            # a numpy-path function may name its scalar compiled version (clearance.vmath)
            obj = getattr(obj, "kernel_impl", obj)
            ns[name] = jitted(obj, fastmath=fastmath,
                              inline="never" if top and parallel else "always", consts=consts)
    if parallel:
        ns["prange"] = numba.prange
    clone = types.FunctionType(fn.__code__, ns, fn.__name__, fn.__defaults__, fn.__closure__)
    clone.__module__ = fn.__module__
    fm = (["fastmath"] if fastmath is True
          else ["fm_" + "_".join(sorted(fastmath))] if fastmath else [])
    variant = "-".join(fm + [f"{k}={v}" for k, v in consts])
    # a build variant's functions get their own names: the compiled symbols of two variants
    # loaded from the disk cache into one process must not collide (numba's symbol names
    # are the qualified name, the argument types and a per-process counter)
    clone.__qualname__ = fn.__qualname__ + (
        "__" + "".join(c if c.isalnum() else "_" for c in variant) if variant else "")
    if top:
        _vectoriser_options()
        numba.config.CACHE_DIR = str(cache_dir(fn, variant))
        fm_opt = set(fastmath) if isinstance(fastmath, frozenset) else fastmath
        out = numba.njit(fastmath=fm_opt, parallel=parallel, cache=True, nogil=True,
                         error_model="numpy")(clone)
    else:
        fm_opt = set(fastmath) if isinstance(fastmath, frozenset) else fastmath
        out = numba.njit(inline=inline, fastmath=fm_opt, cache=False,
                         error_model="numpy")(clone)
    _CACHE[key] = out
    return out
