"""Tests of the HDF5 results files (clearance.io.storage)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from clearance.errors import StorageError
from clearance.io.storage import (
    FORMAT,
    SCHEMA_VERSION,
    create_results,
    open_results,
)


def _write_example(path, **kw):
    with create_results(path, "lpv-fit", attrs={"seed": 3, "method": "output-error"},
                        **kw) as rf:
        rf.write_array("design/train", "u_mm", np.arange(12.0).reshape(3, 4))
        rf.write_array("design/train", "kind", np.array([0, 1, 2], dtype=np.int64))
        rf.write_array("config", "names", ["a", "bé", "c"])
        rf.write_text("config", "plant", "[plant]\nactuator = \"actuator.toml\"  # ü\n")
        rf.write_attrs("coefficients/fit", {"c0_0": 13.9, "n": 5, "ok": True, "name": "x",
                                            "fields": ["c0_0", "c0_vcas"],
                                            "theta": [1.0, 2.5, -3.0]})
        rf.append_rows("history", "obj", np.array([[0, 1.0], [1, 0.5]]))
        rf.append_rows("history", "obj", np.array([[2, 0.25]]))
        rf.mark_complete()


def test_round_trip(tmp_path) -> None:
    path = tmp_path / "sub" / "r.h5"
    _write_example(path)
    assert path.exists()
    assert not list(path.parent.glob(".*partial"))  # temp file renamed away
    with open_results(path, kind="lpv-fit") as rf:
        a = rf.read_attrs()
        assert a["format"] == FORMAT and a["schema_version"] == SCHEMA_VERSION
        assert a["kind"] == "lpv-fit" and a["status"] == "complete"
        assert a["seed"] == 3 and a["method"] == "output-error"
        assert "created_utc" in a and "completed_utc" in a and a["package_version"]
        np.testing.assert_array_equal(rf.read_array("design/train", "u_mm"),
                                      np.arange(12.0).reshape(3, 4))
        assert rf.read_array("design/train", "kind").dtype == np.int64
        assert rf.read_array("config", "names") == ["a", "bé", "c"]
        assert rf.read_array("/config/", "plant").endswith("# ü\n")
        c = rf.read_attrs("coefficients/fit")
        assert c["c0_0"] == 13.9 and c["n"] == 5 and c["ok"] is True and c["name"] == "x"
        assert c["fields"] == ["c0_0", "c0_vcas"]
        np.testing.assert_array_equal(c["theta"], [1.0, 2.5, -3.0])
        np.testing.assert_array_equal(rf.read_array("history", "obj"),
                                      [[0, 1.0], [1, 0.5], [2, 0.25]])
        assert rf.has("design/train") and rf.has("design/train/u_mm")
        assert not rf.has("nothing")
        with pytest.raises(StorageError, match="r.h5: no dataset /design/nope"):
            rf.read_array("design", "nope")
        with pytest.raises(StorageError, match="read-only"):
            rf.write_attrs("x", {"a": 1})
    # plain h5py reads it too (no clearance needed)
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == FORMAT
        assert f["design/train/u_mm"].shape == (3, 4)


def test_refuses_object_arrays_and_reserved_attrs(tmp_path) -> None:
    with create_results(tmp_path / "r.h5", "lpv-fit") as rf:
        with pytest.raises(TypeError):
            rf.write_array("g", "obj", np.array([{"a": 1}], dtype=object))
        with pytest.raises(TypeError):
            rf.write_attrs("g", {"none": None})
        with pytest.raises(ValueError, match="managed"):
            rf.write_attrs("/", {"status": "complete"})
        rf.write_array("g", "a", [1.0])
        with pytest.raises(StorageError, match="exists already"):
            rf.write_array("g", "a", [2.0])
        rf.write_array("g", "a", [2.0], replace=True)
        rf.mark_complete()


def test_refuse_overwrite_and_overwrite(tmp_path) -> None:
    path = tmp_path / "r.h5"
    _write_example(path)
    with pytest.raises(StorageError, match=r"r\.h5: exists already; pass --overwrite"):
        create_results(path, "lpv-fit")
    # overwrite=True: the old file stays intact until the new one is complete
    rf = create_results(path, "campaign", overwrite=True)
    with open_results(path, kind="lpv-fit") as old:
        assert old.read_attrs()["seed"] == 3
    rf.write_attrs("/", {"seed": 9})
    rf.mark_complete()
    with open_results(path) as new:
        assert new.kind == "campaign" and new.read_attrs()["seed"] == 9
        assert not new.has("design")


def test_unfinished_atomic_file_is_discarded(tmp_path) -> None:
    path = tmp_path / "r.h5"
    with pytest.raises(RuntimeError):
        with create_results(path, "lpv-fit") as rf:
            rf.write_array("g", "a", np.ones(3))
            raise RuntimeError("the fit failed")
    assert not path.exists()
    assert not list(tmp_path.iterdir())


def test_truncated_file(tmp_path) -> None:
    path = tmp_path / "r.h5"
    with create_results(path, "lpv-fit") as rf:
        rf.write_array("g", "big", np.random.default_rng(0).normal(size=(200, 100)))
        rf.write_attrs("g", {"x": 1.0})
        rf.mark_complete()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(StorageError, match=r"r\.h5: .*truncated or corrupt") as ei:
        open_results(path)
    assert "\n" not in str(ei.value)


def test_random_bytes_file(tmp_path) -> None:
    path = tmp_path / "noise.h5"
    path.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(StorageError, match=r"noise\.h5: not an HDF5 file"):
        open_results(path)
    empty = tmp_path / "empty.h5"
    empty.write_bytes(b"")
    with pytest.raises(StorageError, match=r"empty\.h5: not an HDF5 file"):
        open_results(empty)
    with pytest.raises(StorageError, match=r"missing\.h5: no such results file"):
        open_results(tmp_path / "missing.h5")


def test_text_that_is_not_utf8_is_an_error(tmp_path) -> None:
    """A string attribute or dataset whose bytes are not UTF-8 (h5py hands them over as
    surrogates, which no writer of a report or scenario can encode) is a one-line
    StorageError naming the file and the attribute, not text passed on."""
    path = tmp_path / "bad.h5"
    _write_example(path)
    with h5py.File(path, "r+") as f:
        f["coefficients/fit"].attrs.create("name", b"x\xffy", dtype=h5py.string_dtype("utf-8"))
        del f["config/plant"]
        f["config"].create_dataset("plant", data=b"a\xfeb", dtype=h5py.string_dtype("utf-8"))
    with open_results(path) as rf:
        with pytest.raises(StorageError, match=r"bad\.h5.*attribute 'name' of "
                                               r"/coefficients/fit is not valid UTF-8"):
            rf.read_attrs("coefficients/fit")
        with pytest.raises(StorageError, match=r"bad\.h5.*cannot read /config/plant"):
            rf.read_array("config", "plant")
        assert rf.read_array("config", "names") == ["a", "bé", "c"]  # valid text still reads

def test_foreign_hdf5_file(tmp_path) -> None:
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["data"] = np.arange(4)
        f.attrs["creator"] = "someone else"
    with pytest.raises(StorageError, match=r"foreign\.h5: not a clearance results file"):
        open_results(path)


def test_other_schema_version_and_kind(tmp_path) -> None:
    path = tmp_path / "r.h5"
    _write_example(path)
    with pytest.raises(StorageError, match=r"r\.h5: holds 'lpv-fit' results, expected "
                                           r"'campaign'"):
        open_results(path, kind="campaign")
    with h5py.File(path, "r+") as f:
        f.attrs["schema_version"] = np.int64(999)
    with pytest.raises(StorageError, match=r"r\.h5: schema version 999, .* reads version 1"):
        open_results(path)


def test_incremental_file_status(tmp_path) -> None:
    path = tmp_path / "c.h5"
    rf = create_results(path, "campaign", incremental=True)
    assert path.exists()
    rf.append_rows("points", "x", np.zeros((2, 3)))
    with pytest.raises(StorageError, match="do not match"):
        rf.append_rows("points", "x", np.zeros((1, 4)))
    rf.close()
    with pytest.raises(StorageError, match=r"c\.h5: incomplete results \(status 'running'"):
        open_results(path)
    # resume: append, then finish
    with open_results(path, "a", kind="campaign", allow_incomplete=True) as rf:
        assert rf.status == "running"
        assert rf.append_rows("points", "x", np.ones((1, 3))) == 3
        rf.mark_complete()
    with open_results(path) as rf:
        np.testing.assert_array_equal(rf.read_array("points", "x")[:, 0], [0, 0, 1])
    with pytest.raises(StorageError, match="exists already"):
        create_results(path, "campaign", incremental=True)


_WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from clearance.io.storage import create_results
    rf = create_results(sys.argv[1], "campaign", incremental=True)
    rf.write_attrs("meta", {"what": "crash test"})
    i = 0
    while True:
        row = np.array([[i, i * 0.5, -i]], dtype=float)
        rf.append_rows("points", "x", row)
        print(i, flush=True)
        i += 1
        time.sleep(0.01)
""")


def test_appended_rows_survive_sigkill(tmp_path) -> None:
    path = tmp_path / "crash.h5"
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path)], stdout=subprocess.PIPE,
                            text=True)
    try:
        last = -1
        deadline = time.monotonic() + 60.0
        while last < 15 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            last = int(line)
        assert last >= 15, "the writer did not get going"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(StorageError, match="incomplete"):
        open_results(path)
    with open_results(path, kind="campaign", allow_incomplete=True) as rf:
        assert rf.status == "running"
        x = rf.read_array("points", "x")
        assert rf.read_attrs("meta")["what"] == "crash test"
    assert x.shape[0] >= last + 1  # every row reported as flushed is there
    n = x.shape[0]
    np.testing.assert_array_equal(x, np.column_stack([np.arange(n), 0.5 * np.arange(n),
                                                      -np.arange(n)]))
