"""Splitting a batch across workers (clearance.search.parallel.BatchRunner.groups)."""

from __future__ import annotations

import numpy as np
import pytest

from clearance.search.parallel import CHUNKS_PER_WORKER, BatchRunner


def _check_groups(groups, size: int, block: int) -> None:
    """Each scenario in exactly one group, every group whole blocks of ``block``."""
    allidx = np.sort(np.concatenate(groups))
    np.testing.assert_array_equal(allidx, np.arange(size))
    for g in groups:
        starts = g[::block]
        assert (starts % block == 0).all()
        for s0 in starts:
            blk = g[(g >= s0) & (g < s0 + block)]
            np.testing.assert_array_equal(blk, np.arange(s0, min(size, s0 + block)))


@pytest.mark.parametrize("seed", range(5))
def test_groups_balance_the_work(seed: int) -> None:
    """The blocks dealt in snake order: whole blocks, every scenario once, and on a batch
    ordered by run length (the OFC band's 7.6-101 s) each worker's work within two blocks'
    work of the mean, where contiguous halves of equal counts are off by far more."""
    rng = np.random.default_rng(seed)
    work = np.where(rng.uniform(size=768) < 0.5, 7.6, 101.0) * rng.uniform(0.5, 1.0, 768)
    work = np.sort(work)  # the batch comes ordered by run length
    r = BatchRunner(None, backend="serial", min_chunk=8)
    r.n_workers = 2
    groups = r.groups(work.size, block=64)
    _check_groups(groups, work.size, 64)
    assert len(groups) == 2 * CHUNKS_PER_WORKER
    per = np.array([work[g].sum() for g in groups])
    blocks = np.array([work[k:k + 64].sum() for k in range(0, work.size, 64)])
    assert np.abs(per - work.sum() / len(groups)).max() <= 2 * blocks.max()
    halves = np.array([work[:384].sum(), work[384:].sum()])
    assert np.abs(halves - work.sum() / 2).max() > 3 * np.abs(per - work.sum() / 2).max()


def test_groups_respect_min_chunk_and_blocks() -> None:
    r = BatchRunner(None, backend="serial", min_chunk=32)
    r.n_workers = 2
    assert [g.tolist() for g in r.groups(64, block=32)] == [list(range(32)),
                                                          list(range(32, 64))]
    assert [g.size for g in r.groups(20, block=64)] == [20]
    g3 = r.groups(1000, block=64)
    _check_groups(g3, 1000, 64)
    assert len(g3) == 2 * CHUNKS_PER_WORKER
    r.n_workers = 3  # snake order: blocks 0 1 2 2 1 0 0 1 ...
    gs = r.groups(90, block=10)
    assert gs[0].tolist() == [*range(0, 10), *range(50, 70)]


def test_ordering_by_length_changes_no_result(plant, fdd) -> None:
    """The runner orders a batch by run length and puts the summaries back: the same arrays,
    bit for bit, as one in-process simulation of the batch in its own order."""
    from clearance.search.parallel import simulate_summary
    from clearance.simulation.scenario import ScenarioBatch, parse_scenario

    scen = []
    for k, (dur, kind) in enumerate([(9.0, "liquid"), (3.0, "none"), (6.0, "solid"),
                                     (3.5, "liquid"), (8.0, "none"), (4.0, "solid")]):
        fault = ({"kind": "none"} if kind == "none" else
                 {"kind": kind, "amplitude_mm": 2.0, "frequency_hz": 2.0, "phase_deg": 30.0,
                  "onset_s": 1.5})
        scen.append(parse_scenario({
            "flight": {"vcas_kt": 280.0, "altitude_ft": 30000.0, "mass_kg": 120000.0,
                       "xcg_frac_mac": 0.25},
            "maneuver": {"kind": "level"},
            "wind": {"kind": "dryden", "intensity": "light", "seed": 11 + k},
            "fault": fault, "run": {"duration_s": dur, "seed": 100 + k}}, source=str(k)))
    batch = ScenarioBatch.from_scenarios(scen)
    want = simulate_summary(batch, plant, fdd, threads=1)
    got = BatchRunner(plant, backend="serial")(batch, fdd)
    for f in ("alarm", "identified", "t_identify_s", "max_theta", "theta_det", "t_fault_s"):
        np.testing.assert_array_equal(getattr(got, f), getattr(want, f))


def test_joblib_failing_during_an_interrupt_is_the_interrupt(plant, fdd) -> None:
    """A Ctrl-C while joblib starts its executor's manager thread made joblib's abort raise
    ``RuntimeError: cannot join thread before it is started`` (seen in
    tests/faults/test_interrupts.py): the runner turns an error raised while an interrupt
    was handled into that interrupt, and closing the broken pool does not raise; any other
    error passes unchanged."""
    from clearance.bench import bench_batch

    class Broken:
        def __init__(self, during_interrupt: bool):
            self.during = during_interrupt

        def __call__(self, tasks):
            if not self.during:
                raise RuntimeError("plain failure")
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise RuntimeError("cannot join thread before it is started") from None

        def __exit__(self, *a):
            raise RuntimeError("cannot join thread before it is started")

    b = bench_batch(256, 1.0)
    r = BatchRunner(plant, backend="loky", n_jobs=2)
    r.n_workers = 2
    r.start = lambda: None  # noqa: E731 - no real pool
    r._parallel = Broken(True)
    with pytest.raises(KeyboardInterrupt):
        r._run(b, fdd)
    r.close()  # the broken pool's shutdown error is not raised after an interrupt
    r2 = BatchRunner(plant, backend="loky", n_jobs=2)
    r2.n_workers = 2
    r2.start = lambda: None  # noqa: E731
    r2._parallel = Broken(False)
    with pytest.raises(RuntimeError, match="plain failure"):
        r2._run(b, fdd)
    with pytest.raises(RuntimeError, match="cannot join"):
        r2.close()  # without an interrupt nothing is hidden
