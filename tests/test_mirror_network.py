"""Network face sources end to end into ``faceapp mirror`` (issue 20): Live Link Face (UDP),
iFacialMocap (UDP text), VMC (OSC over UDP) and FACSvatar (ZeroMQ) packets, spec-exact, replayed
over loopback into a running ``faceapp mirror --route au --head simulated --out D``.

Each session: the sender sends faces (each until the loop has taken it: a network source keeps
only the newest frame, so a frame the loop did not take in time is dropped, by design), then
malformed and truncated packets, more faces, then stops; the loop runs on without it, holds, and
eases the head to neutral; then SIGTERM (or Ctrl-C) ends the session.  Checked: the exit status,
the summary's packet counters (every packet sent is received, every bad one counted malformed),
``human.csv`` holding the sent values exactly (blendshapes by ARKit name; FACSvatar's AUs on
OpenFace's 0-5 scale), ``mirror.csv``/``robot.csv`` one row per frame, the head back at neutral
in the last rows and ``eased_to_neutral``.  A port already in use and an endpoint nothing listens on
are one-line errors.

The sessions run in this process (``faceapp.cli.main``; the test sends the signal to itself, which
the command's handler takes on the main thread), except one in a subprocess that gets a real
SIGTERM from outside.  The model is one small ``faceapp record`` + ``faceapp train`` (defaults) on
the simulated head, shared by all the tests.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from faceapp.cli import main
from faceapp.data.observation import AU_NAMES, BLENDSHAPE_NAMES
from faceapp.hardware.rig import resolve_head
from sources_fixtures import Sender, free_port

TIMEOUT = 20.0
"""Longest wait for the session to do one thing (the machine may be loaded); never reached when it works."""
NEUTRAL_MM = 0.25
"""The robot's face is back at neutral when no landmark is further than this from where it started
(the simulated head's actuators do not come back to the exact same point: 0.08 mm seen)."""

# four faces (canonical ARKit name -> value): exact in float32 (Live Link Face, OSC) and distinct per frame
FACES = [{"JawOpen": (2 + i) / 16, "MouthSmileLeft": i / 8, "EyeBlinkRight": 0.25, "BrowInnerUp": (4 - i) / 8}
         for i in range(4)]
# iFacialMocap sends whole percent
FACES_PCT = [{"JawOpen": (20 + 15 * i) / 100, "MouthSmileLeft": (10 * i) / 100, "EyeBlinkRight": 25 / 100,
              "BrowInnerUp": (40 - 10 * i) / 100} for i in range(4)]
IFM_NAMES = {"JawOpen": "jawOpen", "MouthSmileLeft": "mouthSmile_L", "EyeBlinkRight": "eyeBlink_R",
             "BrowInnerUp": "browInnerUp"}
# FACSvatar: all 17 AUs on its 0..1 scale (k/20: times 5 is exact)
AU_FACES = [{a: ((j + 3 * i) % 20) / 20 for j, a in enumerate(AU_NAMES)} for i in range(4)]


# -- the model ------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def model(tmp_path_factory) -> Path:
    """A model file from ``faceapp train`` with its defaults (so it has the AU route) on a small
    recording of the simulated head."""
    root = tmp_path_factory.mktemp("netmodel")
    assert main(["record", "--head", "simulated", "--random-frames", "32", "--neutral-ratio", "0.25",
                 "--hold-frames", "1", "--interp-steps", "0", "--interp-frames", "none", "--out", str(root / "ds"),
                 "--quiet"]) == 0
    assert main(["train", str(root / "ds"), "--out", str(root / "m.faceapp")]) == 0
    return root / "m.faceapp"


# -- reading the session's files while it runs ---------------------------------------------------------
def rows(path: Path) -> list[dict[str, str]]:
    """The whole rows of a session file so far (a row is written in one piece, but the last line
    may be read half written)."""
    if not path.exists():
        return []
    text = path.read_text()
    if not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    return list(csv.DictReader(text.splitlines(), skipinitialspace=True))   # OpenFace's ", " too


def wait_until(predicate: Callable[[], bool], what: str, timeout: float = TIMEOUT,
               state: Callable[[], str] | None = None) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}" + (f": {state()}" if state else ""))


def landmarks(row: dict[str, str]) -> np.ndarray:
    return np.array([float(row[f"{c}_{i}"]) for c in "XYZ" for i in range(68)])


