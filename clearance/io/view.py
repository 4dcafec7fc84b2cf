"""A results file seen from one of its groups (a tuning campaign's verification clearances).

A tuning campaign's file holds complete clearance trees below ``tuning/iterations/<it>/
verification`` and ``tuning/paper/verification`` (:mod:`clearance.io.layout`).  A
:class:`SubTree` is the file seen from such a group: every path is relative to it, so the
clearance stage machinery writes a complete clearance below it and the clearance readers read
it unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["SubTree"]


class SubTree:
    """An open results file seen from the group ``prefix``.

    Parameters
    ----------
    rf
        An open results file (:class:`clearance.io.storage.ResultsFile`).
    prefix
        The group (it need not exist yet).
    merged_root
        Reading: the root attributes (``read_attrs("/")``) are the file root's (campaign,
        plant and FDD texts, provenance) updated with the group's own (``stages``,
        ``criteria``, ``status``, the design's ``fdd_toml``); without the group, ``status`` is
        ``"missing"``.  Without it (writing), the root attributes are the group's own.
    """

    def __init__(self, rf: Any, prefix: str, *, merged_root: bool = False):
        self._rf = rf
        self.prefix = str(prefix).strip("/")
        self.merged_root = bool(merged_root)

    @property
    def path(self) -> Path:
        """The results file."""
        return self._rf.path

    @property
    def exists(self) -> bool:
        """Whether the group is in the file."""
        return bool(self._rf.has(self.prefix))

    def _g(self, group: str) -> str:
        g = str(group).strip("/")
        return f"{self.prefix}/{g}" if g else self.prefix

    def has(self, path: str) -> bool:
        """Whether ``path`` (relative to the group) exists."""
        return self._rf.has(self._g(path))

    def read_attrs(self, group: str = "/") -> dict[str, Any]:
        """Attributes of ``group`` (see ``merged_root`` for the root)."""
        if str(group).strip("/") or not self.merged_root:
            return self._rf.read_attrs(self._g(group))
        out = dict(self._rf.read_attrs("/"))
        out["status"] = "missing"
        if self.exists:
            out.update(self._rf.read_attrs(self.prefix))
        return out

    def read_array(self, group: str, name: str) -> Any:
        """A dataset below the group."""
        return self._rf.read_array(self._g(group), name)

    def list(self, group: str = "/") -> list[str]:
        """Members of a group below the group."""
        return self._rf.list(self._g(group))

    def write_attrs(self, group: str, mapping: Mapping[str, Any]) -> None:
        """Write attributes of a group below the group."""
        self._rf.write_attrs(self._g(group), mapping)

    def write_array(self, group: str, name: str, array: Any, **kw: Any) -> None:
        """Write a dataset below the group."""
        self._rf.write_array(self._g(group), name, array, **kw)

    def write_text(self, group: str, name: str, text: str, **kw: Any) -> None:
        """Write a text dataset below the group."""
        self._rf.write_text(self._g(group), name, text, **kw)

    def append_rows(self, group: str, name: str, rows: Any) -> int:
        """Append rows to a table below the group."""
        return self._rf.append_rows(self._g(group), name, rows)

    def truncate_rows(self, group: str, name: str, n_rows: int) -> int:
        """Truncate a table below the group."""
        return self._rf.truncate_rows(self._g(group), name, n_rows)

    def flush(self) -> None:
        """Flush the file."""
        self._rf.flush()
