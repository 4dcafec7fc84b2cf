"""HDF5 results files (DESIGN.md §8): plain datasets and attributes, readable with h5py alone.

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

Everything else (groups, datasets, attributes) is the writer's (e.g. :mod:`clearance.lpv_fit`).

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
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from clearance.errors import StorageError
from clearance.interrupts import deferred_signals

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
    "create_results",
    "open_results",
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


# ---------------------------------------------------------------------------- value conversion


def _is_str_seq(values: list[Any]) -> bool:
    return len(values) > 0 and all(isinstance(v, str) for v in values)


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
                 writable: bool = True) -> None:
        self._h5 = h5
        self.path = path
        self.kind = kind
        self._temp = temp_path
        self._writable = writable

    # -- state ---------------------------------------------------------------------------

    @property
    def closed(self) -> bool:
        return self._h5 is None

    @property
    def status(self) -> str:
        """``"running"`` or ``"complete"``."""
        return str(_read_attr(self._file().attrs["status"]))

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
        for k, v in (attrs or {}).items():
            ds.attrs[k] = _attr_value(k, v)

    def write_text(self, group_path: str, name: str, text: str, *, replace: bool = False) -> None:
        """Store a (multi-line) UTF-8 string as a scalar string dataset (e.g. a config file)."""
        if not isinstance(text, str):
            raise TypeError(f"write_text needs a str, got {type(text).__name__}")
        self.write_array(group_path, name, text, replace=replace)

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

    def flush(self) -> None:
        """Write buffered data and metadata to disk."""
        self._file().flush()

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
                raise self._err(f"cannot move the finished file into place: {exc.strerror}"
                                ) from None
            self._temp = None

    def close(self) -> None:
        """Close; an atomic file that was not marked complete is discarded."""
        if self._h5 is not None:
            try:
                self._h5.close()
            finally:
                self._h5 = None
        if self._temp is not None:
            try:
                self._temp.unlink()
            except FileNotFoundError:
                pass
            self._temp = None

    def __enter__(self) -> ResultsFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading -------------------------------------------------------------------------

    def has(self, path: str) -> bool:
        """Whether a group or dataset exists at ``path``."""
        p = _norm_group(path)
        return p == "/" or p in self._file()

    def read_array(self, group_path: str, name: str) -> Any:
        """The dataset ``group_path/name``: an ndarray, or str / list of str for strings."""
        f = self._file()
        p = f"{_norm_group(group_path).rstrip('/')}/{name}"
        try:
            ds = f[p]
        except KeyError:
            raise self._err(f"no dataset {p}") from None
        if not isinstance(ds, h5py.Dataset):
            raise self._err(f"{p} is a group, not a dataset")
        try:
            if h5py.check_string_dtype(ds.dtype) is not None:
                val = ds.asstr()[()]
                return val if isinstance(val, str) else np.asarray(val, dtype=object).tolist()
            return ds[()]
        except OSError as exc:
            raise self._err(f"cannot read {p} (corrupt file?): {_first_line(exc)}") from None

    def read_attrs(self, group_path: str = "/") -> dict[str, Any]:
        """Attributes of a group or dataset as plain Python values (numeric lists as arrays)."""
        f = self._file()
        p = _norm_group(group_path)
        try:
            obj = f[p]
        except KeyError:
            raise self._err(f"no group or dataset {p}") from None
        return {k: _read_attr(v) for k, v in obj.attrs.items()}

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
    if path.exists() and not overwrite:
        raise StorageError(f"{path}: exists already; pass --overwrite (overwrite=True) to "
                           "replace it")
    if path.exists() and path.is_dir():
        raise StorageError(f"{path}: is a directory")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"{path}: cannot create its directory: {exc.strerror}") from None
    temp = None if incremental else path.with_name(f".{path.name}.{os.getpid()}.partial")
    target = path if incremental else temp
    try:
        h5 = h5py.File(target, "w")
    except OSError as exc:
        raise StorageError(f"{path}: cannot create: {_first_line(exc)}") from None
    from clearance import __version__

    rf = ResultsFile(h5, path, kind, temp_path=temp, writable=True)
    try:  # an interrupt before the header is whole removes the file (never a foreign file)
        _write_header(h5, kind, __version__)
        if attrs:
            rf.write_attrs("/", attrs)
        rf.flush()
    except BaseException:
        rf.close()
        if incremental:
            path.unlink(missing_ok=True)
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
        except (OSError, KeyError, RuntimeError) as exc:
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
        if status != STATUS_COMPLETE and not allow_incomplete:
            raise StorageError(f"{path}: incomplete results (status {status!r}: the run that "
                               "wrote it did not finish)")
    except BaseException:
        h5.close()
        raise
    return ResultsFile(h5, path, str(fkind), writable=(mode == "a"))


def _pkg_version() -> str:
    from clearance import __version__

    return __version__
