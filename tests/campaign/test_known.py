"""Known worst cases (``[campaign] known_cases``, :mod:`clearance.campaign.known`): exported
from a finished run, re-simulated by the next ones beside the searches, kept in the bound,
reported when a search misses them, embedded in the results and checked by ``verify``."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.campaign import load_campaign, run_campaign
from clearance.campaign.known import known_points, load_known
from clearance.cli import main
from clearance.config import dict_to_toml, tomllib
from clearance.results import open_results
from clearance.search.stage import check_stage
from tests.test_campaign import tiny


def _cli(args, capsys):
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _run(camp: Path, out: Path) -> dict:
    with open(os.devnull, "w") as devnull:
        return run_campaign(load_campaign(camp), out, quiet=True, stream=devnull)


def _with_known(src: Path, dst: Path, known: str = "known.toml", extra: str = "") -> Path:
    text = src.read_text(encoding="utf-8").replace(
        'name = "tiny"', f'name = "tiny"\nknown_cases = "{known}"', 1)
    dst.write_text(text + extra, encoding="utf-8")
    return dst


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Run A (tiny campaign), its worst cases exported, and run B: A with them as known
    cases."""
    d = tmp_path_factory.mktemp("known")
    a = tiny(d, name="a.toml")
    _run(a, d / "a.h5")
    assert main(["export-known", str(d / "a.h5"), "-o", str(d / "known.toml")]) == 0
    b = _with_known(a, d / "b.toml")
    _run(b, d / "b.h5")
    return d


def test_export_writes_every_worst_case_and_reads_back(runs):
    known = load_known(runs / "known.toml")
    with open_results(runs / "a.h5") as r:
        names = list(r.criteria)
        assert [c.criterion for c in known.cases] == names
        for c in known.cases:
            wc = r.worst(c.criterion)
            assert c.value == wc.value and c.stage == wc.stage
            space = r.campaign(c.criterion).criterion(c.criterion).criterion.space
            assert list(c.x) == space.names
            # x decodes to the stored scenario: the known point is the worst case exactly
            P = known_points(known, r.campaign(c.criterion).criterion(c.criterion).criterion)
            np.testing.assert_array_equal(P, wc.x[None, :])


def test_known_stage_reproduces_the_worst_cases(runs):
    with open_results(runs / "a.h5") as ra, open_results(runs / "b.h5") as rb:
        st = rb.stages
        for name in ra.criteria:
            assert st[f"{name}/known"].status == "complete"
            ev = rb.evaluations(name, "known")
            assert len(ev.rows) == 1
            # same point, same noise draws (the same campaign seed): the same value, and B's
            # bound (its searches are A's) is A's
            assert ev.rows[0]["value"] == ra.worst(name).value
            assert rb.worst(name).value == ra.worst(name).value
        # the file holds the known cases' text, and the campaign read back from it has them
        camp = rb.campaign()
        assert camp.known is not None
        assert camp.known.text == (runs / "known.toml").read_text(encoding="utf-8")


def test_inspect_and_report_list_each_known_case(runs, tmp_path, capsys):
    import json

    code, out, _ = _cli(["inspect", runs / "b.h5", "--json"], capsys)
    assert code == 0
    crit = json.loads(out)["criteria"]
    known = load_known(runs / "known.toml")
    for c in known.cases:
        (rec,) = crit[c.criterion]["re_search"]["known"]
        assert rec["case"] == c.index and rec["recorded"] == c.value
        assert rec["value"] == c.value  # re-simulated in the same campaign: the same value
    code, _, _ = _cli(["report", runs / "b.h5", "-o", tmp_path / "rep", "--no-baseline"],
                      capsys)
    assert code == 0
    md = (tmp_path / "rep" / "summary.md").read_text(encoding="utf-8")
    assert "## Known worst cases" in md
    assert "Known worst cases" in (tmp_path / "rep" / "report.html").read_text(encoding="utf-8")


