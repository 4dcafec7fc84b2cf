"""HDF5 results files (docs/design.md §8): plain datasets and attributes, readable with h5py alone.

This is the only module of the package that imports h5py.  A results file holds no pickles,
no object arrays and nothing that is executed on read: numbers, booleans, UTF-8 strings,
numeric (or numeric structured) arrays, in groups.

Layout
------
Root attributes, written by :func:`create_results`:

``format``          ``"clearance-results"`` (what makes the file ours)
``schema_version``  :data:`SCHEMA_VERSION` (int); a reader refuses any other version
``package_version`` the clearance version that wrote the file
``created_utc``     ISO 8601 time of creation (``completed_utc`` is added on completion)
``kind``            what the file holds, e.g. ``"lpv-fit"``, ``"campaign"``
``status``          ``"running"`` while it is written, ``"complete"`` once finished

Everything else (groups, datasets, attributes) is the writer's (e.g. :mod:`clearance.lpv.fit`).

Two ways of writing
-------------------
* **Atomic** (default, ``incremental=False``): the file is written under a temporary name
  next to the target (``.NAME.<pid>.partial``) and renamed into place by
  :meth:`ResultsFile.mark_complete`.  A run that fails or is killed never leaves a file at
  the target path; an existing file that is overwritten (``overwrite=True``) stays intact
  until the new one is complete.  For results computed in one go (``fit-lpv``).
* **Incremental** (``incremental=True``): the file is written in place with status
  ``"running"``; :meth:`ResultsFile.append_rows` extends resizable datasets and flushes after
  each append, so that the rows written before a crash stay readable and a stopped campaign
  can be resumed (``open_results(path, "a", allow_incomplete=True)``).  Readers refuse a
  ``"running"`` file unless they pass ``allow_incomplete=True``, so a half-written file is
  never mistaken for a complete one.

Writers and failures
--------------------
Every writer (``create_results``, ``open_results(..., "a")``) first takes the lock file of
:mod:`clearance.io.lock` (``FILE.lock``): a file that another live process writes is refused
(:class:`~clearance.io.lock.LockHeldError`) before anything is truncated or written, whatever
``HDF5_USE_FILE_LOCKING`` says.  The lock is released by ``close``/``mark_complete``.

A write that fails (a full disk: ENOSPC; any other I/O error) is a one-line
:class:`~clearance.errors.StorageError`; the HDF5 handle is then *wedged*: kept open and
never touched again, since HDF5 would retry the failed metadata writes on close and may crash
the process at exit.  What was flushed before stays on disk, so the file is resumable.  The
CLI leaves with ``os._exit`` when :func:`wedged_files` is not empty.

Errors
------
Every problem with a file (missing, not HDF5, truncated or corrupt, foreign, other schema
version, other kind, incomplete, would be overwritten, missing dataset) is a
:class:`~clearance.errors.StorageError` whose one-line message starts with the file name.
Passing a value that cannot be stored (an object, ``None``) is a programming error:
``TypeError``.
"""

from __future__ import annotations

import datetime as _dt
import errno as _errno
import functools
import os
import shutil
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from clearance.errors import StorageError
from clearance.interrupts import deferred_signals
from clearance.io.lock import ResultsLock
from clearance.io.schema import attribute_units, dataset_attrs

try:  # h5py is an optional dependency of the package (extra "search")
    import h5py
except ImportError:  # pragma: no cover - depends on the installation
    h5py = None

__all__ = [
    "FORMAT",
    "RESERVED_ATTRS",
    "SCHEMA_VERSION",
    "STATUS_COMPLETE",
    "STATUS_RUNNING",
    "ResultsFile",
    "close_wedged",
    "create_results",
    "open_results",
    "wedged_files",
]

#: Value of the root attribute ``format``.
FORMAT = "clearance-results"
#: Version of the file layout; bump it when a reader of the old layout would misread a file.
SCHEMA_VERSION = 1
STATUS_RUNNING = "running"
STATUS_COMPLETE = "complete"
#: Root attributes managed by this module (not writable through :meth:`write_attrs`).
RESERVED_ATTRS = ("format", "schema_version", "package_version", "created_utc",
                  "completed_utc", "kind", "status")

_STR_DTYPE = None if h5py is None else h5py.string_dtype("utf-8")
_COMPRESS_MIN_ELEMENTS = 4096


