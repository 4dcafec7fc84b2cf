"""The kernel's named boundary: row constants agree with the row lists, one channel list,
the profiling build times every phase without changing a result, and the plain-C anchor of
``clearance bench --anchor`` takes the kernel's decisions."""

from __future__ import annotations

import numpy as np
import pytest

from clearance.bench import bench_batch
from clearance.simulation import engine
from clearance.simulation import kernel as K
from clearance.simulation.engine import simulate


@pytest.mark.parametrize("rows, prefix", [(K.FIN_ROWS, "F_"), (K.IIN_ROWS, "I_"),
                                          (K.FOUT_ROWS, "FO_"), (K.IOUT_ROWS, "IO_"),
                                          (K.REC_CHANNELS, "CH_"), (K.DFT_TABLE_ROWS, "T_"),
                                          (K.PHASES, "P_")])
def test_row_constants_name_their_rows(rows, prefix):
    for k, name in enumerate(rows):
        assert getattr(K, prefix + name.upper()) == k, name
    assert len({getattr(K, prefix + n.upper()) for n in rows}) == len(rows)


def test_one_channel_list():
    assert engine.REC_NAMES is K.REC_CHANNELS
    import dataclasses

    from clearance.simulation.result import TimeHistory

    fields = {f.name for f in dataclasses.fields(TimeHistory)}
    assert set(K.REC_CHANNELS) <= fields


# slow: the profiling build is a kernel compile of its own (about 58 s of CPU in CI, which
# stays under 20 minutes only without it); `python -m pytest -m slow` runs it
@pytest.mark.slow
def test_profiling_build_times_the_phases_and_changes_nothing(plant, fdd):
    b = bench_batch(96, 6.0)
    for mode in ("closed_loop", "open_loop"):
        p: dict[str, int] = {}
        timed = simulate(b, plant, fdd, mode=mode, profile=p, block=32, threads=2)
        plain = simulate(b, plant, fdd, mode=mode)
        assert set(p) == set(K.PHASES)
        ran = {"rng_wind", "wind", "maneuver", "fault", "actuator", "rng_sensor",
               "fdd_chain", "decision", "dft_bank"} | ({"control_law", "airframe"}
                                                       if mode == "closed_loop" else set())
        assert all(p[k] > 0 for k in ran), p
        for name in ("alarm", "t_detect_s", "identified", "t_identify_s", "id_bin",
                     "max_theta", "max_theta_window"):
            assert np.asarray(getattr(timed, name)).tobytes() == \
                np.asarray(getattr(plain, name)).tobytes(), name


def test_c_anchor_takes_the_kernel_decisions(plant, fdd):
    from clearance.bench_anchor import _flushes_subnormals, build, run_open_loop

    lib, note = build()
    if lib is None:
        pytest.skip(note)
    # the -ffast-math library must not switch the process to flush-to-zero (the kernel's
    # results in this process would change); build() checks it, and so does this test
    assert not _flushes_subnormals()
    b = bench_batch(160, 10.0)
    k = simulate(b, plant, fdd, mode="open_loop")
    a = run_open_loop(lib, b, plant, fdd, threads=2)
    io = a["iout"]
    det = np.where(k.alarm, np.round(np.nan_to_num(k.t_detect_s) / fdd.ts_s), -1)
    np.testing.assert_array_equal(io[K.IO_T_DET_STEP], det.astype(np.int64))
    np.testing.assert_array_equal(io[K.IO_ID_BIN], k.id_bin)
    np.testing.assert_array_equal(io[K.IO_ID_STEP] >= 0, k.identified)
    # the C library's sin/cos/log against the kernel's polynomials: round-off only
    np.testing.assert_allclose(a["fout"][K.FO_MAX_THETA], k.max_theta, rtol=1e-9)
    assert k.alarm.any() and k.identified.any() and (~k.alarm).any()