class Replay:
    """The sender's side of one session: what it sent, and waits on the session's files."""

    def __init__(self, out: Path, send: Callable[[Any], None], columns: Callable[[dict[str, float]], dict[str, float]]):
        self.out = out
        self._send = send
        self.columns = columns      # a face as sent -> the human.csv columns it must give
        self.sent = 0
        self.bad = 0
        self.no_face = 0

    def ready(self) -> None:
        """The loop runs: its first frame (a frame without a face: nothing was sent) is on disk."""
        wait_until(lambda: len(rows(self.out / "mirror.csv")) > 0, "the first frame of the session")

    def send(self, packet: Any) -> None:
        self._send(packet)
        self.sent += 1

    def face(self, values: dict[str, float], packet: Any) -> None:
        """Send one face, again while the loop has not taken it (it keeps only the newest frame)."""
        want = self.columns(values)
        end = time.monotonic() + TIMEOUT
        while time.monotonic() < end:
            self.send(packet)
            t = time.monotonic() + 0.25
            while time.monotonic() < t:
                if any(r["success"] == "1" and all(float(r[c]) == v for c, v in want.items())
                       for r in rows(self.out / "human.csv")):
                    return
                time.sleep(0.01)
        raise AssertionError(f"the face {values} never reached human.csv")

    def malformed(self, packets: list[Any]) -> None:
        for p in packets:
            self.send(p)
            self.bad += 1

    def stop_and_wait_neutral(self, head_neutral: dict[str, float]) -> None:
        """The sender stops; wait until the loop, running on without it, commands neutral and the
        robot's face is back where it started."""
        n_before = len(rows(self.out / "mirror.csv"))

        def back() -> bool:
            m, r = rows(self.out / "mirror.csv"), rows(self.out / "robot.csv")
            if len(m) < n_before + 3 or not r:
                return False
            last = m[-1]
            at_neutral = all(float(last[a]) == v for a, v in head_neutral.items())
            return at_neutral and float(np.abs(landmarks(r[-1]) - landmarks(r[0])).max()) < NEUTRAL_MM
        def state() -> str:
            m, r = rows(self.out / "mirror.csv"), rows(self.out / "robot.csv")
            last = {a: m[-1][a] for a in head_neutral} if m else None
            gap = float(np.abs(landmarks(r[-1]) - landmarks(r[0])).max()) if r else None
            return f"{len(m)} rows (from {n_before}), last command {last}, robot {gap} mm from its first row"
        wait_until(back, "the head easing to neutral after the sender stopped", state=state)


def run_mirror(argv: list[str], drive: Callable[[], None], sig: int = signal.SIGTERM) -> tuple[int, BaseException | None]:
    """``faceapp mirror ARGV`` in this process while ``drive`` runs on a thread; then ``sig`` to
    this process (the command's handler takes it on the main thread).  A stray signal after the
    command has put its handler back meets a harmless one, not pytest's default."""
    failure: list[BaseException] = []

    def driver() -> None:
        try:
            drive()
        except BaseException as exc:  # noqa: BLE001 - re-raised by the test after the session ended
            failure.append(exc)
        finally:
            os.kill(os.getpid(), sig)

    old = {s: signal.signal(s, lambda *_: None) for s in (signal.SIGINT, signal.SIGTERM)}
    th = threading.Thread(target=driver, daemon=True)
    try:
        th.start()
        code = main(argv)
        th.join(TIMEOUT)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return code, (failure[0] if failure else None)


def mirror_argv(model: Path, camera: str, out: Path) -> list[str]:
    return ["mirror", "--model", str(model), "--camera", camera, "--head", "simulated", "--out", str(out),
            "--route", "au", "--quiet"]


def run_session(model: Path, camera: str, out: Path, drive: Callable[[], None], capsys, close: Callable[[], None],
                sig: int = signal.SIGTERM) -> tuple[int, Any]:
    """:func:`run_mirror` of ``camera``, then ``close()`` (the sender's socket); ``(code, captured)``,
    after re-raising what went wrong on the sender's side."""
    try:
        code, failure = run_mirror(mirror_argv(model, camera, out), drive, sig=sig)
    finally:
        close()
    err = capsys.readouterr()
    if failure:
        raise failure
    return code, err


def head_neutral() -> dict[str, float]:
    head = resolve_head("simulated")
    return {n: float(v) for n, v in zip(head.names, head.neutral)}


