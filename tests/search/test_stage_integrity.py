"""Stage integrity (issue 13): a stage is complete only when it holds what its method and budget
imply; an interrupt (SIGINT) at any moment -- inside scipy's sampler set-up too -- never leaves
incomplete work marked complete, and ``--resume`` ends with exactly the uninterrupted rows.

The interrupt test is property-style: the moment is drawn at random among the Python and C
function calls of the uninterrupted run (a profile hook raises SIGINT at the k-th call), so it
lands in the sampler initialisation, the method's loop, the HDF5 writes and the summary alike.
The evaluator is a cheap deterministic function (no simulation): the stage machinery is what
is tested.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from clearance.errors import StorageError
from clearance.interrupts import deferred_signals
from clearance.io.storage import create_results, open_results
from clearance.search.criteria import Criterion, Evaluation
from clearance.search.optimizers import run_search
from clearance.search.space import SearchSpace
from clearance.search.stage import (
    RecordedProblem,
    check_stage,
    recheck_on_resume,
    stage_problems,
    stage_rows,
)
from tests.search.helpers import cruise_spec

GROUP = "stages/J_f/s"
METHODS = {
    "montecarlo": {"samples": 48, "sampler": "sobol", "batch": 8},
    "differential_evolution": {"population": 8, "generations": 3},
    "pymoo_ga": {"population": 8, "generations": 3},
    "multistart": {"starts": 8, "refine": 2, "iterations": 2},
}


class FakeEvaluator:
    """A smooth deterministic "criterion" of the points (two noise seeds)."""

    def __call__(self, X: np.ndarray) -> Evaluation:
        u = np.sin(np.arange(1, X.shape[1] + 1) * 0.37)
        base = np.tanh(X @ u / 1e5)
        sv = np.stack([base, base * 0.99], axis=1)
        n = X.shape[0]
        return Evaluation(sv.max(axis=1), sv, np.zeros(n, np.int64), np.zeros(n, np.int64), {})


@pytest.fixture(autouse=True)
def _default_sigint():
    """These tests need Ctrl-C to raise KeyboardInterrupt; a process started in the background
    of a non-interactive shell inherits SIGINT ignored (Python then installs no handler)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@pytest.fixture(scope="module")
def crit(plant):
    return Criterion(name="J_f", kind="false_alarm", space=SearchSpace(cruise_spec(),
                                                                        plant.envelope),
                     noise_seeds=(1, 2))


def _run(path: Path, crit, method: str, opts: dict) -> None:
    rf = (open_results(path, "a", kind="campaign", allow_incomplete=True) if path.exists()
          else create_results(path, "campaign", incremental=True))
    try:
        a = recheck_on_resume(rf, GROUP, crit.space)
        if a.get("status") == "complete":
            return
        prob = RecordedProblem(crit, FakeEvaluator(), rf, GROUP,
                               attrs={"method": method, "options_json": _json(opts), "seed": 5})
        out = run_search(method, prob, opts, 5)
        prob.finish(out)
    finally:
        rf.close()


def _json(o: dict) -> str:
    import json

    return json.dumps(o, sort_keys=True)


def _state(path: Path):
    with open_results(path, "r", kind="campaign", allow_incomplete=True) as rf:
        if not rf.has(GROUP):
            return None, None
        return rf.read_attrs(GROUP).get("status"), stage_rows(rf, GROUP)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and all(np.array_equal(a[f], b[f], equal_nan=True)
                                      for f in a.dtype.names)


class _CallCounter:
    """Profile hook: counts call events; raises SIGINT at call number ``at``."""

    def __init__(self, at: int | None = None):
        self.n, self.at = 0, at

    def __call__(self, frame, event, arg):
        if event in ("call", "c_call"):
            self.n += 1
            if self.n == self.at:
                signal.raise_signal(signal.SIGINT)


