"""Interrupts at random moments (issue 17, item 17, and the catalogue's "kills at random
moments"): a Ctrl-C (SIGINT to the whole process group, loky workers included), a SIGTERM or a
SIGKILL at a random time of a real run; the run stops with one message and no traceback (the
loky workers' start-up included), and ``--resume`` ends exactly as an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.faults.helpers import ROOT
from tests.faults.test_results_files import _same_as
from tests.test_campaign import tiny


def _start(camp: Path, out: Path, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "clearance", "run", str(camp), "-o", str(out),
                             "--quiet", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, cwd=str(camp.parent), start_new_session=True)


def _loky_children(pid: int) -> list[int]:
    """The loky worker processes of process ``pid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmd = (d / "cmdline").read_bytes()
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"loky" in cmd:
            out.append(int(d.name))
    return out


def _interrupt_and_resume(camp: Path, ref: Path, out: Path, sig: int,
                          delay_s: float | None, after_worker_s: float = 0.3) -> str:
    """Run, send ``sig`` to the process group ``delay_s`` after the first line (None:
    ``after_worker_s`` after the first loky worker process exists, i.e. while it imports the
    package), resume, compare with ``ref``; returns the interrupted run's stderr."""
    proc = _start(camp, out)
    # the first line comes once the campaign is loaded and the file created; the loky workers
    # start with the first batch after the kernel's warm-up
    first = proc.stderr.readline()
    assert first.startswith("campaign "), first + proc.stderr.read()
    if delay_s is None:
        t0 = time.time()
        while not _loky_children(proc.pid) and proc.poll() is None:
            assert time.time() - t0 < 120, "no loky worker started"
            time.sleep(0.005)
        time.sleep(after_worker_s)  # past Python's start-up, into the imports
    else:
        time.sleep(delay_s)
    if proc.poll() is None:
        os.killpg(proc.pid, sig)  # Ctrl-C reaches the whole process group
    _, err = proc.communicate(timeout=300)
    err = first + err
    if proc.returncode != 0:  # stopped (it may have finished before the signal arrived)
        assert "Traceback" not in err, err
        if sig == signal.SIGKILL:
            assert proc.returncode == -signal.SIGKILL
        elif proc.returncode == -sig:
            # the signal arrived while the interpreter was shutting down after the run (Python
            # restores the default handlers then): harmless only if the run had finished
            from clearance.io.storage import open_results

            with open_results(out, "r", allow_incomplete=True) as rf:
                assert rf.status == "complete", (proc.returncode, err)
        else:
            assert proc.returncode == 130, (proc.returncode, err)
            if "clearance: stopped; continue with: clearance run" not in err:
                # the signal arrived after the run, while its summary was computed or printed:
                # then the run must have finished
                from clearance.io.storage import open_results

                with open_results(out, "r", allow_incomplete=True) as rf:
                    assert rf.status == "complete", (proc.returncode, err)
        r = _start(camp, out, "--resume")
        _, err2 = r.communicate(timeout=300)
        assert r.returncode == 0, err2
        assert "Traceback" not in err2
    _same_as(ref, out)
    return err


@pytest.fixture(scope="module")
def loky_campaign(tmp_path_factory):
    """The tiny campaign on 2 loky workers, and its uninterrupted (serial) results: the
    backend never changes a result."""
    from clearance.campaign import load_campaign, run_campaign

    d = tmp_path_factory.mktemp("interrupts")
    camp = tiny(d, "loky.toml", backend="loky", mc=400, mc_batch=64, validation=64)
    ref = d / "ref.h5"
    serial = tiny(d, "serial.toml", backend="serial", mc=400, mc_batch=64, validation=64)
    # same campaign but for the backend: the stored campaign texts differ, the results not
    with open(os.devnull, "w") as devnull:
        run_campaign(load_campaign(serial), ref, quiet=True, stream=devnull)
    return camp, ref


def test_ctrl_c_while_loky_workers_start(loky_campaign, tmp_path):
    """SIGINT to the process group right as the workers are spawned and import the package:
    before, each worker printed its import traceback (KeyboardInterrupt in an import)."""
    camp, ref = loky_campaign
    for k, after in enumerate((0.2, 0.5)):
        err = _interrupt_and_resume(camp, ref, tmp_path / f"int{k}.h5", signal.SIGINT, None,
                                    after_worker_s=after)
        assert "KeyboardInterrupt" not in err and "Traceback" not in err, err


@pytest.mark.parametrize("sig", [
    pytest.param(signal.SIGINT, marks=pytest.mark.slow), signal.SIGTERM,
    pytest.param(signal.SIGKILL, marks=pytest.mark.slow)], ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_signal_at_a_random_moment(sig, loky_campaign, tmp_path):
    camp, ref = loky_campaign
    delay = float(np.random.default_rng(int(sig)).uniform(0.5, 4.0))
    _interrupt_and_resume(camp, ref, tmp_path / "sig.h5", sig, delay)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_many_random_interrupts(seed, loky_campaign, tmp_path):
    camp, ref = loky_campaign
    rng = np.random.default_rng(100 + seed)
    sig = [signal.SIGINT, signal.SIGTERM, signal.SIGKILL][seed % 3]
    _interrupt_and_resume(camp, ref, tmp_path / "many.h5", sig, float(rng.uniform(0.0, 8.0)))
