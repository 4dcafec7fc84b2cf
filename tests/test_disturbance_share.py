"""scripts/disturbance_share.py: a stage's best point with the disturbances switched off."""

from __future__ import annotations

import json
import os

from clearance.campaign import load_campaign, run_campaign
from tests.campaign.test_reevaluation import _text
from tests.helpers import load_script


def test_share_of_the_tiny_j_f(tmp_path, capsys):
    """'as stored' reproduces each re-evaluation stage's value (same draws); without the
    sensor noise and the turbulence the fault-free θ of a level run is ~0; a stage without a
    best point is one line, exit 2."""
    p = tmp_path / "tiny-reeval.toml"
    p.write_text(_text(), encoding="utf-8")
    out = tmp_path / "tiny.h5"
    run_campaign(load_campaign(p), out, quiet=True, stream=open(os.devnull, "w"))
    js = tmp_path / "d.json"
    mod = load_script("disturbance_share")
    assert mod.main([str(out), "J_f", "--json", str(js)]) == 0
    d = json.loads(js.read_text())
    assert d["stages"]
    for rec in d["stages"].values():
        assert rec["as stored"]["bound"] == rec["stored"]
        assert rec["neither"]["bound"] < 0.1 * rec["stored"]
        assert set(rec) == {"stored", *mod.CASES}
    capsys.readouterr()
    assert mod.main([str(out), "J_f", "--stages", "nonesuch"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nonesuch" in err[0]
