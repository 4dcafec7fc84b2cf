"""Results files under attack: corrupt internals, concurrent writers, a full disk (issue 17,
items 8, 10 and 11).  Every case is one line ``clearance: error: FILE: ...`` with exit code 2;
a file a live run is writing is never touched; a run stopped by a full disk leaves a file
that ``--resume`` finishes exactly as an uninterrupted run."""

from __future__ import annotations

import errno
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from clearance.campaign import inspect_results, load_campaign, run_campaign
from clearance.io import storage
from clearance.io.lock import LockHeldError, ResultsLock, lock_path, read_owner
from tests.faults.helpers import ROOT, assert_one_line, cli
from tests.test_campaign import _evaluations, _same_rows, tiny

READERS = ("inspect", "inspect-json", "table", "report", "export", "resume")


def _args(which: str, camp: Path, path: Path, tmp: Path) -> list:
    return {
        "inspect": ["inspect", path],
        "inspect-json": ["inspect", path, "--json"],
        "table": ["table", "--results", path, "--quiet"],
        "report": ["report", path, "-o", tmp / "rep", "--no-baseline", "--quiet"],
        "export": ["export-scenario", path, "J_f", "-o", tmp / "wc.toml", "--overwrite"],
        "resume": ["run", camp, "-o", path, "--resume", "--quiet"],
    }[which]


def _same_as(ref: Path, out: Path) -> None:
    a, b = _evaluations(ref), _evaluations(out)
    assert set(a) == set(b)
    for k in a:
        _same_rows(a[k], b[k], k)
    ia, ib = inspect_results(ref), inspect_results(out)
    for k in ("J_f", "J_d", "gap", "threshold", "theta_det", "evaluations", "montecarlo"):
        assert ia[k] == ib[k], k


# ------------------------------------------------------------------------------ corrupt internals


@pytest.mark.parametrize("which", READERS)
def test_missing_status_attribute_is_one_line(which, finished, tmp_path, capsys):
    camp, good = finished
    p = tmp_path / "nostatus.h5"
    shutil.copy(good, p)
    with h5py.File(p, "r+") as f:
        del f.attrs["status"]
    before = p.read_bytes()
    code, _, err = cli(_args(which, camp, p, tmp_path), capsys)
    assert_one_line(code, err, str(p), "status")
    assert p.read_bytes() == before


def _flip(src: Path, dst: Path, offset: int, n: int = 64) -> None:
    data = bytearray(src.read_bytes())
    for i in range(offset, min(offset + n, len(data))):
        data[i] ^= 0xFF
    dst.write_bytes(bytes(data))


def _offsets(path: Path, k: int, seed: int) -> list[int]:
    """k offsets spread over the file (the superblock region excluded: that one is the
    'not an HDF5 file' case of tests/test_campaign.py), reproducible."""
    size = path.stat().st_size
    rng = np.random.default_rng(seed)
    return sorted(int(x) for x in rng.integers(96, size - 64, k))


#: Reads every attribute of every object of a file with h5py alone (no clearance code).
_RAW_WALK = """
import sys, h5py
with h5py.File(sys.argv[1], "r") as f:
    def walk(name, obj):
        for k in obj.attrs.keys():
            try:
                obj.attrs[k]
            except Exception:
                pass
    for k in f.attrs.keys():
        try:
            f.attrs[k]
        except Exception:
            pass
    f.visititems(walk)
"""


def _libhdf5_hangs(path: Path, timeout_s: float = 15.0) -> bool:
    """Whether h5py alone hangs reading the attributes of ``path``: some inverted bytes in an
    HDF5 global heap (where h5py keeps string attributes) send libhdf5's heap decoder into a
    loop that never returns to Python, so no reader can turn it into an error; measured on
    one offset of this test's file (``stages/J_f/de.r2`` ``attribute_units``).  Such a
    corruption is counted apart, never read by the CLI here.  The walk runs with its address
    space capped at 2 GiB: another inverted length field made libhdf5 allocate 4.2 GB for one
    attribute (``.ci/run`` of 2026-12-25, commit 0c45b92); capped, that allocation fails and
    the walk goes on."""
    import resource

    def cap() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    try:
        subprocess.run([sys.executable, "-c", _RAW_WALK, str(path)], capture_output=True,
                       timeout=timeout_s, preexec_fn=cap)
    except subprocess.TimeoutExpired:
        return True
    return False


