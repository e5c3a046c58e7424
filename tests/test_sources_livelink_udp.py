"""The Live Link Face UDP camera, fed spec-exact packets over loopback: values decoded exactly, lost
faces, malformed and truncated packets counted and skipped, newest frame only, a sender that stops,
a port in use."""
from __future__ import annotations

import socket
import struct
import time

import pytest

from faceapp.data.observation import BLENDSHAPE_NAMES
from faceapp.hardware.rig import camera_kind_for
from faceapp.util.errors import UserError
from faceapp_cameras.blendshapes import Malformed
from faceapp_cameras.livelink_udp import UDP_NAMES, LiveLinkSource, build_packet, parse_packet
from sources_fixtures import Sender, read_face, read_frame, sent

VALUES = [(i + 1) / 64 for i in range(61)]        # exact in float32


@pytest.fixture
def src():
    s = LiveLinkSource("livelink:127.0.0.1:0")
    yield s
    s.close()


def test_packet_layout_is_epics():
    """Byte for byte: version 6, length-prefixed strings, int32 frame, float32 subframe, rate, count 61."""
    p = build_packet(VALUES, device="dev", subject="Subj", frame=7, subframe=0.5, rate=(60, 1))
    assert p[0] == 6
    assert p[1:5] == struct.pack(">i", 3) and p[5:8] == b"dev"
    assert p[8:12] == struct.pack(">i", 4) and p[12:16] == b"Subj"
    assert p[16:32] == struct.pack(">ifii", 7, 0.5, 60, 1)
    assert p[32] == 61 and len(p) == 33 + 61 * 4
    assert struct.unpack(">f", p[33:37])[0] == VALUES[0]
    f = parse_packet(p)
    assert (f["device"], f["subject"], f["frame"], f["rate"]) == ("dev", "Subj", 7, (60, 1))


def test_values_decoded_exactly_by_name(src):
    tx = Sender(src.address)
    try:
        tx.send(build_packet(VALUES, frame=1))
        obs = read_face(src)
    finally:
        tx.close()
    for k, name in enumerate(UDP_NAMES[:52]):
        assert obs.blendshapes[BLENDSHAPE_NAMES.index(name)] == VALUES[k], name
    # Epic's EARFaceBlendShape order, by position: JawLeft 15, JawRight 16, MouthLeft 21, MouthRight 22
    # (the CSV export and BLENDSHAPE_NAMES have each pair the other way round)
    for name, k in (("JawLeft", 15), ("JawRight", 16), ("MouthLeft", 21), ("MouthRight", 22), ("TongueOut", 51)):
        assert obs.blendshapes[BLENDSHAPE_NAMES.index(name)] == VALUES[k], name
    yaw, pitch, roll = VALUES[52:55]
    assert obs.pose_r.tolist() == [pitch, yaw, roll]
    assert obs.has_blendshapes and src.subject == "iPhone"


def test_lost_face_malformed_and_truncated(src):
    good = build_packet(VALUES)
    no_face = build_packet(None)
    n = len(no_face)                                # where the count byte is
    bad = [
        b"",                                        # empty
        good[:-3],                                  # truncated inside the values
        good[:n - 5],                               # truncated inside the frame time
        good[:6],                                   # truncated inside the device id
        bytes([5]) + good[1:],                      # another packet version
        good[:n] + bytes([52]) + good[n + 1:],      # a count that does not match
        good[:1] + struct.pack(">i", 10_000) + good[5:],   # a string running past the end
        good[:n + 1] + struct.pack(">f", float("nan")) + good[n + 5:],
    ]
    for b in bad:
        with pytest.raises(Malformed):
            parse_packet(b)
    tx = Sender(src.address)
    try:
        tx.send(no_face)
        assert not read_frame(src).success
        for b in bad:
            tx.send(b)
        tx.send(good)
        sent(src, 2 + len(bad))
        obs = read_face(src)
    finally:
        tx.close()
    assert obs.blendshapes[0] == VALUES[0]
    c = src.counters()
    assert c["malformed"] == len(bad) and c["no_face"] == 1 and c["frames"] == 2
    src.close()
    assert "8 malformed (first: empty packet)" in src.warnings[-1]


