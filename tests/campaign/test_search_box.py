"""A search with a box of its own (``bounds`` of a ``[search.NAME]`` table): it explores a
sub-class of its criterion's class (e.g. the J_f class without turbulence), every point it
stores lies inside that box, the other searches still cover the whole box, the file verifies,
and a bad table is one line naming the key (exit 2)."""

from __future__ import annotations

import json
import os
import shutil

import h5py
import numpy as np
import pytest

from clearance.campaign import format_summary, inspect_clearance, load_campaign, run_campaign
from clearance.cli import main
from clearance.results import open_results
from clearance.search.stage import check_stage
from clearance.verify import verify_results
from tests.test_campaign import tiny

SUB = ('\n[search.sub]\nmethod = "differential_evolution"\npopulation = 8\ngenerations = 2\n'
       'bounds = { "flight.vcas_kt" = [300, 310], "wind.intensity" = "none", '
       '"maneuver.kind" = "pitch_doublet" }\n')


def _sub_campaign(tmp_path, name="sub.toml", bounds=None):
    p = tiny(tmp_path, name=name, extra=SUB if bounds is None else SUB.replace(
        SUB[SUB.index("bounds"):-1], bounds))
    p.write_text(p.read_text().replace('searches = ["de", "grid", "mc"]',
                                       'searches = ["sub", "grid"]', 1))
    return p


def test_the_box_is_parsed_into_the_space_values(tmp_path):
    jf = load_campaign(_sub_campaign(tmp_path)).criterion("J_f")
    sp = jf.criterion.space
    sub = next(s for s in jf.searches if s.name == "sub")
    xl, xu = sub.box(sp)
    j = {n: i for i, n in enumerate(sp.names)}
    assert (xl[j["flight.vcas_kt"]], xu[j["flight.vcas_kt"]]) == (300.0, 310.0)
    assert xl[j["wind.intensity"]] == xu[j["wind.intensity"]] == 0.0  # "none"
    k = sp.variables[j["maneuver.kind"]].choices.index("pitch_doublet")
    assert xl[j["maneuver.kind"]] == xu[j["maneuver.kind"]] == k
    others = [i for n, i in j.items() if n not in ("flight.vcas_kt", "wind.intensity",
                                                      "maneuver.kind")]
    assert np.array_equal(xl[others], sp.xl[others]) and np.array_equal(xu[others],
                                                                         sp.xu[others])
    grid = next(s for s in jf.searches if s.name == "grid")
    assert all(np.array_equal(a, b) for a, b in zip(grid.box(sp), (sp.xl, sp.xu)))
    assert "bounds" not in sub.method_options


def test_a_search_with_its_own_box_stores_points_inside_it(tmp_path):
    p = _sub_campaign(tmp_path)
    out = tmp_path / "sub.h5"
    run_campaign(load_campaign(p), out, quiet=True, stream=open(os.devnull, "w"))
    with open_results(out) as res:
        for stage in ("sub", "sub.r2"):
            ev = res.evaluations("J_f", stage, include_unsimulated=True).array
            assert len(ev) > 0
            assert ((ev["flight_vcas_kt"] >= 300.0) & (ev["flight_vcas_kt"] <= 310.0)).all()
            assert (ev["wind_intensity"] == "none").all()
            assert (ev["maneuver_kind"] == "pitch_doublet").all()
        grid = res.evaluations("J_f", "grid", include_unsimulated=True).array
        assert {250.0, 340.0} <= set(grid["flight_vcas_kt"])  # the grid: the whole box
    assert main(["verify", str(out), "--sample", "4"]) == 0
    bad = tmp_path / "bad.h5"  # a point of the class, outside the search's box: refused
    shutil.copy(out, bad)
    j = load_campaign(p).criterion("J_f").criterion.space.names.index("wind.intensity")
    with h5py.File(bad, "r+") as f:
        ds = f["stages/J_f/sub.r2/evaluations"]
        r = ds[1]
        r["x"][j] = 1.0  # light turbulence: of the criterion's class, not of the box
        ds[1] = r
    v = verify_results(bad, sample=0, seed=0)
    why = "J_f/sub.r2: stage integrity: row 1 lies outside the search's own box"
    assert not v["ok"] and why in v["first_mismatch"], v["first_mismatch"]
    info = inspect_clearance(out)  # inspect names the box of each such stage
    stages = info["criteria"]["J_f"]["stages"]
    assert stages["sub"]["box"] == {"flight.vcas_kt": [300.0, 310.0],
                                    "wind.intensity": [0.0, 0.0], "maneuver.kind": [1.0, 1.0]}
    assert stages["grid"]["box"] is None
    assert "sub, sub.r2: searched a sub-class, the box with flight.vcas_kt in [300, 310]" in (
        format_summary(info))


