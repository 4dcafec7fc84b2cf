"""Tuned DFT identification variables (``[tuning.variables]``, docs/tuning-variables.md).

The library's replay with each candidate's own bank parameters is compared with the simulator
(kernel backend) run with ``fdd._replace(a_id_mm=...)`` on the same scenarios: ϑ_det (1e-12
relative, as tests/tuning/test_library_identification.py), the named bin and the wrong-bin flag
(exactly: integers).  The scenarios are weak OFCs over the band (0.3-1.5 mm, light to severe
turbulence) on which A_id matters: at A_id = 0.2 the bank names several of them in a wrong bin
that it names right, later or not at all, at 0.7.  The parsing tests go through the CLI's exit-2
path; a tiny tuning campaign with a tuned a_id_mm runs end to end and exports its design.
"""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.cli import main
from clearance.errors import ConfigError
from clearance.fdd.params import load_fdd
from clearance.simulation.engine import simulate
from clearance.simulation.scenario import ScenarioBatch, parse_scenario
from clearance.tuning.campaign import load_tuning_campaign
from clearance.tuning.library import build_library, evaluate_tunings, identify_offline
from clearance.tuning.nsga import decode_variables
from clearance.tuning.spec import VARIABLE_KEYS
from tests.tuning.test_library_identification import _solid
from tests.tuning.test_tuning_campaign import ROOT, _run, tiny_tuning

#: (frequency [Hz], amplitude [mm], kind, turbulence, seed): level-cruise OFCs.  Simulated with
#: the shipped FDD file and A_id = 0.2, the bank names 0, 1, 4, 6, 8 and 10 in a wrong bin, all
#: twelve by ϑ_det 1.01; with its A_id = 0.7, only 8 and 10 are named wrongly, but 3 and 7 are
#: not identified and 1, 2, 4 and 9 late (ϑ_det > 1).
WEAK = [(0.234, 0.32, "solid", "moderate", 2001), (4.666, 0.30, "solid", "severe", 2005),
        (3.345, 0.51, "solid", "moderate", 2007), (0.223, 0.45, "liquid", "moderate", 2010),
        (2.853, 0.77, "solid", "light", 2015), (0.337, 1.17, "liquid", "moderate", 2016),
        (1.520, 0.67, "solid", "severe", 2017), (7.364, 0.73, "solid", "moderate", 2019),
        (0.481, 1.05, "solid", "severe", 2023), (2.339, 0.62, "liquid", "light", 2000),
        (0.487, 0.36, "solid", "severe", 2029), (0.732, 0.48, "solid", "light", 2027)]


def _scenarios(with_fault_free: bool = True) -> ScenarioBatch:
    scen = []
    for k, (f, a, kind, wind, seed) in enumerate(WEAK):
        d = _solid(f, a, seed, wind=wind)
        d["fault"]["kind"] = kind
        scen.append(parse_scenario(d, source=f"weak[{k}]"))
    if with_fault_free:  # two fault-free runs: J_f (and so J_th = J_f + κ gap) is not 0
        for k in range(2):
            d = _solid(1.0, 1.0, 3000 + k, wind="severe")
            del d["fault"]
            d["run"]["duration_s"] = 12.0
            scen.append(parse_scenario(d, source=f"free[{k}]"))
    return ScenarioBatch.from_scenarios(scen)


@pytest.fixture(scope="module")
def weak(plant, fdd):
    """The batch, its library (each OFC its own fault case) and the number of OFCs."""
    batch = _scenarios()
    n = len(WEAK)
    case = np.concatenate([np.arange(n), np.full(batch.size - n, -1)])
    return batch, build_library(batch, case, plant, fdd), n


def _sim(batch, plant, fdd, n):
    s = simulate(batch, plant, fdd)
    return (np.where(np.isfinite(s.theta_det[:n]), s.theta_det[:n], 10.0), s.id_bin[:n],
            (s.identified & ~s.frequency_correct)[:n])


