"""numpy's SIMD dispatch is pinned below AVX-512 (``clearance/__init__.py``): its float64
ufuncs' AVX-512 kernels differ from the AVX2 ones in the last bits, which a search amplifies
into another worst case, so the goldens hold on any x86-64 CPU only with the pin.  On a CPU
without AVX-512 the pin changes nothing and ``numpy_simd_pinned`` is True either way; on one
with it (the machine these tests were written on), each test below fails without the pin."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import clearance
from clearance.campaign import load_campaign, run_campaign

ROOT = Path(__file__).resolve().parents[1]


def _probe(code: str, **env: str | None) -> dict:
    e = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    e.update({k: v for k, v in env.items() if v is not None})
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True,
                         check=True, timeout=120)
    return json.loads(out.stdout.strip().splitlines()[-1])


PROBE = ("import json, os, clearance, numpy; "
         "print(json.dumps([os.environ.get('NPY_DISABLE_CPU_FEATURES'), "
         "clearance.numpy_simd_pinned()]))")


def test_the_suite_itself_runs_pinned():
    assert clearance.numpy_simd_pinned()


def test_import_clearance_first_pins_numpy():
    env, pinned = _probe(PROBE)
    assert env and "AVX512_ICL" in env
    assert pinned


def test_a_value_the_user_set_is_kept():
    env, _ = _probe(PROBE, NPY_DISABLE_CPU_FEATURES="AVX512_SPR")
    assert env == "AVX512_SPR"


def test_numpy_first_is_detected():
    """numpy imported before clearance: too late to pin, and said so (False on an AVX-512
    CPU; True where there is nothing to pin)."""
    code = ("import json, numpy\n"
            "from numpy._core import _multiarray_umath as mu\n"
            "wide = [t for t in mu.__cpu_dispatch__ if t == 'X86_V4' or '512' in t]\n"
            "has = any(mu.__cpu_features__.get(t, False) for t in wide)\n"
            "import clearance\n"
            "print(json.dumps([has, clearance.numpy_simd_pinned()]))")
    has_avx512, pinned = _probe(code)
    assert pinned is (not has_avx512)


def test_campaign_warns_and_records_when_not_pinned(tmp_path, monkeypatch, capsys):
    import h5py

    from tests.test_campaign import tiny

    monkeypatch.setattr("clearance.campaign.runner.numpy_simd_pinned", lambda: False)
    out = tmp_path / "tiny.h5"
    run_campaign(load_campaign(tiny(tmp_path)), out, quiet=True,
                 stream=open(os.devnull, "w"))
    assert "AVX-512" in capsys.readouterr().err
    with h5py.File(out, "r") as f:
        assert not bool(f.attrs["numpy_avx512_off"])
