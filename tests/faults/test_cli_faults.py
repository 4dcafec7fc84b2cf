"""Command-line outputs under attack: --plot paths, exports onto existing files, a diverged run
in text mode, a closed pipe (issue 17, items 5, 9, 13 and 15)."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from clearance.cli import _print_summary
from tests.faults.helpers import ROOT, SCENARIO, assert_one_line, cli, run_subprocess

# ------------------------------------------------------------------------------ --plot


def test_plot_onto_a_directory_is_refused(tmp_path, capsys):
    d = tmp_path / "figs"
    d.mkdir()
    code, _, err = cli(["simulate", SCENARIO, "--plot", d], capsys)
    assert_one_line(code, err, f"--plot {d}", "is a directory")
    assert not (tmp_path / "figs.png").exists()


def test_plot_without_suffix_prints_the_file_it_writes(tmp_path, capsys):
    code, out, err = cli(["simulate", SCENARIO, "--plot", tmp_path / "fig"], capsys)
    assert code == 0, err
    written = tmp_path / "fig.png"
    assert written.exists() and written.stat().st_size > 10_000
    assert f"plot              {written}" in out


def test_plot_unknown_format_refused(tmp_path, capsys):
    code, _, err = cli(["simulate", SCENARIO, "--plot", tmp_path / "fig.xyz"], capsys)
    assert_one_line(code, err, "--plot", ".png")


def test_plot_unwritable_is_one_line(tmp_path, capsys):
    """The plot's directory cannot be created (its parent is a file): a real OSError of the
    file system, one line."""
    f = tmp_path / "a-file"
    f.write_text("x")
    code, _, err = cli(["simulate", SCENARIO, "--plot", f / "fig.png"], capsys)
    assert_one_line(code, err, "--plot", "cannot write")


def test_plot_on_a_read_only_filesystem(tmp_path, capsys):
    """The issue's case, a read-only file system (a read-only tmpfs; needs root)."""
    mnt = tmp_path / "ro"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a read-only tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {r.stderr.strip()}")
    try:
        code, _, err = cli(["simulate", SCENARIO, "--plot", mnt / "fig.png"], capsys)
        assert_one_line(code, err, "--plot", "cannot write", "Read-only file system")
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


# ------------------------------------------------------------------------------ exports


def test_export_scenario_refuses_existing_files(finished, tmp_path, capsys):
    _, res = finished
    s = tmp_path / "wc.toml"
    side = tmp_path / "wc.fdd.toml"
    code, _, err = cli(["export-scenario", res, "theta_det/liquid-1.5", "-o", s], capsys)
    assert code == 0, err
    assert s.exists() and side.exists()  # the run's J_th: the side file is written too
    for p in (s, side):
        p.write_text("# mine\n", encoding="utf-8")
    code, _, err = cli(["export-scenario", res, "theta_det/liquid-1.5", "-o", s], capsys)
    assert_one_line(code, err, str(s), "exists already", "--overwrite")
    assert s.read_text() == "# mine\n" and side.read_text() == "# mine\n"
    # only the side file exists: refused as well, before the scenario file is written
    s.unlink()
    code, _, err = cli(["export-scenario", res, "theta_det/liquid-1.5", "-o", s], capsys)
    assert_one_line(code, err, str(side), "exists already")
    assert not s.exists() and side.read_text() == "# mine\n"
    code, _, err = cli(["export-scenario", res, "theta_det/liquid-1.5", "-o", s, "--overwrite"],
                       capsys)
    assert code == 0, err
    assert "[fault]" in s.read_text() and "[fdd]" in side.read_text()


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    from clearance.tuning.campaign import load_tuning_campaign, run_tuning
    from tests.tuning.test_tuning_campaign import tiny_tuning

    d = tmp_path_factory.mktemp("faults-tuning")
    camp = tiny_tuning(d, max_iterations=1)
    out = d / "tt.h5"
    with open(os.devnull, "w") as devnull:
        run_tuning(load_tuning_campaign(camp), out, quiet=True, stream=devnull)
    return out


def test_export_fdd_refuses_an_existing_file(tuned, tmp_path, capsys):
    dst = tmp_path / "fdd.toml"
    dst.write_text("# my design\n", encoding="utf-8")
    code, _, err = cli(["export-fdd", tuned, "-o", dst, "--allow-unverified"], capsys)
    assert_one_line(code, err, str(dst), "exists already", "--overwrite")
    assert dst.read_text() == "# my design\n"
    code, _, err = cli(["export-fdd", tuned, "-o", dst, "--allow-unverified", "--overwrite"],
                       capsys)
    assert code == 0, err
    assert "[fdd]" in dst.read_text()


# ------------------------------------------------------------------------------ divergence


def test_diverged_run_in_text_mode(capsys):
    """A run whose state diverged has no max θ (its outputs are void): the text summary says
    DIVERGED instead of failing on the missing number (JSON mode was already honest)."""
    from clearance.fdd.params import load_fdd
    from clearance.simulation.engine import simulate
    from clearance.simulation.plant import load_plant
    from clearance.simulation.scenario import ScenarioBatch, load_scenario

    res = simulate(ScenarioBatch.from_scenarios([load_scenario(SCENARIO)]), load_plant(),
                   load_fdd())
    # the outputs of a run that diverged at 3.2 s (what the kernel reports for one)
    div = dataclasses.replace(res, diverged=np.array([True]), diverged_step=np.array([320]),
                              max_theta=np.array([np.nan]),
                              max_theta_window=np.array([np.nan]))
    s = div.summary(0)
    assert s["diverged"] and s["max_theta"] is None and s["diverged_at_s"] == pytest.approx(3.2)
    _print_summary("x.toml", s, None)
    out = capsys.readouterr().out
    assert "max θ = —" in out and "DIVERGED at       3.20 s" in out


# ------------------------------------------------------------------------------ closed pipe


@pytest.mark.parametrize("cmd", ["inspect", "maneuvers"])
def test_closed_stdout_is_quiet(cmd, finished):
    """``clearance inspect FILE | head -0``: the reader is gone before the output is written;
    no BrokenPipeError traceback, exit 141 (128 + SIGPIPE, what a killed writer reports)."""
    _, res = finished
    args = [cmd, res] if cmd == "inspect" else [cmd]
    e = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "clearance", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=e)
    proc.stdout.close()  # like `head` exiting at once
    err = proc.stderr.read().decode()
    proc.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipe" not in err, err
    assert proc.returncode == 141, (proc.returncode, err)


def test_head_of_json_output(finished):
    """A real pipe into head: the first line arrives, nothing on stderr."""
    _, res = finished
    e = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run(f"{sys.executable} -m clearance inspect {res} --json | head -1",
                       shell=True, capture_output=True, text=True, env=e, timeout=120)
    assert r.stdout.strip() == "{" and "Traceback" not in r.stderr, r.stderr


def test_json_summary_of_a_simulation_still_complete(capsys):
    r = run_subprocess(["simulate", SCENARIO, "--json"])
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["alarm"] is True
