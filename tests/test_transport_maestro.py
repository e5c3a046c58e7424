"""The ``maestro`` transport, checked byte for byte on the far side of a pseudo-terminal (and on
``loop://``) against Pololu's command reference: compact and Pololu protocol, Set Target and Set
Multiple Targets, pulse mapping (also reversed), quarter-microsecond rounding, clamping, errors and
validation."""
from __future__ import annotations


import numpy as np
import pytest


from faceapp.util.clock import VirtualClock
from faceapp.util.errors import HeadFileError, TransportError
from faceapp.hardware.head import head_resource, parse_head
from faceapp_transports.maestro import MAESTRO_KIND, MaestroLayout


SERVOS = """
[head]
name = "servos"
[transport]
kind = "maestro"
port = "/dev/ttyNOPE"
rate_hz = 1000
[transport.maestro]
protocol = "{protocol}"
device = {device}
multiple = {multiple}
[transport.maestro.pulse_us]
a = [1000, 2000]
b = [2000, 1000]     # reversed servo
c = [992, 2000]
[[actuators]]
name = "a"
channel = 0
min = 0
max = 100
neutral = 50
[[actuators]]
name = "b"
channel = 1
min = 0
max = 100
neutral = 0
[[actuators]]
name = "c"
channel = 2
min = -1
max = 1
neutral = 0
"""


def servos(protocol: str = "compact", device: int = 12, multiple: bool = False):
    return parse_head(SERVOS.format(protocol=protocol, device=device,
                                    multiple=str(multiple).lower()), source="servos.toml")


def one_servo(channel: int, pulse: str = "[1000, 2000]", maestro: str = ""):
    return parse_head(f"""
[head]
name = "one"
[transport]
kind = "maestro"
rate_hz = 1000
[transport.maestro]
{maestro}
pulse_us = {{ s = {pulse} }}
[[actuators]]
name = "s"
channel = {channel}
min = 0
max = 100
neutral = 50
""")


MIN_POSE = [0, 0, -1]        # a 1000 us, b 2000 us (reversed), c 992 us
MIN_TARGETS = "20 1f 40 3e 00 1f"


# -- the reference's own examples ---------------------------------------------------------------------

def test_reference_examples(pty):
    # "set the target of servo 0 to 1500 us": 0x84, 0x00, 0x70, 0x2E (compact) ...
    with MAESTRO_KIND.open(one_servo(0), port=pty.url) as t:
        t.send_now([50])
        assert pty.read(4) == bytes([0x84, 0x00, 0x70, 0x2E])
    # ... and 0xAA, 0x0C, 0x04, 0x00, 0x70, 0x2E with the Pololu protocol and device number 12
    with MAESTRO_KIND.open(one_servo(0, maestro='protocol = "pololu"\ndevice = 12'), port=pty.url) as t:
        t.send_now([50])
        assert pty.read(6) == bytes([0xAA, 0x0C, 0x04, 0x00, 0x70, 0x2E])


# -- both protocols, single and multiple targets -----------------------------------------------------

@pytest.mark.parametrize("protocol, multiple, expected", [
    ("compact", False, "84 00 20 1f 84 01 40 3e 84 02 00 1f"),
    ("compact", True, f"9f 03 00 {MIN_TARGETS}"),
    ("pololu", False, "aa 0c 04 00 20 1f aa 0c 04 01 40 3e aa 0c 04 02 00 1f"),
    ("pololu", True, f"aa 0c 1f 03 00 {MIN_TARGETS}"),
])
def test_protocols_and_commands_byte_for_byte(pty, protocol, multiple, expected):
    with MAESTRO_KIND.open(servos(protocol, multiple=multiple), port=pty.url) as t:
        t.send_now(MIN_POSE)
        want = bytes.fromhex(expected)
        assert pty.read(len(want) + 1, timeout=0.1) == want


def test_device_number_is_sent(pty):
    with MAESTRO_KIND.open(servos("pololu", device=127, multiple=True), port=pty.url) as t:
        t.send_now(MIN_POSE)
        assert pty.read(11) == bytes.fromhex(f"aa 7f 1f 03 00 {MIN_TARGETS}")