def test_a_sampler_in_its_own_box_is_judged_against_that_box(tmp_path):
    """Stage integrity compares a Monte Carlo sample's share of points outside the envelope
    with a uniform sample of the box it drew from: the slow, low corner of the J_f box lies
    inside the envelope (the whole box: 46 % outside), and its sample is complete."""
    p = tiny(tmp_path, name="low.toml", extra=(
        '\n[search.low]\nmethod = "montecarlo"\nsampler = "sobol"\nsamples = 64\nbatch = 32\n'
        'bounds = { "flight.vcas_kt" = [250, 260], "flight.altitude_ft" = [25000, 27000] }\n'))
    p.write_text(p.read_text().replace('searches = ["de", "grid", "mc"]',
                                       'searches = ["low", "grid"]', 1))
    camp = load_campaign(p)
    out = tmp_path / "low.h5"
    run_campaign(camp, out, quiet=True, stream=open(os.devnull, "w"))
    sp = camp.criterion("J_f").criterion.space
    with h5py.File(out, "r") as f:
        g = f["stages/J_f/low"]
        assert g.attrs["status"] == "complete"
        rows = g["evaluations"][: int(g.attrs["n_committed"])]
        opts = json.loads(g.attrs["options_json"])
    assert len(rows) == 64 and (rows["feasible"] == 1).all()
    assert check_stage(rows, "montecarlo", opts, sp) == []
    whole = {k: v for k, v in opts.items() if k != "bounds"}  # judged against the whole box
    assert any("outside the envelope" in m and "uniform sample of the box has 46" in m
               for m in check_stage(rows, "montecarlo", whole, sp))


@pytest.mark.parametrize("bounds, key, says", [
    ('bounds = { "flight.vcas" = [300, 310] }', "search.sub.bounds.flight.vcas",
     "did you mean"),
    ('bounds = { "wind.intensity" = "stormy" }', "search.sub.bounds.wind.intensity",
     "unknown value"),
    ('bounds = { "flight.vcas_kt" = [200, 310] }', "search.sub.bounds.flight.vcas_kt",
     "<= lo <= hi <="),
    ('bounds = { "flight.vcas_kt" = [310, 300] }', "search.sub.bounds.flight.vcas_kt",
     "<= lo <= hi <="),
    ('bounds = { "flight.vcas_kt" = [300, 305, 310] }', "search.sub.bounds.flight.vcas_kt",
     "[lo, hi]"),
    ('bounds = { "wind.intensity" = 0.5 }', "search.sub.bounds.wind.intensity", "integer"),
    ('bounds = 3', "search.sub.bounds", "expected a table"),
])
def test_bad_bounds_are_one_line_naming_the_key(tmp_path, capsys, bounds, key, says):
    p = _sub_campaign(tmp_path, bounds=bounds)
    assert main(["run", str(p), "-o", str(tmp_path / "b.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and key in err and says in err, err
    assert not (tmp_path / "b.h5").exists()


def test_bounds_on_a_method_without_a_box_of_its_own(tmp_path, capsys):
    p = tiny(tmp_path, name="g.toml")
    p.write_text(p.read_text().replace('[search.grid]\nmethod = "grid"',
                                       '[search.grid]\nmethod = "grid"\n'
                                       'bounds = { "flight.vcas_kt" = [300, 310] }'))
    assert main(["run", str(p), "-o", str(tmp_path / "g.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "search.grid.bounds" in err and len(err.splitlines()) == 1, err
