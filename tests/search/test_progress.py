"""The text progress bar: rate, ETA, terminal and log modes."""

from __future__ import annotations

import io

from clearance.search.progress import ProgressBar, format_duration


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_log_mode_lines():
    s = io.StringIO()
    b = ProgressBar("J_f/de", 100, stream=s, interval_s=1e9)
    b.update(40)
    b.update(60)
    b.close("worst 0.5")
    lines = s.getvalue().splitlines()
    assert len(lines) == 2  # start and end only (no flood in a log)
    assert "0/100" in lines[0] and "100/100" in lines[1] and "worst 0.5" in lines[1]
    assert "pts/s" in lines[1] and "ETA" in lines[1] and "elapsed" in lines[1]


def test_terminal_mode_redraws_in_place():
    s = _Tty()
    b = ProgressBar("J_d/de", 10, stream=s)
    b.update(5)
    b.close()
    out = s.getvalue()
    assert out.startswith("\r") and out.endswith("\n") and out.count("\n") == 1
    assert "|############............|" in out or "10/10" in out


def test_format_duration():
    assert format_duration(5) == "0:05"
    assert format_duration(3725) == "1:02:05"
    assert format_duration(float("inf")) == "?"
