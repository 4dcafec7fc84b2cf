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
    work[:384] *= 3.0  # the first half of the batch is the longer one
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
    assert r.chunks(40, np.ones(40)) == [(0, 20), (20, 40)]
    assert r.chunks(20, np.ones(20)) == [(0, 20)]
    parts = r.chunks(1000, np.ones(1000))
    _check_cover(parts, 1000)
    assert len(parts) == 2 * CHUNKS_PER_WORKER
