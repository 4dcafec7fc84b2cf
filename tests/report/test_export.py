"""``clearance export-evaluations``: a table that opens in pandas without this package."""

from __future__ import annotations

import h5py
import numpy as np
import pandas as pd
import pytest

from clearance.cli import main
from clearance.config import tomllib
from clearance.export import export_evaluations, unit_suffixed


def _stored(path, crit):
    """Every stage's evaluation rows and the criterion's attributes, read with h5py alone."""
    with h5py.File(path, "r") as f:
        g = f[f"stages/{crit}"]
        rows = {s: g[s]["evaluations"][()] for s in g if "evaluations" in g[s]}
        attrs = dict(g.attrs)
        worst = tomllib.loads(g["worst"]["scenario_toml"][()].decode())
    return rows, attrs, worst


@pytest.mark.parametrize("crit", ["J_f", "J_d", "theta_det/liquid-0.5"])
def test_csv_rows_match_the_file(quick_results, tmp_path, crit):
    out = tmp_path / "ev.csv"
    summary = export_evaluations(quick_results, crit, out)
    df = pd.read_csv(out)
    rows, attrs, worst = _stored(quick_results, crit)
    n_sim = sum(int(r["simulated"].sum()) for r in rows.values())
    n_all = sum(len(r) for r in rows.values())
    assert len(df) == n_sim == summary["rows"] and summary["not_simulated"] == n_all - n_sim
    assert set(df["stage"]) == {s for s, r in rows.items() if r["simulated"].any()}
    # the criterion's bound is the worst exported value (max for J_f/theta, min for J_d); of a
    # re-evaluated criterion, the worst of its re-evaluation stages' rows
    from clearance.results import open_results

    with open_results(quick_results) as r:
        cc = r.campaign(crit).criterion(crit)
    re = df["method"].eq("reevaluation")
    assert re.any() == cc.reevaluated
    pool = df[re] if cc.reevaluated else df
    best = pool["value"].max() if attrs["sense"] > 0 else pool["value"].min()
    assert best == pytest.approx(float(attrs["value"]), rel=0, abs=1e-12)
    # per-seed columns: the value is the order statistic of the row's own stage's seeds
    own = [f"value_seed_{s}" for s in attrs["noise_seeds"]]
    extra = [f"value_seed_{s}" for s in cc.reeval_noise_seeds]
    assert [c for c in df.columns if c.startswith("value_seed_")] == own + extra
    parts = [(df[~re], own, cc.criterion)]
    if cc.reevaluated:
        parts.append((df[re], extra, cc.reeval_criterion))
    for part, cols, crit_ in parts:
        assert part[[c for c in df.columns if c.startswith("value_seed_")
                     and c not in cols]].isna().all().all()
        sv = part[cols].to_numpy(float)
        srt = np.sort(sv, axis=1)  # ascending: the k-th largest is srt[:, -k]
        agg = srt[:, -crit_.rank] if attrs["sense"] > 0 else srt[:, crit_.rank - 1]
        np.testing.assert_allclose(part["value"], agg, rtol=0, atol=1e-12)
    # the worst row's scenario columns are the stored worst case's scenario (file units)
    w = pool.loc[pool["value"].idxmax() if attrs["sense"] > 0 else pool["value"].idxmin()]
    for k, v in worst["flight"].items():
        assert w[f"flight_{k}"] == pytest.approx(v, rel=1e-12)
    assert w["maneuver_kind"] == worst["maneuver"]["kind"]
    assert w["wind_kind"] == worst["wind"]["kind"]
    # a criterion with a gust class exports the gust (quick.toml's J_f has one)
    gust_cols = ["gust_length_m", "gust_onset_s", "gust_vertical_frac_uds",
                 "gust_longitudinal_frac_uds"]
    assert all(c in df.columns for c in gust_cols) == (crit == "J_f")
    if crit == "J_f" and "length_m" in worst["wind"]:
        assert w["gust_length_m"] == pytest.approx(worst["wind"]["length_m"], rel=1e-12)
        assert w["gust_vertical_frac_uds"] == pytest.approx(worst["wind"]["vertical"], rel=1e-12)
    if crit == "J_f":
        assert df["fault_kind"].eq("none").all() and df["fault_amplitude_mm"].isna().all()
    else:
        assert w["fault_case"] == (crit.split("/")[1] if "/" in crit else w["fault_case"])
        assert w["fault_frequency_hz"] == pytest.approx(worst["fault"]["frequency_hz"])
        np.testing.assert_allclose(df["t_detec_s"], 3.0 / df["fault_frequency_hz"])
    assert df["simulated"].eq(1).all() and df["value"].notna().all()
    assert df["wind_intensity"].isin(["none", "light", "moderate", "severe"]).all()


