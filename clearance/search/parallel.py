"""Batched simulation across cores (joblib) or a Dask cluster (joblib's Dask backend).

A :class:`BatchRunner` takes one :class:`ScenarioBatch`, orders it by run length, deals its
kernel blocks to the workers (:meth:`BatchRunner.groups`), simulates each worker's part with
:func:`clearance.simulation.engine.simulate` (``threads=1`` in a worker) and puts the
per-scenario summaries back in the batch's order.  The kernel advances a block of scenarios
in lockstep until its longest run ends, so a block of runs of very different lengths (the OFC
band's ϑ_det runs last 7.6 to 101 s) computes mostly for finished lanes; ordered by length,
a population of 768 random solid band runs took 0.32 s instead of 0.95 s on 2 loky workers
(medians of 5 interleaved calls; README, the engine section).  Because the compiled kernel
gives a scenario the same result whatever batch, chunk, thread count or process it runs in
(counter-based noise keyed by the scenario's own seeds), the concatenated arrays are bit for
bit those of one in-process call: the backend and the number of workers never change a result.

Backends:

* ``"serial"`` -- in-process, numba threads (all cores);
* ``"threads"`` -- in-process, ``n_jobs`` numba threads (-1 = all cores): no worker
  processes, no pickling, the kernel's blocks of a batch taken from one queue by the threads.
  On 2 cores it is as fast as loky: the cruise clearance ran 412.6 s against 414.5 s, its
  stages 1-7 % faster, every stage's evaluations bit for bit the same (README, "Speed");
* ``"loky"`` -- joblib's default process backend, ``n_jobs`` workers;
* ``"dask"`` -- ``joblib.parallel_config(backend="dask")`` with a ``distributed.Client``
  connected to ``scheduler`` (e.g. ``tcp://10.0.0.5:8786``).

Worker processes compile the kernel once or, with a warm disk cache
(:func:`clearance._jit.cache_dir`), load it in well under a second.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from clearance.errors import ConfigError
from clearance.simulation.scenario import ScenarioBatch

__all__ = ["BACKENDS", "BatchOutputs", "BatchRunner", "simulate_summary"]

BACKENDS = ("serial", "threads", "loky", "dask")
#: The backends that simulate in this process.
IN_PROCESS = ("serial", "threads")
#: Tasks per worker of a batch (:meth:`BatchRunner.groups`).
CHUNKS_PER_WORKER = 1
#: Summary arrays carried back from a worker.
FIELDS = ("alarm", "identified", "t_identify_s", "max_theta", "max_theta_window", "t_fault_s",
          "t_detec_s", "theta_det", "diverged", "frequency_correct", "false_identification",
          "frequency_offset")


@dataclasses.dataclass(frozen=True)
class BatchOutputs:
    """Per-scenario summaries of a batch (arrays (B,)), the fields of :data:`FIELDS`."""

    alarm: np.ndarray
    identified: np.ndarray
    t_identify_s: np.ndarray
    max_theta: np.ndarray
    max_theta_window: np.ndarray
    t_fault_s: np.ndarray
    t_detec_s: np.ndarray
    theta_det: np.ndarray
    diverged: np.ndarray
    frequency_correct: np.ndarray
    false_identification: np.ndarray
    frequency_offset: np.ndarray

    @staticmethod
    def concatenate(parts: list[BatchOutputs]) -> BatchOutputs:
        return BatchOutputs(**{f: np.concatenate([getattr(p, f) for p in parts])
                               for f in FIELDS})

    def take(self, idx: np.ndarray) -> BatchOutputs:
        """The scenarios ``idx`` (any order), every field."""
        return BatchOutputs(**{f: getattr(self, f)[idx] for f in FIELDS})


def simulate_summary(batch: ScenarioBatch, plant: Any, fdd: Any,
                     threads: int | None = 1) -> BatchOutputs:
    """Simulate a batch (kernel backend) and keep the summary arrays (the worker task)."""
    from clearance.simulation.engine import simulate

    res = simulate(batch, plant, fdd, threads=threads)
    return BatchOutputs(**{f: np.asarray(getattr(res, f)) for f in FIELDS})


def quiet_worker_start() -> bool:
    """Start loky worker processes with SIGINT blocked, so that a Ctrl-C while a worker is
    still importing does not print the worker's import traceback.

    A Ctrl-C goes to the whole process group; the parent process handles it (the run stops,
    the file stays resumable) and joblib ends its workers itself, so the workers never need
    SIGINT.  The signal mask of the thread that forks is inherited across ``fork`` and
    ``exec``: SIGINT is blocked in that thread around loky's ``fork_exec`` only (the parent's
    other threads, and this one afterwards, still receive it).  Returns False, and changes
    nothing, when this joblib's loky has no ``fork_exec`` to wrap (the start-up is then only
    noisy, never different).
    """
    import signal

    try:
        from joblib.externals.loky.backend import fork_exec as fe
    except ImportError:  # pragma: no cover - another joblib layout
        return False
    orig = getattr(fe, "fork_exec", None)
    if orig is None or not hasattr(signal, "pthread_sigmask"):  # pragma: no cover
        return False
    if getattr(orig, "_clearance_quiet", False):
        return True

    def fork_exec(*args: Any, **kw: Any) -> Any:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            return orig(*args, **kw)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    fork_exec._clearance_quiet = True  # type: ignore[attr-defined]
    fe.fork_exec = fork_exec
    return True


def _after_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` was raised while a ``KeyboardInterrupt`` was being handled (one is in
    its chain of ``__context__`` / ``__cause__``)."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


class BatchRunner:
    """Callable ``runner(batch, fdd) -> BatchOutputs`` on the chosen backend.

    Parameters
    ----------
    plant
        The plant (sent once per task; it is small).
    backend
        ``"serial"``, ``"threads"``, ``"loky"`` or ``"dask"``.
    n_jobs
        Workers (loky: processes, threads: threads, -1 = all cores; dask: ignored, the
        cluster decides).
    scheduler
        Dask scheduler address (backend ``"dask"``).
    min_chunk
        Smallest chunk sent to a worker; batches smaller than this run in-process.
    """

    def __init__(self, plant: Any, *, backend: str = "serial", n_jobs: int = 1,
                 scheduler: str | None = None, min_chunk: int = 32):
        if backend not in BACKENDS:
            raise ConfigError(f"unknown parallel backend {backend!r} (expected one of: "
                              f"{', '.join(BACKENDS)})")
        if backend == "dask" and not scheduler:
            raise ConfigError("the dask backend needs a scheduler address (--scheduler ADDRESS "
                              "or $CLEARANCE_SCHEDULER)")
        self.plant = plant
        self.backend = backend
        self.n_jobs = int(n_jobs)
        self.scheduler = scheduler
        self.min_chunk = max(1, int(min_chunk))
        self._client = None
        self._parallel = None
        self._config = None
        self._interrupted = False
        self.n_workers = 1

    # -- lifecycle -----------------------------------------------------------------------

    def __enter__(self) -> BatchRunner:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        if self.backend in IN_PROCESS or self._parallel is not None:
            if self.backend == "threads":
                import joblib

                self.n_workers = self.n_jobs if self.n_jobs > 0 else (joblib.cpu_count() or 1)
            return
        import joblib

        if self.backend == "loky":
            quiet_worker_start()
            n = self.n_jobs if self.n_jobs > 0 else (joblib.cpu_count() or 1)
            self.n_workers = max(1, n)
            self._parallel = joblib.Parallel(n_jobs=self.n_workers, backend="loky")
            self._parallel.__enter__()
            return
        try:
            from distributed import Client
        except ImportError:  # pragma: no cover - depends on the installation
            raise ConfigError("the dask backend needs 'dask' and 'distributed' "
                              "(pip install 'clearance[dask]')") from None
        try:
            self._client = Client(self.scheduler, timeout="20s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ConfigError(f"cannot connect to the Dask scheduler {self.scheduler}: "
                              f"{exc}") from None
        info = self._client.scheduler_info()
        self.n_workers = max(1, sum(int(w.get("nthreads", 1))
                                    for w in info.get("workers", {}).values()))
        self._config = joblib.parallel_config(backend="dask", client=self._client,
                                              wait_for_workers_timeout=20)
        self._config.__enter__()
        self._parallel = joblib.Parallel(n_jobs=-1)
        self._parallel.__enter__()

    def close(self) -> None:
        if self._parallel is not None:
            try:
                self._parallel.__exit__(None, None, None)
            except RuntimeError:
                # a pool an interrupt stopped while it started (see :meth:`_run`) may not
                # shut down cleanly; its workers were already terminated by joblib's abort
                if not self._interrupted:
                    raise
            finally:
                self._parallel = None
        if self._config is not None:
            self._config.__exit__(None, None, None)
            self._config = None
        if self._client is not None:
            self._client.close()
            self._client = None

    # -- running -------------------------------------------------------------------------

    def groups(self, size: int, block: int | None = None) -> list[np.ndarray]:
        """The scenarios of each worker's task: the batch's kernel blocks (``block``
        scenarios, default the kernel's :data:`~clearance.simulation.engine.BLOCK_SIZE`)
        dealt to the workers in snake order (0, 1, 1, 0, 0, 1, ... for two), so that each task
        holds whole blocks and about the same mix of short and long runs of the batch,
        ordered by length (:meth:`__call__`).  Measured against the former split, contiguous
        chunks cut at equal nominal work (12 populations of 96 random candidates x 8 draws
        of the cruise class, 2 loky workers, medians of 3, bit-identical summaries): the
        solid band's ϑ_det 0.73 s against 0.79 s, liquid 0.5 Hz 0.87 against 0.88 s, liquid
        7 Hz 0.40 against 0.41 s, J_f 4.06 against 3.98 s (its three runs of each scatter
        over 3.8-4.1 s).  Runs that end at their identification make a chunk's real work
        unpredictable from the nominal run lengths, and a worker that finishes first
        idles."""
        from clearance.simulation.engine import BLOCK_SIZE

        blk = int(block or BLOCK_SIZE)
        nblk = -(-size // blk)
        n = max(1, min(self.n_workers * CHUNKS_PER_WORKER, nblk,
                       -(-size // self.min_chunk)))
        owner = np.empty(nblk, np.int64)
        for b in range(nblk):
            k, r = divmod(b, n)
            owner[b] = r if k % 2 == 0 else n - 1 - r
        out = []
        for w in range(n):
            bl = np.flatnonzero(owner == w)
            if bl.size:
                out.append(np.concatenate([np.arange(b * blk, min(size, (b + 1) * blk))
                                           for b in bl]))
        return out

    def __call__(self, batch: ScenarioBatch, fdd: Any, plant: Any = None) -> BatchOutputs:
        """The summaries of ``batch`` with ``fdd`` on the runner's plant (or on ``plant``,
        e.g. :func:`clearance.search.criteria.quiet_plant` of it)."""
        if batch.size == 0:
            return BatchOutputs(**{f: np.zeros(0) for f in FIELDS})
        plant = self.plant if plant is None else plant
        dur = np.asarray(batch.duration_s, float)
        order = np.argsort(dur, kind="stable")
        if np.array_equal(order, np.arange(batch.size)):
            return self._run(batch, fdd, plant)
        inv = np.empty_like(order)
        inv[order] = np.arange(order.size)
        return self._run(batch.take(order), fdd, plant).take(inv)

    def _run(self, batch: ScenarioBatch, fdd: Any, plant: Any = None) -> BatchOutputs:
        """The summaries of ``batch`` in its order (its blocks dealt to the workers)."""
        plant = self.plant if plant is None else plant
        if self.backend == "threads":
            self.start()
            return simulate_summary(batch, plant, fdd, threads=self.n_workers)
        if self.backend == "serial" or batch.size < self.min_chunk:
            return simulate_summary(batch, plant, fdd, threads=None)
        self.start()
        from joblib import delayed

        groups = self.groups(batch.size)
        if len(groups) == 1:
            return simulate_summary(batch, plant, fdd, threads=None)
        tasks = [delayed(simulate_summary)(batch.take(g), plant, fdd, 1) for g in groups]
        idx = np.concatenate(groups)
        inv = np.empty_like(idx)
        inv[idx] = np.arange(idx.size)
        try:
            parts = list(self._parallel(tasks))
        except KeyboardInterrupt:
            self._interrupted = True
            raise
        except Exception as exc:
            if not _after_interrupt(exc):
                raise
            # joblib failed while it handled the interrupt (e.g. a Ctrl-C while it started
            # its executor's manager thread, then "cannot join thread before it is started"
            # from its abort): that is the interrupt, and the pool is not usable any more
            self._interrupted = True
            raise KeyboardInterrupt from None
        return BatchOutputs.concatenate(parts).take(inv)