def test_pulse_mapping_min_max_midpoint_and_reversed(pty):
    with MAESTRO_KIND.open(servos(multiple=True), port=pty.url) as t:
        t.send_now([100, 100, 1])               # max -> hi_us * 4: 8000, 4000 (reversed), 8000
        assert pty.read(9) == bytes.fromhex("9f 03 00 40 3e 20 1f 40 3e")
        t.start_from(None)                      # each pose as from a fresh process: no ramp
        t.send_now([50, 50, 0])                 # midpoints: 1500, 1500, 1496 us -> 6000, 6000, 5984
        assert pty.read(9) == bytes.fromhex("9f 03 00 70 2e 70 2e 60 2e")
        t.start_from(None)
        t.send_now([25, 75, 0.5])               # quarter way: 1250, 1250, 1748 us
        assert pty.read(9) == bytes.fromhex("9f 03 00 08 27 08 27 50 36")
    layout = MaestroLayout.from_head(servos())
    assert layout.targets(np.array([0.0, 0.0, -1.0])) == [(0, 4000), (1, 8000), (2, 3968)]
    assert layout.targets(np.array([100.0, 100.0, 1.0])) == [(0, 8000), (1, 4000), (2, 8000)]


def test_quarter_microsecond_rounding_half_up():
    layout = MaestroLayout.from_head(one_servo(5, "[1000, 1001]"))
    # value 10 -> 1000.1 us -> 4000.4; 12.5 -> 4000.5; 15 -> 4000.6
    assert [layout.targets(np.array([v]))[0][1] for v in (10, 12.5, 15)] == [4000, 4001, 4001]
    # a range that does not start on a quarter-microsecond: the target stays inside it
    layout = MaestroLayout.from_head(one_servo(5, "[1000.1, 1999.9]"))
    assert [layout.targets(np.array([v]))[0][1] for v in (0, 100)] == [4001, 7999]


def test_clamping_above_max_sends_max_and_nan_holds(pty):
    with MAESTRO_KIND.open(servos(), port=pty.url) as t:
        t.send_now([1e6, -1e6, 7])              # a max (2000 us), b min (2000 us, reversed), c max
        assert pty.read(12) == bytes.fromhex("84 00 40 3e 84 01 40 3e 84 02 40 3e")
        t.start_from(None)
        t.send_now([float("nan"), 50, 1])       # a holds at max; b -> 1500 us
        assert pty.read(12) == bytes.fromhex("84 00 40 3e 84 01 70 2e 84 02 40 3e")


def test_multiple_targets_split_into_runs_of_consecutive_channels():
    head = parse_head("""
[head]
name = "gaps"
[transport]
kind = "maestro"
[transport.maestro]
multiple = true
[transport.maestro.pulse_us]
p = [1000, 2000]
q = [1000, 2000]
r = [1000, 2000]
s = [1000, 2000]
u = [1000, 2000]
""" + "".join(f"""
[[actuators]]
name = "{n}"
channel = {c}
min = 0
max = 100
neutral = 0
""" for n, c in [("s", 4), ("p", 0), ("u", 6), ("q", 1), ("r", 3)]))
    frame = MaestroLayout.from_head(head).encode(np.array([100, 0, 50, 100, 0], float))
    # channel 0 (p=0), 1 (q=100) | 3 (r=0), 4 (s=100) | 6 (u=50)
    assert frame == bytes.fromhex("9f 02 00 20 1f 40 3e  9f 02 03 20 1f 40 3e  84 06 70 2e")


def test_builtin_auflem_head_end_to_end(pty):
    head = head_resource("faceapp_head_auflem", "head.toml")
    with MAESTRO_KIND.open(head, port=pty.url) as t:
        t.send_now(head.neutral)                # left servos at 0, mirrored right ones at 255
        assert pty.read(20, timeout=0.3) == bytes.fromhex(
            "9f 08 00 40 25 20 38 30 22 30 3b 20 1f 40 3e 20 1f 20 1f")
        t.start_from(None)
        t.send_now({"nose_left": 255, "eyebrow_left": 255, "cheek_left": 255})
        assert pty.read(19) == bytes.fromhex("9f 08 00 20 38 40 25 30 3b 30 22 40 3e 20 1f 20 1f 20 1f")


