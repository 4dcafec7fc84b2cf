"""Chunking of a batch across workers (clearance.search.parallel.BatchRunner.chunks)."""

from __future__ import annotations

import numpy as np
import pytest

from clearance.search.parallel import CHUNKS_PER_WORKER, BatchRunner


def _check_cover(parts: list[tuple[int, int]], size: int) -> None:
    assert parts[0][0] == 0 and parts[-1][1] == size
    assert all(b > a for a, b in parts)
    assert all(parts[k][1] == parts[k + 1][0] for k in range(len(parts) - 1))


@pytest.mark.parametrize("seed", range(5))
def test_chunks_balance_the_work(seed: int) -> None:
    """Contiguous chunks covering the batch, each within one scenario's work of the mean
    (the best a contiguous cut can do), where equal counts are off by far more on runs of
    very different lengths (the OFC band's 7.6-101 s)."""
    rng = np.random.default_rng(seed)
    work = np.where(rng.uniform(size=768) < 0.5, 7.6, 101.0) * rng.uniform(0.5, 1.0, 768)
    work = np.sort(work)  # the batch comes ordered by run length
    r = BatchRunner(None, backend="serial", min_chunk=8)
    r.n_workers = 2
    parts = r.chunks(work.size, work)
    _check_cover(parts, work.size)
    assert len(parts) == 2 * CHUNKS_PER_WORKER
    per = np.array([work[a:b].sum() for a, b in parts])
    assert np.abs(per - work.sum() / len(parts)).max() <= work.max()
    even = np.array([work[a:b].sum() for a, b in r.chunks(work.size)])
    assert np.abs(even - work.sum() / len(parts)).max() > 3 * work.max()


def test_chunks_respect_min_chunk() -> None:
    r = BatchRunner(None, backend="serial", min_chunk=32)
    r.n_workers = 2
    assert r.chunks(64, np.ones(64)) == [(0, 32), (32, 64)]
    assert r.chunks(20, np.ones(20)) == [(0, 20)]
    parts = r.chunks(1000, np.ones(1000))
    _check_cover(parts, 1000)
    assert len(parts) == 2 * CHUNKS_PER_WORKER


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
