"""``clearance verify``: passes on an untouched campaign file, fails with a one-line reason (exit
1) on a file whose evaluations, worst cases, bounds or configuration texts were altered."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.campaign import load_campaign, run_campaign
from clearance.cli import main
from clearance.verify import verify_results
from tests.test_campaign import tiny

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    d = tmp_path_factory.mktemp("verify")
    out = d / "tiny.h5"
    run_campaign(load_campaign(tiny(d)), out, quiet=True, stream=open(os.devnull, "w"))
    return out


def _tampered(src: Path, dst: Path, edit) -> Path:
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


def _edit_row(group: str, field: str, delta: float, best: bool = False):
    def edit(f):
        ds = f[f"{group}/evaluations"]
        n = int(f[group].attrs["n_committed"])
        rows = ds[:n]
        i = int(f[group].attrs["best_index"]) if best else int(
            np.flatnonzero((rows["simulated"] == 1)
                           & (np.arange(n) != int(f[group].attrs["best_index"])))[0])
        r = ds[i]
        r[field] = r[field] + delta
        ds[i] = r
    return edit


def test_untouched_file_verifies(finished, capsys):
    out = verify_results(finished, sample=8, seed=3)
    assert out["ok"], out["first_mismatch"]
    assert out["resimulated"] >= 3 + 3 * 8  # every worst case and the samples
    names = [c["check"] for c in out["checks"]]
    assert "config hashes" in names and "J_f/worst" in names and "results" in names
    assert main(["verify", str(finished), "--sample", "4", "--seed", "1"]) == 0
    assert "VERIFIED" in capsys.readouterr().out


@pytest.mark.parametrize("what,edit,reason", [
    ("an evaluation", _edit_row("stages/J_f/de", "value", 1e-6), "re-simulates to"),
    ("a per-seed value", _edit_row("stages/J_d/de", "seed_values", 1e-9), "re-simulates to"),
    ("the best evaluation", _edit_row("stages/J_f/mc", "value", 0.5, best=True),
     "is not the most critical stored evaluation"),
    ("the worst case", lambda f: f["stages/J_f/worst"].attrs.__setitem__(
        "value", f["stages/J_f/worst"].attrs["value"] + 1e-3), "re-simulates to"),
    ("a worst case's x", lambda f: f["stages/J_d/worst"].attrs.__setitem__(
        "x", f["stages/J_d/worst"].attrs["x"] * (1 + 1e-9)), "is not row"),
    ("a criterion value", lambda f: f["stages/theta_det/liquid-1.5"].attrs.__setitem__(
        "value", 0.01), "are not those of the stored evaluations"),
    ("J_th", lambda f: f["results"].attrs.__setitem__("threshold", 0.5), "J_th"),
    ("the campaign text", lambda f: f.attrs.__setitem__(
        "campaign_toml", f.attrs["campaign_toml"].replace("population = 8", "population = 9")),
     "campaign_toml does not match its stored SHA-256"),
    ("the FDD text", lambda f: f.attrs.__setitem__(
        "fdd_toml", f.attrs["fdd_toml"] + "\n# edited\n"), "fdd_toml does not match"),
    ("a stage's row count", lambda f: f["stages/J_f/mc"].attrs.__setitem__("n_committed", 20),
     "budget gives 24"),
])
def test_tampered_file_fails_with_one_line(finished, tmp_path, capsys, what, edit, reason):
    bad = _tampered(finished, tmp_path / "bad.h5", edit)
    out = verify_results(bad, sample=10000, seed=0)
    assert not out["ok"], what
    assert reason in out["first_mismatch"], (what, out["first_mismatch"])
    code = main(["verify", str(bad), "--sample", "10000", "--seed", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err[-1].startswith("clearance: verify: ") and reason in err[-1]


def test_verify_errors_exit_2(tmp_path, capsys):
    assert main(["verify", str(tmp_path / "missing.h5")]) == 2
    assert "no such results file" in capsys.readouterr().err


@pytest.mark.parametrize("which,field", [("J_f", "max_theta"), ("J_d", "max_theta_window"),
                                         ("theta_det/liquid-1.5", "normalized_detection_time")])
def test_exported_worst_case_replays_with_the_plain_command(finished, tmp_path, capsys,
                                                            monkeypatch, which, field):
    """export-scenario writes the scenario with its FDD and plant files beside it, named in
    [files]: the plain `clearance simulate wc.toml`, run from another directory, gives the
    stored value bit for bit."""
    d = tmp_path / "out"
    assert main(["export-scenario", str(finished), which, "-o", str(d / "wc.toml")]) == 0
    text = capsys.readouterr().out
    assert "replay with: clearance simulate" in text and "--fdd" not in text
    assert (d / "wc.fdd.toml").exists() and (d / "wc.plant" / "plant.toml").exists()
    body = (d / "wc.toml").read_text(encoding="utf-8")
    assert "[files]" in body and 'fdd = "wc.fdd.toml"' in body
    assert "# replay with: clearance simulate wc.toml" in body
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "out/wc.toml", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)[field]
    with h5py.File(finished, "r") as f:
        assert got == float(f[f"stages/{which}/worst"].attrs["value"])
    # a flag still overrides the scenario's files: the shipped FDD gives another threshold
    assert main(["simulate", "out/wc.toml", "--json", "--fdd", str(ROOT / "configs" / "fdd.toml"),
                 "--plant", str(ROOT / "configs" / "plant.toml")]) == 0
    assert json.loads(capsys.readouterr().out)["threshold"] == 0.7


def test_scenario_files_table_is_checked(tmp_path, capsys):
    src = (ROOT / "configs" / "scenarios" / "liquid-0p5hz.toml").read_text(encoding="utf-8")
    bad = tmp_path / "s.toml"
    bad.write_text(src + '\n[files]\nfdd = "missing.fdd.toml"\nplnt = "x"\n', encoding="utf-8")
    assert main(["simulate", str(bad)]) == 2
    assert "[files.plnt]" in capsys.readouterr().err
    bad.write_text(src + '\n[files]\nfdd = "missing.fdd.toml"\n', encoding="utf-8")
    assert main(["simulate", str(bad)]) == 2
    assert "missing.fdd.toml" in capsys.readouterr().err