def _check_flipped(camp: Path, good: Path, tmp: Path, capsys, offsets, readers) -> dict:
    outcomes: dict[str, int] = {}
    for off in offsets:
        p = tmp / f"flip{off}.h5"
        _flip(good, p, off)
        if _libhdf5_hangs(p):
            outcomes["libhdf5-hang"] = outcomes.get("libhdf5-hang", 0) + 1
            continue
        for which in readers:
            _flip(good, p, off)
            code, _, err = cli(_args(which, camp, p, tmp), capsys)  # nothing escapes main
            lines = [ln for ln in err.splitlines() if ln.startswith("clearance: error:")]
            assert "Traceback" not in err, (off, which, err)
            if code == 2:
                assert len(lines) == 1, err
            else:  # flipped bytes in data that no reader checks (e.g. a time history)
                assert code == 0, (off, which, code, err)
            outcomes[f"{which}:{code}"] = outcomes.get(f"{which}:{code}", 0) + 1
    return outcomes


def test_flipped_bytes_are_one_line_or_harmless(finished, tmp_path, capsys):
    """64 bytes inverted at 12 places of a finished file: each reader either works or says
    in one line that the file is corrupt -- never a traceback."""
    camp, good = finished
    # three places in the first kilobytes (the superblock and the root group's metadata)
    # and 12 random ones
    got = _check_flipped(camp, good, tmp_path, capsys, [200, 700, 1800] + _offsets(good, 12, 17),
                         ("inspect-json", "table", "export"))
    print(got)
    assert any(k.endswith(":2") for k in got), got  # some of them did hit the metadata
    assert got.get("libhdf5-hang", 0) <= 1, got  # libhdf5's own hangs stay rare


@pytest.mark.slow
def test_flipped_bytes_many_places_all_readers(finished, tmp_path, capsys):
    camp, good = finished
    got = _check_flipped(camp, good, tmp_path, capsys, _offsets(good, 48, 3), READERS)
    print(got)


# ------------------------------------------------------------------------------ concurrent writers

HOLD = """
import sys, time
sys.path.insert(0, {root!r})
from clearance.io.storage import open_results
rf = open_results({path!r}, "a", allow_incomplete=True)
print("holding", flush=True)
time.sleep(120)
"""


