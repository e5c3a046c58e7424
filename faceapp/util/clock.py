"""Clocks: real time for hardware and the GUI, virtual time for headless simulation.

Everything that waits (settle times, rate limits, the simulated head's physics) asks a clock instead
of calling :func:`time.sleep` directly.  With a :class:`VirtualClock` a 0.25 s settle costs no wall
time, so a 500-pose recording on the simulated head runs in seconds, and it is reproducible.
"""
from __future__ import annotations

import heapq
import itertools
import threading
import time
from typing import Callable


class Clock:
    """Interface: ``now()`` in seconds, ``sleep(dt)``, and ``call_at(t, fn)`` to run ``fn`` once the
    clock reaches ``t`` (used by transports to send a coalesced pose when its slot opens)."""

    virtual = False

    def now(self) -> float:
        raise NotImplementedError

    def sleep(self, dt: float) -> None:
        raise NotImplementedError

    def call_at(self, t: float, fn: Callable[[], None]) -> None:
        raise NotImplementedError


class RealClock(Clock):
    """Monotonic wall time; scheduled calls run on a timer thread."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, dt: float) -> None:
        if dt > 0:
            time.sleep(dt)

    def call_at(self, t: float, fn: Callable[[], None]) -> None:
        timer = threading.Timer(max(0.0, t - self.now()), fn)
        timer.daemon = True
        timer.start()


class VirtualClock(Clock):
    """Time that advances only when somebody sleeps; scheduled calls run inside ``sleep``."""

    virtual = True

    def __init__(self, start: float = 0.0):
        self._t = float(start)
        self._lock = threading.RLock()
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()

    def now(self) -> float:
        return self._t

    def advance(self, dt: float) -> None:
        self.sleep(dt)

    def sleep(self, dt: float) -> None:
        with self._lock:
            target = self._t + max(0.0, float(dt))
            while self._queue and self._queue[0][0] <= target:
                t, _, fn = heapq.heappop(self._queue)
                self._t = max(self._t, t)
                fn()
            self._t = target

    def call_at(self, t: float, fn: Callable[[], None]) -> None:
        with self._lock:
            if t <= self._t:
                fn()
            else:
                heapq.heappush(self._queue, (t, next(self._seq), fn))