def test_newest_frame_only_and_a_sender_that_stops(src):
    tx = Sender(src.address)
    try:
        for k in range(5):
            tx.send(build_packet([k / 8] * 61, frame=k))
        sent(src, 5)
        obs = read_face(src)
        assert obs.blendshapes[0] == 4 / 8               # the newest, not the oldest
        assert src.counters()["dropped"] == 4
        # the sender stops: reads return frames without a face, each within about a frame period
        t0 = time.monotonic()
        frames = [src.read() for _ in range(5)]
        took = time.monotonic() - t0
    finally:
        tx.close()
    assert all(f.meta.get("idle") and not f.meta["observation"].success for f in frames)
    assert took < 5 * 0.25
    t = [f.t for f in frames]
    assert all(b > a for a, b in zip(t, t[1:]))
    assert src.counters()["idle"] >= 5
    thread = src._thread
    src.close()
    assert not thread.is_alive() and src.read() is None


def test_port_in_use_is_a_clear_error():
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        with pytest.raises(UserError, match=f"camera livelink:127.0.0.1:{port}: UDP port {port} is already in use"):
            LiveLinkSource(f"livelink:127.0.0.1:{port}")
    finally:
        holder.close()
    with pytest.raises(UserError, match="port 'x' is not a number"):
        LiveLinkSource("livelink:x")


def test_registered_as_a_live_kind():
    kind = camera_kind_for("livelink:11111")
    assert kind.name == "livelink" and kind.live


@pytest.mark.parametrize("virtual", [False, True])
def test_through_the_mirror_feed(src, virtual):
    """The live loop's :class:`~faceapp.live.feed.Feed` (on its reader thread with a real clock, on
    the loop's own thread with a virtual one): faces while the sender sends, then frames without a
    face, each ``next()`` back within a frame period or two; nothing ever stalls."""
    import threading

    from faceapp.live.feed import Feed
    from faceapp.util.clock import RealClock, VirtualClock

    feed = Feed(src, VirtualClock() if virtual else RealClock()).start()
    assert feed.threaded is not virtual
    tx = Sender(src.address)

    def send():
        for k in range(20):
            tx.send(build_packet([k / 32] * 61, frame=k))
            time.sleep(0.01)

    sender = threading.Thread(target=send)
    sender.start()
    seen, waits = [], []
    try:
        end = time.monotonic() + 0.8
        while time.monotonic() < end:
            t0 = time.monotonic()
            frame = feed.next(timeout=1.0)
            waits.append(time.monotonic() - t0)
            assert frame is not None
            seen.append(frame.meta["observation"].success)
    finally:
        sender.join()
        tx.close()
        feed.close()
    assert any(seen) and not seen[-1]                  # faces, then none once the sender stopped
    assert max(waits) < 0.25
    assert src.counters()["frames"] == 20


def test_the_wait_starts_from_the_rate_the_packets_declare(src):
    """Live Link Face's packets carry their rate: a 30/s take is waited for 3 periods of 1/30 s from
    its first packet on, not of the 60/s assumed before any packet came."""
    from faceapp_cameras.netsource import DEFAULT_FPS, IDLE_PERIODS

    assert src._period == pytest.approx(1 / DEFAULT_FPS)
    src.handle(build_packet(VALUES, frame=1, rate=(30, 1)), arrival=10.0)
    assert src.fps == 30 and src._period == pytest.approx(1 / 30)
    src.handle(build_packet(VALUES, frame=2, rate=(30, 1)), arrival=10.0 + 1 / 30)
    assert src._period == pytest.approx(1 / 30)
    t0 = time.perf_counter()
    assert read_frame(src) is not None                       # the newest frame, at once
    empty = src.read()                                       # nothing new: waits IDLE_PERIODS / 30 s
    assert empty.meta.get("idle") and not empty.meta["observation"].success
    assert time.perf_counter() - t0 >= IDLE_PERIODS / 30 * 0.9


def test_a_sender_that_declares_no_rate_is_measured_from_its_first_step():
    from faceapp_cameras.ifacialmocap import IFacialMocapSource, build_text
    from faceapp_cameras.netsource import DEFAULT_FPS

    s = IFacialMocapSource("ifacialmocap:127.0.0.1", listen_port=0)
    try:
        assert s._period == pytest.approx(1 / DEFAULT_FPS)
        for k in range(2):
            s.handle(build_text({"jawOpen": 0.5}).encode(), arrival=5.0 + k / 30)
        assert s._period == pytest.approx(1 / 30)             # the first step, not a tenth of the way
        s.handle(build_text({"jawOpen": 0.5}).encode(), arrival=5.0 + 2 / 30 + 0.01)
        assert s._period == pytest.approx(0.9 / 30 + 0.1 * (1 / 30 + 0.01))   # then smoothed
    finally:
        s.close()
