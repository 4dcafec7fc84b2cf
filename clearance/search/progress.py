"""A text progress bar on stderr with rate and ETA (no dependency).

On a terminal the bar is redrawn in place (at most 10 times a second); otherwise (a log file,
CI) a line is written at most every ``interval_s`` seconds and at the end.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar", "format_duration"]


def format_duration(s: float) -> str:
    """``h:mm:ss`` or ``m:ss``."""
    if not s == s or s == float("inf"):  # NaN / inf
        return "?"
    s = int(round(max(s, 0.0)))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


class ProgressBar:
    """``bar = ProgressBar("J_f/de", total=240, unit="pts"); bar.update(24); ...; bar.close()``.

    ``total`` may be an estimate (an upper bound): the bar then ends below 100 %.
    """

    def __init__(self, label: str, total: int, *, unit: str = "pts",
                 stream: TextIO | None = None, width: int = 24, interval_s: float = 5.0,
                 enabled: bool = True):
        self.label = label
        self.total = max(int(total), 1)
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.interval_s = interval_s
        self.enabled = enabled
        self.n = 0
        self.t0 = time.perf_counter()
        self._last = 0.0
        try:
            self.tty = bool(self.stream.isatty())
        except (AttributeError, ValueError):
            self.tty = False
        self._draw(force=True)

    def update(self, n: int) -> None:
        self.n += int(n)
        self._draw()

    def _line(self) -> str:
        el = time.perf_counter() - self.t0
        frac = min(self.n / self.total, 1.0)
        fill = int(round(frac * self.width))
        rate = self.n / el if el > 0 else 0.0
        eta = (self.total - self.n) / rate if rate > 0 and self.n < self.total else 0.0
        return (f"{self.label:<28} |{'#' * fill}{'.' * (self.width - fill)}| "
                f"{self.n:>6}/{self.total:<6} {self.unit}  {rate:8.1f} {self.unit}/s  "
                f"elapsed {format_duration(el)}  ETA {format_duration(eta)}")

    def _draw(self, force: bool = False, end: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if self.tty:
            if force or end or now - self._last >= 0.1:
                self.stream.write("\r" + self._line() + ("\n" if end else ""))
                self.stream.flush()
                self._last = now
        elif force or end or now - self._last >= self.interval_s:
            self.stream.write(self._line() + "\n")
            self.stream.flush()
            self._last = now

    def close(self, note: str = "") -> None:
        if self.enabled:
            if not self.tty and note:
                self.stream.write(self._line() + f"  {note}\n")
                self.stream.flush()
            elif self.tty:
                self.stream.write("\r" + self._line() + (f"  {note}" if note else "") + "\n")
                self.stream.flush()
            else:
                self._draw(end=True)
        self.enabled = False