def _require_h5py() -> None:
    if h5py is None:  # pragma: no cover - depends on the installation
        raise StorageError("h5py is needed for results files (pip install h5py)")


def _now_utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _norm_group(group_path: str) -> str:
    g = str(group_path).strip("/")
    return "/" + g if g else "/"


# ---------------------------------------------------------------------------- failures

#: Open HDF5 handles whose writes failed (e.g. a full disk).  HDF5 cannot close such a file
#: (it tries to flush its metadata again and, at interpreter exit, may crash the process), so
#: the handle is kept here, never closed or garbage-collected; the CLI leaves with
#: ``os._exit`` when this is not empty.  What was flushed before the failure is on disk.
_WEDGED: list[Any] = []

_F = TypeVar("_F", bound=Callable[..., Any])


def _quiet_unraisable(unraisable: Any) -> None:
    """``sys.unraisablehook`` while a file is wedged: h5py objects of that file released
    later (datasets, groups) fail to close in their ``__dealloc__`` for the same reason the
    write failed, already reported in one line; those echoes are dropped, anything else goes
    to the previous hook."""
    exc = unraisable.exc_value
    where = f"{unraisable.object!r} {unraisable.err_msg or ''}"
    tb = unraisable.exc_traceback
    in_h5py = "h5py" in where
    while tb is not None and not in_h5py:
        in_h5py = "h5py" in tb.tb_frame.f_code.co_filename
        tb = tb.tb_next
    if _WEDGED and in_h5py and isinstance(exc, (RuntimeError, OSError)):
        return
    _PREV_UNRAISABLE[0](unraisable)


def _quiet_excepthook(etype: Any, value: Any, tb: Any) -> None:
    """``sys.excepthook`` while a file is wedged: Cython prints the traceback of an exception
    in ``__dealloc__`` through it before the unraisable hook; see :func:`_quiet_unraisable`."""
    in_h5py, t = False, tb
    while t is not None and not in_h5py:
        in_h5py = "h5py" in t.tb_frame.f_code.co_filename
        t = t.tb_next
    if _WEDGED and in_h5py and isinstance(value, (RuntimeError, OSError)):
        return
    _PREV_UNRAISABLE[1](etype, value, tb)


_PREV_UNRAISABLE: list[Any] = []


def _install_quiet_unraisable() -> None:
    import sys

    if not _PREV_UNRAISABLE:
        _PREV_UNRAISABLE.extend([sys.unraisablehook, sys.excepthook])
        sys.unraisablehook = _quiet_unraisable
        sys.excepthook = _quiet_excepthook


def wedged_files() -> list[str]:
    """Names of the results files whose writes failed in this process (see ``_WEDGED``)."""
    out = []
    for h5 in _WEDGED:
        try:
            out.append(str(h5.filename))
        except Exception:  # noqa: BLE001 - a wedged handle may not even report its name
            out.append("?")
    return out


def close_wedged() -> int:
    """Try to close the wedged handles (e.g. after space was freed); returns how many are
    left wedged."""
    left = []
    for h5 in _WEDGED:
        try:
            h5.close()
        except Exception:  # noqa: BLE001 - HDF5 failing again: keep it wedged
            left.append(h5)
    _WEDGED[:] = left
    return len(left)


#: Free space below which a results file stops taking writes (see
#: :meth:`ResultsFile._reserve_space`) [bytes].
SPACE_RESERVE_BYTES = 256 * 1024


def _no_space(exc: BaseException) -> bool:
    text = str(exc)
    return (getattr(exc, "errno", None) in (_errno.ENOSPC, _errno.EDQUOT)
            or "errno = 28" in text or "No space left" in text or "Disk quota" in text)


def _reading(method: _F) -> _F:
    """Turn HDF5 failures inside a read (corrupt internals: flipped bytes, a missing object)
    into one-line :class:`StorageError`."""

    @functools.wraps(method)
    def wrapper(self: ResultsFile, *args: Any, **kw: Any) -> Any:
        try:
            return method(self, *args, **kw)
        except StorageError:
            raise
        except (OSError, RuntimeError, KeyError, ValueError, UnicodeDecodeError) as exc:
            if isinstance(exc, ValueError) and not _from_h5py(exc):
                raise
            raise self._err(f"corrupt results file, cannot read it ({_first_line(exc)})"
                            ) from None

    return wrapper  # type: ignore[return-value]


