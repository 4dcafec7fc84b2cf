"""The progress bars: tqdm on a terminal (width, labels, rate, ETA, 100 % at the end) and
plain lines in a log."""

from __future__ import annotations

import io
import re

import pytest

from clearance.search.progress import ProgressBar, format_duration, shorten


class _Tty(io.StringIO):
    def isatty(self):
        return True


def _redraws(out: str) -> list[str]:
    """Every state the terminal showed: the text between carriage returns / newlines."""
    return [s for s in re.split(r"[\r\n]", out) if s]


def test_log_mode_lines():
    s = io.StringIO()
    b = ProgressBar("J_f/de", 100, stream=s, interval_s=1e9)
    b.update(40)
    b.update(60)
    b.close("worst 0.5")
    lines = s.getvalue().splitlines()
    assert len(lines) == 2  # start and end only (no flood in a log)
    assert "\r" not in s.getvalue()
    assert "0/100" in lines[0] and "100/100" in lines[1] and "worst 0.5" in lines[1]
    assert "pts/s" in lines[1] and "ETA" in lines[1] and "elapsed" in lines[1]
    assert "100%" in lines[1]


def test_log_mode_estimate_not_reached_ends_at_100_percent():
    s = io.StringIO()
    b = ProgressBar("J_f/de", 288, stream=s, interval_s=1e9)
    b.update(209)
    b.close()
    last = s.getvalue().splitlines()[-1]
    assert "209/209" in last and "100%" in last and "/288" not in last


def test_log_mode_long_label_keeps_the_columns():
    s = io.StringIO()
    a = ProgressBar("J_f/de", 10, stream=s, interval_s=1e9)
    b = ProgressBar("theta_det/liquid-0.5-with-a-very-long-case-name/differential_evolution",
                    10, stream=s, interval_s=1e9)
    la, lb = s.getvalue().splitlines()
    assert la.index("%") == lb.index("%")  # the label column has one width
    assert "…" in lb and lb.startswith("theta_det/") and "evolution" in lb
    a.close()
    b.close()


@pytest.mark.parametrize("cols", [60, 80, 100, 160])
def test_terminal_width_respected(cols):
    s = _Tty()
    b = ProgressBar("theta_det/liquid-0.5/differential_evolution_with_a_long_name", 288,
                    stream=s, ncols=cols)
    for _ in range(20):
        b.update(10)
    b.close("worst 0.412345 (theta_det)")
    shown = _redraws(s.getvalue())
    assert shown and all(len(x) <= cols for x in shown), max(map(len, shown))
    final = shown[-1]
    assert "100%" in final and "200/200" in final
    if cols >= 80:  # rate and ETA fit
        assert "pts/s" in final and "<" in final and "…" in final


def test_terminal_mode_redraws_in_place():
    s = _Tty()
    b = ProgressBar("J_d/de", 10, stream=s, ncols=100)
    b.update(5)
    b.close("worst 1.5")
    out = s.getvalue()
    assert out.startswith("\r") and out.endswith("\n") and out.count("\n") == 1
    assert "5/5" in _redraws(out)[-1] and "worst 1.5" in _redraws(out)[-1]


def test_terminal_estimate_exceeded_never_over_100_percent():
    s = _Tty()
    b = ProgressBar("J_d/ga", 10, stream=s, ncols=100)
    b.update(15)
    b.close()
    assert all("%" not in x or int(x.split("%")[0].split()[-1]) <= 100
               for x in _redraws(s.getvalue()))
    assert "15/15" in _redraws(s.getvalue())[-1]


def test_disabled_draws_nothing():
    s = _Tty()
    b = ProgressBar("x", 10, stream=s, enabled=False)
    b.update(3)
    b.close("n")
    assert s.getvalue() == ""


def test_shorten():
    assert shorten("abc", 10) == "abc"
    assert shorten("theta_det/liquid-0.5/de", 12) == "theta…0.5/de"
    assert len(shorten("x" * 100, 20)) == 20


def test_format_duration():
    assert format_duration(5) == "0:05"
    assert format_duration(3725) == "1:02:05"
    assert format_duration(float("inf")) == "?"
