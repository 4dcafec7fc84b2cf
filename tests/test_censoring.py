"""ϑ_det runs are long enough that no identification is censored below the stated horizon
(``[detection_time] periods_after``, default 5 t_detec, at least 3); a miss within it is
reported as a real miss -- counted, with its lower bound beside the penalty (issue 13)."""

from __future__ import annotations

import json
import os

import h5py
import pytest

from clearance.campaign import PERIODS_AFTER, format_summary, load_campaign, run_campaign
from clearance.cli import main
from tests.test_campaign import tiny


def test_default_horizon_and_its_floor(tmp_path, capsys):
    camp = load_campaign(tiny(tmp_path))
    cc = camp.criterion("theta_det/liquid-1.5")
    assert cc.criterion.space.spec.periods_after == PERIODS_AFTER == 5.0
    # onset_max 1.5 s + 5 t_detec (2 s) + 0.5 s
    assert cc.criterion.space.max_duration_s() == pytest.approx(1.5 + 5 * 2.0 + 0.5)
    p = tiny(tmp_path, name="short.toml", extra="")
    p.write_text(p.read_text().replace('cases = ["liquid-1.5"]',
                                       'cases = ["liquid-1.5"]\nperiods_after = 2.0'))
    assert main(["run", str(p), "-o", str(tmp_path / "s.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "[detection_time.periods_after]" in err and "2" in err


def test_a_miss_inside_the_horizon_is_a_real_miss(tmp_path):
    """A 0.05 mm OFC (far below A_id) is never identified: every evaluation is a miss, counted
    and reported as such, with ϑ_det ≥ the horizon beside the penalty."""
    p = tiny(tmp_path)
    text = p.read_text()
    text = text.replace('cases = ["liquid-1.5"]', 'cases = ["liquid-3"]')
    text = text.replace('[detection]\nmaneuvers = ["level"]',
                        '[detection]\nmaneuvers = ["level"]\nfaults = ["liquid-1.5", "solid-7"]')
    text += '\n[[faults]]\nkind = "liquid"\nfrequency_hz = 3.0\namplitude_mm = 0.05\n'
    p.write_text(text)
    info = run_campaign(load_campaign(p), tmp_path / "m.h5", quiet=True,
                        stream=open(os.devnull, "w"))
    row = info["theta_det"][0]
    assert row["case"] == "liquid-3" and not row["identified"]
    assert row["theta_det"] == 10.0  # the penalty
    assert row["missed_lower_bound"] >= 5.0  # (t_end - t_f)/t_detec, the horizon
    with h5py.File(tmp_path / "m.h5", "r") as f:
        sim = {s: int(f[f"stages/theta_det/liquid-3/{s}"].attrs["n_simulated"])
               for s in ("ga", "ga.r2", "validation")}
    n_eval = sum(sim.values())
    assert row["n_missed"] == n_eval  # every simulated candidate, counted
    w = [x for x in info["warnings"] if "liquid-3" in x]
    assert any(f"{sim['ga']} of the {sim['ga']} candidates simulated in stage ga" in x
               and "real misses" in x for x in w), w
    assert any("NOT IDENTIFIED in its worst case" in x and "ϑ_det ≥" in x for x in w), w
    text = format_summary(info)
    assert "MISSED (ϑ ≥" in text and f"{n_eval} evaluations not identified" in text
    js = json.loads(json.dumps(info))
    assert js["theta_det"][0]["horizon_t_detec"] == 5.0