def _interrupt_property(tmp_path: Path, crit, method: str, trials: int, seed: int) -> None:
    opts = METHODS[method]
    _run(tmp_path / f"{method}-warm.h5", crit, method, opts)  # imports done before counting
    ref = tmp_path / f"{method}-ref.h5"
    counter = _CallCounter()
    sys.setprofile(counter)
    try:
        _run(ref, crit, method, opts)
    finally:
        sys.setprofile(None)
    status, want = _state(ref)
    assert status == "complete" and not check_stage(want, method, opts, crit.space)
    rng = np.random.default_rng(seed)
    moments = rng.integers(1, counter.n + 1, trials)
    interrupted = 0
    for k, at in enumerate(moments):
        p = tmp_path / f"{method}-{k}.h5"
        hook = _CallCounter(int(at))
        sys.setprofile(hook)
        try:
            _run(p, crit, method, opts)
        except KeyboardInterrupt:
            interrupted += 1
        finally:
            sys.setprofile(None)
        if not p.exists():
            continue  # interrupted while the file was created (it removes itself)
        status, rows = _state(p)
        if status == "complete":  # marked complete: it must be the whole, exact stage
            assert _same(rows, want), (method, int(at))
        _run(p, crit, method, opts)  # --resume
        status, rows = _state(p)
        assert status == "complete" and _same(rows, want), (method, int(at))
    assert interrupted >= trials // 2  # the moments really interrupted the runs


@pytest.mark.parametrize("method", list(METHODS))
def test_interrupt_at_random_moments(tmp_path, crit, method):
    _interrupt_property(tmp_path, crit, method, trials=6, seed=hash(method) % 1000)


@pytest.mark.slow
@pytest.mark.parametrize("method", list(METHODS))
def test_interrupt_at_many_random_moments(tmp_path, crit, method):
    _interrupt_property(tmp_path, crit, method, trials=60, seed=13)


def test_deferred_signals_delivers_after_the_section():
    hit = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            signal.raise_signal(signal.SIGINT)
            hit.append("after the signal, still inside")
    assert hit == ["after the signal, still inside"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_repeated_sampler_points_are_not_complete(tmp_path, crit):
    """The corruption of the issue: a Sobol stage of identical points."""
    p = tmp_path / "r.h5"
    _run(p, crit, "montecarlo", METHODS["montecarlo"])
    _, rows = _state(p)
    bad = rows.copy()
    bad["x"][:] = rows["x"][0]
    bad["margin"][:] = rows["margin"][0]
    problems = check_stage(bad, "montecarlo", METHODS["montecarlo"], crit.space)
    assert any("distinct" in t for t in problems), problems
    short = rows[:-8]
    assert any("budget gives 48" in t for t in check_stage(short, "montecarlo",
                                                            METHODS["montecarlo"], crit.space))
    # stored as complete (as the swallowed Ctrl-C did): --resume finds it and runs it again
    with open_results(p, "a", kind="campaign", allow_incomplete=True) as rf:
        rf.truncate_rows(GROUP, "evaluations", 0)
        rf.append_rows(GROUP, "evaluations", bad)
        rf.flush()
        assert stage_problems(rf, GROUP, crit.space)
        said = []
        a = recheck_on_resume(rf, GROUP, crit.space, said.append)
        assert a["status"] == "partial" and "runs again" in said[0]
    _run(p, crit, "montecarlo", METHODS["montecarlo"])
    assert _same(_state(p)[1], rows)


def test_finish_refuses_an_incomplete_stage(tmp_path, crit):
    p = tmp_path / "f.h5"
    opts = METHODS["montecarlo"]
    with create_results(p, "campaign", incremental=True) as rf:
        prob = RecordedProblem(crit, FakeEvaluator(), rf, GROUP,
                               attrs={"method": "montecarlo", "options_json": _json(opts)})
        X = crit.space.xl + np.random.default_rng(0).random((8, crit.space.n_var)) * (
            crit.space.xu - crit.space.xl)
        X = crit.space.quantize(X) if hasattr(crit.space, "quantize") else X
        prob.evaluate(X)  # one batch of 8 where the budget is 48
        with pytest.raises(StorageError, match="NOT complete.*budget gives 48"):
            prob.finish()
        assert rf.read_attrs(GROUP)["status"] == "partial"
        assert stage_rows(rf, GROUP).size == 0  # dropped: --resume runs the stage afresh
    _run(p, crit, "montecarlo", opts)  # and it does, to a whole stage
    status, rows = _state(p)
    assert status == "complete" and not check_stage(rows, "montecarlo", opts, crit.space)
