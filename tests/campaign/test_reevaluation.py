"""Re-evaluation of the searches' best candidates (``reevaluation = { points, noise_seeds }``):
the stage plan, the choice of the points, the bound taken over the re-evaluations, the worst
case, ``verify`` on an untouched and a tampered file, and bad input."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.campaign import (
    load_campaign,
    reeval_reach,
    reeval_source,
    reeval_stage,
    reevaluation_points,
    run_campaign,
    with_fresh_seeds,
)
from clearance.cli import main
from clearance.io.storage import open_results
from clearance.search.stage import row_dtype, stage_rows
from clearance.verify import verify_results
from tests.test_campaign import TINY

#: the tiny campaign with the J_f and J_d bounds taken over re-evaluations
REEVAL = "reevaluation = {{ points = 3, noise_seeds = 5 }}\n"


def _text(validation: int = 16) -> str:
    t = TINY.replace("[detection]\n", REEVAL + "\n[detection]\n", 1)
    t = t.replace("validation = 16\n\n[detection_time]", "validation = 16\n" + REEVAL
                  + "\n[detection_time]", 1)
    return t.format(backend="serial", mc=24, mc_batch=8, validation=validation)


@pytest.fixture(scope="module")
def reevaluated(tmp_path_factory) -> tuple[object, Path]:
    d = tmp_path_factory.mktemp("reeval")
    camp = d / "tiny-reeval.toml"
    camp.write_text(_text(), encoding="utf-8")
    out = d / "tiny-reeval.h5"
    c = load_campaign(camp)
    run_campaign(c, out, quiet=True, stream=open(os.devnull, "w"))
    return c, out


def _rows(n_var: int, xs, objectives, feasible=None, simulated=None) -> np.ndarray:
    rows = np.zeros(len(xs), row_dtype(n_var, 2))
    rows["x"] = np.asarray(xs, float).reshape(len(xs), n_var)
    rows["objective"] = objectives
    rows["value"] = -np.asarray(objectives, float)
    rows["feasible"] = 1 if feasible is None else feasible
    rows["simulated"] = 1 if simulated is None else simulated
    return rows


def test_stage_plan_and_names(reevaluated):
    c, _ = reevaluated
    jf = c.criterion("J_f")
    plan = [(s, m) for s, m, _ in jf.stage_plan()]
    assert plan == [("de", "differential_evolution"), ("de.reeval", "reevaluation"),
                    ("de.r2", "differential_evolution"), ("de.r2.reeval", "reevaluation"),
                    ("grid", "grid"), ("grid.reeval", "reevaluation"),
                    ("mc", "montecarlo"), ("mc.reeval", "reevaluation"),
                    ("mc.r2", "montecarlo"), ("mc.r2.reeval", "reevaluation"),
                    ("validation", "validation"), ("validation.reeval", "reevaluation")]
    assert reeval_source("de.r2.reeval") == "de.r2" and reeval_source("de.r2") is None
    assert reeval_stage("validation") == "validation.reeval"
    # its own noise seeds, independent of the searches'; the same order statistic
    rc = jf.reeval_criterion
    assert len(rc.noise_seeds) == 5 and not set(rc.noise_seeds) & set(jf.criterion.noise_seeds)
    assert (rc.quantile, rc.confidence, rc.space) == (jf.criterion.quantile,
                                                      jf.criterion.confidence, jf.criterion.space)
    # a criterion without the key has none
    td = c.criteria[-1]
    assert not td.reevaluated and all(m != "reevaluation" for _, m, _ in td.stage_plan())
    # the budget message counts the re-evaluations: K x S x the longest run
    from clearance.campaign import campaign_cost

    cost = campaign_cost(c)
    steps = round(jf.criterion.space.max_duration_s() / c.fdd.ts_s)
    assert cost["J_f/de.reeval"] == cost["J_f/validation.reeval"] == 3 * 5 * steps
    assert "theta_det/liquid-1.5/ga.reeval" not in cost
    # a verification's fresh seeds draw fresh re-evaluation seeds too
    fresh = with_fresh_seeds(c, "verification-1").criterion("J_f")
    assert len(fresh.reeval_noise_seeds) == 5
    assert fresh.reeval_noise_seeds != jf.reeval_noise_seeds


def test_reevaluation_points_choice():
    """The K most critical distinct feasible simulated candidates, most critical first, ties
    in row order; duplicates (a search's repeated points) once."""
    from clearance.search.space import SearchSpace

    c = load_campaign_text(_text()).criterion("J_f")
    n = c.criterion.space.n_var
    x = [np.full(n, 0.1 * i) for i in range(6)]
    rows = _rows(n, [x[0], x[1], x[1], x[2], x[3], x[4], x[5]],
                 [-1.0, -3.0, -3.0, -2.0, -5.0, -2.0, -9.0],
                 feasible=[1, 1, 1, 1, 1, 1, 0], simulated=[1, 1, 0, 1, 1, 1, 0])
    got = reevaluation_points(rows, c.criterion, 3)
    assert np.array_equal(got, np.array([x[3], x[1], x[2]]))
    got = reevaluation_points(rows, c.criterion, 10)
    assert np.array_equal(got, np.array([x[3], x[1], x[2], x[4], x[0]]))
    assert reevaluation_points(None, c.criterion, 3).shape == (0, n)
    assert isinstance(c.criterion.space, SearchSpace)


def load_campaign_text(text: str):
    from clearance.campaign import parse_campaign
    from clearance.config import tomllib

    return parse_campaign(tomllib.loads(text), source="tiny-reeval.toml")


def test_reach_counts_the_search_and_the_reevaluation():
    n = 1
    src = _rows(n, [[0.0], [1.0], [2.0], [1.0], [3.0]], [-1, -2, -3, -2, -4],
                simulated=[1, 1, 1, 0, 1])
    re = _rows(n, [[3.0], [2.0], [1.0]], [-0.5, -0.99, -0.2])  # values 0.5, 0.99, 0.2
    # within 1 % of 1.0: only x = 2 (row 2 of the search: 3 simulated rows so far)
    assert reeval_reach(src, re, 1.0, +1, n_seeds=4, n_reeval=15) == 3 * 4 + 15
    assert reeval_reach(src, re, 2.0, +1, n_seeds=4, n_reeval=15) is None
    assert reeval_reach(src, None, 1.0, +1, 4, 15) is None


def test_bounds_come_from_the_reevaluations(reevaluated):
    c, out = reevaluated
    rf = open_results(out, "r")
    try:
        for name in ("J_f", "J_d"):
            cc = c.criterion(name)
            ca = rf.read_attrs(f"stages/{name}")
            crit = cc.criterion
            vals = {}
            for st, method, _sc in cc.stage_plan():
                rows = stage_rows(rf, f"stages/{name}/{st}")
                ok = rows["feasible"] == 1
                v = rows["value"][ok]
                vals[st] = v.max() if crit.sense > 0 else v.min()
                if method == "reevaluation":
                    src = stage_rows(rf, f"stages/{name}/{reeval_source(st)}")
                    want = reevaluation_points(src, crit, 3)
                    assert np.array_equal(np.asarray(rows["x"], float), want), st
                    assert rows["seed_values"].shape[1] == 5
                    # fresh draws: not the searches' values for the same points
                    assert not np.array_equal(rows["value"], src["value"][:len(rows)])
            re_vals = [v for st, v in vals.items() if reeval_source(st) is not None]
            bound = max(re_vals) if crit.sense > 0 else min(re_vals)
            assert ca["value"] == bound
            wa = rf.read_attrs(f"stages/{name}/worst")
            assert reeval_source(str(wa["stage"])) is not None
            assert wa["replay_value"] == wa["value"] == bound
        # the validation record: the sample's size, its re-evaluated worst, no 3/n bound
        ca = rf.read_attrs("stages/J_f")
        vre = stage_rows(rf, "stages/J_f/validation.reeval")
        assert ca["validation_n"] == 16 and ca["validation_worst"] == vre["value"].max()
        assert not np.isfinite(ca["validation_p95_upper"])
        assert "re-evaluated with 5 fresh noise draws" in str(ca["validation_text"])
        # the bounds of /results are the re-evaluated ones
        res = rf.read_attrs("results")
        assert res["J_f"] == rf.read_attrs("stages/J_f")["value"]
    finally:
        rf.close()


def test_verify_passes_and_catches_a_reevaluation_of_other_points(reevaluated, tmp_path):
    _, out = reevaluated
    ok = verify_results(out, sample=16, seed=2)
    assert ok["ok"], ok["first_mismatch"]
    assert any(c["check"] == "J_f/de.reeval" for c in ok["checks"])
    bad = tmp_path / "bad.h5"
    shutil.copy(out, bad)
    with h5py.File(bad, "r+") as f:  # re-evaluate another point of the search than its best
        g = "stages/J_f/de.reeval"
        src = f["stages/J_f/de/evaluations"][:]
        ds = f[f"{g}/evaluations"]
        r = ds[0]
        taken = {np.asarray(x).tobytes() for x in ds["x"]}
        other = next(o for o in src if o["feasible"] == 1
                     and np.asarray(o["x"]).tobytes() not in taken)
        r["x"], r["margin"] = other["x"], other["margin"]  # a coherent row, the wrong point
        ds[0] = r
    res = verify_results(bad, sample=0, seed=0)
    assert not res["ok"] and "most critical distinct candidates" in res["first_mismatch"]


@pytest.mark.parametrize("table,key", [
    ("{ points = 0, noise_seeds = 5 }", "false_alarm.reevaluation.points"),
    ("{ points = 3 }", "false_alarm.reevaluation"),
    ("{ points = 3, noise_seeds = 5, seeds = 2 }", "false_alarm.reevaluation"),
    ("{ points = 3, noise_seeds = 1 }", "false_alarm.reevaluation.noise_seeds"),
    ("3", "false_alarm.reevaluation"),
    # the re-evaluation's quantile: outside (0, 1), not a number, too few draws for it
    ("{ points = 3, noise_seeds = 5, quantile = 1.5 }", "false_alarm.reevaluation.quantile"),
    ("{ points = 3, noise_seeds = 5, quantile = \"high\" }",
     "false_alarm.reevaluation.quantile"),
    ("{ points = 3, noise_seeds = 5, quantile = 0.99 }",
     "false_alarm.reevaluation.noise_seeds"),
])
def test_bad_reevaluation_exits_2(tmp_path, capsys, table, key):
    text = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16).replace(
        "[detection]\n", f"reevaluation = {table}\n\n[detection]\n", 1)
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    code = main(["run", str(p), "-o", str(tmp_path / "bad.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0] and "bad.toml" in err[0], err
    assert not (tmp_path / "bad.h5").exists()



def test_inspect_report_and_export_read_a_reevaluated_file(reevaluated, tmp_path, capsys):
    """The readers know the re-evaluation stages: inspect lists them and gives the re-search
    values of the re-evaluations, the report is written, the export labels each row's seeds."""
    import json

    _, out = reevaluated
    assert main(["inspect", str(out), "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    jf = js["criteria"]["J_f"]
    assert "de.reeval" in jf["stages"] and "validation.reeval" in jf["stages"]
    rs = jf["re_search"]
    assert rs["reevaluated"] is True
    assert all("search_value" in s for s in rs["searches"])
    assert max(s["value"] for s in rs["searches"]) <= jf["value"] + 1e-15
    assert main(["report", str(out), "-o", str(tmp_path / "rep"), "--quiet"]) == 0
    assert (tmp_path / "rep" / "report.html").exists()
    csv = tmp_path / "ev.csv"
    assert main(["export-evaluations", str(out), "J_f", "-o", str(csv)]) == 0
    head = csv.read_text(encoding="utf-8").splitlines()[0].split(",")
    assert sum(h.startswith("value_seed_") for h in head) == 2 + 5


def test_an_interrupted_reevaluation_resumes_to_the_same_bound(reevaluated, tmp_path):
    """A re-evaluation stage cut after its first committed row (a stopped run) is continued by
    --resume: its points replay the stored row, and the bound and the stage rows are those of
    the uninterrupted run, bit for bit."""
    c, out = reevaluated
    stopped = tmp_path / "stopped.h5"
    shutil.copy(out, stopped)
    with h5py.File(stopped, "r+") as f:
        g = f["stages/J_f/de.r2.reeval"]
        g.attrs["status"] = "partial"
        g.attrs["n_committed"] = 1
        del g["history"]
        del f["stages/J_f/worst"]
        f.attrs["status"] = "running"
    run_campaign(c, stopped, resume=True, quiet=True, stream=open(os.devnull, "w"))
    a, b = open_results(out, "r"), open_results(stopped, "r")
    try:
        ra = stage_rows(a, "stages/J_f/de.r2.reeval")
        rb = stage_rows(b, "stages/J_f/de.r2.reeval")
        assert len(rb) == len(ra) == 3
        assert np.array_equal(ra["x"], rb["x"]) and np.array_equal(ra["seed_values"],
                                                                   rb["seed_values"])
        assert a.read_attrs("stages/J_f")["value"] == b.read_attrs("stages/J_f")["value"]
        assert b.read_attrs("stages/J_f/worst")["value"] == a.read_attrs(
            "stages/J_f/worst")["value"]
    finally:
        a.close()
        b.close()


# ------------------------------------------------- re-evaluation in fresh turbulence realisations

FRESH = "reevaluation = {{ points = 3, noise_seeds = 5, fresh_wind = true }}\n"


@pytest.fixture(scope="module")
def fresh_wind(tmp_path_factory) -> tuple[object, Path]:
    """The tiny campaign with J_f re-evaluated in fresh turbulence realisations (J_d as in
    :func:`reevaluated`, which has no turbulence)."""
    d = tmp_path_factory.mktemp("fresh-wind")
    camp = d / "tiny-fresh.toml"
    t = TINY.replace("[detection]\n", FRESH + "\n[detection]\n", 1)
    camp.write_text(t.format(backend="serial", mc=24, mc_batch=8, validation=16),
                    encoding="utf-8")
    out = d / "tiny-fresh.h5"
    c = load_campaign(camp)
    run_campaign(c, out, quiet=True, stream=open(os.devnull, "w"))
    return c, out


def test_fresh_wind_reevaluates_the_same_points_in_new_realisations(fresh_wind, reevaluated):
    """Same searches, same points, same re-evaluation noise seeds: only the turbulence of each
    draw differs, so the re-evaluated values differ; the bound is theirs and the stage says
    how it was drawn."""
    c, out = fresh_wind
    _, out0 = reevaluated
    cc = c.criterion("J_f")
    assert cc.reeval_fresh_wind and cc.reeval_criterion.fresh_wind
    assert not cc.criterion.fresh_wind  # the searches keep the searched realisation
    a, b = open_results(out, "r"), open_results(out0, "r")
    try:
        ra, rb = stage_rows(a, "stages/J_f/de.reeval"), stage_rows(b, "stages/J_f/de.reeval")
        assert np.array_equal(ra["x"], rb["x"])
        assert not np.array_equal(ra["seed_values"], rb["seed_values"])
        import json

        opts = json.loads(a.read_attrs("stages/J_f/de.reeval")["options_json"])
        assert opts["fresh_wind"] is True
        re_best = max(stage_rows(a, f"stages/J_f/{s}")["value"].max()
                      for s, m, _ in cc.stage_plan() if m == "reevaluation")
        assert a.read_attrs("stages/J_f")["value"] == re_best
    finally:
        a.close()
        b.close()


def test_fresh_wind_worst_case_replays_and_verifies(fresh_wind, tmp_path, capsys):
    """The stored worst case ran in a redrawn realisation: the exported scenario names that
    seed and the plain ``clearance simulate`` reproduces the bound bit for bit; ``verify``
    passes, and fails once the stage no longer says it redrew the turbulence."""
    import json

    from clearance.search.criteria import fresh_wind_seed

    c, out = fresh_wind
    wc = tmp_path / "wc.toml"
    assert main(["export-scenario", str(out), "J_f", "-o", str(wc)]) == 0
    capsys.readouterr()
    with h5py.File(out, "r") as f:
        wa = dict(f["stages/J_f/worst"].attrs)
    from clearance.config import load_toml

    seed = int(load_toml(wc)["wind"]["seed"])
    assert seed == int(fresh_wind_seed(np.array([int(wa["noise_seed"])]), 2**31 - 1)[0])
    x = np.asarray(wa["x"], float)
    assert seed != int(x[list(c.criterion("J_f").criterion.space.names).index("wind.seed")])
    assert main(["simulate", str(wc), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["max_theta"] == float(wa["value"])
    ok = verify_results(out, sample=8, seed=1)
    assert ok["ok"], ok["first_mismatch"]
    bad = tmp_path / "bad.h5"
    shutil.copy(out, bad)
    with h5py.File(bad, "r+") as f:
        g = f["stages/J_f/de.reeval"]
        o = json.loads(g.attrs["options_json"])
        del o["fresh_wind"]
        g.attrs["options_json"] = json.dumps(o, sort_keys=True)
    res = verify_results(bad, sample=0, seed=0)
    assert not res["ok"] and "de.reeval" in res["first_mismatch"]


@pytest.mark.parametrize("where,table,key", [
    ("[detection]\n", "{ points = 3, noise_seeds = 5, fresh_wind = 1 }",
     "false_alarm.reevaluation.fresh_wind"),
    ("[detection_time]\n", "{ points = 3, noise_seeds = 5, fresh_wind = true }",
     "detection.reevaluation.fresh_wind"),
])
def test_bad_fresh_wind_exits_2(tmp_path, capsys, where, table, key):
    """A non-boolean, or fresh turbulence on a criterion without turbulence: one line, exit 2."""
    text = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16).replace(
        where, f"reevaluation = {table}\n\n{where}", 1)
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    code = main(["run", str(p), "-o", str(tmp_path / "bad.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0] and "bad.toml" in err[0], err


def test_a_criterion_may_draw_more_noise_seeds_than_the_campaign(tmp_path, capsys):
    """``noise_seeds`` in a criterion's table sets that criterion's draws per candidate (the
    others keep [campaign]'s); one too small for the order statistic is one line, exit 2."""
    base = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16)
    p = tmp_path / "more.toml"
    p.write_text(base.replace("[detection]\n", "[detection]\nnoise_seeds = 12\n", 1),
                 encoding="utf-8")
    c = load_campaign(p)
    n0 = len(load_campaign_text(base).criterion("J_f").criterion.noise_seeds)
    assert len(c.criterion("J_d").criterion.noise_seeds) == 12
    assert len(c.criterion("J_f").criterion.noise_seeds) == n0 != 12
    p.write_text(base.replace("[detection]\n", "[detection]\nnoise_seeds = 0\n", 1),
                 encoding="utf-8")
    code = main(["run", str(p), "-o", str(tmp_path / "x.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "detection.noise_seeds" in err[0], err


def _random_wind_text() -> str:
    """The tiny campaign with a ϑ_det criterion in light turbulence whose realisation is random
    (``wind_realisation = "random"``), re-evaluated."""
    base = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16)
    return base.replace('[detection_time]\ncases = ["liquid-1.5"]\n',
                        '[detection_time]\ncases = ["liquid-1.5"]\nwind = "light"\n'
                        'wind_realisation = "random"\n'
                        "reevaluation = { points = 3, noise_seeds = 5 }\n", 1)


def test_random_wind_realisation(tmp_path, capsys):
    """``wind_realisation = "random"``: no ``wind.seed`` variable, every draw of a candidate in
    its own realisation (the searches and, implied, the re-evaluation); the worst case replays
    with the plain ``clearance simulate`` to the stored value, and ``verify`` passes."""
    import json

    from clearance.config import load_toml
    from clearance.search.criteria import fresh_wind_seed

    p = tmp_path / "rw.toml"
    p.write_text(_random_wind_text(), encoding="utf-8")
    c = load_campaign(p)
    cc = c.criterion("theta_det/liquid-1.5")
    assert "wind.seed" not in cc.criterion.space.names and cc.criterion.fresh_wind
    assert cc.reeval_fresh_wind and cc.reeval_criterion.fresh_wind
    assert "wind.seed" in c.criterion("J_f").criterion.space.names  # the default: searched
    b = cc.criterion.batch(cc.criterion.space.xl[None, :])
    assert len(set(b.wind_seed.tolist())) == b.size  # one realisation per draw
    out = tmp_path / "rw.h5"
    run_campaign(c, out, quiet=True, stream=open(os.devnull, "w"))
    wc = tmp_path / "wc.toml"
    assert main(["export-scenario", str(out), "theta_det/liquid-1.5", "-o", str(wc)]) == 0
    capsys.readouterr()
    with h5py.File(out, "r") as f:
        wa = dict(f["stages/theta_det/liquid-1.5/worst"].attrs)
    assert int(load_toml(wc)["wind"]["seed"]) == int(
        fresh_wind_seed(np.array([int(wa["noise_seed"])]), 2**31 - 1)[0])
    assert main(["simulate", str(wc), "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["normalized_detection_time"] == float(wa["value"])
    ok = verify_results(out, sample=8, seed=1)
    assert ok["ok"], ok["first_mismatch"]


@pytest.mark.parametrize("edit,key", [
    (lambda t: t.replace('wind_realisation = "random"', 'wind_realisation = "fresh"'),
     "detection_time.wind_realisation"),
    (lambda t: t.replace("reevaluation = { points = 3, noise_seeds = 5 }\n",
                         "reevaluation = { points = 3, noise_seeds = 5, fresh_wind = false }\n"),
     "detection_time.reevaluation.fresh_wind"),
    (lambda t: t.replace('wind = "light"\n', 'wind = "none"\n'),
     "detection_time.wind_realisation"),
])
def test_bad_wind_realisation_exits_2(tmp_path, capsys, edit, key):
    """An unknown value, a re-evaluation in a searched realisation that does not exist, or a
    random realisation without turbulence: one line naming the key, exit 2."""
    p = tmp_path / "bad.toml"
    p.write_text(edit(_random_wind_text()), encoding="utf-8")
    code = main(["run", str(p), "-o", str(tmp_path / "bad.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0] and "bad.toml" in err[0], err


def _run_j_f(c, cc, out: Path, stage: str):
    """Run campaign ``c`` into ``out``; J_f's ``stage`` rows and options, the bound and the
    most critical re-evaluated value."""
    import json

    run_campaign(c, out, quiet=True, stream=open(os.devnull, "w"))
    with open_results(out, "r") as rf:
        rows = stage_rows(rf, f"stages/J_f/{stage}")
        opts = json.loads(rf.read_attrs(f"stages/J_f/{stage}")["options_json"])
        bound = rf.read_attrs("stages/J_f")["value"]
        re_best = max(stage_rows(rf, f"stages/J_f/{st}")["value"].max()
                      for st, m, _ in cc.stage_plan() if m == "reevaluation")
    return rows, opts, bound, re_best


def test_reevaluation_quantile(tmp_path, capsys):
    """``reevaluation = { ..., quantile = Q }``: the re-evaluation stages reduce their draws
    with the Q quantile's order statistic (here the largest of 8: 1 - 0.8^8 >= 0.7), the
    searches keep the campaign's (0.5 at 0.7); the stage options say so, the bound is the most
    critical re-evaluated value and ``verify`` re-simulates it."""

    from clearance.search.criteria import order_rank

    base = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16)
    text = base.replace("[detection]\n", "reevaluation = { points = 3, noise_seeds = 8, "
                        "quantile = 0.8 }\n\n[detection]\n", 1)
    p = tmp_path / "q.toml"
    p.write_text(text, encoding="utf-8")
    c = load_campaign(p)
    cc = c.criterion("J_f")
    assert cc.reeval_quantile == 0.8 and cc.reeval_criterion.quantile == 0.8
    assert cc.criterion.quantile == 0.5  # the searches' statistic is the campaign's
    assert order_rank(8, 0.8, 0.7) == 1 < order_rank(8, 0.5, 0.7)
    out = tmp_path / "q.h5"
    rows, opts, bound, re_best = _run_j_f(c, cc, out, "de.reeval")
    assert opts["quantile"] == 0.8
    ok = rows["feasible"] == 1
    # each re-evaluated value is the largest of its 8 draws, not the campaign's statistic
    assert np.array_equal(rows["value"][ok], rows["seed_values"][ok].max(axis=1))
    import dataclasses

    campaign_q = dataclasses.replace(cc.reeval_criterion, quantile=0.5)
    assert not np.array_equal(campaign_q.reduce(rows["seed_values"][ok])[0], rows["value"][ok])
    assert bound == re_best
    from clearance.results import inspect_results

    nz = inspect_results(out)["criteria"]["J_f"]["noise"]
    assert (nz["bound_seeds"], nz["bound_quantile"], nz["bound_rank"]) == (8, 0.8, 1)
    assert nz["quantile"] == 0.5  # the searches' own
    res = verify_results(out, sample=8, seed=1)
    assert res["ok"], res["first_mismatch"]


def _quiet_text() -> str:
    """The tiny campaign whose J_f has a second DE search without sensor noise, re-evaluated."""
    base = TINY.format(backend="serial", mc=24, mc_batch=8, validation=16)
    t = base.replace('searches = ["de", "grid", "mc"]',
                     'searches = ["de", "grid", "mc", "de_q"]', 1)
    t = t.replace("[detection]\n", "reevaluation = { points = 3, noise_seeds = 5 }\n\n"
                  "[detection]\n", 1)
    return t + ('\n[search.de_q]\nmethod = "differential_evolution"\npopulation = 8\n'
                "generations = 2\nsensor_noise = false\n\n[baseline]\npoints = 4\n"
                "amplitudes = false\n")


def test_search_without_sensor_noise(tmp_path, capsys):
    """``sensor_noise = false``: the search's runs have no sensor noise and one draw per
    candidate (its stored values re-simulate bit for bit on the noise-free plant and lie below
    the same points with noise), its best candidates are re-evaluated with the noise, the
    bound is taken over the re-evaluations, and ``verify`` passes."""
    import dataclasses

    from clearance.search.criteria import CriterionEvaluator, quiet_plant
    from clearance.search.parallel import BatchRunner

    p = tmp_path / "q.toml"
    p.write_text(_quiet_text(), encoding="utf-8")
    c = load_campaign(p)
    cc = c.criterion("J_f")
    s = next(x for x in cc.searches if x.name == "de_q")
    assert not s.sensor_noise and "sensor_noise" not in s.method_options
    qc = cc.stage_criterion("de_q")
    assert not qc.sensor_noise and len(qc.noise_seeds) == 1 and qc.quantile is None
    assert cc.stage_criterion("de").sensor_noise
    assert any(st == "de_q.reeval" for st, _m, _c in cc.stage_plan())
    out = tmp_path / "q.h5"
    rows, opts, bound, re_best = _run_j_f(c, cc, out, "de_q")
    assert opts["sensor_noise"] is False and rows["seed_values"].shape[1] == 1
    assert bound == re_best
    ok = np.flatnonzero(rows["feasible"] == 1)[:4]
    X = rows["x"][ok]
    with BatchRunner(c.plant, backend="serial") as runner:
        quiet = CriterionEvaluator(qc, c.plant, c.fdd, runner)(X)
        assert np.array_equal(quiet.values, rows["value"][ok])
        # the same draw with the noise on is more critical (the noise's share of theta)
        noisy = CriterionEvaluator(dataclasses.replace(qc, sensor_noise=True), c.plant, c.fdd,
                                   runner)(X)
        assert (noisy.values > quiet.values).all()
    # the same as a runner of the plant without sensor noise
    with BatchRunner(quiet_plant(c.plant), backend="serial") as runner_q:
        direct = CriterionEvaluator(dataclasses.replace(qc, sensor_noise=True),
                                    quiet_plant(c.plant), c.fdd, runner_q)(X)
    assert np.array_equal(direct.values, quiet.values)
    res = verify_results(out, sample=16, seed=3)
    assert res["ok"], res["first_mismatch"]
    assert main(["export-evaluations", str(out), "J_f", "-o", str(tmp_path / "e.csv")]) == 0
    # the baseline stage replays the criterion's own evaluations, not the noise-free ones
    with open_results(out, "r") as rf:
        assert rf.read_attrs("/")["status"] == "complete" and rf.has("baseline")


@pytest.mark.parametrize("edit,key", [
    (lambda t: t.replace("sensor_noise = false", "sensor_noise = 0"), "search.de_q.sensor_noise"),
    (lambda t: t.replace("reevaluation = { points = 3, noise_seeds = 5 }\n\n[detection]",
                         "[detection]"), "false_alarm.reevaluation"),
])
def test_bad_sensor_noise_exits_2(tmp_path, capsys, edit, key):
    """Not a boolean, or a noise-free search with nothing to re-evaluate its candidates with
    the noise: one line naming the key, exit 2."""
    p = tmp_path / "bad.toml"
    p.write_text(edit(_quiet_text()), encoding="utf-8")
    code = main(["run", str(p), "-o", str(tmp_path / "bad.h5")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and key in err[0] and "bad.toml" in err[0], err
