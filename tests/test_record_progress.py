"""Terminal progress: counts, rate, ETA, in-place redraw on a terminal, short logs on a pipe."""
from __future__ import annotations

import io

from faceapp.util.progress import Progress, format_duration


class Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


class FakeTime:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_rate_and_eta_from_a_known_clock():
    clock = FakeTime()
    p = Progress(1000, stream=io.StringIO(), clock=clock)
    clock.t += 10
    p.set(250)
    assert p.rate == 25.0
    assert p.eta == 30.0
    assert "250/1000 frames" in p.line() and "25.0%" in p.line() and "ETA 0:30" in p.line()


def test_resume_start_does_not_inflate_the_rate():
    clock = FakeTime()
    p = Progress(100, stream=io.StringIO(), clock=clock, start=60)
    clock.t += 4
    p.set(80)
    assert p.rate == 5.0 and p.eta == 4.0


def test_terminal_redraws_in_place_and_pipe_logs_sparsely():
    clock = FakeTime()
    tty = Tty()
    p = Progress(10, stream=tty, clock=clock, interval=1.0)
    for _ in range(10):
        clock.t += 0.25
        p.update()
    p.close()
    out = tty.getvalue()
    assert out.count("\r") == 4  # drawn at t=0.25, 1.25, 2.25 and at close
    assert out.endswith("\n") and "10/10" in out and "ETA" not in out.split("\r")[-1]

    pipe = io.StringIO()
    clock = FakeTime()
    p = Progress(10, stream=pipe, clock=clock, log_interval=100.0)
    for _ in range(10):
        clock.t += 1
        p.update()
    p.close()
    lines = pipe.getvalue().splitlines()
    assert len(lines) == 2 and "\r" not in pipe.getvalue()  # first update and the final line


def test_disabled_progress_writes_nothing():
    s = io.StringIO()
    p = Progress(5, stream=s, enabled=False)
    p.update(5)
    p.close()
    assert s.getvalue() == ""


def test_format_duration():
    assert format_duration(4.24) == "4.2 s"
    assert format_duration(125) == "2:05"
    assert format_duration(3723) == "1:02:03"
    assert format_duration(float("inf")) == "?"