def test_library_with_tuned_a_id_is_the_simulator(weak, plant, fdd):
    """(b), (c): one population, A_id 0.2 and 0.5 (one repeated, one at a lower J_th: the
    dedupe on (scenario, start, bank parameters)); ϑ_det, the bin and the wrong-bin flag of
    every OFC are the simulator's with that A_id and J_th."""
    batch, lib, n = weak
    a_id = np.array([0.2, 0.5, 0.2, 0.5])
    thr = fdd.threshold * np.array([1.0, 1.0, 1.0, 0.9])
    X = np.tile([fdd.alpha, fdd.beta, fdd.gamma_per_s], (4, 1))
    ev = evaluate_tunings(lib, X, fdd, thresholds=thr, n_cases=n,
                          variables={"a_id_mm": a_id}, bins=True)
    flags = []
    for p in range(4):
        th, b, wrong = _sim(batch, plant, fdd._replace(a_id_mm=float(a_id[p]),
                                                       threshold=float(thr[p])), n)
        np.testing.assert_allclose(ev.theta_det[p], th, rtol=1e-12, atol=0, err_msg=str(p))
        np.testing.assert_array_equal(ev.id_bin[p, :n], b, err_msg=str(p))
        np.testing.assert_array_equal(ev.wrong_bin[p, :n], wrong, err_msg=str(p))
        assert ev.wrong_bins[p] == wrong.sum()
        assert ev.frequency_error[p] == wrong.sum() / n
        flags.append(wrong)
    # the test can fail: A_id changes what is named, and the library would miss it on the
    # campaign's grid (A_id 0.7) for every candidate
    assert flags[0].sum() > flags[1].sum() >= 0 and flags[0].any()
    assert (ev.theta_det[0] != ev.theta_det[1]).any()
    ev0 = evaluate_tunings(lib, X, fdd, thresholds=thr, n_cases=n)
    assert (ev0.theta_det[0] != ev.theta_det[0]).any()
    # the fault-free runs are no ϑ_det scenarios: never named
    assert (ev.id_bin[:, n:] == -1).all() and not ev.wrong_bin[:, n:].any()