def _holder(path: Path, env: dict | None = None) -> subprocess.Popen:
    """A live writer: another process with the results file open for writing (our lock and
    HDF5's); returns once it holds it."""
    e = {**os.environ, **(env or {})}
    proc = subprocess.Popen([sys.executable, "-c", HOLD.format(root=str(ROOT), path=str(path))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=e)
    line = proc.stdout.readline()
    assert line.strip() == "holding", proc.stderr.read()
    return proc


def _running_copy(good: Path, dst: Path) -> Path:
    shutil.copy(good, dst)
    with h5py.File(dst, "r+") as f:
        f.attrs["status"] = "running"
    return dst


@pytest.mark.parametrize("flags", [["--overwrite"], ["--resume"]])
@pytest.mark.parametrize("hdf5_locking", ["TRUE", "FALSE"])
def test_live_writer_is_never_touched(flags, hdf5_locking, finished, tmp_path, monkeypatch,
                                      capsys):
    """--overwrite or --resume against a file another live process is writing: refused in one
    line naming the owner, the file unchanged -- with HDF5's own locking on or off."""
    camp, good = finished
    p = _running_copy(good, tmp_path / "live.h5")
    monkeypatch.setenv("HDF5_USE_FILE_LOCKING", hdf5_locking)
    proc = _holder(p, {"HDF5_USE_FILE_LOCKING": hdf5_locking})
    try:
        before = p.read_bytes()
        owner = read_owner(p)
        assert owner["pid"] == proc.pid and owner["host"] == socket.gethostname()
        code, _, err = cli(["run", camp, "-o", p, *flags, "--quiet"], capsys)
        line = assert_one_line(code, err, str(p), "is being written by", f"process {proc.pid}")
        assert "lock" in line
        assert p.read_bytes() == before
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("owner", ["dead", "pid-reused"])
def test_stale_lock_of_a_dead_process_is_taken_over(owner, finished, tmp_path, capsys):
    """A lock file left by a killed run (SIGKILL: no clean-up) on this host: nobody holds its
    flock, so it is taken over -- also when its pid now belongs to another live process."""
    camp, good = finished
    p = _running_copy(good, tmp_path / "stale.h5")
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    pid = int(dead) if owner == "dead" else 1  # pid 1 is always alive
    lock_path(p).write_text(json.dumps({"pid": pid, "host": socket.gethostname(),
                                        "started_utc": "2026-01-01T00:00:00Z"}) + "\n")
    code, _, err = cli(["run", camp, "-o", p, "--resume", "--quiet"], capsys)
    assert code == 0, err
    assert not lock_path(p).exists()  # released at the end
    _same_as(good, p)


def test_lock_of_another_host_is_refused(finished, tmp_path, capsys):
    camp, good = finished
    p = _running_copy(good, tmp_path / "nfs.h5")
    lock_path(p).write_text(json.dumps({"pid": 1234, "host": "node17.cluster",
                                        "started_utc": "2026-01-01T00:00:00Z"}) + "\n")
    code, _, err = cli(["run", camp, "-o", p, "--resume", "--quiet"], capsys)
    assert_one_line(code, err, "process 1234 on node17.cluster", "delete it only if")


def test_lock_api(tmp_path):
    p = tmp_path / "x.h5"
    a = ResultsLock(p).acquire()
    assert a.held and read_owner(p)["pid"] == os.getpid()
    # the same process asking again through another object: refused while held (a second
    # writer in one process is as dangerous as in two)
    with pytest.raises(LockHeldError):
        _take_from_child(p)
    a.release()
    assert not lock_path(p).exists() and read_owner(p) is None
    with ResultsLock(p) as b:
        assert b.held
    assert not lock_path(p).exists()


def _take_from_child(p: Path) -> None:
    r = subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT)!r})\n"
                        "from clearance.io.lock import ResultsLock\n"
                        f"ResultsLock({str(p)!r}).acquire()"], capture_output=True, text=True)
    if "LockHeldError" in r.stderr:
        raise LockHeldError(r.stderr.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr


def test_create_results_refuses_a_held_file(tmp_path):
    p = tmp_path / "held.h5"
    rf = storage.create_results(p, "campaign", incremental=True)
    try:
        with pytest.raises(LockHeldError):
            _take_from_child(p)
    finally:
        rf.close()
    assert not lock_path(p).exists()


@pytest.mark.slow
def test_overwrite_against_a_real_live_run(tmp_path):
    """The issue's case: a real run writing its file, then ``run --overwrite`` on it: refused,
    and the live run finishes with the results of an undisturbed run."""
    camp = tiny(tmp_path, mc=6000, mc_batch=8, validation=64)
    ref = tmp_path / "ref.h5"
    run_campaign(load_campaign(camp), ref, quiet=True, stream=open(os.devnull, "w"))
    out = tmp_path / "live.h5"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1",
           "HDF5_USE_FILE_LOCKING": "FALSE"}
    live = subprocess.Popen([sys.executable, "-m", "clearance", "run", str(camp), "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    seen, t0 = "", time.time()
    while "J_f/mc" not in seen:
        line = live.stderr.readline()
        assert line or live.poll() is None, seen
        seen += line
        assert time.time() - t0 < 120
    others = [subprocess.Popen([sys.executable, "-m", "clearance", "run", str(camp), "-o",
                                str(out), *flags, "--quiet"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=env)
              for flags in (["--overwrite"], ["--resume"])]
    for o in others:
        _, err = o.communicate(timeout=120)
        assert o.returncode == 2 and "is being written by" in err, err
    assert live.poll() is None, "the live run ended before the other writers were refused"
    _, err = live.communicate(timeout=300)
    assert live.returncode == 0, err
    _same_as(ref, out)


# ------------------------------------------------------------------------------ full disk

#: What h5py raised on a full tmpfs (measured: clearance run campaigns/quick.toml -o
#: /mnt/2MB-tmpfs/q.h5), the message shortened.
ENOSPC_FLUSH = ("Unable to synchronously flush file (file write failed: time = ..., filename = "
                "'q.h5', file descriptor = 3, errno = 28, error message = 'No space left on "
                "device', buf = 0x0, total write size = 59807, bytes this sub-write = 59807, "
                "offset = 2097152)")


def _disk_full(after: int, exc: BaseException):
    """An h5py.File.flush that fails like a full disk from its ``after``-th call on."""
    orig = h5py.File.flush
    calls = [0]

    def flush(f):
        calls[0] += 1
        if calls[0] >= after:
            raise exc
        return orig(f)

    return orig, flush


class _Exit(BaseException):
    pass


@pytest.mark.parametrize("exc", [RuntimeError(ENOSPC_FLUSH),
                                 OSError(errno.ENOSPC, "No space left on device")],
                         ids=["RuntimeError", "OSError"])
def test_full_disk_is_one_line_and_resumable(exc, finished, tmp_path, monkeypatch, capsys):
    camp, good = finished
    out = tmp_path / "full.h5"
    orig, full = _disk_full(after=25, exc=exc)
    monkeypatch.setattr(h5py.File, "flush", full)
    exits: list[int] = []

    def fake_exit(code):  # the CLI leaves with os._exit when HDF5 cannot close the file
        exits.append(code)
        raise _Exit

    monkeypatch.setattr(os, "_exit", fake_exit)
    with pytest.raises(_Exit):
        cli(["run", camp, "-o", out, "--quiet"], capsys)
    err = capsys.readouterr().err
    assert exits == [2]
    lines = [ln for ln in err.splitlines() if ln.startswith("clearance: error:")]
    assert len(lines) == 1 and "no space left on device" in lines[0] and "--resume" in lines[0]
    assert "Traceback" not in err
    assert storage.wedged_files() == [str(out)]
    assert not lock_path(out).exists()  # released: the next run may take the file
    monkeypatch.setattr(h5py.File, "flush", orig)
    assert storage.close_wedged() == 0  # (the injected failure left HDF5 able to close it)
    code, _, err = cli(["run", camp, "-o", out, "--resume", "--quiet"], capsys)
    assert code == 0, err
    _same_as(good, out)


def _small_tmpfs(tmp_path: Path, size: str) -> Path | None:
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return None
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    return mnt if r.returncode == 0 else None


def test_real_full_disk_exit_2_no_crash(finished, tmp_path):
    """A real full file system (a 600 kB tmpfs; needs root, skipped otherwise): one line,
    exit 2 -- not the segmentation fault (139) of HDF5 closing a file it cannot write -- and
    the partial file, copied elsewhere, resumes to the uninterrupted run's results."""
    camp, good = finished
    mnt = _small_tmpfs(tmp_path, "600k")
    if mnt is None:
        pytest.skip("no tmpfs (needs root); the injected-ENOSPC tests cover the CI path")
    try:
        assert good.stat().st_size > 700_000
        out = mnt / "full.h5"
        r = subprocess.run([sys.executable, "-m", "clearance", "run", str(camp), "-o", str(out),
                            "--quiet"], capture_output=True, text=True, timeout=300,
                           env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=str(tmp_path))
        assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
        assert "Traceback" not in r.stderr
        err = [ln for ln in r.stderr.splitlines() if ln.startswith("clearance: error:")]
        assert len(err) == 1 and "no space left" in err[0], r.stderr
        assert not lock_path(out).exists()
        copy = tmp_path / "copy.h5"
        shutil.copy(out, copy)
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)
    r = subprocess.run([sys.executable, "-m", "clearance", "run", str(camp), "-o", str(copy),
                        "--resume", "--quiet"], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    _same_as(good, copy)



def test_inspect_of_a_live_file_names_the_writer(finished, tmp_path, monkeypatch, capsys):
    """HDF5's own lock keeps a reader out of a file being written; the message names the
    writer from our lock file."""
    camp, good = finished
    p = _running_copy(good, tmp_path / "live.h5")
    monkeypatch.setenv("HDF5_USE_FILE_LOCKING", "TRUE")
    proc = _holder(p, {"HDF5_USE_FILE_LOCKING": "TRUE"})
    try:
        code, _, err = cli(["inspect", p], capsys)
        assert_one_line(code, err, str(p), f"is being written by process {proc.pid}")
    finally:
        proc.kill()
        proc.wait()
