"""Issue 24: the simulated cameras keep their frame rate on a real clock whose sleeps overshoot.

A clock that is not virtual (the cameras pace on it as on the wall clock) but deterministic: each
sleep wakes 4 ms late, as a busy machine's do.  The frames must still come at the camera's rate on
average (the lateness made up), not at one period plus the overshoot."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.plugins import registries
from faceapp.util.clock import Clock
from faceapp_head_sim.cadence import next_due


class LateClock(Clock):
    """Not virtual; time moves only when slept, and every sleep overshoots by ``late`` seconds."""

    virtual = False

    def __init__(self, late: float):
        self.t, self.late = 0.0, late

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        if dt > 0:
            self.t += dt + self.late

    def call_at(self, t, fn) -> None:      # the sources under test schedule nothing
        raise AssertionError("not used")


def test_next_due_keeps_the_cadence_and_never_bursts():
    assert next_due(-np.inf, 5.0, 0.1) == pytest.approx(5.1)
    assert next_due(5.1, 5.104, 0.1) == pytest.approx(5.2)        # late by 4 ms: made up
    assert next_due(5.2, 5.35, 0.1) == pytest.approx(5.35)        # more than a period late: due now


@pytest.mark.parametrize("spec", ["sim-person:identity=1", "sim"])
def test_a_camera_keeps_its_rate_when_sleeps_overshoot(spec):
    reg = registries()
    head = reg.heads.get("simulated")
    clock = LateClock(late=0.004)
    tr = reg.transports.get("sim").open(head, clock=clock)
    kind = "sim-person" if spec.startswith("sim-person") else "sim"
    src = reg.frame_sources.get(kind).open(spec, head=head, transport=tr)
    try:
        times = [src.read().t for _ in range(31)]
    finally:
        src.close()
        tr.close()
    fps = 30.0 / (times[-1] - times[0])
    # one period plus the overshoot would be 1 / (1/30 + 0.004) = 26.8 frames/s
    assert fps == pytest.approx(src.fps, rel=0.02), fps
