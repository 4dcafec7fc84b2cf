"""Typed, validated configuration records (PyBaMM-style: units in key names).

A parameter record is an immutable :class:`typing.NamedTuple` whose field names carry
their units (``pressure_pa``, ``arm_m``, ``vcas_kt``).  NamedTuples of floats are also what
the compiled simulator kernel receives, so the same object travels from the TOML file to
the inner loop without conversion.

Each record class may declare a class attribute ``BOUNDS: dict[str, tuple[lo, hi]]``
(closed interval, ``None`` for an open side).  :func:`build_record` rejects unknown keys
(with a "did you mean ..." suggestion), missing keys, wrong types and values out of range,
naming the file and the dotted key.  :func:`record_to_toml` writes a record back, so that
load -> save -> load gives the same object.
"""

from __future__ import annotations

import difflib
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import tomli_w

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from clearance.errors import ConfigError, MissingKeyError, RangeError, UnknownKeyError

T = TypeVar("T")

_PACKAGE = Path(__file__).resolve().parent
#: Root of the source checkout the package runs from, or None for an installed wheel: the
#: folder above the package when it holds this project's ``pyproject.toml``.
CHECKOUT: Path | None = (
    _PACKAGE.parent if (_PACKAGE.parent / "pyproject.toml").is_file()
    and (_PACKAGE.parent / "configs").is_dir() else None
)
#: The shipped files inside an installed wheel (copied there by the build, see setup.py).
DATA_DIR = _PACKAGE / "data"


def shipped_dir(kind: str = "configs") -> Path:
    """Folder of the shipped ``configs`` or ``campaigns``.

    A source checkout's top-level folder (what the README's commands use, and what a
    developer edits), else the copy inside the installed package (``clearance/data/``),
    so an installed wheel finds its defaults without a checkout.
    """
    if kind not in ("configs", "campaigns"):
        raise ValueError(f"unknown shipped folder {kind!r}")
    if CHECKOUT is not None:
        return CHECKOUT / kind
    return DATA_DIR / kind


#: The shipped plant, FDD and scenario files (``configs/``).
CONFIG_DIR = shipped_dir("configs")


def default_config_path(name: str) -> Path:
    """Path of a shipped config file, e.g. ``default_config_path("actuator.toml")``.

    Looks in the checkout's ``configs/``, or in an installed package in its data copy
    (:func:`shipped_dir`).
    """
    p = CONFIG_DIR / name
    if p.exists():
        return p
    raise ConfigError(f"shipped config {name!r} not found in {CONFIG_DIR} (a broken "
                      f"installation: reinstall the package)")


