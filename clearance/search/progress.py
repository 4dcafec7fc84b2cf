"""Progress bars on stderr with rate and ETA (tqdm on a terminal, plain lines in a log).

On a terminal the bar is drawn by :mod:`tqdm`, redrawn in place at most 10 times a second and
never wider than the terminal (its width is read again at every redraw, so a resize is
followed; labels longer than a third of it are shortened in the middle with ``…``).
Otherwise (a log file, CI) a plain line is written at most every ``interval_s`` seconds and at
the end, as before.

``total`` may be an estimate (an upper bound, e.g. a DE budget that stops early on
convergence): a bar that is closed has finished its stage, so it ends at 100 % with the
count actually done (``209/209``, not ``209/288``).
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

from tqdm import tqdm

__all__ = ["ProgressBar", "format_duration", "shorten", "terminal_columns"]

#: Columns of the fixed part of a terminal bar (percentage, counts, elapsed, ETA, rate).
_FIXED_COLUMNS = 58
#: Width of the label column in log lines.
LOG_LABEL_WIDTH = 28


def format_duration(s: float) -> str:
    """``h:mm:ss`` or ``m:ss``."""
    if not s == s or s == float("inf"):  # NaN / inf
        return "?"
    s = int(round(max(s, 0.0)))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def shorten(label: str, width: int) -> str:
    """``label`` cut to ``width`` characters with ``…`` in the middle (its start names the
    criterion, its end the stage: ``theta_det/liq…0.5/de``)."""
    width = max(int(width), 3)
    if len(label) <= width:
        return label
    head = (width - 1) // 2
    tail = width - 1 - head
    return label[:head] + "…" + label[len(label) - tail:]


def terminal_columns(stream: TextIO, default: int = 80) -> int:
    """Width of the terminal behind ``stream`` (``$COLUMNS`` or ``default`` if unknown)."""
    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, ValueError, OSError):
        pass
    try:
        return int(os.environ.get("COLUMNS", default))
    except ValueError:
        return default


class ProgressBar:
    """``bar = ProgressBar("J_f/de", total=240, unit="pts"); bar.update(24); ...; bar.close()``.

    Parameters
    ----------
    label
        What runs (shortened to fit).
    total
        Expected number of units, may be an upper bound (see the module docstring).
    unit
        Unit name shown with the counts and the rate.
    stream
        Where to draw (default stderr); a terminal if ``stream.isatty()``.
    ncols
        Terminal width to use instead of the terminal's own (tests; fixed then).
    interval_s
        Seconds between two plain lines when ``stream`` is not a terminal.
    enabled
        False draws nothing.
    """

    def __init__(self, label: str, total: int, *, unit: str = "pts",
                 stream: TextIO | None = None, ncols: int | None = None,
                 interval_s: float = 5.0, enabled: bool = True):
        self.label = label
        self.total = max(int(total), 1)
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.interval_s = interval_s
        self.enabled = enabled
        self.n = 0
        self.t0 = time.perf_counter()
        self._last = 0.0
        self._bar: tqdm | None = None
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        if not enabled:
            return
        if self.tty:
            cols = ncols if ncols is not None else terminal_columns(self.stream)
            desc = shorten(label, max(8, min(40, cols - _FIXED_COLUMNS, cols // 3)))
            self._bar = tqdm(
                total=self.total, desc=desc, unit=unit, file=self.stream, ncols=ncols,
                dynamic_ncols=ncols is None, mininterval=0.1, leave=True, smoothing=0.3,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                           "[{elapsed}<{remaining}, {rate_fmt}]{postfix}")
        else:
            self._write_line()

    def update(self, n: int) -> None:
        """Count ``n`` more units done."""
        self.n += int(n)
        if not self.enabled:
            return
        if self._bar is not None:
            if self.n > self._bar.total:  # an estimate exceeded: grow it, never > 100 %
                self._bar.total = self.n
            self._bar.update(int(n))
            return
        now = time.perf_counter()
        if now - self._last >= self.interval_s:
            self._write_line()

    def _line(self, note: str = "") -> str:
        el = time.perf_counter() - self.t0
        frac = min(self.n / self.total, 1.0)
        rate = self.n / el if el > 0 else 0.0
        eta = (self.total - self.n) / rate if rate > 0 and self.n < self.total else 0.0
        label = shorten(self.label, LOG_LABEL_WIDTH)
        return (f"{label:<{LOG_LABEL_WIDTH}} {100 * frac:3.0f}% "
                f"{self.n:>6}/{self.total:<6} {self.unit}  {rate:8.1f} {self.unit}/s  "
                f"elapsed {format_duration(el)}  ETA {format_duration(eta)}"
                + (f"  {note}" if note else ""))

    def _write_line(self, note: str = "") -> None:
        self.stream.write(self._line(note) + "\n")
        self.stream.flush()
        self._last = time.perf_counter()

    def close(self, note: str = "") -> None:
        """The stage is finished: draw the bar at 100 % (``n/n``) with ``note``, once."""
        if self.enabled:
            self.total = max(self.n, 1)
            if self._bar is not None:
                self._bar.total = self.total
                if note:
                    self._bar.set_postfix_str(note, refresh=False)
                self._bar.close()  # the final draw: 100 %, the whole run's mean rate
            else:
                self._write_line(note)
        self.enabled = False
