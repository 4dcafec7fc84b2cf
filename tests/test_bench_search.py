"""scripts/bench_search.py: methods x independent seeds on a campaign's real criteria."""

from __future__ import annotations

import json

import pytest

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


def test_bench_search_confirm(tmp_path, capsys):
    """--confirm C: each run's re-evaluated best point drawn again with C fresh draws -- the
    value of that point under draws neither the search nor its re-evaluation used (checked
    against the criterion evaluated directly there with the same confirmation seeds)."""
    import numpy as np

    from clearance.campaign import load_campaign
    from clearance.search.criteria import CriterionEvaluator
    from clearance.search.parallel import BatchRunner

    mod = _script()
    out = tmp_path / "c.json"
    code = mod.main([str(tiny(tmp_path)), "--criteria", "J_f", "--searches", "de",
                     "--seeds", "2", "--reevaluate", "3", "4", "--confirm", "6",
                     "--json", str(out)])
    assert code == 0
    c = json.loads(out.read_text())["criteria"]["J_f"]
    conf = [r["confirmed"] for r in c["runs"]]
    assert all(v is not None for v in conf) and c["confirmed_best_known"] == max(conf)
    assert c["confirmed"]["de"]["within_1pct"] >= 1
    assert "confirmed (each run's re-evaluated best with 6 fresh draws)" in capsys.readouterr().out
    camp = load_campaign(tiny(tmp_path))
    crit = camp.criterion("J_f").criterion
    r = c["runs"][0]
    x = np.asarray([r["reevaluated"]["x"]])
    with BatchRunner(camp.plant, backend="serial") as runner:
        cc = mod._reevaluation_criterion(camp.seed + 1, crit, 6)
        assert float(CriterionEvaluator(cc, camp.plant, camp.fdd, runner)(x).values[0]) == (
            r["confirmed"])
        rc = mod._reevaluation_criterion(camp.seed, crit, 4)
        # the point is the re-evaluation's best, with the re-evaluation's own draws
        assert float(CriterionEvaluator(rc, camp.plant, camp.fdd, runner)(x).values[0]) == (
            r["reevaluated"]["value"])
    with pytest.raises(SystemExit):
        mod.main([str(tiny(tmp_path)), "--criteria", "J_f", "--confirm", "4"])


def test_bench_search_combined(tmp_path, capsys):
    """--combined R: campaign seed g is the most critical of seeds gR..gR+R-1 of every search."""
    out = tmp_path / "m.json"
    mod = _script()
    code = mod.main([str(tiny(tmp_path)), "--criteria", "J_d", "--searches", "de", "mc",
                     "--seeds", "4", "--combined", "2", "--json", str(out)])
    assert code == 0
    c = json.loads(out.read_text())["criteria"]["J_d"]
    comb = c["combined"]["value"]
    assert comb["best_known"] == c["best_known"] and len(comb["values"]) == 2
    for g, v in enumerate(comb["values"]):
        assert v == min(r["value"] for r in c["runs"] if g * 2 <= r["k"] < g * 2 + 2)
    assert comb["within_1pct"] == sum(v <= c["best_known"] * 1.01 for v in comb["values"])
    assert "combined (value; 2 campaign seeds of 2 repeats" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        mod.main([str(tiny(tmp_path)), "--seeds", "3", "--combined", "2"])


def test_bench_search_noise_off(tmp_path):
    """--search-noise-off: the search sees one noise-free draw per candidate (its
    simulations count one run per candidate) and the re-evaluation draws the noise again."""
    out = tmp_path / "n.json"
    mod = _script()
    code = mod.main([str(tiny(tmp_path)), "--criteria", "J_f", "--searches", "de",
                     "--seeds", "1", "--search-noise-off", "--reevaluate", "2", "3",
                     "--json", str(out)])
    assert code == 0
    r = json.loads(out.read_text())["criteria"]["J_f"]["runs"][0]
    # noise off: far below the noisy re-evaluation of the same kind of points
    assert r["value"] < r["reevaluated"]["value"]
    assert r["reevaluated"]["simulations"] == 2 * 3
    with pytest.raises(SystemExit):
        mod.main([str(tiny(tmp_path)), "--criteria", "J_f", "--search-noise-off"])


def test_bench_search_keeps_a_search_in_its_own_box(tmp_path):
    """A [search.NAME] table's bounds hold in the benchmark as in the campaign: the best
    point each run re-evaluates lies inside the search's box."""
    from clearance.campaign import load_campaign
    from tests.campaign.test_search_box import _sub_campaign

    p = _sub_campaign(tmp_path)
    names = load_campaign(p).criterion("J_f").criterion.space.names
    out = tmp_path / "s.json"
    assert _script().main([str(p), "--criteria", "J_f", "--searches", "sub", "--seeds", "2",
                           "--reevaluate", "2", "2", "--json", str(out)]) == 0
    runs = json.loads(out.read_text())["criteria"]["J_f"]["runs"]
    assert len(runs) == 2
    for r in runs:
        x = dict(zip(names, r["reevaluated"]["x"]))
        assert 300.0 <= x["flight.vcas_kt"] <= 310.0 and x["wind.intensity"] == 0.0