def check_session(out: Path, replay: Replay, code: int, stderr: str, faces: list[dict[str, float]]) -> dict:
    """What every network session must have left (see the module docstring)."""
    assert code == 130, stderr            # ended by the signal: 130, as for Ctrl-C
    assert "Traceback" not in stderr
    summary = strict_json(out / "summary.json")
    assert summary["ended"] == "stopped" and summary["eased_to_neutral"] is True
    assert summary["route"] == "au"
    packets = summary["packets"]
    assert packets["received"] == replay.sent, packets
    assert packets["malformed"] == replay.bad, packets
    assert packets["no_face"] == replay.no_face, packets
    assert packets["frames"] == replay.sent - replay.bad, packets
    m, h, r = rows(out / "mirror.csv"), rows(out / "human.csv"), rows(out / "robot.csv")
    assert len(m) == len(h) == len(r) == summary["frames"]      # one row per frame, frames without a face too
    assert summary["frames_with_face"] == sum(x["success"] == "1" for x in h) >= len(faces)
    for values in faces:            # every face sent is in human.csv exactly as sent
        want = replay.columns(values)
        assert any(x["success"] == "1" and all(float(x[c]) == v for c, v in want.items()) for x in h), values
    neutral = head_neutral()
    assert all(float(m[-1][a]) == v for a, v in neutral.items())
    moved = max(float(np.abs(landmarks(x) - landmarks(r[0])).max()) for x in r)
    assert moved > 10 * NEUTRAL_MM, moved                           # the faces moved the robot...
    assert float(np.abs(landmarks(r[-1]) - landmarks(r[0])).max()) < NEUTRAL_MM   # ...and it is back at neutral
    return summary


