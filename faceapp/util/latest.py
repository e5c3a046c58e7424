"""A hand-over between threads that keeps only the newest value.

Where a producer can run faster than its consumer (camera frames for a slower extractor, slider
moves for a serial port, poses for a rate limit) a queue would fill with stale values and the
consumer would fall ever further behind.  The consumer only ever wants the newest value, so the
hand-over holds one: :meth:`Latest.put` replaces a value nobody took yet (and counts it in
:attr:`Latest.dropped`), :meth:`Latest.take` and :meth:`Latest.get` empty it.

Written once for the camera worker, the GUI's transport link and the transport's rate limiter.
(Named ``Latest`` rather than "slot": in this project a slot is a Qt slot or a transport's
rate-limit time slot.)  Qt-free and thread-safe; values may be anything except ``None``, which
means "nothing".
"""
from __future__ import annotations

import threading
from typing import Generic, TypeVar

T = TypeVar("T")


class Latest(Generic[T]):
    """One place for the newest value of type ``T``.

    ``put`` never blocks; ``get`` blocks until a value arrives, :meth:`wake` or :meth:`close` is
    called, or the timeout passes.  ``close`` is for the end of the producer (or of the whole
    hand-over): it discards the value, wakes every waiter, and from then on ``put`` is ignored and
    ``get`` returns ``None`` at once, so a consumer thread can always be stopped.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._value: T | None = None
        self._woken = False
        self._closed = False
        self._dropped = 0

    def put(self, value: T) -> bool:
        """Make ``value`` the newest, replacing any value not yet taken.  Returns False (and keeps
        nothing) when the hand-over is closed, so a producer may run on after its consumer ended."""
        if value is None:
            raise ValueError("Latest.put(None): None means 'no value'; put a real value")
        with self._cond:
            if self._closed:
                return False
            if self._value is not None:
                self._dropped += 1
            self._value = value
            self._cond.notify_all()
            return True

    def take(self) -> T | None:
        """The newest value (emptying the place), or None when there is none; never blocks."""
        with self._cond:
            value, self._value = self._value, None
            return value

    def get(self, timeout: float | None = None) -> T | None:
        """Wait for a value and take it.  Returns None when woken without one (:meth:`wake`), when
        closed, or after ``timeout`` seconds; the caller then checks why (its own stop flags)."""
        with self._cond:
            self._cond.wait_for(lambda: self._value is not None or self._woken or self._closed, timeout)
            self._woken = False
            if self._closed:
                return None
            value, self._value = self._value, None
            return value

    def wake(self) -> None:
        """Make a waiting :meth:`get` return now, with or without a value; if none waits, the next
        one returns at once.  For a consumer that has other reasons to wake up than a new value
        (a stop request, a connect request) and keeps those in its own flags."""
        with self._cond:
            self._woken = True
            self._cond.notify_all()

    def close(self) -> None:
        """Discard the value and wake every waiter for good (see the class docstring).  Idempotent."""
        with self._cond:
            self._closed = True
            self._value = None
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        with self._cond:
            return self._closed

    @property
    def has_value(self) -> bool:
        """True while a value waits to be taken (without taking it)."""
        with self._cond:
            return self._value is not None

    @property
    def dropped(self) -> int:
        """How many values were replaced before anyone took them: the work newest-wins saved."""
        with self._cond:
            return self._dropped