def test_unsimulated_points_only_on_request(quick_results, tmp_path):
    rows, _, _ = _stored(quick_results, "J_f")
    n_all = sum(len(r) for r in rows.values())
    s = export_evaluations(quick_results, "J_f", tmp_path / "all.csv", include_unsimulated=True)
    df = pd.read_csv(tmp_path / "all.csv")
    assert len(df) == n_all == s["rows"]
    off = df[df["simulated"] == 0]
    assert len(off) > 0 and off["value"].isna().all()  # never simulated: no value


def test_cli_errors_are_one_line(quick_results, tmp_path, capsys):
    assert main(["export-evaluations", str(quick_results), "J_x"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("clearance: error:") and "did you mean 'J_f'" in err
    assert main(["export-evaluations", str(quick_results), "J_f", "-o",
                 str(tmp_path / "x.xlsx")]) == 2
    assert "expected .csv or .parquet" in capsys.readouterr().err
    assert main(["export-evaluations", str(quick_results), "J_d", "-o",
                 str(tmp_path / "d.csv"), "--json"]) == 0
    assert '"rows"' in capsys.readouterr().out


def test_parquet_needs_pyarrow(quick_results, tmp_path, capsys):
    pytest.importorskip("pandas")
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        assert main(["export-evaluations", str(quick_results), "J_d", "-o",
                     str(tmp_path / "d.parquet")]) == 2
        assert "pyarrow" in capsys.readouterr().err
        return
    export_evaluations(quick_results, "J_d", tmp_path / "d.parquet")
    assert len(pd.read_parquet(tmp_path / "d.parquet")) > 0


def test_unit_suffixed():
    assert unit_suffixed("maneuver_amplitude", "stick") == "maneuver_amplitude_stick"
    assert unit_suffixed("maneuver_gamma_deg", "deg") == "maneuver_gamma_deg"
    assert unit_suffixed("maneuver_rate_kt_per_s", "kt/s") == "maneuver_rate_kt_per_s"
    assert unit_suffixed("maneuver_roll_rate_deg_s", "deg/s") == "maneuver_roll_rate_deg_s"


def test_inspect_keeps_points_outside_the_envelope_apart(quick_results, tmp_path):
    """inspect: per stage, the points outside Π (never simulated) are counted on their own,
    consistent with the export and with the stored rows."""
    from clearance.campaign import format_summary
    from clearance.results import inspect_results

    info = inspect_results(quick_results)
    st = info["criteria"]["J_f"]["stages"]
    rows, _, _ = _stored(quick_results, "J_f")
    for s, d in st.items():
        assert d["outside_envelope"] == int((rows[s]["feasible"] == 0).sum())
    s = export_evaluations(quick_results, "J_f", tmp_path / "jf.csv")
    assert s["not_simulated"] == sum(d["outside_envelope"] for d in st.values()) > 0
    text = format_summary(info)
    assert "outside" in next(x for x in text.splitlines() if x.startswith("criterion"))
    line = next(x for x in text.splitlines() if " sobol " in x)
    n_in = st["sobol"]["evaluations"] - st["sobol"]["outside_envelope"]
    assert f" {n_in} " in line and f" {st['sobol']['outside_envelope']} " in line