def _writing(method: _F) -> _F:
    """Turn a failed write into one-line :class:`StorageError`; the file is then wedged (no
    further access, see ``_WEDGED``): what was flushed before stays on disk."""

    @functools.wraps(method)
    def wrapper(self: ResultsFile, *args: Any, **kw: Any) -> Any:
        try:
            self._reserve_space()
            return method(self, *args, **kw)
        except StorageError:
            raise
        except (OSError, RuntimeError) as exc:
            self._wedge()
            if _no_space(exc):
                raise self._err("cannot write: no space left on device; what was written "
                                "before is kept (free space, then continue with --resume)"
                                ) from None
            raise self._err(f"cannot write ({_first_line(exc)}); what was written before is "
                            "kept (continue with --resume)") from None
        except KeyError as exc:
            raise self._err(f"corrupt results file, cannot write it ({_first_line(exc)})"
                            ) from None

    return wrapper  # type: ignore[return-value]


def _from_h5py(exc: BaseException) -> bool:
    """Whether an exception was raised inside h5py (not by our own argument checks)."""
    tb = exc.__traceback__
    while tb is not None:
        mod = tb.tb_frame.f_globals.get("__name__", "")
        if mod.startswith("h5py"):
            return True
        tb = tb.tb_next
    return False


# ---------------------------------------------------------------------------- value conversion


def _attr_value(key: str, value: Any) -> Any:
    """Convert a Python/numpy value to what is stored as an HDF5 attribute."""
    if isinstance(value, (bool, np.bool_)):
        return np.bool_(value)
    if isinstance(value, (int, np.integer)):
        return np.int64(value)
    if isinstance(value, (float, np.floating)):
        return np.float64(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value) if not isinstance(value, np.ndarray) else value
        if arr.dtype.kind in "OUS":
            items = arr.ravel().tolist()
            if arr.size == 0 or not all(isinstance(v, (str, bytes)) for v in items):
                raise TypeError(f"attribute {key!r}: only lists of numbers or of strings can be "
                                "stored")
            items = [v.decode("utf-8") if isinstance(v, bytes) else v for v in items]
            return np.array(items, dtype=_STR_DTYPE).reshape(arr.shape)
        if arr.dtype.kind == "b":
            return arr.astype(np.bool_)
        if arr.dtype.kind in "iu":
            return arr.astype(np.int64)
        if arr.dtype.kind == "f":
            return arr.astype(np.float64)
        raise TypeError(f"attribute {key!r}: unsupported array dtype {arr.dtype}")
    raise TypeError(f"attribute {key!r}: cannot store a {type(value).__name__} "
                    "(str, int, float, bool or lists of them)")


def _read_attr(value: Any) -> Any:
    """Inverse of :func:`_attr_value`: plain Python scalars, str lists, numeric ndarrays."""
    if isinstance(value, bytes):
        return value.decode("utf-8")
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "OSU":
            return [v.decode("utf-8") if isinstance(v, bytes) else str(v)
                    for v in value.ravel().tolist()]
        return value
    return value


def _is_text(value: Any) -> bool:
    """False for a str (or list of str) holding bytes that were not UTF-8 (h5py hands them
    over as surrogates: a corrupt file); True for anything else."""
    try:
        for v in value if isinstance(value, list) else (value,):
            if isinstance(v, str):
                v.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _check_numeric_dtype(dt: np.dtype, what: str) -> None:
    if dt.fields is not None:
        for name, (sub, *_rest) in dt.fields.items():
            if sub.base.kind not in "biuf":
                raise TypeError(f"{what}: field {name!r} of dtype {sub} cannot be stored "
                                "(numeric fields only)")
        return
    if dt.kind not in "biuf":
        raise TypeError(f"{what}: dtype {dt} cannot be stored (numbers, booleans or strings)")


def _dataset_value(what: str, array: Any) -> tuple[Any, bool]:
    """(value to store, is_string) for :meth:`ResultsFile.write_array`."""
    if isinstance(array, str):
        return array, True
    arr = np.asarray(array)
    if arr.dtype.kind in "OUS":
        items = arr.ravel().tolist()
        if not all(isinstance(v, (str, bytes)) for v in items):
            raise TypeError(f"{what}: object arrays cannot be stored (numbers or strings only)")
        items = [v.decode("utf-8") if isinstance(v, bytes) else v for v in items]
        return np.array(items, dtype=_STR_DTYPE).reshape(arr.shape), True
    _check_numeric_dtype(arr.dtype, what)
    return arr, False