def test_verify_passes_and_fails_on_altered_known_cases(runs, tmp_path, capsys):
    code, out, _ = _cli(["verify", runs / "b.h5", "--sample", "4"], capsys)
    assert code == 0, out
    bad = tmp_path / "bad.h5"
    shutil.copy(runs / "b.h5", bad)
    with h5py.File(bad, "a") as f:
        f.attrs["known_toml"] = f.attrs["known_toml"].replace("criterion", "criterion ", 1)
    code, out, _ = _cli(["verify", bad, "--sample", "4"], capsys)
    assert code == 1 and "known_toml" in out


def test_stage_check_compares_the_rows_with_the_known_points(runs):
    with open_results(runs / "b.h5") as r:
        c = r.campaign().criterion("J_f")
        s = next(s for s in c.searches if s.name == "known")
        with h5py.File(runs / "b.h5", "r") as f:
            g = f["stages/J_f/known"]
            rows = g["evaluations"][: int(g.attrs["n_committed"])]
        assert check_stage(rows, "known", s.options, c.criterion.space) == []
        moved = dict(s.options, points=(np.asarray(s.options["points"]) * 1.0000001).tolist())
        assert any("not the known cases" in p
                   for p in check_stage(rows, "known", moved, c.criterion.space))


def test_a_search_that_misses_a_known_case_is_beaten_and_the_bound_keeps_it(runs, tmp_path,
                                                                           capsys):
    """Campaign C: B with a GA of one small generation for ϑ_det and no validation: its
    search misses A's worst case, the bound is still A's value and the search is reported
    beaten (``--strict`` exits 1)."""
    shutil.copy(runs / "known.toml", tmp_path / "known.toml")
    text = (runs / "b.toml").read_text(encoding="utf-8")
    text = text.replace('method = "pymoo_ga"\npopulation = 8\ngenerations = 2',
                        'method = "pymoo_ga"\npopulation = 4\ngenerations = 0')
    assert 'population = 4' in text
    (tmp_path / "c.toml").write_text(text, encoding="utf-8")
    _run(tmp_path / "c.toml", tmp_path / "c.h5")
    with open_results(runs / "a.h5") as ra, open_results(tmp_path / "c.h5") as rc:
        name = "theta_det/liquid-1.5"
        want = ra.worst(name).value
        got = rc.worst(name)
        assert got.value == want and got.stage == "known"
        ga = [rc.stages[f"{name}/{s}"].value for s in ("ga", "ga.r2")]
        assert max(ga) < want
    code, out, _ = _cli(["inspect", tmp_path / "c.h5", "--strict"], capsys)
    assert code == 1
    assert f"{name}: optimizer pymoo_ga (stage ga" in out and "BEATEN by a known worst case" in out


def test_a_case_without_x_is_encoded_from_its_scenario(runs, tmp_path):
    data = tomllib.loads((runs / "known.toml").read_text(encoding="utf-8"))
    for c in data["case"]:
        c.pop("x")
    (tmp_path / "known.toml").write_text(dict_to_toml(data), encoding="utf-8")
    camp = load_campaign(_with_known(runs / "a.toml", tmp_path / "b.toml"))
    with open_results(runs / "a.h5") as r:
        for cc in camp.criteria:
            s = next(s for s in cc.searches if s.name == "known")
            x = np.asarray(s.options["points"], float)[0]
            np.testing.assert_allclose(x, r.worst(cc.name).x, rtol=1e-9, atol=1e-9)


def _edited_known(runs: Path, tmp_path: Path, edit) -> Path:
    data = tomllib.loads((runs / "known.toml").read_text(encoding="utf-8"))
    edit(data["case"][0])
    (tmp_path / "known.toml").write_text(dict_to_toml(data), encoding="utf-8")
    return _with_known(runs / "a.toml", tmp_path / "b.toml")


def _drop_x_and(change):
    def edit(c):
        c.pop("x")
        change(c)
    return edit


