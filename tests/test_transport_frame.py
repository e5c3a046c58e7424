"""The ``frame`` transport, checked byte for byte on the far side of a pseudo-terminal (and on
``loop://``): every checksum kind, address/no address, start/end bytes, rounding, clamping, channel
order, serial settings, port errors, write timeouts, validation, and a real-clock burst."""
from __future__ import annotations

import copy
import math
import termios
import time

import numpy as np
import pytest


from faceapp.cli import main
from faceapp.util.errors import HeadFileError, TransportError
from faceapp.hardware.head import Head, head_from_dict, head_resource, parse_head
from faceapp.util.clock import VirtualClock
from faceapp_transports.frame import FRAME_KIND, FrameLayout, checksum_byte

VALUES = [17 * i + 3 for i in range(14)]           # 03 14 25 ... e0, one per alab actuator
VALUE_HEX = "03 14 25 36 47 58 69 7a 8b 9c ad be cf e0"


def alab(**frame) -> Head:
    """The alab-android head with its [transport.frame] replaced by ``frame``."""
    d = copy.deepcopy(head_resource("faceapp_head_alab", "head.toml").to_dict())
    d["transport"]["frame"] = frame
    return head_from_dict(d, source="test")


SMALL = """
[head]
name = "small"
[transport]
kind = "frame"
port = "/dev/ttyNOPE"
rate_hz = 1000
{extra}
[transport.frame]
start = [0x7E]
checksum = "xor"
end = [0x0D, 0x0A]
[[actuators]]
name = "jaw"
channel = 2
min = 10.5
max = 200
neutral = 50
[[actuators]]
name = "brow"
channel = 0
min = 0
max = 255
neutral = 128
[[actuators]]
name = "lid"
channel = 1
min = 30
max = 90
neutral = 60
"""


def small(extra: str = ""):
    return parse_head(SMALL.format(extra=extra), source="small.toml")


# -- bytes on the wire ------------------------------------------------------------------------------

@pytest.mark.parametrize("checksum, tail", [("none", ""), ("sum8", "36"), ("xor", "22")])
def test_each_checksum_kind_byte_for_byte(pty, checksum, tail):
    head = alab(start=[0xFF, 0xFF], address=1, checksum=checksum, end=[])
    with FRAME_KIND.open(head, port=pty.url) as t:
        t.send_now(VALUES)
        expected = bytes.fromhex(f"ff ff 01 {VALUE_HEX} {tail}")
        assert pty.read(len(expected) + 1, timeout=0.1) == expected
        assert t.layout.length == len(expected)


def test_checksums_cover_only_address_and_values():
    assert checksum_byte("sum8", bytes([0x01, 0xFF, 0x02])) == b"\x02"     # (1+255+2) mod 256
    assert checksum_byte("xor", bytes([0x0F, 0xF0, 0x01])) == b"\xfe"
    assert checksum_byte("xor", b"") == b"\x00"
    assert checksum_byte("none", b"\x05") == b""
    head = alab(start=[0xAA], checksum="sum8", end=[0x55])                  # no address byte
    frame = FrameLayout.from_head(head).encode(np.array(VALUES, float))
    assert frame == bytes.fromhex(f"aa {VALUE_HEX} 35 55")                  # sum(values) = 0x635


def test_builtin_alab_head_frame_and_newline_byte_unchanged(pty):
    """The shipped head file's layout; value 10 (a newline byte) must reach the wire as is."""
    head = head_resource("faceapp_head_alab", "head.toml")
    values = [10] + [0] * 13
    with FRAME_KIND.open(head, port=pty.url) as t:
        t.send_now(values)
        assert pty.read(19, timeout=0.1) == bytes.fromhex("ff ff 01 0a" + " 00" * 13 + " 0b")
        assert t.describe() == f"frame on {pty.url}"


