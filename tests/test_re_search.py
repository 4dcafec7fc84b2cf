"""Independent re-searches (issue 13): every optimizer and Monte Carlo search of a criterion runs
``campaign.repeats`` times with independent seeds; inspect shows each one's value, the spread
and the simulations each needed to come within 1 % of the bound; a spread above the tolerance
is a warning; every tuning verification uses fresh seeds."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest

from clearance.campaign import (
    format_summary,
    load_campaign,
    reach_count,
    run_campaign,
    with_fresh_seeds,
)
from clearance.cli import main
from clearance.search.stage import row_dtype
from tests.test_campaign import tiny


def test_repeats_are_stages_with_independent_seeds(tmp_path, capsys):
    camp = load_campaign(tiny(tmp_path))
    assert camp.repeats == 2
    jf = camp.criterion("J_f")
    assert [s.name for s in jf.searches] == ["de", "de.r2", "grid", "mc", "mc.r2"]
    seeds = jf.search_seeds
    assert len({seeds["de"], seeds["de.r2"], seeds["mc"], seeds["mc.r2"]}) == 4
    one = tiny(tmp_path, name="one.toml")
    one.write_text(one.read_text().replace("kappa = 0.5", "kappa = 0.5\nrepeats = 1"))
    c1 = load_campaign(one)
    assert [s.name for s in c1.criterion("J_f").searches] == ["de", "grid", "mc"]
    assert c1.criterion("J_f").search_seeds["de"] == seeds["de"]  # repeat 1: the same seed
    clash = tiny(tmp_path, name="clash.toml",
                 extra='\n[search."de.r2"]\nmethod = "montecarlo"\nsamples = 4\n')
    assert main(["run", str(clash), "-o", str(tmp_path / "c.h5"), "--quiet"]) == 2
    assert "[search.de.r2]" in capsys.readouterr().err


def test_a_search_table_sets_its_own_repeats(tmp_path, capsys):
    base = load_campaign(tiny(tmp_path)).criterion("J_f")
    p = tiny(tmp_path, name="r4.toml")
    p.write_text(p.read_text().replace('[search.de]\nmethod = "differential_evolution"',
                                       '[search.de]\nmethod = "differential_evolution"\n'
                                       'repeats = 4'))
    jf = load_campaign(p).criterion("J_f")
    assert [s.name for s in jf.searches] == ["de", "de.r2", "de.r3", "de.r4", "grid", "mc",
                                             "mc.r2"]
    seeds = jf.search_seeds
    assert len({seeds[f"de{r}"] for r in ("", ".r2", ".r3", ".r4")}) == 4
    for s in ("de", "de.r2", "mc", "mc.r2"):  # seeds keyed by stage name: unchanged
        assert seeds[s] == base.search_seeds[s]
    assert all("repeats" not in s.method_options for s in jf.searches)
    for text, key in (('[search.grid]\nmethod = "grid"', "search.grid.repeats"),
                      ('[search.de]\nmethod = "differential_evolution"',
                       "search.de.repeats")):
        bad = tiny(tmp_path, name="bad.toml")
        value = "2" if "grid" in key else "0"  # grid has no seed; 0 repeats is out of range
        bad.write_text(bad.read_text().replace(text, f"{text}\nrepeats = {value}"))
        assert main(["run", str(bad), "-o", str(tmp_path / "b.h5"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert key in err and len(err.strip().splitlines()) == 1, err


def test_reach_count():
    rows = np.zeros(5, row_dtype(1, 2))
    rows["feasible"] = [1, 1, 0, 1, 1]
    rows["simulated"] = [1, 1, 0, 1, 0]
    rows["value"] = [0.5, 0.9, np.nan, 0.995, 0.995]
    assert reach_count(rows, 1.0, +1, n_seeds=2) == 3 * 2  # row 3: third simulated point
    assert reach_count(rows, 0.8, +1, n_seeds=2) == 2 * 2
    assert reach_count(rows, 2.0, +1, n_seeds=2) is None
    assert reach_count(rows, 0.5, -1, n_seeds=3) == 3  # smaller is worse: the first row


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    d = tmp_path_factory.mktemp("research")
    out = d / "tiny.h5"
    info = run_campaign(load_campaign(tiny(d)), out, quiet=True, stream=open(os.devnull, "w"))
    return out, info


def test_inspect_shows_each_search_and_the_spread(finished):
    out, info = finished
    for name, c in info["criteria"].items():
        rs = c["re_search"]
        stages = {r["stage"]: r for r in rs["searches"]}
        for s, r in stages.items():  # each search's value is its stage's best
            assert r["value"] == c["stages"][s]["worst"], (name, s)
        pool = [stages[s]["value"] for s in rs["spread_of"]]
        assert len(pool) >= 2
        bound = c["value"]
        assert rs["spread"] == pytest.approx((max(pool) - min(pool)) / abs(bound), abs=1e-15)
        with h5py.File(out, "r") as f:
            for s, r in stages.items():
                ev = f[f"stages/{name}/{s}/evaluations"][()]
                n = len(f[f"stages/{name}"].attrs["noise_seeds"])
                assert r["simulations"] == int(ev["simulated"].sum()) * n
                assert r["reach_1pct"] == reach_count(ev, bound, int(f[f"stages/{name}"]
                                                                     .attrs["sense"]), n)
        warned = any("independent searches DISAGREE" in w and w.startswith(name + ":")
                     for w in info["warnings"])
        assert warned == (rs["spread"] > rs["tolerance"]), name
    assert "independent searches (de, de.r2), spread" in format_summary(info)
    js = json.loads(json.dumps(info))
    assert js["criteria"]["J_f"]["re_search"]["tolerance"] == 0.01


def test_fresh_seeds_for_verifications(tmp_path):
    camp = load_campaign(tiny(tmp_path))
    a, b = with_fresh_seeds(camp, "verification", "x"), with_fresh_seeds(camp, "verification",
                                                                          "y")
    for cc, ca, cb in zip(camp.criteria, a.criteria, b.criteria, strict=True):
        assert ca.criterion.noise_seeds == cc.criterion.noise_seeds  # the same criterion
        for s in cc.search_seeds:
            assert len({cc.search_seeds[s], ca.search_seeds[s], cb.search_seeds[s]}) == 3
        assert ca.validation_seed != cc.validation_seed


def test_tuning_verifications_use_fresh_seeds(tmp_path):
    from clearance.tuning.campaign import load_tuning_campaign, run_tuning
    from tests.tuning.test_tuning_campaign import tiny_tuning

    camp = tiny_tuning(tmp_path, paper="true")
    out = tmp_path / "t.h5"
    run_tuning(load_tuning_campaign(camp), out, quiet=True, stream=open(os.devnull, "w"))
    with h5py.File(out, "r") as f:
        groups = [f"tuning/iterations/{i}/verification" for i in f["tuning/iterations"]
                  if f"tuning/iterations/{i}/verification" in f] + ["tuning/paper/verification"]
        seeds = [int(f[f"{g}/stages/J_f/de"].attrs["seed"]) for g in groups]
        clearance_seed = json.loads(f.attrs["seeds_json"])["J_f"]["searches"]["de"]
        # "verified" needs the verification's independent searches to agree within tolerance
        n_checked = 0
        for g in groups[:-1]:
            ig = f[g].parent
            fails = [str(x) for x in ig.attrs["fails"] if str(x)]
            for name in json.loads(f.attrs["seeds_json"]):
                rs = json.loads(f[f"{g}/stages/{name}"].attrs["re_search_json"])
                disagree = rs["spread"] is not None and rs["spread"] > rs["tolerance"]
                # (this tiny campaign's designs exclude no fault case from the comparison)
                assert (f"spread:{name}" in fails) == disagree, (g, name, fails)
                n_checked += 1
            assert bool(ig.attrs["verified"]) == (not fails)
    assert len(set(seeds)) == len(seeds) and clearance_seed not in seeds
    assert n_checked > 0