@pytest.mark.parametrize("edit, key, words", [
    (lambda c: c.update(criterion="J_ff"), "case[1].criterion", "did you mean 'J_f'"),
    (_drop_x_and(lambda c: c["scenario"].update(maneuver={
        "kind": "turn", "start_s": 0.7, "bank_deg": 10.0, "duration_s": 2.0,
        "roll_rate_deg_s": 5.0})),
     "case[1].scenario", "not in the criterion's class"),
    (_drop_x_and(lambda c: c["scenario"]["flight"].update(vcas_kt=200.0)),
     "case[1].scenario", "not in the criterion's class"),
    (lambda c: c.update(x="fast"), "case[1].x", "VARIABLE = number"),
    (lambda c: c.pop("scenario"), "case[1]", "scenario"),
])
def test_bad_known_cases_exit_2_naming_the_key(runs, tmp_path, capsys, edit, key, words):
    camp = _edited_known(runs, tmp_path, edit)
    code, out, err = _cli(["run", camp, "-o", tmp_path / "x.h5"], capsys)
    assert code == 2
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "known.toml" in err and key in err and words in err, err
    assert not (tmp_path / "x.h5").exists()


def test_campaign_errors_of_known_cases_exit_2(runs, tmp_path, capsys):
    camp = _with_known(runs / "a.toml", tmp_path / "b.toml", known="nope.toml")
    code, _, err = _cli(["run", camp, "-o", tmp_path / "x.h5"], capsys)
    assert code == 2 and "campaign.known_cases" in err and "nope.toml" in err
    shutil.copy(runs / "known.toml", tmp_path / "known.toml")
    camp = _with_known(runs / "a.toml", tmp_path / "b.toml",
                       extra='\n[search.known]\nmethod = "grid"\nlevels = 2\n')
    code, _, err = _cli(["run", camp, "-o", tmp_path / "x.h5"], capsys)
    assert code == 2 and "search.known" in err


def test_export_known_refuses_an_existing_file_and_merges_without_repeats(runs, tmp_path,
                                                                         capsys):
    out = tmp_path / "k.toml"
    assert _cli(["export-known", runs / "a.h5", "-o", out], capsys)[0] == 0
    before = out.read_text(encoding="utf-8")
    code, _, err = _cli(["export-known", runs / "a.h5", "-o", out], capsys)
    assert code == 2 and "exists already" in err
    code, text, _ = _cli(["export-known", runs / "b.h5", "-o", out, "--merge"], capsys)
    assert code == 0 and "0 added" in text
    assert len(load_known(out).cases) == len(tomllib.loads(before)["case"])
    code, text, _ = _cli(["export-known", runs / "a.h5", "-o", tmp_path / "j.toml",
                          "--criteria", "theta_det"], capsys)
    assert code == 0
    assert [c.criterion for c in load_known(tmp_path / "j.toml").cases] == [
        "theta_det/liquid-1.5"]


def test_a_tuning_campaign_re_simulates_the_known_cases_in_its_verifications(runs, tmp_path,
                                                                            capsys):
    """The known cases of a tuning campaign's clearance part run in every verification
    clearance of the tuned designs, and the tuning file verifies."""
    from clearance.tuning.campaign import load_tuning_campaign, run_tuning
    from tests.tuning.test_tuning_campaign import tiny_tuning

    shutil.copy(runs / "known.toml", tmp_path / "known.toml")
    camp = tiny_tuning(tmp_path)
    camp.write_text(camp.read_text(encoding="utf-8").replace(
        'name = "tiny-tuning"', 'name = "tiny-tuning"\nknown_cases = "known.toml"', 1),
        encoding="utf-8")
    out = tmp_path / "tt.h5"
    with open(os.devnull, "w") as devnull:
        run_tuning(load_tuning_campaign(camp), out, quiet=True, stream=devnull)
    with open_results(out) as r:
        known = [k for k in r.stages if k.endswith("/known")]
        assert sorted(known) == sorted(f"{c}/known" for c in r.criteria)
        assert all(r.stages[k].status == "complete" for k in known)
    code, text, _ = _cli(["verify", out, "--sample", "2"], capsys)
    assert code == 0, text