def test_channel_order_rounding_clamping_start_and_end(pty):
    head = small()                       # actuators listed jaw(ch2), brow(ch0), lid(ch1)
    with FRAME_KIND.open(head, port=pty.url) as t:
        t.send_now([126.5, 254.49, 44.5])          # rounded half up (not to even) / down
        assert pty.read(7) == bytes([0x7E, 254, 45, 127, 254 ^ 45 ^ 127, 0x0D, 0x0A])
        t.start_from(None)                         # each pose as from a fresh process: no ramp
        t.send_now([300, -20, 95])                 # above max sends max, below min sends min
        assert pty.read(7) == bytes([0x7E, 0, 90, 200, 0 ^ 90 ^ 200, 0x0D, 0x0A])
        t.start_from(None)
        t.send_now([0, 999, 0])                    # min 10.5 -> smallest whole byte inside is 11
        assert pty.read(7) == bytes([0x7E, 255, 30, 11, 255 ^ 30 ^ 11, 0x0D, 0x0A])
        t.start_from(None)
        t.send_now({"lid": 60})                    # a mapping moves only what it names
        assert pty.read(7) == bytes([0x7E, 255, 60, 11, 255 ^ 60 ^ 11, 0x0D, 0x0A])
        t.start_from(None)
        t.send_now({"lid": float("nan")})          # NaN holds the previous value
        assert pty.read(7) == bytes([0x7E, 255, 60, 11, 255 ^ 60 ^ 11, 0x0D, 0x0A])


def test_nothing_outside_limits_is_ever_written(rng):
    head = small()
    lo = np.array([11, 0, 30])
    hi = np.array([200, 255, 90])
    neutral = np.array([50, 128, 60])
    poses = rng.uniform(-300, 600, size=(400, 3))
    specials = np.array([np.nan, np.inf, -np.inf, -1e300, 1e300, -0.0])
    mask = rng.random(poses.shape) < 0.2
    poses[mask] = rng.choice(specials, size=int(mask.sum()))
    clock = VirtualClock()
    with FRAME_KIND.open(head, port="loop://", rate_hz=0, clock=clock) as t:
        for k, p in enumerate(poses):
            if k % 2 == 0:
                t.start_from(None)                 # half the poses as from a fresh process: direct
            t.send(p)
            clock.advance(0.02)
        n = t.writes
        data = t.port.read(7 * n)
    assert len(data) == 7 * n and n >= len(poses) // 2
    order = [1, 2, 0]                              # wire position -> actuator index (by channel)
    for k in range(n):
        frame = data[7 * k: 7 * k + 7]
        assert frame[0] == 0x7E and frame[-2:] == b"\r\n"
        assert frame[4] == frame[1] ^ frame[2] ^ frame[3]
        got = np.array([frame[1 + order.index(i)] for i in range(3)])
        assert np.all(got >= lo) and np.all(got <= hi), got
    assert np.all(neutral >= lo)


def test_serial_settings_from_head_file_reach_the_port(pty):
    head = small(extra='baudrate = 57600\nparity = "E"\nstopbits = 2\nbytesize = 7')
    with FRAME_KIND.open(head, port=pty.url) as t:
        iflag, oflag, cflag, lflag, ispeed, ospeed, cc = termios.tcgetattr(pty.slave)
        assert ispeed == ospeed == termios.B57600
        assert cflag & termios.CSTOPB
        # Linux ptys always report 8 bits without parity, so those two are checked on the port
        assert (t.port.parity, t.port.bytesize, t.port.stopbits) == ("E", 7, 2)
        assert (t.port.timeout, t.port.write_timeout) == (0.5, 0.5)


# -- ports ------------------------------------------------------------------------------------------

def test_port_option_overrides_head_file_port(pty):
    head = small()                                 # head file says /dev/ttyNOPE
    with FRAME_KIND.open(head, port=pty.url) as t:
        t.send_now([50, 128, 60])
        assert pty.read(7) == bytes([0x7E, 128, 60, 50, 128 ^ 60 ^ 50, 0x0D, 0x0A])


def test_head_file_port_is_used_without_override(pty):
    head = parse_head(SMALL.format(extra="").replace("/dev/ttyNOPE", pty.url))
    with FRAME_KIND.open(head) as t:
        t.send_now([50, 128, 60])
        assert len(pty.read(7)) == 7


def test_missing_port_is_a_clear_transport_error():
    with pytest.raises(TransportError) as info:
        FRAME_KIND.open(small())
    assert "'/dev/ttyNOPE' does not exist" in str(info.value)


def test_busy_port_is_a_clear_transport_error(pty):
    with FRAME_KIND.open(small(), port=pty.url):
        with pytest.raises(TransportError, match="busy"):
            FRAME_KIND.open(small(), port=pty.url)