def read_text(path: str | Path) -> str:
    """Read a UTF-8 text file, turning I/O and decoding errors into :class:`ConfigError`.

    Every configuration text the package reads (scenario, FDD, plant parts, campaign) goes
    through here, so that a missing file, a directory, an unreadable file or bytes that are
    not UTF-8 are one-line errors naming the file.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"file not found: {path}") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, expected a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}: not UTF-8 text (invalid byte 0x{data[exc.start]:02x} on "
                          f"line {line}), expected a UTF-8 encoded TOML file") from None


def loads_toml(text: str, source: str) -> dict[str, Any]:
    """Parse TOML text, turning syntax errors and absurd nesting into :class:`ConfigError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML (nested too deeply), expected tables and "
                          "flat arrays of values") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, turning I/O, encoding and syntax errors into :class:`ConfigError`."""
    return loads_toml(read_text(path), str(Path(path)))


def did_you_mean(word: str, choices: list[str] | tuple[str, ...]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or a list of the choices."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.5)
    if close:
        return f" (did you mean {close[0]!r}?)"
    return f" (expected one of: {', '.join(sorted(choices))})"


def check_keys(
    table: Mapping[str, Any],
    allowed: list[str] | tuple[str, ...],
    *,
    required: list[str] | tuple[str, ...] = (),
    source: str | None = None,
    prefix: str = "",
) -> None:
    """Reject unknown keys and report missing required ones (and a value that is no table)."""
    if not isinstance(table, Mapping):
        raise ConfigError(f"expected a table, got {table!r}"[:200], source=source,
                          key=prefix.rstrip(".") or None)
    for key in table:
        if key not in allowed:
            raise UnknownKeyError(
                f"unknown key {key!r}{did_you_mean(key, allowed)}",
                source=source,
                key=f"{prefix}{key}",
            )
    for key in required:
        if key not in table:
            raise MissingKeyError(
                f"missing required key {key!r}", source=source, key=f"{prefix}{key}"
            )


def check_number(
    value: Any,
    *,
    key: str,
    source: str | None = None,
    lo: float | None = None,
    hi: float | None = None,
    integer: bool = False,
) -> float:
    """Validate a scalar number (bool rejected) and its range; return it as float/int."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ConfigError(f"expected {kind}, got {value!r}", source=source, key=key)
    if integer and not isinstance(value, int):
        raise ConfigError(f"expected an integer, got {value!r}", source=source, key=key)
    if not math.isfinite(value):
        raise RangeError(f"expected a finite number, got {value!r}", source=source, key=key)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise RangeError(
            f"value {value!r} out of range, expected {lo_s} <= value <= {hi_s}",
            source=source,
            key=key,
        )
    return int(value) if integer else float(value)


def build_record(
    cls: type[T],
    table: Mapping[str, Any],
    *,
    source: str | None = None,
    prefix: str = "",
    defaults: Mapping[str, Any] | None = None,
) -> T:
    """Build a NamedTuple record from a TOML table, validating every key.

    Parameters
    ----------
    cls
        NamedTuple class; optional class attributes ``BOUNDS`` (field -> (lo, hi)),
        ``CHOICES`` (field -> tuple of allowed strings) and ``INTEGERS`` (set of fields).
    table
        The TOML table.
    source, prefix
        File name and dotted prefix used in error messages.
    defaults
        Values used for absent keys (fields that have a NamedTuple default are optional too).
    """
    fields = cls._fields  # type: ignore[attr-defined]
    field_defaults = dict(getattr(cls, "_field_defaults", {}))
    if defaults:
        field_defaults.update(defaults)
    bounds = getattr(cls, "BOUNDS", {})
    choices = getattr(cls, "CHOICES", {})
    integers = getattr(cls, "INTEGERS", frozenset())
    required = [f for f in fields if f not in field_defaults]
    check_keys(table, fields, required=required, source=source, prefix=prefix)
    values = {}
    for f in fields:
        v = table.get(f, field_defaults.get(f))
        key = f"{prefix}{f}"
        if f in choices:
            if not isinstance(v, str) or v not in choices[f]:
                raise ConfigError(
                    f"invalid value {v!r}{did_you_mean(str(v), choices[f])}",
                    source=source,
                    key=key,
                )
            values[f] = v
        elif isinstance(field_defaults.get(f), str) and f not in bounds:
            if not isinstance(v, str):
                raise ConfigError(f"expected a string, got {v!r}", source=source, key=key)
            values[f] = v
        else:
            lo, hi = bounds.get(f, (None, None))
            values[f] = check_number(
                v, key=key, source=source, lo=lo, hi=hi, integer=f in integers
            )
    return cls(**values)


def jsonable(v: Any) -> Any:
    """``v`` with numpy scalars and arrays as plain Python values and non-finite floats as
    None (a JSON-ready copy; dict keys as strings)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


def finite_or_none(v: Any) -> float | None:
    """``float(v)`` if it is a finite number, else None (attributes read back from files)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _plain(v: Any, key: str = "") -> Any:
    """``v`` with numpy scalars/arrays and tuples turned into TOML-serialisable values."""
    if isinstance(v, Mapping):
        return {str(k): _plain(x, f"{key}.{k}" if key else str(k)) for k, x in v.items()}
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ConfigError(f"cannot write the non-finite number {f!r} to TOML", key=key)
        return f
    if isinstance(v, np.ndarray):
        return [_plain(x, key) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_plain(x, key) for x in v]
    if isinstance(v, str):
        return v
    raise ConfigError(f"cannot write a {type(v).__name__} to TOML", key=key)


def dict_to_toml(tables: Mapping[str, Any], header: str = "") -> str:
    """Write ``{table: {key: value}}`` (any nesting) as TOML text with :mod:`tomli_w`.

    Floats keep full precision, numpy scalars and arrays are written as plain numbers and
    lists, keys that are not bare (``liquid-0.5``) are quoted and strings are escaped, so
    ``tomllib.loads(dict_to_toml(d)) == d`` for every such ``d``.  ``header`` becomes
    ``#`` comment lines on top (each line of it, so a newline cannot end the comment).
    NaN and infinities are rejected (:class:`ConfigError`): they are never valid inputs of
    the project's files.
    """
    body = tomli_w.dumps(_plain(tables))
    lines = [f"# {line}".rstrip() for line in header.splitlines()] if header else []
    if lines:
        return "\n".join(lines) + "\n\n" + body
    return body


def record_to_dict(rec: Any) -> dict[str, Any]:
    """NamedTuple -> plain dict (for TOML output and HDF5 attributes)."""
    return dict(rec._asdict())


def check_writable(paths: list[Path] | tuple[Path, ...], *, overwrite: bool) -> None:
    """Refuse output files that exist (unless ``overwrite``) or are directories, before
    anything is written (so that a command writing two files writes both or neither)."""
    for p in paths:
        p = Path(p)
        if p.is_dir():
            raise ConfigError(f"{p}: is a directory, expected a file name")
        if p.exists() and not overwrite:
            raise ConfigError(f"{p}: exists already; expected --overwrite to replace it")


def write_text_file(path: str | Path, text: str, *, overwrite: bool = False) -> Path:
    """Write a UTF-8 text file atomically (a temporary file beside it, then renamed), refusing
    an existing one unless ``overwrite``; I/O errors are one-line :class:`ConfigError`."""
    import os

    path = Path(path)
    check_writable([path], overwrite=overwrite)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(text, encoding="utf-8")
        if not overwrite and path.exists():  # appeared meanwhile: never replace it silently
            raise FileExistsError(17, "exists already", str(path))
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
