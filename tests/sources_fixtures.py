"""Helpers for the network source tests: a UDP sender on loopback and a read that waits for a face."""
from __future__ import annotations

import socket
import time
from typing import Any

from faceapp_cameras.netsource import wait_for


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A loopback port nobody listens on now (UDP by default, ``socket.SOCK_STREAM`` for TCP)."""
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Sender:
    """A UDP socket on loopback that sends datagrams to one address (a phone, a tracker)."""

    def __init__(self, to: tuple[str, int], port: int = 0):
        self.to = to
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(2.0)

    def send(self, data: bytes | str) -> None:
        self.sock.sendto(data.encode() if isinstance(data, str) else data, self.to)

    def close(self) -> None:
        self.sock.close()


def sent(src: Any, n: int, timeout: float = 3.0) -> None:
    """Wait until the source has received ``n`` packets (loopback is fast, but it is a thread)."""
    assert wait_for(lambda: src.counters()["received"] >= n, timeout), src.counters()


def read_face(src: Any, timeout: float = 3.0) -> Any:
    """The next observation with a face (idle frames in between are skipped)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        frame = src.read()
        assert frame is not None
        obs = frame.meta["observation"]
        if obs.success:
            return obs
    raise AssertionError(f"no face within {timeout} s: {src.counters()}")


def read_frame(src: Any, timeout: float = 3.0) -> Any:
    """The next observation that is not an idle read (a face, or a frame the sender said had none)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        frame = src.read()
        assert frame is not None
        if not frame.meta.get("idle"):
            return frame.meta["observation"]
    raise AssertionError(f"no frame within {timeout} s: {src.counters()}")