# ---------------------------------------------------------------------------- the file object


#: Attributes written by :mod:`clearance.io.schema` (units, descriptions, code names): they
#: describe the file for other tools (``h5dump -A``) and are left out of :meth:`read_attrs`,
#: so readers of this package see exactly the attributes their writers set.
SCHEMA_ATTRS = frozenset({"units", "description", "field_names", "field_units",
                          "field_descriptions", "attribute_units", "maneuver_kind_names",
                          "wind_intensity_names", "fault_kind_names"})


def _describe_dataset(ds: Any, what: str) -> None:
    """Attach the schema's ``units`` and ``description`` (see :mod:`clearance.io.schema`)."""
    for k, v in dataset_attrs(what, ds.dtype).items():
        ds.attrs[k] = _attr_value(k, v)


class ResultsFile:
    """An open results file (from :func:`create_results` or :func:`open_results`).

    Group paths are ``"/"``-separated (``"validation/heldout"``; ``""`` or ``"/"`` is the
    root); groups are created as needed.  Use it as a context manager: leaving the block
    without :meth:`mark_complete` closes the file (an atomic one is then discarded; an
    incremental one stays on disk with status ``"running"``).

    Attributes
    ----------
    path : Path
        The file's (final) path.
    kind : str
        The root attribute ``kind``.
    """

    def __init__(self, h5: Any, path: Path, kind: str, *, temp_path: Path | None = None,
                 writable: bool = True, lock: ResultsLock | None = None) -> None:
        self._h5 = h5
        self.path = path
        self.kind = kind
        self._temp = temp_path
        self._writable = writable
        self._lock = lock

    def _wedge(self) -> None:
        """A write failed: keep the HDF5 handle out of reach (never closed, see ``_WEDGED``)
        and release our lock, so that a later ``--resume`` can take the file over."""
        if self._h5 is not None:
            _WEDGED.append(self._h5)
            _install_quiet_unraisable()
            self._h5 = None
        self._temp = None  # an atomic file's partial copy stays (it is of no use, but safe)
        self._release_lock()

    def _reserve_space(self) -> None:
        """Stop cleanly before the disk is full: with less than :data:`SPACE_RESERVE_BYTES`
        free beside the file, flush what is written (the reserve holds HDF5's metadata) and
        refuse the write.  HDF5 has no journal, so a write that runs into ENOSPC can leave
        metadata half-written and the file unreadable; stopping while a flush still fits keeps
        it whole and resumable."""
        if self._h5 is None or not self._writable:
            return
        try:
            free = shutil.disk_usage(self.path.parent).free
        except OSError:
            return
        if free >= SPACE_RESERVE_BYTES:
            return
        try:
            self._h5.flush()
        except (OSError, RuntimeError):
            pass
        self._wedge()
        raise self._err(f"cannot write: no space left on device (less than "
                        f"{SPACE_RESERVE_BYTES // 1024} KiB free, stopped before the disk was "
                        "full); what was written before is kept (free space, then continue "
                        "with --resume)")

    def _release_lock(self) -> None:
        if self._lock is not None:
            lock, self._lock = self._lock, None
            lock.release()

    # -- state ---------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._h5 is None

    @property
    @_reading
    def status(self) -> str:
        """``"running"`` or ``"complete"``."""
        try:
            return str(_read_attr(self._file().attrs["status"]))
        except KeyError:
            raise self._err("corrupt results file: the root attribute 'status' is missing"
                            ) from None

    def _file(self) -> Any:
        if self._h5 is None:
            raise StorageError(f"{self.path}: the results file is closed")
        return self._h5

    def _wfile(self) -> Any:
        f = self._file()
        if not self._writable:
            raise StorageError(f"{self.path}: opened read-only (use mode='a' to write)")
        return f

    def _err(self, msg: str) -> StorageError:
        return StorageError(f"{self.path}: {msg}")

    def _group(self, group_path: str, create: bool) -> Any:
        f = self._wfile() if create else self._file()
        g = _norm_group(group_path)
        if g == "/":
            return f
        if g in f:
            obj = f[g]
            if not isinstance(obj, h5py.Group):
                raise self._err(f"{g} is a dataset, not a group")
            return obj
        if not create:
            raise self._err(f"no group {g}")
        return f.require_group(g)

    # -- writing -------------------------------------------------------------------------

    @_writing
    def write_array(self, group_path: str, name: str, array: Any, *,
                    attrs: Mapping[str, Any] | None = None, replace: bool = False) -> None:
        """Store ``array`` (numbers, booleans, numeric structured rows, a str or str array) as
        dataset ``group_path/name``.

        Large numeric arrays are gzip-compressed (built into every HDF5).  An existing dataset
        of that name is an error unless ``replace=True``.
        """
        what = f"{_norm_group(group_path).rstrip('/')}/{name}"
        value, is_str = _dataset_value(what, array)
        g = self._group(group_path, create=True)
        if name in g:
            if not replace:
                raise self._err(f"dataset {what} exists already (replace=True to replace it)")
            del g[name]
        kw: dict[str, Any] = {}
        if not is_str and np.ndim(value) > 0 and np.size(value) >= _COMPRESS_MIN_ELEMENTS:
            kw = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
        if is_str:
            ds = g.create_dataset(name, data=value, dtype=_STR_DTYPE)
        else:
            ds = g.create_dataset(name, data=value, **kw)
        _describe_dataset(ds, what)
        for k, v in (attrs or {}).items():
            ds.attrs[k] = _attr_value(k, v)

    @_writing
    def write_text(self, group_path: str, name: str, text: str, *, replace: bool = False) -> None:
        """Store a (multi-line) UTF-8 string as a scalar string dataset (e.g. a config file)."""
        if not isinstance(text, str):
            raise TypeError(f"write_text needs a str, got {type(text).__name__}")
        self.write_array(group_path, name, text, replace=replace)

    @_writing
    def write_attrs(self, group_path: str, mapping: Mapping[str, Any]) -> None:
        """Set attributes of a group (created as needed) or of an existing dataset.

        Values: str, int, float, bool (numpy scalars too), lists/arrays of numbers or of
        strings.  The root attributes of :data:`RESERVED_ATTRS` are managed here and refused.
        """
        f = self._wfile()
        g = _norm_group(group_path)
        obj = f[g] if (g != "/" and g in f) else self._group(group_path, create=True)
        for k, v in mapping.items():
            if g == "/" and k in RESERVED_ATTRS:
                raise ValueError(f"root attribute {k!r} is managed by clearance.io.storage")
            obj.attrs[str(k)] = _attr_value(str(k), v)
        obj.attrs["attribute_units"] = attribute_units(g, obj.attrs.items())

    @_writing
    def append_rows(self, group_path: str, name: str, rows: Any) -> int:
        """Append rows to the resizable dataset ``group_path/name`` and flush the file.

        ``rows`` has shape (n, *row_shape) (numeric or numeric structured dtype); the first
        append creates the dataset with that row shape and dtype, later appends must match.
        Returns the number of rows after the append.  The data are on disk when this returns
        (HDF5 flush), so they survive a later crash of the writing process.
        """
        what = f"{_norm_group(group_path).rstrip('/')}/{name}"
        arr = np.asarray(rows)
        _check_numeric_dtype(arr.dtype, what)
        if arr.ndim == 0:
            raise ValueError(f"{what}: rows must have shape (n, ...), got a scalar")
        g = self._group(group_path, create=True)
        if name not in g:
            row_bytes = max(1, arr.dtype.itemsize * int(np.prod(arr.shape[1:], dtype=np.int64)))
            chunk_rows = int(max(1, min(65536, (64 * 1024) // row_bytes)))
            ds = g.create_dataset(name, shape=(0, *arr.shape[1:]), maxshape=(None, *arr.shape[1:]),
                                  dtype=arr.dtype, chunks=(chunk_rows, *arr.shape[1:]))
            _describe_dataset(ds, what)
        else:
            ds = g[name]
            if not isinstance(ds, h5py.Dataset) or ds.maxshape[0] is not None:
                raise self._err(f"{what} is not an appendable dataset")
            if ds.shape[1:] != arr.shape[1:]:
                raise self._err(f"{what}: rows of shape {arr.shape[1:]} do not match the stored "
                                f"rows {ds.shape[1:]}")
            if ds.dtype != arr.dtype:
                try:
                    arr = arr.astype(ds.dtype, casting="same_kind")
                except TypeError as exc:
                    raise self._err(f"{what}: rows of dtype {arr.dtype} do not match the "
                                    f"stored {ds.dtype}") from exc
        n0 = ds.shape[0]
        ds.resize(n0 + arr.shape[0], axis=0)
        ds[n0:] = arr
        self.flush()
        return int(ds.shape[0])

    @_writing
    def truncate_rows(self, group_path: str, name: str, n_rows: int) -> int:
        """Shrink the appendable dataset ``group_path/name`` to its first ``n_rows`` rows (no-op
        when it holds no more) and flush; returns the number of rows kept.

        Used when resuming: rows appended by a run that was killed before it recorded them as
        committed are dropped and computed again.
        """
        what = f"{_norm_group(group_path).rstrip('/')}/{name}"
        g = self._group(group_path, create=False)
        if name not in g:
            raise self._err(f"no dataset {what}")
        ds = g[name]
        if not isinstance(ds, h5py.Dataset) or ds.maxshape[0] is not None:
            raise self._err(f"{what} is not an appendable dataset")
        n = int(n_rows)
        if n < 0:
            raise ValueError("n_rows must be >= 0")
        if ds.shape[0] > n:
            self._wfile()
            ds.resize(n, axis=0)
            self.flush()
        return int(min(n, ds.shape[0]))

    @_writing
    def flush(self) -> None:
        """Write buffered data and metadata to disk."""
        self._file().flush()

    @_writing
    def mark_complete(self) -> None:
        """Finish the file: status ``"complete"``, flushed and closed (an atomic file is then
        renamed into place, replacing an older file at the target when ``overwrite`` was
        given).  No writes after this."""
        f = self._wfile()
        f.attrs["status"] = STATUS_COMPLETE
        f.attrs["completed_utc"] = _now_utc()
        f.flush()
        f.close()
        self._h5 = None
        if self._temp is not None:
            try:
                with open(self._temp, "rb+") as fh:
                    os.fsync(fh.fileno())
                os.replace(self._temp, self.path)
            except OSError as exc:
                self._release_lock()
                raise self._err(f"cannot move the finished file into place: {exc.strerror}"
                                ) from None
            self._temp = None
        self._release_lock()

    def close(self) -> None:
        """Close (and release the lock); an atomic file that was not marked complete is
        discarded.  A file whose last write failed was wedged already: nothing to close."""
        try:
            if self._h5 is not None:
                try:
                    self._h5.close()
                except (OSError, RuntimeError) as exc:
                    if self._writable:  # its metadata could not be written: wedged
                        self._wedge()
                        raise self._err(f"cannot close: {_first_line(exc)}"
                                        + ("; what was written before is kept (free space, "
                                           "then continue with --resume)"
                                           if _no_space(exc) else "")) from None
                finally:
                    self._h5 = None
            if self._temp is not None:
                try:
                    self._temp.unlink()
                except FileNotFoundError:
                    pass
                self._temp = None
        finally:
            self._release_lock()

    def __enter__(self) -> ResultsFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading -------------------------------------------------------------------------

    @_reading
    def has(self, path: str) -> bool:
        """Whether a group or dataset exists at ``path``."""
        p = _norm_group(path)
        return p == "/" or p in self._file()

    def _dataset(self, group_path: str, name: str) -> tuple[str, Any]:
        """(path, the HDF5 object at ``group_path/name``), or a StorageError naming it."""
        p = f"{_norm_group(group_path).rstrip('/')}/{name}"
        try:
            return p, self._file()[p]
        except KeyError:
            raise self._err(f"no dataset {p}") from None

    @_reading
    def read_array(self, group_path: str, name: str) -> Any:
        """The dataset ``group_path/name``: an ndarray, or str / list of str for strings."""
        p, ds = self._dataset(group_path, name)
        if not isinstance(ds, h5py.Dataset):
            raise self._err(f"{p} is a group, not a dataset")
        try:
            if h5py.check_string_dtype(ds.dtype) is not None:
                val = ds.asstr()[()]
                return val if isinstance(val, str) else np.asarray(val, dtype=object).tolist()
            return ds[()]
        except (OSError, UnicodeDecodeError) as exc:
            raise self._err(f"cannot read {p} (corrupt file?): {_first_line(exc)}") from None

    @_reading
    def read_into(self, group_path: str, name: str, out: np.ndarray) -> None:
        """Read the numeric dataset ``group_path/name`` into the preallocated array ``out``
        (same shape; converted to its dtype), without an intermediate copy: a large dataset
        (a residual library) is read straight into the buffer that keeps it."""
        p, ds = self._dataset(group_path, name)
        if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "biuf":
            raise self._err(f"{p} is not a numeric dataset")
        if tuple(ds.shape) != tuple(out.shape):
            raise self._err(f"{p} holds shape {tuple(ds.shape)}, expected {tuple(out.shape)}")
        if out.size == 0:
            return
        try:
            ds.read_direct(out)
        except OSError as exc:
            raise self._err(f"cannot read {p} (corrupt file?): {_first_line(exc)}") from None

    @_reading
    def read_attrs(self, group_path: str = "/") -> dict[str, Any]:
        """Attributes of a group or dataset as plain Python values (numeric lists as arrays)."""
        f = self._file()
        p = _norm_group(group_path)
        try:
            obj = f[p]
        except KeyError:
            raise self._err(f"no group or dataset {p}") from None
        out = {}
        for k, v in obj.attrs.items():
            if k in SCHEMA_ATTRS:
                continue
            out[k] = _read_attr(v)
            if not _is_text(out[k]):
                raise self._err(f"attribute {k!r} of {p} is not valid UTF-8 text (corrupt "
                                "file?)")
        return out

    @_reading
    def list(self, group_path: str = "/") -> list[str]:
        """Names of the members of a group."""
        return sorted(self._group(group_path, create=False).keys())


def _signal_safe(cls: type) -> type:
    """Every HDF5 operation of ``cls`` runs with SIGINT / SIGTERM deferred to its end
    (:mod:`clearance.interrupts`): h5py's compiled locks turn an interrupt inside them into a
    SystemError and may leave a half-written record; the interrupt arrives right after."""
    import functools

    def wrap(fn):
        @functools.wraps(fn)
        def safe(*args, **kwargs):
            with deferred_signals():
                return fn(*args, **kwargs)
        return safe

    for name in ("write_array", "write_text", "write_attrs", "append_rows", "truncate_rows",
                 "flush", "mark_complete", "close", "has", "read_array", "read_attrs", "list",
                 "__exit__"):
        setattr(cls, name, wrap(getattr(cls, name)))
    return cls


_signal_safe(ResultsFile)

# ---------------------------------------------------------------------------- create / open


def _write_header(h5: Any, kind: str, version: str) -> None:
    h5.attrs["format"] = FORMAT
    h5.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
    h5.attrs["package_version"] = version
    h5.attrs["created_utc"] = _now_utc()
    h5.attrs["kind"] = kind
    h5.attrs["status"] = STATUS_RUNNING


@deferred_signals()
def create_results(path: str | Path, kind: str, *, overwrite: bool = False,
                   attrs: Mapping[str, Any] | None = None,
                   incremental: bool = False) -> ResultsFile:
    """Create a results file of the given ``kind`` (status ``"running"``).

    Parameters
    ----------
    path
        Target file; its directory is created if needed.
    kind
        What the file holds (``"lpv-fit"``, ``"campaign"``, ...).
    overwrite
        Replace an existing file.  Without it an existing file is a :class:`StorageError`
        (the CLI's ``--overwrite``).
    attrs
        Extra root attributes (see :meth:`ResultsFile.write_attrs`).
    incremental
        False (default): written under a temporary name, renamed by ``mark_complete``.
        True: written in place, appended rows are durable; see the module docstring.
    """
    _require_h5py()
    if not isinstance(kind, str) or not kind:
        raise ValueError("kind must be a non-empty string")
    path = Path(path)
    if path.exists() and path.is_dir():
        raise StorageError(f"{path}: is a directory")
    if path.exists() and not overwrite:
        raise StorageError(f"{path}: exists already; pass --overwrite (overwrite=True) to "
                           "replace it")
    # our lock before anything is written or truncated (a live writer's file is never touched)
    lock = ResultsLock(path).acquire()
    try:
        if path.exists() and not overwrite:  # created meanwhile by a writer that is now done
            raise StorageError(f"{path}: exists already; pass --overwrite (overwrite=True) to "
                               "replace it")
        temp = None if incremental else path.with_name(f".{path.name}.{os.getpid()}.partial")
        target = path if incremental else temp
        try:
            h5 = h5py.File(target, "w")
        except OSError as exc:
            raise StorageError(f"{path}: cannot create: {_first_line(exc)}") from None
    except BaseException:
        lock.release()
        raise
    from clearance._version import __version__

    rf = ResultsFile(h5, path, kind, temp_path=temp, writable=True, lock=lock)
    try:  # an interrupt before the header is whole removes the file (never a foreign file)
        try:
            _write_header(h5, kind, __version__)
        except (OSError, RuntimeError) as exc:
            rf._wedge()
            raise StorageError(f"{path}: cannot write: {_first_line(exc)}") from None
        if attrs:
            rf.write_attrs("/", attrs)
        rf.flush()
    except BaseException:
        wedged = rf.closed
        try:
            rf.close()
        finally:
            if incremental and not wedged:
                path.unlink(missing_ok=True)
            rf._release_lock()
        raise
    return rf


@deferred_signals()
def open_results(path: str | Path, mode: str = "r", *, kind: str | Iterable[str] | None = None,
                 allow_incomplete: bool = False) -> ResultsFile:
    """Open an existing results file, checking that it is ours and readable.

    Parameters
    ----------
    mode
        ``"r"`` (read) or ``"a"`` (read and write, e.g. to resume a campaign).
    kind
        Expected kind(s); another kind is a :class:`StorageError`.
    allow_incomplete
        Accept a file with status ``"running"`` (a run that did not finish).

    Raises
    ------
    StorageError
        Missing file, not HDF5, truncated or corrupt, not a clearance results file, another
        schema version, another kind, incomplete; the message names the file.
    """
    _require_h5py()
    if mode not in ("r", "a"):
        raise ValueError(f"mode must be 'r' or 'a', got {mode!r}")
    path = Path(path)
    if not path.exists():
        raise StorageError(f"{path}: no such results file")
    if path.is_dir():
        raise StorageError(f"{path}: is a directory, not a results file")
    lock = ResultsLock(path).acquire() if mode == "a" else None
    try:
        return _open_checked(path, mode, kind, allow_incomplete, lock)
    except BaseException:
        if lock is not None:
            lock.release()
        raise


def _open_checked(path: Path, mode: str, kind: str | Iterable[str] | None,
                  allow_incomplete: bool, lock: ResultsLock | None) -> ResultsFile:
    try:
        h5 = h5py.File(path, "r" if mode == "r" else "r+")
    except OSError as exc:
        try:
            is_h5 = h5py.is_hdf5(path)
        except OSError:
            is_h5 = False
        if not is_h5:
            raise StorageError(f"{path}: not an HDF5 file (corrupt, or not a results file)"
                               ) from None
        raise StorageError(f"{path}: cannot be opened, truncated or corrupt HDF5 file "
                           f"({_first_line(exc)})") from None
    try:
        try:
            a = {k: _read_attr(v) for k, v in h5.attrs.items()}
        except (OSError, KeyError, RuntimeError, ValueError) as exc:
            raise StorageError(f"{path}: corrupt HDF5 file, its attributes cannot be read "
                               f"({_first_line(exc)})") from None
        if a.get("format") != FORMAT:
            raise StorageError(f"{path}: not a clearance results file (no format = "
                               f"{FORMAT!r} attribute)")
        ver = a.get("schema_version")
        if ver != SCHEMA_VERSION:
            raise StorageError(f"{path}: schema version {ver!r}, this clearance "
                               f"({_pkg_version()}) reads version {SCHEMA_VERSION}")
        fkind = a.get("kind")
        if kind is not None:
            kinds = (kind,) if isinstance(kind, str) else tuple(kind)
            if fkind not in kinds:
                want = " or ".join(repr(k) for k in kinds)
                raise StorageError(f"{path}: holds {fkind!r} results, expected {want}")
        status = a.get("status")
        if status not in (STATUS_COMPLETE, STATUS_RUNNING):
            raise StorageError(f"{path}: corrupt results file: root attribute 'status' is "
                               f"{status!r}, expected {STATUS_RUNNING!r} or {STATUS_COMPLETE!r}")
        if status != STATUS_COMPLETE and not allow_incomplete:
            raise StorageError(f"{path}: incomplete results (status {status!r}: the run that "
                               "wrote it did not finish)")
    except BaseException:
        try:
            h5.close()
        except (OSError, RuntimeError):
            pass
        raise
    return ResultsFile(h5, path, str(fkind), writable=(mode == "a"), lock=lock)


def _pkg_version() -> str:
    from clearance._version import __version__

    return __version__
