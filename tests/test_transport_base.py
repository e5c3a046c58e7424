"""The Transport base class: clamping, rate limiting with coalescing, send_now, closing, errors,
and the serial helpers (open_serial, write_all, serial_settings).  Time is a VirtualClock here, so
nothing waits on the wall clock; the real-clock burst is in test_transport_frame.py."""
from __future__ import annotations

import os

import numpy as np
import pytest

from faceapp.util.clock import VirtualClock
from faceapp.util.errors import TransportError
from faceapp.hardware.head import parse_head
from faceapp.hardware.transport import NullTransport, Transport, open_serial, serial_settings, write_all

HEAD = """
[head]
name = "three"
[transport]
kind = "null"
rate_hz = 10
[[actuators]]
name = "a"
channel = 0
min = 0
max = 100
neutral = 10
[[actuators]]
name = "b"
channel = 1
min = -50
max = 50
neutral = 0
[[actuators]]
name = "c"
channel = 2
min = 0
max = 1
neutral = 0.5
mirror = "a"
mirror_invert = true
"""


class Recorder(Transport):
    """A real subclass that keeps every written pose with the clock time it was written at."""

    kind = "recorder"

    def __init__(self, head, fail_on: int | None = None, **kw):
        super().__init__(head, **kw)
        self.log: list[tuple[float, list[float]]] = []
        self.fail_on = fail_on
        self.close_calls = 0

    def _write(self, pose):
        if self.fail_on is not None and len(self.log) + 1 == self.fail_on:
            raise TransportError("recorder: port failed")
        self.log.append((self.clock.now(), pose.tolist()))

    def _close(self):
        self.close_calls += 1


@pytest.fixture
def head():
    return parse_head(HEAD)


@pytest.fixture
def clock():
    return VirtualClock()


def test_rate_comes_from_head_file_unless_overridden(head, clock):
    assert Recorder(head, clock=clock).min_interval == pytest.approx(0.1)
    assert Recorder(head, rate_hz=20, clock=clock).min_interval == pytest.approx(0.05)


def test_first_send_goes_out_at_once_then_only_the_newest_pose(head, clock):
    t = Recorder(head, clock=clock)
    t.send([1, 0, 0])
    assert t.log == [(0.0, [1, 0, 0.99])]
    for i, v in enumerate([2, 3, 4]):
        clock.advance(0.02)
        t.send([v, 0, 0])
    assert len(t.log) == 1                      # still inside the first interval
    clock.advance(0.05)                         # t = 0.11 > slot at 0.1
    assert [p[0] for _, p in t.log] == [1, 4]   # 2 and 3 were replaced, never sent
    assert t.log[1][0] == pytest.approx(0.1)
    clock.advance(1.0)
    assert len(t.log) == 2                      # nothing left to send
    assert t.requests == 4 and t.writes == 2 and t.coalesced == 2
    assert t.last_sent.tolist() == [4, 0, 0.96]


def test_burst_of_100_on_virtual_clock(head, clock):
    """100 slider moves 4.3 ms apart at 20 Hz: one write per 50 ms slot, the last pose last."""
    t = Recorder(head, rate_hz=20, clock=clock)
    poses = [[i, -50 + i, 0] for i in range(100)]
    for p in poses:
        t.send(p)
        clock.advance(0.0043)
    clock.advance(0.1)
    times = [w for w, _ in t.log]
    assert times == pytest.approx([0.05 * k for k in range(10)])   # 0, 0.05, ..., 0.45
    assert t.log[-1][1][:2] == poses[-1][:2]
    # every write carried the newest pose requested at that moment
    assert [p[0] for _, p in t.log] == [min(int(w / 0.0043), 99) for w in times]


def test_send_now_waits_for_the_slot_and_supersedes_a_waiting_pose(head, clock):
    t = Recorder(head, clock=clock)
    t.send([1, 0, 0])
    clock.advance(0.03)
    t.send([2, 0, 0])                           # waiting for the slot at 0.1
    t.send_now([3, 0, 0])
    assert clock.now() == pytest.approx(0.1)
    assert [p[0] for _, p in t.log] == [1, 3]
    clock.advance(1.0)
    assert [p[0] for _, p in t.log] == [1, 3]   # the superseded pose 2 never goes out


def test_send_now_without_wait_when_slot_is_free(head, clock):
    t = Recorder(head, clock=clock)
    t.send_now([5, 0, 0])
    clock.advance(0.5)
    t.send_now([6, 0, 0])
    assert [w for w, _ in t.log] == [0.0, 0.5]


def test_zero_rate_means_no_limit_of_its_own(head, clock):
    """rate_hz = 0: every command goes out at once; only a ramp steps at the safety stage's pace."""
    t = Recorder(head, rate_hz=0, clock=clock)
    for v in range(5):
        t.send([v, 0, 0])
        clock.advance(0.02)
    assert [p[0] for _, p in t.log] == [0, 1, 2, 3, 4]


