"""The baseline comparison as a campaign stage (clearance/campaign/baseline.py): a campaign
with a ``[baseline]`` table computes it at the end of its run and stores it; the report reads
the stored record and simulates nothing; a file without one says so."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from clearance.campaign import baseline as B
from clearance.campaign import load_campaign, run_campaign
from clearance.cli import main
from clearance.io.storage import open_results
from clearance.report import build_report
from tests.test_campaign import tiny

BASELINE = "\n[baseline]\npoints = 4\namplitudes = false\n"


def _run(camp: Path, out: Path) -> None:
    with open(os.devnull, "w") as devnull:
        run_campaign(load_campaign(camp), out, quiet=True, stream=devnull)


def _no_simulation(monkeypatch) -> None:
    def refuse(*_a, **_k):
        raise AssertionError("the report re-simulated")

    monkeypatch.setattr(B, "_simulate", refuse)


@pytest.fixture(scope="module")
def with_baseline(tmp_path_factory):
    d = tmp_path_factory.mktemp("baseline-stage")
    out = d / "tiny.h5"
    _run(tiny(d, extra=BASELINE), out)
    return out


def test_campaign_stores_the_baseline_it_computes(with_baseline):
    with open_results(with_baseline, "r", kind="campaign") as rf:
        stored = B.read_baseline(rf)
        again = B.baseline_clearance(rf, points=4, amplitudes=False)
        assert rf.read_attrs("baseline")["points"] == 4
    assert stored is not None and stored["points_per_criterion"] == 4
    # the stored numbers are those of the computation, bit for bit (JSON round trip)
    assert json.dumps(stored, sort_keys=True) == json.dumps(again, sort_keys=True)
    assert stored["false_alarm"] is not None and stored["replay_max_diff"] <= 1e-12


def test_report_reads_the_stored_baseline(with_baseline, tmp_path, monkeypatch):
    _no_simulation(monkeypatch)
    r = build_report(with_baseline, tmp_path / "rep")
    rep = json.loads(Path(r["json"]).read_text(encoding="utf-8"))
    with open_results(with_baseline, "r", kind="campaign") as rf:
        assert rep["baseline"] == json.loads(json.dumps(B.read_baseline(rf)))
    assert "baseline" in r["sections"]
    # a stored baseline is not computed again (a resumed run's [baseline] stage)
    with open_results(with_baseline, "a", kind="campaign") as rf:
        assert B.run_baseline(rf, load_campaign(tiny(tmp_path, extra=BASELINE)).baseline,
                              lambda _m: None) == B.read_baseline(rf)


def test_file_without_a_stored_baseline_says_so(tmp_path, monkeypatch):
    out = tmp_path / "plain.h5"
    _run(tiny(tmp_path), out)
    _no_simulation(monkeypatch)
    r = build_report(out, tmp_path / "rep")
    assert "baseline" not in r["sections"]
    assert any("baseline comparison not computed: the results file holds none" in n
               for n in r["notes"])
    rep = json.loads(Path(r["json"]).read_text(encoding="utf-8"))
    assert rep["baseline"] is None


@pytest.mark.parametrize("table, needle", [
    ("points = 0", "[baseline.points]"),
    ("pionts = 4", "did you mean"),
    ("amplitudes = 1", "[baseline.amplitudes]"),
])
def test_bad_baseline_table_is_one_line(tmp_path, capsys, table, needle):
    camp = tiny(tmp_path, extra=f"\n[baseline]\n{table}\n")
    assert main(["run", str(camp), "-o", str(tmp_path / "b.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "b.h5").exists()


def test_baseline_config_is_read_with_the_campaign(tmp_path, capsys):
    """A [baseline] config that cannot be read is refused before anything runs (not at the
    end of the run), and a results file's campaign text parses without the file."""
    camp = tiny(tmp_path, extra='\n[baseline]\npoints = 4\nconfig = "no-such-baseline.toml"\n')
    assert main(["run", str(camp), "-o", str(tmp_path / "b.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no-such-baseline.toml" in err and err.count("\n") == 1
    assert not (tmp_path / "b.h5").exists()


def test_stored_campaign_text_with_a_baseline_config(with_baseline, tmp_path):
    """campaign_from_texts of a file whose campaign names a [baseline] config elsewhere."""
    import shutil

    import h5py

    from clearance.campaign import campaign_from_texts

    res = tmp_path / "moved.h5"
    shutil.copy(with_baseline, res)
    with h5py.File(res, "r+") as f:
        text = f.attrs["campaign_toml"]
        assert "[baseline]" in text
        f.attrs["campaign_toml"] = text.replace("[baseline]", '[baseline]\nconfig = "gone.toml"')
    with open_results(res, "r", kind="campaign") as rf:
        camp = campaign_from_texts(rf.read_attrs("/"))
    assert camp.baseline is None and camp.criteria
