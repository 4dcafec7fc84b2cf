"""scripts/estimate_scatter.py: the best point of each re-evaluation stage re-drawn."""

from __future__ import annotations

import json
import os

import numpy as np

from clearance.campaign import load_campaign, run_campaign
from clearance.results import open_results
from clearance.search.criteria import CriterionEvaluator
from clearance.search.parallel import BatchRunner
from tests.campaign.test_reevaluation import _text
from tests.helpers import load_script


def test_scatter_of_the_reevaluated_tiny_j_f(tmp_path, capsys):
    """The reader's ``best_x`` is the stage's most critical point (re-simulated with the
    stage's own draws it gives the stored value); the script re-draws it ``--sets`` times
    with the stage's number of draws; a stage without a best point is one line, exit 2."""
    p = tmp_path / "tiny-reeval.toml"
    p.write_text(_text(), encoding="utf-8")
    camp = load_campaign(p)
    out = tmp_path / "tiny.h5"
    run_campaign(camp, out, quiet=True, stream=open(os.devnull, "w"))
    with open_results(out) as res:
        st = res.stages["J_f/de.reeval"]
    cc = camp.criterion("J_f")
    with BatchRunner(camp.plant, backend="serial") as runner:
        e = CriterionEvaluator(cc.stage_criterion("de.reeval"), camp.plant, camp.fdd,
                               runner)(np.asarray(st.best_x)[None, :])
    assert float(e.values[0]) == st.value
    js = tmp_path / "s.json"
    mod = load_script("estimate_scatter")
    assert mod.main([str(out), "J_f", "--sets", "3", "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    names = [s for s, _m, _c in cc.stage_plan() if s.endswith(".reeval")]
    assert list(d["stages"]) == names
    for rec in d["stages"].values():
        assert rec["draws"] == 5 and len(rec["values"]) == 3 and np.isfinite(rec["sd"])
        assert rec["min"] <= rec["mean"] <= rec["max"]
    capsys.readouterr()
    assert mod.main([str(out), "J_f", "--stages", "nonesuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nonesuch" in err[0]
