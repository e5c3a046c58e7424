"""The newest-value hand-over (faceapp.util.latest.Latest) used by the camera worker, the GUI's
transport link and the transport's rate limiter.

Thread tests assert only what holds for every interleaving (wake and close are sticky, so it does
not matter whether the waiter is already waiting), and every join has a timeout, so a bug fails
instead of hanging the suite.
"""
from __future__ import annotations

import threading

import pytest

from faceapp.util.latest import Latest

JOIN_S = 5.0


def in_thread(fn) -> tuple[threading.Thread, list]:
    """Run ``fn`` on a thread; its result lands in the returned list."""
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    t.start()
    return t, out


def finished(t: threading.Thread) -> bool:
    t.join(JOIN_S)
    return not t.is_alive()


def test_put_replaces_an_unread_value_and_counts_it():
    box: Latest[int] = Latest()
    assert box.take() is None and not box.has_value
    assert box.put(1) and box.put(2) and box.put(3)
    assert box.has_value and box.dropped == 2
    assert box.take() == 3
    assert box.take() is None and box.dropped == 2
    box.put(4)
    assert box.take() == 4 and box.dropped == 2   # taken in time: nothing dropped


def test_none_is_not_a_value():
    with pytest.raises(ValueError):
        Latest().put(None)


def test_get_returns_a_waiting_value_at_once_and_times_out_without_one():
    box: Latest[str] = Latest()
    box.put("a")
    assert box.get(timeout=0) == "a"
    assert box.get(timeout=0) is None
    assert box.get(timeout=0.01) is None


def test_a_waiting_get_receives_the_value_put_from_another_thread():
    box: Latest[int] = Latest()
    t, out = in_thread(box.get)
    box.put(7)
    assert finished(t) and out == [7]


def test_wake_returns_a_waiting_get_without_a_value_and_is_sticky():
    box: Latest[int] = Latest()
    t, out = in_thread(box.get)
    box.wake()
    assert finished(t) and out == [None]
    box.wake()                                  # nobody waits: the next get returns at once ...
    assert box.get() is None
    assert box.get(timeout=0.01) is None        # ... once; then get waits again (here: times out)
    box.put(1)
    box.wake()
    assert box.get() == 1                       # a value that waits is handed over, not lost


def test_close_wakes_every_waiter_discards_the_value_and_ignores_later_puts():
    box: Latest[int] = Latest()
    waiters = [in_thread(box.get) for _ in range(3)]
    box.close()
    box.close()                                 # idempotent
    for t, out in waiters:
        assert finished(t) and out == [None]
    assert box.closed
    assert box.put(5) is False and not box.has_value
    assert box.get() is None and box.take() is None

    full: Latest[int] = Latest()
    full.put(1)
    full.close()
    assert full.get() is None                   # closing means: nothing more, not even what waited


def test_a_fast_producer_never_queues_and_the_consumer_ends_on_the_newest():
    """Whatever the interleaving: the consumer sees values in order, none twice, every value is
    either taken or counted as dropped, and the newest is never lost."""
    n = 5000
    box: Latest[int] = Latest()
    seen: list[int] = []
    producer_done = threading.Event()

    def consume() -> None:
        while not producer_done.is_set():
            v = box.get()       # a value, or None once woken because the producer is done
            if v is not None:
                seen.append(v)
        v = box.take()          # what the producer put after the last get
        if v is not None:
            seen.append(v)

    consumer = threading.Thread(target=consume, daemon=True)
    consumer.start()
    for i in range(n):
        box.put(i)
    producer_done.set()
    box.wake()
    assert finished(consumer)
    assert seen == sorted(set(seen))
    assert seen[-1] == n - 1
    assert len(seen) + box.dropped == n
