"""Helpers of the fault-injection suite: run the CLI and check the one-line error contract."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from clearance.cli import main

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
SCENARIO = CONFIGS / "scenarios" / "liquid-0p5hz.toml"


def cli(args, capsys) -> tuple[int, str, str]:
    """``clearance ARGS`` in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def assert_one_line(code: int, err: str, *needles: str) -> str:
    """Exit 2 and exactly one line ``clearance: error: ...`` on stderr (no traceback), which
    contains every needle; returns the line."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert "Traceback" not in err, err
    assert len(lines) == 1 and lines[0].startswith("clearance: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def copy_plant(dst: Path) -> Path:
    """A copy of the shipped plant files in ``dst``; returns the plant.toml path."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in ("plant.toml", "actuator.toml", "aircraft.toml", "envelope.toml",
                 "sensor.toml", "lpv.toml"):
        shutil.copy(CONFIGS / name, dst / name)
    return dst / "plant.toml"


def run_subprocess(args, *, cwd: Path | None = None, env: dict | None = None,
                   timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m clearance ARGS`` in a new process (output captured as text)."""
    e = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-m", "clearance", *map(str, args)],
                          capture_output=True, text=True, cwd=str(cwd or ROOT), env=e,
                          timeout=timeout)