def test_nothing_outside_pulse_ranges_is_ever_written(rng):
    head = servos(multiple=True)
    poses = rng.uniform(-500, 500, size=(300, 3))
    mask = rng.random(poses.shape) < 0.25
    poses[mask] = rng.choice([np.nan, np.inf, -np.inf, -1e300, 1e300], size=int(mask.sum()))
    lo = np.array([4000, 4000, 3968])
    hi = np.array([8000, 8000, 8000])
    clock = VirtualClock()
    with MAESTRO_KIND.open(head, port="loop://", rate_hz=0, clock=clock) as t:
        for k, p in enumerate(poses):
            if k % 2 == 0:
                t.start_from(None)              # half of them as from a fresh process: direct
            t.send(p)
            clock.advance(0.02)
        n = t.writes
        data = t.port.read(9 * n)
    assert len(data) == 9 * n and n >= len(poses) // 2
    for k in range(n):
        cmd = data[9 * k: 9 * k + 9]
        assert cmd[:3] == b"\x9f\x03\x00" and all(b < 0x80 for b in cmd[1:])
        q = np.array([cmd[3 + 2 * i] | cmd[4 + 2 * i] << 7 for i in range(3)])
        assert np.all(q >= lo) and np.all(q <= hi), q


# -- open options, ports, errors ----------------------------------------------------------------------

def test_open_passes_rate_and_clock_to_the_base_class():
    clock = VirtualClock()
    with MAESTRO_KIND.open(servos(), port="loop://", rate_hz=4, clock=clock) as t:
        assert t.clock is clock and t.min_interval == 0.25
        t.send(MIN_POSE)
        t.send([100, 100, 1])
        assert t.writes == 1
        clock.advance(0.25)
        assert t.writes == 2 and t.last_sent.tolist() == [100, 100, 1]
        assert t.describe() == "maestro on loop://"


def test_missing_port_and_no_port_are_clear_errors():
    with pytest.raises(TransportError, match="'/dev/ttyNOPE' does not exist"):
        MAESTRO_KIND.open(servos())
    with pytest.raises(TransportError, match="no serial port given"):
        MAESTRO_KIND.open(one_servo(0))


def test_busy_port_is_a_clear_error(pty):
    with MAESTRO_KIND.open(servos(), port=pty.url):
        with pytest.raises(TransportError, match="busy"):
            MAESTRO_KIND.open(servos(), port=pty.url)


def test_bad_settings_fail_before_the_port_is_opened(pty):
    with pytest.raises(HeadFileError, match="transport.maestro.protocol"):
        MAESTRO_KIND.open(servos(protocol="fast"), port=pty.url)
    assert pty.read(1, timeout=0.05) == b""


# -- validation ------------------------------------------------------------------------------------

def test_validate_lists_every_bad_field():
    head = servos()
    table = dict(head.transport)
    table["maestro"] = {"protocol": "fast", "device": 200, "multiple": "yes", "speed": 3,
                        "pulse_us": {"a": [10, 5000], "b": [1500, 1500], "z": [1000, 2000]}}
    problems = dict(MAESTRO_KIND.validate(table, head))
    assert set(problems) == {"transport.maestro.protocol", "transport.maestro.device",
                             "transport.maestro.multiple", "transport.maestro.speed",
                             "transport.maestro.pulse_us.a[0]", "transport.maestro.pulse_us.a[1]",
                             "transport.maestro.pulse_us.b", "transport.maestro.pulse_us.c",
                             "transport.maestro.pulse_us.z"}
    assert "64..4080" in problems["transport.maestro.pulse_us.a[1]"]
    assert "missing" in problems["transport.maestro.pulse_us.c"]
    assert "no actuator" in problems["transport.maestro.pulse_us.z"]
    assert MAESTRO_KIND.validate(head.transport, head) == []


def test_validate_shapes_channels_and_missing_tables():
    bad = dict(servos().transport)
    bad["maestro"] = {"pulse_us": {"a": 1500, "b": [1000, "x"], "c": [1000, 2000, 3000]}}
    assert set(dict(MAESTRO_KIND.validate(bad, servos()))) == {
        "transport.maestro.pulse_us.a", "transport.maestro.pulse_us.b", "transport.maestro.pulse_us.c"}
    assert [p for p, _ in MAESTRO_KIND.validate({"kind": "maestro"}, servos())] == ["transport.maestro"]
    assert [p for p, _ in MAESTRO_KIND.validate({"maestro": {}}, servos())] == ["transport.maestro.pulse_us"]
    head = one_servo(24)
    assert [p for p, _ in MAESTRO_KIND.validate(head.transport, head)] == ["actuators[0].channel"]
    auflem = head_resource("faceapp_head_auflem", "head.toml")
    assert MAESTRO_KIND.validate(auflem.transport, auflem) == []
