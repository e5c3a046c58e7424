"""When a simulated camera's next frame is due on a real clock.

A real camera exposes on its own clock: frame k at t0 + k/fps, whether or not the reader was on
time.  The simulated cameras render on the reader's thread, and used to schedule each frame one
period after the last one *started*; every late wake-up (a sleep that overshoots, a thread that
waits for the GIL) then lengthened that period for good, and on a busy two-core machine a 30 fps
sim-person gave 25.6-27.5 frames/s (issue 24).  Here the next frame is due one period after the
last one was *due*, so lateness is made up; a frame more than a period late is not (the next is due
at once, then the cadence goes on from there), so a slow render drops frames but never bursts.
"""
from __future__ import annotations

import math


def next_due(due: float, now: float, period: float) -> float:
    """The time the frame after one that was ``due`` and started at ``now`` is due."""
    if not math.isfinite(due):           # the first frame: the cadence starts with it
        return now + period
    return max(due + period, now)
