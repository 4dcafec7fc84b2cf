"""scripts/bench_search.py: methods x independent seeds on a campaign's real criteria."""

from __future__ import annotations

import json

from tests.helpers import load_script
from tests.test_campaign import tiny


def _script():
    return load_script("bench_search")


def test_bench_search_tiny(tmp_path, capsys):
    out = tmp_path / "b.json"
    code = _script().main([str(tiny(tmp_path)), "--criteria", "J_d", "--searches", "de", "mc",
                           "--seeds", "2", "--json", str(out)])
    assert code == 0
    js = json.loads(out.read_text())
    c = js["criteria"]["J_d"]
    vals = [r["value"] for r in c["runs"]]
    assert c["best_known"] == min(vals)  # J_d: smaller is worse
    assert set(c["searches"]) == {"de", "mc"}  # the criterion's own and another table
    for t in c["searches"].values():
        assert len(t["values"]) == 2
        assert t["within_1pct"] == sum(v <= c["best_known"] * 1.01 for v in t["values"])
        for r in t["reach_1pct"]:
            assert r is None or r % 2 == 0  # candidates x 2 noise seeds
    assert len({r["seed"] for r in c["runs"]}) == 4
    assert "J_d: best known" in capsys.readouterr().out


def test_bench_search_reevaluation_and_common_noise(tmp_path, capsys):
    """--reevaluate K S: each run's K best re-evaluated with S fresh draws, with its own table;
    --common-noise W: the criterion with the base noise seeds for every candidate."""
    out = tmp_path / "r.json"
    mod = _script()
    code = mod.main([str(tiny(tmp_path)), "--criteria", "J_f", "--searches", "de",
                     "--seeds", "2", "--reevaluate", "3", "4", "--json", str(out)])
    assert code == 0
    c = json.loads(out.read_text())["criteria"]["J_f"]
    rv = [r["reevaluated"]["value"] for r in c["runs"]]
    assert c["reevaluated_best_known"] == max(rv)
    assert all(r["reevaluated"]["simulations"] == 3 * 4 for r in c["runs"])
    assert c["reevaluated"]["de"]["within_1pct"] >= 1
    assert "re-evaluated (3 points x 4 draws)" in capsys.readouterr().out
    # common random numbers: the same seeds for every candidate, a bounded wind seed
    from clearance.campaign import load_campaign

    crit = load_campaign(tiny(tmp_path)).criterion("J_f").criterion
    crn = mod._common_noise(crit, 4)
    import numpy as np

    X = np.vstack([crn.space.xl, crn.space.xu])
    assert (crn.seeds_of(X) == np.asarray(crit.noise_seeds)).all()
    i = crn.space.names.index("wind.seed")
    assert crn.space.xu[i] == 3


def test_bench_search_reevaluation_over_fresh_winds(tmp_path):
    """--reevaluate-wind W: each re-evaluated candidate in W fresh turbulence realisations x S
    noise draws (K x W x S simulations), its value an order statistic over all W·S runs."""
    out = tmp_path / "w.json"
    code = _script().main([str(tiny(tmp_path)), "--criteria", "J_f", "--searches", "de",
                           "--seeds", "1", "--reevaluate", "2", "3", "--reevaluate-wind", "2",
                           "--json", str(out)])
    assert code == 0
    r = json.loads(out.read_text())["criteria"]["J_f"]["runs"][0]["reevaluated"]
    assert r["simulations"] == 2 * 2 * 3 and r["value"] is not None


def test_bench_search_fresh_wind_is_the_campaigns_reevaluation(tmp_path):
    """--fresh-wind: the re-evaluation criterion is the campaign's fresh-wind one (each draw in
    its own realisation): K x S simulations, and a value other than the plain re-evaluation's
    of the same points and noise seeds."""
    vals = {}
    for flag in ([], ["--fresh-wind"]):
        out = tmp_path / f"f{len(flag)}.json"
        code = _script().main([str(tiny(tmp_path)), "--criteria", "J_f", "--searches", "de",
                               "--seeds", "1", "--reevaluate", "2", "5", "--json", str(out),
                               *flag])
        assert code == 0
        r = json.loads(out.read_text())["criteria"]["J_f"]["runs"][0]
        assert r["reevaluated"]["simulations"] == 2 * 5
        vals[bool(flag)] = (r["value"], r["reevaluated"]["value"])
    assert vals[True][0] == vals[False][0]  # the same search
    assert vals[True][1] != vals[False][1]  # re-evaluated in other realisations


def test_bench_search_search_fresh_wind(tmp_path):
    """--search-fresh-wind: the searched criterion has no wind.seed variable and runs every
    noise draw in its own realisation (the draws of one candidate differ in wind seed)."""
    from clearance.campaign import load_campaign

    mod = _script()
    crit = load_campaign(tiny(tmp_path)).criterion("J_f").criterion
    c = mod._search_fresh_wind(crit)
    assert "wind.seed" in crit.space.names and "wind.seed" not in c.space.names
    assert c.fresh_wind and c.space.n_var == crit.space.n_var - 1
    import numpy as np

    b = c.batch(c.space.xl[None, :])
    assert b.size == len(c.noise_seeds) and len(set(b.wind_seed.tolist())) == b.size
    out = tmp_path / "s.json"
    code = mod.main([str(tiny(tmp_path)), "--criteria", "J_f", "--searches", "de",
                     "--seeds", "1", "--search-fresh-wind", "--reevaluate", "2", "3",
                     "--fresh-wind", "--json", str(out)])
    assert code == 0
    r = json.loads(out.read_text())["criteria"]["J_f"]["runs"][0]
    assert r["value"] is not None and np.isfinite(r["reevaluated"]["value"])
