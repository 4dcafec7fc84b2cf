"""The shipped example files (``clearance examples``): list them, or copy them for a new user.

The shipped files are the checkout's ``configs/`` (plant, FDD and baseline configs, example
scenarios in ``configs/scenarios/``) and ``campaigns/``, or their copy inside an installed
wheel (:func:`clearance.config.shipped_dir`).  Copying keeps the two folders side by side,
so the campaigns' relative paths (``fdd = "../configs/fdd-paper.toml"``) still resolve::

    clearance examples                 # what is shipped, one line each
    clearance examples -o my-study/    # my-study/configs/..., my-study/campaigns/...
    clearance simulate my-study/configs/scenarios/liquid-0p5hz.toml
    clearance run my-study/campaigns/quick.toml -o results/quick.h5
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from clearance.config import shipped_dir
from clearance.errors import ConfigError

__all__ = ["describe", "list_examples", "copy_examples"]

FOLDERS = ("configs", "campaigns")


def describe(path: Path) -> str:
    """The first comment line of a shipped file (its description), or ``""``."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return ""
    for line in lines:
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            return s.lstrip("#").strip()
        if path.suffix == ".csv":
            return f"CSV columns {s}"
        return ""
    return ""


def list_examples() -> list[dict[str, Any]]:
    """Every shipped file: ``{"path": "configs/scenarios/x.toml", "kind", "description",
    "source"}`` (``source`` the absolute path it is read from), sorted by path."""
    out = []
    for folder in FOLDERS:
        root = shipped_dir(folder)
        for p in sorted(root.rglob("*")):
            if not p.is_file() or p.suffix not in (".toml", ".csv") or "__pycache__" in p.parts:
                continue
            rel = Path(folder) / p.relative_to(root)
            kind = ("known cases" if rel.parts[:2] == ("campaigns", "known")
                    else "campaign" if folder == "campaigns"
                    else "scenario" if rel.parts[1:2] == ("scenarios",) else "config")
            out.append({"path": rel.as_posix(), "kind": kind, "description": describe(p),
                        "source": str(p)})
    return out


def copy_examples(dest: str | Path, *, overwrite: bool = False) -> list[Path]:
    """Copy the shipped ``configs/`` and ``campaigns/`` into ``dest`` (created if needed).

    A file that exists in ``dest`` with other contents is an error unless ``overwrite``
    (nothing is copied then); identical files are left as they are.

    Returns
    -------
    The files written (absolute paths).
    """
    dest = Path(dest)
    if dest.exists() and not dest.is_dir():
        raise ConfigError(f"{dest}: not a directory, expected a folder for the examples")
    plan = []
    for e in list_examples():
        src, tgt = Path(e["source"]), dest / e["path"]
        if tgt.exists():
            if tgt.is_file() and tgt.read_bytes() == src.read_bytes():
                continue
            if not overwrite:
                raise ConfigError(f"{tgt}: exists and differs from the shipped "
                                  f"{e['path']}, expected a new folder (or --overwrite)")
        plan.append((src, tgt))
    written = []
    try:
        for src, tgt in plan:
            tgt.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src, tgt)
            written.append(tgt.resolve())
    except OSError as exc:
        raise ConfigError(f"{dest}: cannot copy the examples ({exc.strerror or exc})") from None
    return written