def test_write_timeout_is_a_transport_error_not_a_hang(pty):
    head = small(extra="write_timeout = 0.05")     # nobody reads the pty: its buffer fills up
    with FRAME_KIND.open(head, port=pty.url, rate_hz=0) as t:
        start = time.monotonic()
        with pytest.raises(TransportError, match=f"frame on {pty.url}: write timed out"):
            for k in range(20000):
                t.start_from(None)                 # straight out, no ramp: fill the buffer fast
                t.send_now([50 + k % 2, 128, 60])
        assert time.monotonic() - start < 5


def test_bad_settings_fail_before_the_port_is_opened(pty):
    head = alab(start=[0xFF], checksum="crc16")
    with pytest.raises(HeadFileError, match="transport.frame.checksum"):
        FRAME_KIND.open(head, port=pty.url)
    assert pty.read(1, timeout=0.05) == b""


# -- rate limit on a real clock ----------------------------------------------------------------------

def test_burst_of_100_slider_updates_on_a_real_clock(pty):
    head = head_resource("faceapp_head_alab", "head.toml")
    poses = [[(i * 5 + k * 11) % 256 for k in range(14)] for i in range(100)]
    with FRAME_KIND.open(head, port=pty.url, rate_hz=20) as t:
        start = time.monotonic()
        for p in poses:
            t.send(p)
            time.sleep(0.003)
        time.sleep(0.08)                            # > one interval: the coalesced pose goes out
        t.wait_settled(timeout=5)                   # the last jump ramps out through the safety stage
        data = pty.read_until_quiet(0.1)
        elapsed = time.monotonic() - start
        writes = t.writes
    n = len(data) // 18
    assert len(data) == 18 * n and n == writes
    assert n <= math.floor(elapsed * 20) + 1, (n, elapsed)
    assert n >= 3                                   # it sent, not just dropped
    frames = [data[18 * k: 18 * k + 18] for k in range(n)]
    for f in frames:
        assert f[:3] == b"\xff\xff\x01" and f[17] == sum(f[2:17]) & 0xFF
    assert list(frames[0][3:17]) == poses[0]        # the first pose goes out at once
    assert list(frames[-1][3:17]) == poses[-1]      # and the last pose is the last frame


# -- validation ------------------------------------------------------------------------------------

def test_validate_lists_every_bad_field():
    head = small()
    table = dict(head.transport)
    table["frame"] = {"start": [0xFF, 256, "x"], "address": 300, "checksum": "crc", "end": "oops",
                      "stop": [1]}
    table["baud"] = 9600
    table["maestro"] = {"protocol": "compact"}      # another kind's table is not our business
    problems = dict(FRAME_KIND.validate(table, head))
    assert set(problems) == {"transport.frame.start[1]", "transport.frame.start[2]",
                             "transport.frame.address", "transport.frame.checksum",
                             "transport.frame.end", "transport.frame.stop", "transport.baud"}
    assert "none, sum8, xor" in problems["transport.frame.checksum"]
    assert FRAME_KIND.validate(head.transport, head) == []
    assert FRAME_KIND.validate({"kind": "frame"}, head) == []       # all frame fields optional
    assert FRAME_KIND.validate({"frame": 3}, head) == [("transport.frame", "must be a table, got 3")]


def test_validate_rejects_limits_that_do_not_fit_a_byte():
    text = SMALL.format(extra="").replace("max = 200", "max = 1000").replace("min = 30", "min = -5")
    problems = dict(FRAME_KIND.validate(parse_head(text).transport, parse_head(text)))
    assert set(problems) == {"actuators[0].max", "actuators[2].min"}
    text = SMALL.format(extra="").replace("min = 10.5\nmax = 200\nneutral = 50",
                                          "min = 10.2\nmax = 10.8\nneutral = 10.5")
    assert "no whole byte" in dict(FRAME_KIND.validate(parse_head(text).transport,
                                                       parse_head(text)))["actuators[0].max"]


def test_head_validate_command_reports_frame_problems(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.format(extra="").replace('checksum = "xor"', 'checksum = "crc"\naddress = -1'))
    assert main(["head", "validate", str(bad)]) == 1
    out = capsys.readouterr().out
    assert "transport.frame.checksum" in out and "transport.frame.address" in out
    good = tmp_path / "good.toml"
    good.write_text(SMALL.format(extra=""))
    assert main(["head", "validate", str(good)]) == 0
