"""Deferring SIGINT / SIGTERM across sections that must not be cut (issue 13, stage integrity).

A Ctrl-C (SIGINT) arriving inside compiled third-party code is not always propagated: scipy's
Sobol sampler, for instance, initialises its direction numbers in a Cython function that
cannot raise, so the ``KeyboardInterrupt`` is printed as "Exception ignored in ..." and the
sampler returns garbage (the same point over and over) while the run goes on.  Such sections --
a sampler set up, a batch appended with its ``n_committed`` counter, a stage's summary written
-- run inside :func:`deferred_signals`: a signal received there is recorded and delivered (as
the handler that was installed before would have, ``KeyboardInterrupt`` for the default SIGINT
handler) only when the section has ended.

Outside the main thread (where Python does not allow installing handlers) the context manager
does nothing.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["deferred_signals"]

_SIGNALS = tuple(s for s in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None))
                 if s is not None)
_depth = 0


@contextlib.contextmanager
def deferred_signals() -> Iterator[None]:
    """Run the body with SIGINT and SIGTERM deferred to its end (re-entrant)."""
    global _depth
    if threading.current_thread() is not threading.main_thread() or _depth > 0:
        yield  # nested (the outer section defers) or not the main thread
        return
    pending: list[int] = []

    def _record(signum, frame):  # noqa: ARG001 - signal handler signature
        pending.append(signum)

    old = {s: signal.getsignal(s) for s in _SIGNALS}
    _depth = 1
    try:
        for s in _SIGNALS:
            signal.signal(s, _record)
        yield
    finally:
        _depth = 0
        # restore SIGTERM before SIGINT; a restored handler may run at once for a signal that
        # arrived meanwhile (signal.signal checks): it is recorded and delivered below instead
        for s in reversed(_SIGNALS):
            try:
                signal.signal(s, old[s])
            except KeyboardInterrupt:
                pending.append(signal.SIGINT)
    if pending:
        s = pending[0]
        h = old.get(s)
        if h == signal.SIG_IGN:
            return
        if callable(h):
            h(s, None)  # e.g. the default SIGINT handler: raises KeyboardInterrupt
            return
        raise KeyboardInterrupt  # SIG_DFL of SIGTERM: stop as cleanly as Ctrl-C
