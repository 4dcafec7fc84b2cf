"""Both identification rules on the same validation runs (clearance.campaign.rules)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from clearance.campaign import parse_campaign
from clearance.campaign.rules import compare_rules, rule_statistics
from clearance.config import load_toml
from clearance.errors import ConfigError
from clearance.io import layout
from clearance.io.storage import open_results as open_h5
from clearance.search.parallel import BatchRunner
from clearance.search.stage import stage_rows
from tests.conftest import QUICK

OWN = load_toml(QUICK.parent / load_toml(QUICK)["campaign"]["fdd"])["fdd"].get(
    "identification", "selective")
OTHER = "paper" if OWN == "selective" else "selective"


def _campaign(rule: str | None):
    data = load_toml(QUICK)
    if rule is not None:
        data["campaign"]["compare_identification"] = rule
    return parse_campaign(data, source=str(QUICK), base_dir=QUICK.parent)


def test_bad_rule_is_one_line_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"campaign\.compare_identification.*did you mean"):
        _campaign("papr")
    # the FDD file's own rule is not a comparison
    with pytest.raises(ConfigError, match="FDD file's own rule"):
        _campaign(OWN)


def test_rule_statistics_counts_violations() -> None:
    th = rule_statistics(np.array([[0.5, 1.0, 1.2], [10.0, np.nan, 0.2]]), "detection_time")
    assert th["runs"] == 5 and th["violations"]["count"] == 2 and th["worst"] == 10.0
    fe = rule_statistics(np.array([[0.0, 1.0], [0.0, 0.0]]), "frequency_error")
    assert fe["violations"]["count"] == 1 and fe["median"] == 0.0


def test_same_runs_with_the_other_rule(quick_results, tmp_path, plant) -> None:
    """The comparison re-simulates exactly the stored validation runs: with the FDD file's own
    rule it reproduces the stored per-seed values bit for bit; with the other rule the runs
    (points, wind, noise) and the decision are the same, only the bank's verdict changes.
    (The quick campaign validates its ϑ_det cases; the frequency-error criteria take the same
    path with :func:`rule_statistics`'s other branch.)"""
    camp = _campaign(OTHER)
    path = tmp_path / "q.h5"
    shutil.copy(quick_results, path)
    runner = BatchRunner(plant, backend="serial")
    ccs = [cc for cc in camp.criteria if cc.criterion.name.startswith("theta_det/")
           and cc.validation > 0]
    assert ccs
    cc = ccs[0]
    name = cc.criterion.name
    with open_h5(path, "a", allow_incomplete=True) as rf:
        thr = float(rf.read_attrs(layout.criterion_group(name))["threshold_used"])
        fdd = camp.fdd._replace(threshold=thr)
        rows = stage_rows(rf, layout.stage_group(name, layout.VALIDATION))
        own = rows["seed_values"][rows["feasible"] == 1]
        said: list[str] = []
        out = compare_rules(rf, camp, cc, fdd, runner, said.append)
        stored = json.loads(rf.read_attrs(layout.result_group(name))["rule_comparison_json"])
        assert stored == out and out["rule"] == OTHER and out["own_rule"] == OWN
        assert out["rules"][OWN] == rule_statistics(own, cc.criterion.kind)
        assert out["rules"][OTHER]["runs"] == own.size and len(said) == 1
        # stored and not re-simulated on a second call ...
        assert compare_rules(rf, camp, cc, fdd, None, said.append) == out
        # ... unless asked to; the "other" rule set to the own one reproduces the stored runs
        same = dataclasses.replace(camp, compare_identification=OWN)
        again = compare_rules(rf, same, cc, fdd, runner, said.append, recompute=True)
        assert again["rules"][OWN] == out["rules"][OWN]
        # back to the comparison with the other rule: simulated again, the same figures
        assert compare_rules(rf, camp, cc, fdd, runner, said.append, recompute=True) == out
    # inspect carries it, and the report's table shows both rules' per-run shares
    from clearance.campaign import inspect_results
    from clearance.campaign.inspection import ClearanceInspection
    from clearance.report.html import rule_comparison_rows

    info = inspect_results(path)
    assert info["criteria"][name]["rule_comparison"] == out
    criteria = ClearanceInspection.from_dict(info).criteria
    row = next(r for r in rule_comparison_rows(criteria) if r[0] == name)
    n = out["rules"][OWN]["runs"]
    assert row[2] == n
    assert row[3].startswith(f"{out['rules'][OWN]['violations']['count']} of {n} (")
    assert row[5].startswith(f"{out['rules'][OTHER]['violations']['count']} of {n} (")
    # an independent replay of the first runs: the same decision under both rules
    from clearance.simulation.engine import simulate

    c = cc.criterion
    ok = rows["feasible"] == 1
    X = np.asarray(rows["x"][ok], float).reshape(int(ok.sum()), -1)[:4]
    batch = c.space.with_noise(c.space.decode(X), c.seeds_of(X))
    res_own = simulate(batch, plant, fdd)
    res_other = simulate(batch, plant, fdd._replace(identification=OTHER))
    assert np.array_equal(res_own.t_detect_s, res_other.t_detect_s, equal_nan=True)
    assert np.allclose(c.scenario_values(res_own).reshape(own[:4].shape), own[:4])