def test_values_are_clamped_nan_holds_and_mirrors_follow(head, clock):
    t = Recorder(head, rate_hz=0, clock=clock)
    sent = t.send([250, -80, 7])
    assert sent.tolist() == [100, -50, 0.0]      # c mirrors a inverted: a at max -> c at min
    assert t.log[-1][1] == [100, -50, 0.0]
    t.send([np.nan, np.inf, 0])                  # the safety stage: non-finite values hold
    clock.advance(1.0)
    assert t.log[-1][1] == [100, -50, 0.0]
    t.send({"b": 12.5})                          # a mapping moves only what it names
    clock.advance(1.0)
    assert t.log[-1][1] == [100, 12.5, 0.0]
    t.send([10, 0, 0])                           # a jump ramps at max_speed (4 ranges per second)
    clock.advance(1.0)
    assert t.log[-1][1] == [10, 0, 0.9]
    a = [p[0] for _, p in t.log]
    assert max(abs(x - y) for x, y in zip(a, a[1:])) <= 400 * 0.02 + 1e-9


def test_flush_writes_a_waiting_pose_at_once_and_the_next_slot_counts_from_it(head, clock):
    t = Recorder(head, clock=clock)
    t.send([1, 0, 0])
    clock.advance(0.02)
    t.send([2, 0, 0])                            # its slot was booked for t = 0.1
    clock.advance(0.03)
    t.flush()
    assert [(round(w, 6), p[0]) for w, p in t.log] == [(0.0, 1), (0.05, 2)]
    t.send([3, 0, 0])                            # the booked slot at 0.1 is too early now
    clock.advance(0.099)                         # t = 0.149
    assert len(t.log) == 2
    clock.advance(0.002)
    assert [(round(w, 6), p[0]) for w, p in t.log] == [(0.0, 1), (0.05, 2), (0.15, 3)]


def test_close_drops_waiting_pose_and_refuses_more(head, clock):
    t = Recorder(head, clock=clock)
    with t:
        t.send([1, 0, 0])
        t.send([2, 0, 0])
    clock.advance(1.0)
    assert [p[0] for _, p in t.log] == [1]
    assert t.close_calls == 1
    t.close()
    assert t.close_calls == 1
    with pytest.raises(TransportError, match="closed"):
        t.send([3, 0, 0])
    with pytest.raises(TransportError, match="closed"):
        t.send_now([3, 0, 0])


def test_error_in_a_coalesced_write_is_reported_not_lost(head, clock):
    seen = []
    t = Recorder(head, fail_on=2, clock=clock)
    t.on_error = seen.append
    t.send([1, 0, 0])
    t.send([2, 0, 0])
    clock.advance(0.2)
    assert isinstance(t.error, TransportError) and seen == [t.error]
    assert t.writes == 1


def test_error_in_an_immediate_write_reaches_the_caller(head, clock):
    t = Recorder(head, fail_on=1, clock=clock)
    with pytest.raises(TransportError, match="port failed"):
        t.send([1, 0, 0])
    assert t.writes == 0 and t.last_sent is None


def test_null_transport_keeps_last_values(head, clock):
    t = NullTransport(head, clock=clock)
    t.send_now([20, 5, 0])
    assert t.last_sent.tolist() == [20, 5, 0.8]
    assert t.describe() == "null"


# -- serial helpers ---------------------------------------------------------------------------------

def test_serial_settings_defaults_and_values():
    assert serial_settings({}) == {"baudrate": 115200, "parity": "N", "stopbits": 1, "bytesize": 8,
                                   "timeout": 0.5, "write_timeout": 0.5}
    s = serial_settings({"baudrate": 9600, "parity": "E", "stopbits": 2, "bytesize": 7, "timeout": 0.2})
    assert s == {"baudrate": 9600, "parity": "E", "stopbits": 2, "bytesize": 7, "timeout": 0.2,
                 "write_timeout": 0.2}
    assert serial_settings({"timeout": 1, "write_timeout": 0.1})["write_timeout"] == 0.1


@pytest.mark.parametrize("url, words", [
    ("", ["no serial port given", "[transport] port"]),
    ("/dev/ttyNOPE", ["/dev/ttyNOPE", "does not exist"]),
    ("/dev/null", ["cannot open serial port '/dev/null'"]),
    ("nope://x", ["cannot open serial port 'nope://x'", "nope"]),
])
def test_open_serial_failures_are_clear(url, words):
    with pytest.raises(TransportError) as info:
        open_serial(url)
    for w in words:
        assert w in str(info.value)


def test_open_serial_busy_port():
    master, slave = os.openpty()
    try:
        url = os.ttyname(slave)
        first = open_serial(url)
        try:
            with pytest.raises(TransportError, match="busy"):
                open_serial(url)
        finally:
            first.close()
        open_serial(url).close()                 # free again once closed
    finally:
        os.close(master)
        os.close(slave)


def test_write_all_times_out_instead_of_hanging():
    master, slave = os.openpty()                 # nobody reads the master: the buffer fills up
    try:
        port = open_serial(os.ttyname(slave), write_timeout=0.05)
        try:
            with pytest.raises(TransportError, match="test port: write timed out"):
                for _ in range(100):
                    write_all(port, b"\x00" * 4096, "test port")
        finally:
            port.close()
    finally:
        os.close(master)
        os.close(slave)


def test_write_all_on_loop_url_round_trips():
    port = open_serial("loop://", timeout=0.1)
    write_all(port, b"\x01\x02\xff", "loop")
    assert port.read(3) == b"\x01\x02\xff"
    port.close()
    with pytest.raises(TransportError, match="loop: port failed"):
        write_all(port, b"\x01", "loop")