def test_bins_with_restart_windows(weak, plant, fdd):
    """The named bin is the grid's with dft_hop = 1 too (the kernel's columns are the bins)."""
    batch, _, n = weak
    f1 = fdd._replace(dft_hop=1, dft_first_deferral=0.0)
    lib = build_library(batch, np.concatenate([np.arange(n), [-1, -1]]), plant, f1)
    X = np.array([[f1.alpha, f1.beta, f1.gamma_per_s]] * 2)
    ev = evaluate_tunings(lib, X, f1, thresholds=np.full(2, f1.threshold), n_cases=n,
                          variables={"a_id_mm": np.array([0.3, 0.7])}, bins=True)
    for p, a in enumerate((0.3, 0.7)):
        th, b, wrong = _sim(batch, plant, f1._replace(a_id_mm=a), n)
        np.testing.assert_allclose(ev.theta_det[p], th, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(ev.id_bin[p, :n], b)
        np.testing.assert_array_equal(ev.wrong_bin[p, :n], wrong)


def test_a_id_acts_on_the_bank_only(weak, fdd):
    """(d): candidates that differ only in A_id have the same θ statistics bit for bit (J_f,
    J_d, J_th, detection delays), and ϑ_det of every OFC does not increase as A_id falls; the
    wrong names grow (the reason for the frequency-error constraint)."""
    _, lib, n = weak
    a_id = np.array([1.0, 0.85, 0.7, 0.55, 0.4, 0.3, 0.2, 0.1])
    X = np.tile([fdd.alpha, fdd.beta, fdd.gamma_per_s], (a_id.size, 1))
    ev = evaluate_tunings(lib, X, fdd, kappa=0.5, n_cases=n, variables={"a_id_mm": a_id})
    for f in ("J_f", "J_d", "gap_normalized", "threshold", "td_worst", "tdn_worst",
              "worst_f", "worst_d"):
        v = getattr(ev, f)
        assert (v == v[0]).all(), f
    assert ev.J_f[0] > 0.0 and np.isfinite(ev.J_d[0])
    d = np.diff(ev.theta_det, axis=0)  # A_id falling from row to row
    assert (d <= 0.0).all(), np.argwhere(d > 0)
    assert (ev.theta_det[-1] < ev.theta_det[0]).sum() >= 3
    assert ev.wrong_bins[-1] > ev.wrong_bins[0]


def test_dedupe_builds_one_bank_per_parameter_vector(weak, fdd, monkeypatch):
    """identify_offline runs one compiled call per distinct grid, each on its own pairs."""
    from clearance.tuning import library as LB

    _, lib, n = weak
    calls = []
    orig = LB._identify_pairs

    def spy(values, offsets, rod, keys, n_steps, grid, window):
        calls.append((float(grid.threshold_mm[0]), len(keys)))
        return orig(values, offsets, rod, keys, n_steps, grid, window)

    monkeypatch.setattr(LB, "_identify_pairs", spy)
    X = np.tile([fdd.alpha, fdd.beta, fdd.gamma_per_s], (5, 1))
    ev = evaluate_tunings(lib, X, fdd, n_cases=n,
                          variables={"a_id_mm": np.array([0.3, 0.6, 0.3, 0.6, 0.6])})
    assert len(calls) == 2 and calls[0][0] < calls[1][0]
    assert all(k == n for _, k in calls)  # one start per OFC: the repeats are computed once
    assert (ev.theta_det[0] == ev.theta_det[2]).all() and (ev.theta_det[1] == ev.theta_det[4]).all()
    # identify_offline without groups: the former single-grid call
    starts = np.full((1, lib.size), -1, np.int64)
    assert (identify_offline(lib.values, lib.offsets, starts, lib.n_steps,
                             LB.dft_grid_from_params(fdd), fdd.window) == -1).all()


# ---------------------------------------------------------------- the campaign file

VARIABLES = """
[tuning.variables]
{body}
"""


def _with_variables(tmp_path: Path, body: str, name: str = "tv.toml", **kw) -> Path:
    p = tiny_tuning(tmp_path, name=name, **kw)
    p.write_text(p.read_text() + VARIABLES.format(body=body), encoding="utf-8")
    return p


def test_parse_variables(tmp_path):
    p = _with_variables(tmp_path, "a_id_mm = [0.4, 0.9]\ndft_dominance = [0.5, 1.5]\n"
                                  "dft_dominance_confirmed = [0.2, 1.0]")
    tc = load_tuning_campaign(p)
    assert tc.tuning.variables == (("a_id_mm", 0.4, 0.9), ("dft_dominance", 0.5, 1.5),
                                   ("dft_dominance_confirmed", 0.2, 1.0))
    # the confirmed factor is capped at the dominance factor (the FDD file's rule)
    v = decode_variables(np.array([[0.5, -1.0, 0.6, 0.7, 0.9], [0.5, -1.0, 2.0, 1.2, 0.3]]),
                         tc.tuning.variables)
    np.testing.assert_array_equal(v["dft_dominance_confirmed"], [0.7, 0.3])
    np.testing.assert_array_equal(v["a_id_mm"], [0.6, 0.9])  # clipped to its range
    # without the table: nothing tuned
    assert load_tuning_campaign(tiny_tuning(tmp_path, name="plain.toml")).tuning.variables == ()


def test_quick_tuning_example_block_parses(tmp_path):
    """The commented-out [tuning.variables] block of campaigns/quick-tuning.toml, uncommented,
    is a valid table (every key, the FDD file's ranges); commented, nothing is tuned."""
    src = ROOT / "campaigns" / "quick-tuning.toml"
    assert load_tuning_campaign(src).tuning.variables == ()
    lines = src.read_text(encoding="utf-8").splitlines()
    start = lines.index("# [tuning.variables]")
    block = []
    for line in lines[start:]:
        if not line.startswith("# "):
            break
        block.append(line[2:])
    assert len([b for b in block if not b.startswith(" ")]) == 1 + len(VARIABLE_KEYS)
    p = tmp_path / "qt.toml"
    p.write_text("\n".join(lines[:start] + block + lines[start + len(block):]) + "\n",
                 encoding="utf-8")
    tc = load_tuning_campaign(p)
    assert [n for n, _, _ in tc.tuning.variables] == list(VARIABLE_KEYS)


@pytest.mark.parametrize("body, needle", [
    ("a_id_mn = [0.4, 0.9]", "[tuning.variables.a_id_mn] unknown key 'a_id_mn' "
                             "(did you mean 'a_id_mm'?)"),
    ("a_per_s = [5.0, 20.0]", "[tuning.variables.a_per_s] unknown key"),
    ("a_id_mm = [0.9, 0.4]", "[tuning.variables.a_id_mm] expected [lo, hi] with lo < hi"),
    ("a_id_mm = [0.7, 0.7]", "[tuning.variables.a_id_mm] expected [lo, hi] with lo < hi"),
    ("a_id_mm = 0.7", "[tuning.variables.a_id_mm] expected [lo, hi]"),
    ("a_id_mm = [0.0, 0.9]", "[tuning.variables.a_id_mm] [0, 0.9] reaches a_id_mm = 0"),
    ("dft_edge_deferral = [0.0, 0.4]", "[tuning.variables.dft_edge_deferral]"),
    # the campaign's FDD file has dft_dominance = 1: a confirmed factor above it is refused
    ("dft_dominance_confirmed = [0.2, 1.2]", "[tuning.variables.dft_dominance_confirmed]"),
    # the rod veto needs dft_dominance > 0: the range's lower end 0 is refused
    ("dft_dominance = [0.0, 1.0]", "[tuning.variables.dft_dominance]"),
])
def test_bad_variables_are_one_line_errors(tmp_path, capsys, body, needle):
    p = _with_variables(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        load_tuning_campaign(p)
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    assert main(["run", str(p), "-o", str(tmp_path / "b.h5"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "b.h5").exists()


# ---------------------------------------------------------------- end to end


def test_tuning_with_a_id_end_to_end(tmp_path, capsys):
    """(e): a tiny tuning campaign with a_id_mm tuned: the search vectors, the generations,
    the fronts and the designs carry it, the verification clearance simulates with it, and
    export-fdd writes it."""
    camp = _with_variables(tmp_path, "a_id_mm = [0.4, 0.9]", max_iterations=2)
    out = tmp_path / "tv.h5"
    info = _run(camp, out)
    t = info["tuning"]
    a = t["variables"]["a_id_mm"]
    assert 0.4 <= a <= 0.9 and a != load_fdd().a_id_mm
    assert t["wrong_bins"] == 0 and all("variables" in h for h in t["history"])
    with h5py.File(out, "r") as f:
        its = sorted(int(i) for i in f["tuning/iterations"])
        g = f[f"tuning/iterations/{its[-1]}"]
        rows = g["generations"][()]
        assert rows["x"].shape[1] == 3 and rows["G"].shape[1] == 2
        np.testing.assert_array_equal(rows["variables"][:, 0], np.clip(rows["x"][:, 2], 0.4, 0.9))
        assert (rows["variables"] >= 0.4).all() and (rows["variables"] <= 0.9).all()
        assert len(np.unique(rows["variables"])) > 1
        ch = json.loads(g.attrs["chosen_json"])
        assert ch["variables"]["a_id_mm"] == a and ch["wrong_bins"] == 0
        assert g["front_variables"].shape == (g["front_X"].shape[0], 1)
        np.testing.assert_array_equal(f["tuning/front_variables"][()][:, 0],
                                      f["tuning/front_X"][()][:, 2])
        assert list(f["tuning"].attrs["variables"]) == ["a_id_mm"]
        ver_fdd = g["verification"].attrs["fdd_toml"]
    assert f"a_id_mm = {a!r}" in ver_fdd  # the verification simulated the tuned A_id
    dst = tmp_path / "tuned.toml"
    args = ["export-fdd", str(out), "-o", str(dst)] + ([] if t["verified"]
                                                        else ["--allow-unverified"])
    assert main(args) == 0
    capsys.readouterr()
    exported = load_fdd(dst)
    assert exported.a_id_mm == a
    assert (exported.alpha, exported.beta, exported.gamma_per_s, exported.threshold) == (
        t["alpha"], t["beta"], t["gamma"], t["J_th"])
    header = " ".join(line[2:] for line in dst.read_text().split("[fdd]")[0].splitlines())
    assert f"Also tuned, the DFT identification ([tuning.variables], docs/tuning-variables.md): " \
        f"a_id_mm = {a:.6g}" in header
    assert main(["inspect", str(out)]) == 0
    assert "tuned DFT variables: a_id_mm = " in capsys.readouterr().out


def test_runs_without_variables_store_no_new_columns(tuning_results):
    """A run without [tuning.variables] stores what it stored before (no new columns)."""
    with h5py.File(tuning_results, "r") as f:
        rows = f["tuning/iterations/0/generations"][()]
        assert "variables" not in rows.dtype.names and rows["x"].shape[1] == 2
        assert rows["G"].ndim == 1 and "wrong_bins" not in rows.dtype.names
        assert "front_variables" not in f["tuning"] and "variables" not in f["tuning"].attrs
        s = json.loads(f["tuning"].attrs["summary_json"])
        assert "variables" not in s and "wrong_bins" not in s
        assert "variables" not in json.loads(f["tuning/iterations/0"].attrs["chosen_json"])
