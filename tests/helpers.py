"""Helpers shared by the tests of the repository's scripts."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str) -> ModuleType:
    """The module of ``scripts/<name>.py`` (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def assert_banks_agree(batch, plant, fdd, res, tr, rule) -> None:
    """The numpy bank names ``res``'s (the kernel's) bin at its time on ``batch``'s first
    scenario, and ``scripts/identification_replay.py``'s :func:`replay_overlapping` of
    ``rule`` on the recording ``tr`` names the kernel's bins at the kernel's steps."""
    import numpy as np
    import pytest

    from clearance.fdd.dft import dft_grid_from_params
    from clearance.simulation.engine import simulate

    ref = simulate(batch, plant, fdd, backend="numpy")
    assert int(ref.id_bin[0]) == int(res.id_bin[0])
    assert ref.t_identify_s[0] == pytest.approx(res.t_identify_s[0], abs=1e-9)
    step, b = load_script("identification_replay").replay_overlapping(
        tr, dft_grid_from_params(fdd), rule)
    np.testing.assert_array_equal(b, tr["id_bin"])
    np.testing.assert_array_equal(step, tr["id_step"])
