"""``livelink:PORT`` camera: Epic's Live Link Face app (iPhone ARKit) streaming over UDP.

In the app: Settings, Live Link, add this machine's address and the port (11111 by default), and
``faceapp mirror --camera livelink`` (or ``livelink:PORT``, ``livelink:HOST:PORT`` to listen on one
address only) receives its frames.

Packet layout (big-endian, as the app sends it; packet version 6)::

    uint8   version                      6
    int32   length, bytes device id      UTF-8
    int32   length, bytes subject name   UTF-8
    int32   frame number                 of the timecode
    float32 subframe
    int32   frame rate numerator         e.g. 60
    int32   frame rate denominator       e.g. 1
    uint8   count                        61; absent when the phone lost the face
    float32 x count                      the values, in :data:`UDP_NAMES` order

The 61 values are the 52 ARKit blendshapes in Epic's ``EARFaceBlendShape`` order (note
``JawLeft, JawRight`` and ``MouthLeft, MouthRight``, which the app's CSV export writes the other
way round; both are parsed by name), then head yaw, pitch and roll (radians) and the two eyes' yaw,
pitch and roll.  The head rotation becomes ``pose_r`` = (pitch, yaw, roll) as sent.  A packet that
ends after the frame time is a frame without a face; any other length, a version other than 6, a
string that runs past the end or a value that is not finite is malformed: counted and skipped.
"""
from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import numpy as np

from faceapp.data.observation import BLENDSHAPE_NAMES, Observation

from .blendshapes import Malformed, arkit_index, blendshape_observation
from .netsource import UdpSource

PREFIX = "livelink"
DEFAULT_PORT = 11111
VERSION = 6

_UDP_SWAPS = {"JawLeft": "JawRight", "JawRight": "JawLeft", "MouthLeft": "MouthRight", "MouthRight": "MouthLeft"}
UDP_NAMES: tuple[str, ...] = tuple(_UDP_SWAPS.get(n, n) for n in BLENDSHAPE_NAMES) + (
    "HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
    "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
"""The 61 values of a packet, in the order sent: the 52 shapes in the CSV export's order but for two
swapped pairs (JawLeft/JawRight, MouthLeft/MouthRight), then head and eye rotations."""
N_VALUES = len(UDP_NAMES)
_TO_ARKIT = np.array([arkit_index(n) for n in UDP_NAMES[:52]], dtype=np.int64)
_HEAD = (UDP_NAMES.index("HeadPitch"), UDP_NAMES.index("HeadYaw"), UDP_NAMES.index("HeadRoll"))
_FRAME_TIME = struct.Struct(">ifii")


def accepts_livelink(spec: str) -> bool:
    """``PREFIX:...``, or the bare word when no file or folder of that name is here."""
    return spec.startswith(PREFIX + ":") or (spec == PREFIX and not Path(spec).exists())


def _string(data: bytes, pos: int, what: str) -> tuple[str, int]:
    if pos + 4 > len(data):
        raise Malformed(f"{len(data)}-byte packet ends inside the {what} length")
    (n,) = struct.unpack_from(">i", data, pos)
    pos += 4
    if n < 0 or pos + n > len(data):
        raise Malformed(f"{what} length {n} runs past the end of the {len(data)}-byte packet")
    try:
        return data[pos:pos + n].decode("utf-8"), pos + n
    except UnicodeDecodeError:
        raise Malformed(f"{what} is not UTF-8") from None


def parse_packet(data: bytes) -> dict[str, Any]:
    """The fields of one packet (see the module docstring): ``version, device, subject, frame,
    subframe, rate, values`` (61 floats, or None when the phone lost the face)."""
    if not data:
        raise Malformed("empty packet")
    version = data[0]
    if version != VERSION:
        raise Malformed(f"packet version {version}, expected {VERSION}")
    device, pos = _string(data, 1, "device id")
    subject, pos = _string(data, pos, "subject name")
    if pos + _FRAME_TIME.size > len(data):
        raise Malformed(f"{len(data)}-byte packet ends inside the frame time")
    frame, subframe, num, den = _FRAME_TIME.unpack_from(data, pos)
    pos += _FRAME_TIME.size
    out: dict[str, Any] = {"version": version, "device": device, "subject": subject, "frame": frame,
                           "subframe": subframe, "rate": (num, den), "values": None}
    if pos == len(data):
        return out
    count = data[pos]
    pos += 1
    if count != N_VALUES:
        raise Malformed(f"value count {count}, expected {N_VALUES}")
    if len(data) - pos != 4 * count:
        raise Malformed(f"{len(data) - pos} bytes of values for {count} floats ({4 * count} bytes)")
    values = struct.unpack_from(f">{count}f", data, pos)
    bad = [UDP_NAMES[i] for i, v in enumerate(values) if not math.isfinite(v)]
    if bad:
        raise Malformed(f"{bad[0]} is not a finite number")
    out["values"] = values
    return out


def build_packet(values: Any = None, device: str = "faceapp-test", subject: str = "iPhone", frame: int = 0,
                 subframe: float = 0.0, rate: tuple[int, int] = (60, 1)) -> bytes:
    """A packet exactly as the app sends it (``values``: 61 floats in :data:`UDP_NAMES` order, or
    None for a frame without a face).  For tests and replaying."""
    dev, sub = device.encode(), subject.encode()
    out = bytes([VERSION]) + struct.pack(">i", len(dev)) + dev + struct.pack(">i", len(sub)) + sub
    out += _FRAME_TIME.pack(frame, subframe, *rate)
    if values is not None:
        vals = [float(v) for v in values]
        out += bytes([len(vals)]) + struct.pack(f">{len(vals)}f", *vals)
    return out


class LiveLinkSource(UdpSource):
    """Live Link Face frames on a UDP port."""

    kind = "livelink"
    prefix = PREFIX
    default_port = DEFAULT_PORT

    def __init__(self, spec: str, **kw: Any):
        super().__init__(spec, **kw)
        self.subject: str | None = None
        self.device: str | None = None
        self.start()

    def decode(self, packet: bytes) -> Observation | None:
        p = parse_packet(packet)
        self.subject, self.device = p["subject"], p["device"]
        num, den = p["rate"]
        if den > 0 and 10 <= num / den <= 240:
            self.declare_rate(num / den)
        if p["values"] is None:
            return Observation.failed()
        vals = np.asarray(p["values"], dtype=float)
        shapes = np.zeros(52)
        shapes[_TO_ARKIT] = vals[:52]
        return blendshape_observation(shapes, pose_r=vals[list(_HEAD)])

    def describe(self) -> str:
        who = f", subject {self.subject}" if self.subject else ""
        return f"Live Link Face on UDP {self.host}:{self.port}{who}"


def open_livelink(spec: str, head: Any = None, transport: Any = None, **options: Any) -> LiveLinkSource:
    return LiveLinkSource(spec)
