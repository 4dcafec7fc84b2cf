"""Shipped files without a checkout: ``clearance examples`` and the shipped-config lookup."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import clearance.config as C
from clearance.campaign import load_campaign
from clearance.cli import main
from clearance.examples import copy_examples, list_examples
from clearance.simulation.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_checkout_is_detected_and_used():
    assert C.CHECKOUT == ROOT
    assert C.shipped_dir("configs") == ROOT / "configs"
    assert C.default_config_path("fdd.toml") == ROOT / "configs" / "fdd.toml"
    with pytest.raises(ValueError):
        C.shipped_dir("secrets")


def test_installed_layout_reads_package_data(monkeypatch, tmp_path):
    """Without a checkout the lookup goes to clearance/data/ (what setup.py's hook fills)."""
    monkeypatch.setattr(C, "CHECKOUT", None)
    monkeypatch.setattr(C, "DATA_DIR", tmp_path)
    assert C.shipped_dir("campaigns") == tmp_path / "campaigns"
    monkeypatch.setattr(C, "CONFIG_DIR", C.shipped_dir("configs"))
    with pytest.raises(C.ConfigError, match="shipped config 'plant.toml' not found"):
        C.default_config_path("plant.toml")


def test_list_has_every_shipped_file():
    ex = list_examples()
    paths = {e["path"] for e in ex}
    want = {p.relative_to(ROOT).as_posix() for d in ("configs", "campaigns")
            for p in (ROOT / d).rglob("*.toml")}
    assert want <= paths
    kinds = {e["path"]: e["kind"] for e in ex}
    assert kinds["campaigns/quick.toml"] == "campaign"
    assert kinds["configs/scenarios/liquid-0p5hz.toml"] == "scenario"
    assert kinds["configs/fdd.toml"] == "config"
    assert all(e["description"] for e in ex if e["path"].endswith(".toml"))


def test_copy_keeps_campaign_paths_valid(tmp_path):
    written = copy_examples(tmp_path / "study")
    assert len(written) == len(list_examples())
    camp = load_campaign(tmp_path / "study" / "campaigns" / "quick.toml")
    assert camp.fdd_text == (ROOT / "configs" / "fdd-paper.toml").read_text(encoding="utf-8")
    load_scenario(tmp_path / "study" / "configs" / "scenarios" / "liquid-0p5hz.toml")
    # a second copy is a no-op; a user's edit is never overwritten silently
    assert copy_examples(tmp_path / "study") == []
    f = tmp_path / "study" / "configs" / "fdd.toml"
    f.write_text("# mine\n")
    with pytest.raises(C.ConfigError, match="exists and differs"):
        copy_examples(tmp_path / "study")
    assert f.read_text() == "# mine\n"
    assert copy_examples(tmp_path / "study", overwrite=True) == [f.resolve()]


def test_cli(tmp_path, capsys):
    assert main(["examples"]) == 0
    out = capsys.readouterr().out
    assert "campaigns/quick.toml" in out and "configs/scenarios/profile-stick.toml" in out
    assert main(["examples", "--json"]) == 0
    assert any(e["path"] == "configs/plant.toml" for e in json.loads(capsys.readouterr().out))
    (tmp_path / "file").write_text("x")
    assert main(["examples", "-o", str(tmp_path / "file")]) == 2
    assert "not a directory" in capsys.readouterr().err
