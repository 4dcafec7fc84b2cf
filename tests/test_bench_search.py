"""scripts/bench_search.py: methods x independent seeds on a campaign's real criteria."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from tests.test_campaign import tiny

ROOT = Path(__file__).resolve().parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("bench_search",
                                                  ROOT / "scripts" / "bench_search.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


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