def strict_json(path: Path) -> dict:
    """A JSON file that any JSON reader takes (no NaN or Infinity)."""
    def refuse(name: str) -> None:
        raise AssertionError(f"{path} holds {name}, which is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


def blendshape_columns(values: dict[str, float]) -> dict[str, float]:
    """All 52 human.csv columns of a blendshape face: the sent shapes, every other one 0."""
    return {n: float(values.get(n, 0.0)) for n in BLENDSHAPE_NAMES}


# -- the sources -----------------------------------------------------------------------------------------
def test_livelink_session(model, tmp_path, capsys):
    from faceapp_cameras.livelink_udp import UDP_NAMES, build_packet

    def packet(values: dict[str, float], frame: int, yaw: float = 0.125) -> bytes:
        v = np.zeros(len(UDP_NAMES))
        for name, x in values.items():
            v[UDP_NAMES.index(name)] = x
        v[UDP_NAMES.index("HeadYaw")] = yaw
        return build_packet(v, frame=frame)

    port, out = free_port(), tmp_path / "out"
    tx = Sender(("127.0.0.1", port))
    replay = Replay(out, tx.send, blendshape_columns)

    def drive() -> None:
        replay.ready()
        replay.face(FACES[0], packet(FACES[0], 0))
        replay.face(FACES[1], packet(FACES[1], 1))
        good = packet(FACES[2], 2)
        replay.malformed([good[:-3],                      # truncated inside the values
                          good[:20],                      # truncated inside the subject name
                          b"",                            # empty
                          bytes([5]) + good[1:],          # another packet version
                          good[:-4 * 61 - 1] + bytes([60]) + good[-4 * 60:]])   # a count of 60
        replay.send(build_packet(None, frame=3))          # the phone lost the face: a frame without one
        replay.no_face += 1
        replay.face(FACES[2], good)
        replay.face(FACES[3], packet(FACES[3], 4))
        replay.stop_and_wait_neutral(head_neutral())

    code, err = run_session(model, f"livelink:127.0.0.1:{port}", out, drive, capsys, tx.close)
    summary = check_session(out, replay, code, err.err, FACES)
    assert "5 malformed" in err.err and "5 malformed" in err.out      # the warning and the packets line
    assert any("5 malformed (first: " in w for w in summary["warnings"])


def test_ifacialmocap_session(model, tmp_path, capsys):
    from faceapp_cameras.ifacialmocap import build_text

    def packet(values: dict[str, float], version: int) -> bytes:
        return build_text({IFM_NAMES[n]: v for n, v in values.items()}, head=(5, -10, 2, 0, 0, 0),
                          version=version).encode()

    port, out = free_port(), tmp_path / "out"
    tx = Sender(("127.0.0.1", port))
    replay = Replay(out, tx.send, blendshape_columns)

    def drive() -> None:
        replay.ready()
        replay.face(FACES_PCT[0], packet(FACES_PCT[0], 2))
        replay.face(FACES_PCT[1], packet(FACES_PCT[1], 1))         # the v1 text ('-') too
        text = packet(FACES_PCT[2], 2)
        replay.malformed([text[:5],                                # truncated in the first name: no shape
                          b"\xff\xfejawOpen&50|",                  # not UTF-8
                          b"jawOpen&fifty|mouthSmile_L&3|",        # not a number
                          b"=head#1,2|",                           # a head without its angles, no shape
                          b"FM_SAD&30|"])                          # no ARKit shape at all
        replay.face(FACES_PCT[2], text)
        replay.face(FACES_PCT[3], packet(FACES_PCT[3], 2))
        replay.stop_and_wait_neutral(head_neutral())

    # the "phone" is this machine: the source's start request comes back to it and is not a packet
    code, err = run_session(model, f"ifacialmocap:127.0.0.1:{port}", out, drive, capsys, tx.close, sig=signal.SIGINT)
    check_session(out, replay, code, err.err, FACES_PCT)
    assert "5 malformed" in err.err


def test_vmc_session(model, tmp_path, capsys):
    pytest.importorskip("pythonosc")
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    from faceapp_cameras.vmc import APPLY, VAL

    def msg(address: str, *args: Any):
        b = OscMessageBuilder(address)
        for a in args:
            b.add_arg(a)
        return b.build()

    def packet(values: dict[str, float]) -> bytes:
        b = OscBundleBuilder(IMMEDIATELY)
        for name, v in values.items():
            b.add_content(msg(VAL, name, float(v)))
        b.add_content(msg(APPLY))
        return b.build().dgram

    port, out = free_port(), tmp_path / "out"
    tx = Sender(("127.0.0.1", port))
    replay = Replay(out, tx.send, blendshape_columns)

    def drive() -> None:
        replay.ready()
        replay.face(FACES[0], packet(FACES[0]))
        replay.face(FACES[1], packet(FACES[1]))
        good = packet(FACES[2])
        replay.malformed([good[:-6],                                    # a bundle cut short
                          b"not osc at all",
                          msg(VAL, "JawOpen", "wide").dgram,            # a value that is not a number
                          msg(VAL, 3, 0.5).dgram])                      # a name that is not a string
        replay.face(FACES[2], good)
        replay.face(FACES[3], packet(FACES[3]))
        replay.stop_and_wait_neutral(head_neutral())

    code, err = run_session(model, f"vmc:127.0.0.1:{port}", out, drive, capsys, tx.close)
    check_session(out, replay, code, err.err, FACES)


def test_facsvatar_session(model, tmp_path, capsys):
    zmq = pytest.importorskip("zmq")
    from faceapp_cameras.facsvatar import build_message

    port, out = free_port(socket.SOCK_STREAM), tmp_path / "out"
    ctx = zmq.Context()
    pub = ctx.socket(zmq.XPUB)          # a PUB that also says when the subscriber has subscribed
    pub.setsockopt(zmq.LINGER, 0)
    pub.bind(f"tcp://127.0.0.1:{port}")

    def columns(au: dict[str, float]) -> dict[str, float]:     # human.csv: OpenFace's AUxx_r, 0-5
        return {f"{a}_r": v * 5.0 for a, v in au.items()}

    replay = Replay(out, pub.send_multipart, columns)

    def drive() -> None:
        assert pub.poll(int(TIMEOUT * 1000)), "the source never subscribed"
        pub.recv()                                              # the subscription
        replay.ready()
        pose = {"pose_Rx": 0.05, "pose_Ry": -0.25, "pose_Rz": 0.0}
        replay.face(AU_FACES[0], build_message(au=AU_FACES[0], pose=pose, frame=0))
        replay.face(AU_FACES[1], build_message(au=AU_FACES[1], frame=1))
        good = build_message(au=AU_FACES[2], frame=2)
        replay.malformed([good[:2],                                          # two parts
                          [good[0], good[1], good[2][:-7]],                  # JSON cut short
                          [good[0], good[1], b"[1, 2, 3]"],                  # not an object
                          [good[0], good[1], b'{"au_r": {"AU01": "high"}}']])  # not a number
        replay.send([b"openface", b"", b""])                                 # end of stream: no face
        replay.no_face += 1
        replay.face(AU_FACES[2], good)
        replay.face(AU_FACES[3], build_message(au=AU_FACES[3], frame=3))
        replay.stop_and_wait_neutral(head_neutral())

    code, err = run_session(model, f"facsvatar:tcp://127.0.0.1:{port}", out, drive, capsys,
                            lambda: (pub.close(), ctx.term()))
    check_session(out, replay, code, err.err, AU_FACES)


def test_a_sender_that_never_sends(model, tmp_path, capsys):
    """Nothing arrives: the loop runs on frames without a face, the head stays at neutral, and the
    end says so (a warning naming the likely cause; the summary still plain JSON)."""
    port, out = free_port(), tmp_path / "out"

    def drive() -> None:
        wait_until(lambda: len(rows(out / "mirror.csv")) >= 5, "five frames without a face")

    code, failure = run_mirror(mirror_argv(model, f"livelink:127.0.0.1:{port}", out), drive)
    err = capsys.readouterr()
    if failure:
        raise failure
    assert code == 130 and "Traceback" not in err.err
    summary = strict_json(out / "summary.json")
    assert summary["packets"]["received"] == 0 and summary["frames_with_face"] == 0 <= 5 <= summary["frames"]
    assert summary["eased_to_neutral"] is True and summary["descriptor_r"]["mouth_open"] is None
    assert "nothing ever arrived: is the sender running" in err.err
    assert all(r["success"] == "0" for r in rows(out / "human.csv"))
    assert all(float(rows(out / "mirror.csv")[-1][a]) == v for a, v in head_neutral().items())


# -- a real SIGTERM from outside ------------------------------------------------------------------------
def test_sigterm_from_outside_ends_a_livelink_session(model, tmp_path):
    """``kill -TERM`` on a running ``faceapp mirror`` of a Live Link Face stream: eased to neutral,
    every file complete, exit 130."""
    from faceapp_cameras.livelink_udp import UDP_NAMES, build_packet

    port, out = free_port(), tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "faceapp", *mirror_argv(model, f"livelink:127.0.0.1:{port}", out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    tx = Sender(("127.0.0.1", port))
    replay = Replay(out, tx.send, blendshape_columns)
    try:
        wait_until(lambda: len(rows(out / "mirror.csv")) > 0 or proc.poll() is not None,
                   "the first frame of the session", timeout=120.0)     # a fresh interpreter: slow on a loaded machine
        assert proc.poll() is None, proc.communicate()
        v = np.zeros(len(UDP_NAMES))
        for name, x in FACES[1].items():
            v[UDP_NAMES.index(name)] = x
        replay.face(FACES[1], build_packet(v))
        replay.malformed([build_packet(v)[:-1]])
        replay.stop_and_wait_neutral(head_neutral())
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        tx.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    summary = check_session(out, replay, proc.returncode, stderr, [FACES[1]])
    assert "easing to neutral" in stderr
    assert "head eased to neutral: yes" in stdout and "packets:" in stdout
    assert summary["packets"]["received"] == replay.sent


# -- errors before the first frame --------------------------------------------------------------------
def test_port_in_use_is_a_one_line_error(model, tmp_path, capsys):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    try:
        code = main(mirror_argv(model, f"livelink:127.0.0.1:{port}", tmp_path / "out"))
    finally:
        taken.close()
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert err == f"faceapp: error: camera livelink:127.0.0.1:{port}: UDP port {port} is already in use " \
                  "(another program, or another faceapp, listens on it)"
    assert not (tmp_path / "out").exists()


def test_unreachable_endpoint_is_a_one_line_error(model, tmp_path, capsys):
    pytest.importorskip("zmq")
    port = free_port(socket.SOCK_STREAM)
    code = main(mirror_argv(model, f"facsvatar:tcp://127.0.0.1:{port}", tmp_path / "out"))
    err = capsys.readouterr().err.strip()
    assert code != 0
    assert "\n" not in err and "Traceback" not in err
    assert err.startswith(f"faceapp: error: camera facsvatar:tcp://127.0.0.1:{port}: nothing answers at "
                          f"tcp://127.0.0.1:{port}")
    assert not (tmp_path / "out").exists()
