"""Issue: a false-alarm clearance that holds -- the campaign side: gust classes, noise
quantiles, per-run statistics, the cleared domain in exported FDD files, replays."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from clearance.campaign import inspect_results, load_campaign, run_campaign
from clearance.config import tomllib
from clearance.fdd.params import fdd_to_toml, load_fdd
from tests.test_campaign import _cli, tiny

GUST = ('wind = "moderate"\ngust = { length_m = [9.0, 107.0], onset_s = [0.5, 2.5], '
        'vertical = [-1.0, 1.0], longitudinal = [-1.0, 1.0] }\nnoise_check = 40\n')


def _gusty(tmp_path: Path, name: str = "gusty.toml") -> Path:
    p = tiny(tmp_path, name)
    p.write_text(p.read_text().replace('wind = "moderate"\n', GUST), encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def gusty(tmp_path_factory):
    d = tmp_path_factory.mktemp("gusty")
    camp = _gusty(d)
    out = d / "gusty.h5"
    info = run_campaign(load_campaign(camp), out, quiet=True, stream=open(os.devnull, "w"))
    return camp, out, info


def test_gust_class_is_searched_and_the_worst_gust_replays(gusty, tmp_path, capsys):
    camp, out, info = gusty
    c = load_campaign(camp)
    names = c.criteria[0].criterion.space.names
    for v in ("wind.seed", "gust.length_m", "gust.onset_s", "gust.vertical",
              "gust.longitudinal"):
        assert v in names
    wc = tmp_path / "wc.toml"
    code, _, err = _cli(["export-scenario", out, "J_f", "-o", wc], capsys)
    assert code == 0, err
    doc = tomllib.loads(wc.read_text())
    assert doc["wind"]["kind"] in ("gust", "dryden+gust") and "length_m" in doc["wind"]
    code, text, err = _cli(["simulate", wc, "--json", "--backend", "numpy"], capsys)
    assert code == 0, err
    assert json.loads(text)["max_theta"] == pytest.approx(info["J_f"], rel=1e-9)


def test_results_state_the_quantile_the_run_statistics_and_the_noise_check(gusty):
    _, out, _ = gusty
    d = inspect_results(out)
    jf = d["criteria"]["J_f"]
    # the searches' statistic; no re-evaluation, so no separate statistic of the bound
    assert jf["noise"] == {"seeds": 2, "quantile": 0.5, "confidence": 0.7, "rank": 1,
                           "bound_seeds": None, "bound_quantile": None, "bound_rank": None,
                           "bound_fresh_wind": None}
    st = jf["run_statistics"]
    assert st["runs"] == 16 * 2 and st["threshold"] == pytest.approx(d["threshold"])
    lo, hi = st["beyond_threshold"]["ci95"]
    assert 0.0 <= lo <= hi <= 1.0
    nc = jf["noise_check"]
    assert nc["draws"] == 40 and nc["expected_at_most"] == pytest.approx(0.5)
    assert nc["consistent"] == (nc["beyond_bound"]["ci95"][0] <= 0.5)


@pytest.mark.parametrize("old,new,key", [
    ("noise_quantile = 0.5", "noise_quantile = 1.0", "campaign.noise_quantile"),
    ("noise_quantile = 0.5", "noise_quantile = 0.0", "campaign.noise_quantile"),
    ("noise_confidence = 0.7", "noise_confidence = 0.99", "campaign.noise_seeds"),
    ("onset_s = [0.5, 2.5]", "onset_s = [0.5, 3.5]", "false_alarm.gust.onset_s"),
    ("length_m = [9.0, 107.0]", "length_m = [5.0, 107.0]", "false_alarm.gust.length_m"),
    ("vertical = [-1.0, 1.0]", "vertical = [-2.0, 1.0]", "false_alarm.gust.vertical"),
])
def test_bad_noise_and_gust_keys_are_one_line_exit_2(tmp_path, capsys, old, new, key):
    p = _gusty(tmp_path)
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new), encoding="utf-8")
    code, _, err = _cli(["run", p, "-o", tmp_path / "x.h5", "--quiet"], capsys)
    assert code == 2 and key in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.h5").exists()


def test_exported_fdd_carries_the_cleared_domain(gusty, tmp_path, capsys):
    camp, out, info = gusty
    fdd = tmp_path / "cleared.toml"
    code, _, err = _cli(["export-fdd", out, "-o", fdd], capsys)
    assert code == 0, err
    doc = tomllib.loads(fdd.read_text())
    cl = doc["cleared"]
    assert cl["campaign"] == "tiny" and len(cl["results_sha256"]) == 64
    assert cl["vcas_kt"] == [250.0, 340.0] and cl["wind"] == "moderate"
    assert cl["maneuvers"] == ["level", "pitch_doublet"] and "gust" in cl
    assert cl["J_f"] == pytest.approx(info["J_f"]) and cl["noise_quantile"] == 0.5
    assert doc["fdd"]["threshold"] == pytest.approx(info["threshold"])
    assert {f["kind"] for f in cl["faults"]} == {"liquid", "solid"}
    inside = tmp_path / "in.toml"
    inside.write_text("[flight]\nvcas_kt = 300.0\naltitude_ft = 30000.0\nmass_kg = 120000.0\n"
                      "xcg_frac_mac = 0.25\n[run]\nduration_s = 2.0\n", encoding="utf-8")
    outside = tmp_path / "out.toml"
    outside.write_text(inside.read_text().replace("300.0", "200.0").replace("30000.0",
                                                                             "10000.0"))
    code, text, err = _cli(["simulate", inside, outside, "--fdd", fdd, "--json"], capsys)
    assert code == 0
    lines = [json.loads(x) for x in text.strip().splitlines()]
    assert [x["in_cleared_domain"] for x in lines] == [True, False]
    assert "outside the domain" in err and "out.toml" in err and "in.toml" not in err
    bare = tmp_path / "bare.toml"  # an FDD file without a [cleared] record
    bare.write_text(fdd_to_toml(load_fdd(fdd)), encoding="utf-8")
    code, text, _ = _cli(["simulate", inside, "--json", "--fdd", bare], capsys)
    assert json.loads(text)["in_cleared_domain"] is None


def test_band_fault_below_a_req_is_outside_the_cleared_domain(tmp_path, capsys):
    """The shipped design's record carries each band case's A_req(f): a solid OFC at 1.8 Hz is
    cleared from A_req(1.8 Hz) (about 1.58 mm), so 1.2 mm there is outside, 2 mm inside, and
    1.2 mm at 0.4 Hz (A_req = 1 mm) inside.  (At exactly 1.5 Hz the Table 1 case, 1 mm and
    more, is part of the class too.)"""
    from clearance.campaign.cleared import in_cleared_domain
    from clearance.fdd.params import load_cleared
    from clearance.simulation.plant import load_plant
    from clearance.simulation.scenario import parse_scenario

    cl = load_cleared()
    band = [c for c in cl["faults"] if c["kind"] == "solid" and c.get("a_req_hz")]
    assert band and band[0]["frequency_hz"] == [0.15625, 10.0]
    env = load_plant().envelope

    def scen(a_mm, f_hz):
        return parse_scenario({
            "flight": {"vcas_kt": 280.0, "altitude_ft": 30000.0, "mass_kg": 120000.0,
                       "xcg_frac_mac": 0.25},
            "fault": {"kind": "solid", "amplitude_mm": a_mm, "frequency_hz": f_hz,
                      "onset_s": 2.0}, "run": {"duration_s": 6.0}})

    assert [in_cleared_domain(cl, scen(a, f), env)[0] for a, f in
            ((1.2, 1.8), (2.0, 1.8), (1.2, 0.4))] == [False, True, True]
    why = in_cleared_domain(cl, scen(1.2, 1.8), env)[1]
    assert any("outside the cleared fault class" in w for w in why)
