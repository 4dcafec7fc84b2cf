"""A campaign with a band fault case (frequency range, requirement curve A_req(f)) end to end:
the ϑ_det search over the band and the report's requirement plot (worst ϑ_det per frequency)."""

from __future__ import annotations

import json
import os

from clearance.campaign import load_campaign, run_campaign
from clearance.cli import main

BAND_CAMPAIGN = """
[campaign]
name = "band"
seed = 3
noise_seeds = 1
noise_quantile = 0.5
noise_confidence = 0.5
threshold = 0.7

[parallel]
backend = "serial"

[envelope]
vcas_kt = [250.0, 340.0]
altitude_ft = [25000.0, 39000.0]
mass_kg = [100000.0, 150000.0]
xcg_frac_mac = [0.15, 0.35]

[maneuvers]
start_s = [0.5, 1.0]

[[faults]]
kind = "liquid"
frequency_hz = [0.625, 10.0]
amplitude_mm = [0.0, 3.0]
a_req = { frequency_hz = [0.625, 10.0], amplitude_mm = [1.2, 2.5] }

[detection_time]
onset_s = [1.0, 1.5]
searches = ["mc"]
validation = 8

[search.mc]
method = "montecarlo"
sampler = "sobol"
samples = 16
batch = 16
"""


def test_band_campaign_and_requirement_plot(tmp_path, capsys):
    camp = tmp_path / "band.toml"
    camp.write_text(BAND_CAMPAIGN, encoding="utf-8")
    out = tmp_path / "band.h5"
    info = run_campaign(load_campaign(camp), out, quiet=True, stream=open(os.devnull, "w"))
    (row,) = info["theta_det"]
    assert row["case"] == "liquid-0.625-10" and 0.625 <= row["frequency_hz"] <= 10.0
    rep = tmp_path / "rep"
    assert main(["report", str(out), "-o", str(rep), "--no-baseline"]) == 0
    assert (rep / "band_theta_det.png").stat().st_size > 1000
    figs = json.loads((rep / "report.json").read_text())
    assert "band_theta_det.png" in json.dumps(figs)
