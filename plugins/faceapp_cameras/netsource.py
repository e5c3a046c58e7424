"""The common part of the network face sources (Live Link Face, iFacialMocap, VMC, FACSvatar).

A sender on the network (a phone, a tracker program) sends frames at its own rate whether or not
the mirror keeps up, and may stop at any moment (the phone locked, the Wi-Fi dropped).  So each
source receives on its own thread and hands over only the newest frame
(:class:`~faceapp.util.latest.Latest`): a frame replaced before anyone read it is *dropped*, never
queued.  :meth:`NetworkSource.read` never blocks for long: it waits at most :data:`IDLE_PERIODS`
frame periods for a new frame and otherwise returns a frame without a face (``success`` false,
``meta["idle"]``), so the mirror loop runs on, holds the last command and eases the head to neutral
when the sender has stopped, exactly as when a webcam loses the face.  ``read`` returns ``None``
only after :meth:`close`.

Every packet is counted: ``received`` (packets that arrived), ``frames`` (faces and "no face"
frames decoded), ``no_face`` (frames the sender said had no face), ``dropped`` (frames replaced by a
newer one before a read took them), ``malformed`` (packets that could not be read: counted and
skipped; the first reason is kept) and ``idle`` (reads that found nothing new within a frame
period).  :meth:`NetworkSource.counters` gives them as a dict (the mirror's summary shows them as
``packets``), and :meth:`close` adds the one-line :meth:`~NetworkSource.summary` to
:attr:`NetworkSource.warnings` when there is something to warn about (:meth:`~NetworkSource.worth_warning`:
nothing ever arrived, malformed packets, the receiver failed), so a clean session prints no warning.

A subclass opens its socket in ``__init__`` (a port in use or an endpoint that cannot be reached is
a :class:`~faceapp.util.errors.UserError` naming it, before any thread starts), then calls
:meth:`start`; it implements :meth:`_receive` (one packet, or None after a short timeout) and
:meth:`decode` (a packet to an observation, None for a packet that completes no frame, or
:class:`~faceapp_cameras.blendshapes.Malformed`).
"""
from __future__ import annotations

import errno
import socket
import threading
import time
from typing import Any

import numpy as np

from faceapp.data.observation import Observation
from faceapp.hardware.camera import SENDER_SILENT_S, Frame, FrameSource
from faceapp.util.clock import RealClock
from faceapp.util.errors import UserError
from faceapp.util.latest import Latest

from .blendshapes import Malformed

POLL = 0.1
"""Longest single wait of the receiving thread, seconds: it checks for :meth:`close` between waits."""
DEFAULT_FPS = 60.0
"""The rate assumed until the sender's own is measured (ARKit senders stream at 60 fps)."""
IDLE_PERIODS = 3.0
"""Frame periods :meth:`NetworkSource.read` waits for a new frame before it says "nothing came".
Not one: a sender's packets jitter by about a period, and the mirror's feed keeps only the newest
frame, so an idle frame read a moment before the next packet replaced the face the loop had not
yet taken (a frame without a face in the middle of a stream: the loop held, the GUI's bars blinked;
benchmarks/mirror_network.py).  Three periods (50 ms at 60 fps) is still far inside the loop's
face-lost hold."""
MIN_FPS, MAX_FPS = 10.0, 240.0
"""The range the measured rate is kept in: read() waits between 1/240 and 1/10 s for a frame."""
MAX_PACKET = 65535


def bind_udp(spec: str, host: str, port: int) -> socket.socket:
    """A UDP socket bound to ``host:port``; a port in use, a port that needs privileges or an
    address this machine does not have is a :class:`UserError` naming the spec."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            why = f"UDP port {port} is already in use (another program, or another faceapp, listens on it)"
        elif exc.errno == errno.EACCES:
            why = f"UDP port {port} needs administrator rights; use a port from 1024 up"
        elif exc.errno == errno.EADDRNOTAVAIL:
            why = f"{host} is not an address of this machine"
        else:
            why = f"cannot listen on UDP {host}:{port}: {exc.strerror or exc}"
        raise UserError(f"camera {spec}: {why}") from None
    except OverflowError:
        sock.close()
        raise UserError(f"camera {spec}: port {port} is not 0..65535") from None
    sock.settimeout(POLL)
    return sock


def parse_host_port(spec: str, prefix: str, default_port: int, default_host: str = "0.0.0.0") -> tuple[str, int]:
    """``(host, port)`` from ``PREFIX``, ``PREFIX:PORT`` or ``PREFIX:HOST:PORT``; a port that is not
    a number in 0..65535 is a :class:`UserError`."""
    rest = spec[len(prefix):].lstrip(":") if spec.startswith(prefix) else spec
    host, port_text = default_host, rest
    if ":" in rest:
        host, port_text = rest.rsplit(":", 1)
        host = host or default_host
    if not port_text:
        return host, default_port
    if not (port_text.isascii() and port_text.isdigit()) or int(port_text) > 65535:
        raise UserError(f"camera {spec}: port {port_text!r} is not a number 0..65535 "
                        f"(give {prefix.rstrip(':')}:PORT, e.g. {prefix.rstrip(':')}:{default_port})")
    return host, int(port_text)


class NetworkSource(FrameSource):
    """Frames decoded from packets on a receiving thread; see the module docstring."""

    kind = "network"
    gives_observations = True
    frame_count = None
    groups: tuple[str, ...] = ("blendshapes",)
    """Feature groups the frames carry (:data:`faceapp.data.featurecolumns.GROUPS` names)."""

    def __init__(self, spec: str, fps: float | None = None):
        self.spec = spec
        self.clock = RealClock()
        self.fps = float(fps) if fps else DEFAULT_FPS
        self.warnings: list[str] = []
        self._latest: Latest[Observation] = Latest()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._counts = {"received": 0, "frames": 0, "no_face": 0, "malformed": 0, "idle": 0}
        self._first_malformed: str | None = None
        self._last_arrival: float | None = None
        self._period = 1.0 / self.fps
        self._stepped = False       # a step between two packets has been measured
        self._declared = False      # the sender said its rate (declare_rate)
        self._index = 0
        self._last_t = -np.inf
        self._closed = False
        self.error: BaseException | None = None
        self._empty = np.zeros((0, 0, 3), np.uint8)

    # -- the receiving thread ----------------------------------------------------------------------
    def start(self) -> "NetworkSource":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=f"{self.kind}-receiver", daemon=True)
            self._thread.start()
        return self

    def _receive(self) -> Any:
        """One packet, or None when nothing came within :data:`POLL` seconds."""
        raise NotImplementedError

    def decode(self, packet: Any) -> Observation | None:
        """The frame a packet completes (a face, or ``Observation.failed()`` when the sender says it
        lost the face), None when the packet completes no frame; :class:`Malformed` when it cannot
        be read."""
        raise NotImplementedError

    def _idle(self) -> None:
        """Called on the receiving thread after a poll with no packet (a handshake to repeat...)."""

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    packet = self._receive()
                except (socket.timeout, BlockingIOError, InterruptedError):
                    packet = None
                except OSError:
                    if self._stop.is_set():
                        break
                    raise
                if packet is None:
                    self._idle()
                    continue
                self.handle(packet)
        except Exception as exc:  # noqa: BLE001 - kept for close() and the summary
            self.error = exc
            self.warnings.append(f"{self.spec}: the receiver stopped: {type(exc).__name__}: {exc}")

    def handle(self, packet: Any, arrival: float | None = None) -> Observation | None:
        """Count and decode one packet, and make its frame the newest (the receiving thread calls
        it; tests may too).  Returns the decoded frame, or None."""
        now = self.clock.now() if arrival is None else arrival
        with self._lock:
            self._counts["received"] += 1
        try:
            obs = self.decode(packet)
        except Malformed as exc:
            with self._lock:
                self._counts["malformed"] += 1
                if self._first_malformed is None:
                    self._first_malformed = str(exc)
            return None
        if obs is None:
            return None
        with self._lock:
            self._counts["frames"] += 1
            if not obs.success:
                self._counts["no_face"] += 1
            if self._last_arrival is not None:
                step = now - self._last_arrival
                if 0 < step < 1.0:   # the sender's rate, smoothed; a pause is not a rate
                    step = min(max(step, 1 / MAX_FPS), 1 / MIN_FPS)
                    # the first step replaces the assumed rate outright (a 30/s sender would
                    # otherwise be waited for half a period until the average had moved), unless
                    # the sender declared its rate
                    first = not self._stepped and not self._declared
                    self._period = step if first else 0.9 * self._period + 0.1 * step
                    self._stepped = True
            self._last_arrival = now
        obs.timestamp = now
        self._latest.put(obs)
        return obs

    def declare_rate(self, fps: float) -> None:
        """The rate the sender says it streams at (Live Link Face's packets carry it): the wait
        starts from it instead of :data:`DEFAULT_FPS`, and the measured steps then refine it."""
        with self._lock:
            self.fps = float(fps)
            if not self._declared and not self._stepped:
                self._period = 1.0 / self.fps
            self._declared = True

    # -- the reader's side ---------------------------------------------------------------------
    def read(self) -> Frame | None:
        """The newest frame, waiting at most :data:`IDLE_PERIODS` frame periods for it; a frame
        without a face when nothing came (``meta["idle"]``); None once closed."""
        if self._closed:
            return None
        obs = self._latest.get(timeout=IDLE_PERIODS * self._period)
        meta: dict[str, Any] = {"source": self.spec}
        if obs is None:
            if self._closed:
                return None
            with self._lock:
                self._counts["idle"] += 1
            obs = Observation.failed(timestamp=self.clock.now())
            meta["idle"] = True
        t = max(float(obs.timestamp), self._last_t + 1e-6)   # strictly increasing, whatever the race
        self._last_t = t
        obs.timestamp = t
        obs.frame = self._index
        meta["observation"] = obs
        frame = Frame(image=self._empty, t=t, index=self._index, meta=meta)
        self._index += 1
        return frame

    def flush(self) -> None:
        self._latest.take()

    def counters(self) -> dict[str, int]:
        """Packets received, frames decoded, frames without a face, dropped, malformed, idle reads."""
        with self._lock:
            out = dict(self._counts)
        out["dropped"] = self._latest.dropped
        return out

    @property
    def fps_measured(self) -> float:
        return 1.0 / self._period

    def silent_for(self) -> float | None:
        """Seconds since the last frame arrived (None before the first)."""
        last = self._last_arrival
        return None if last is None else self.clock.now() - last

    def summary(self) -> str:
        c = self.counters()
        text = (f"{self.spec}: {c['received']} packet(s) received, {c['frames']} frame(s) "
                f"({c['no_face']} without a face), {c['dropped']} dropped (a newer one came first), "
                f"{c['malformed']} malformed")
        if self._first_malformed:
            text += f" (first: {self._first_malformed})"
        if c["received"] == 0:
            text += "; nothing ever arrived: is the sender running and sending to this machine and port?"
        else:
            silent = self.silent_for()
            if silent is not None and silent > SENDER_SILENT_S:
                text += f"; the sender was silent for the last {silent:.1f} s"
        return text

    def worth_warning(self) -> bool:
        """Whether :meth:`close` puts :meth:`summary` in the warnings: nothing ever arrived, a
        packet was malformed, or the receiver stopped on an error."""
        c = self.counters()
        return c["received"] == 0 or c["malformed"] > 0 or self.error is not None

    def _close_transport(self) -> None:
        """Close the socket(s); called after the thread has ended."""

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._latest.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_transport()
        if self.worth_warning():
            self.warnings.append(self.summary())


class UdpSource(NetworkSource):
    """A :class:`NetworkSource` that listens on one UDP port."""

    default_port = 0
    prefix = ""

    def __init__(self, spec: str, fps: float | None = None, host: str | None = None, port: int | None = None):
        super().__init__(spec, fps)
        if host is None or port is None:
            h, p = parse_host_port(spec, self.prefix, self.default_port)
            host = h if host is None else host
            port = p if port is None else port
        self.host = host
        self.sock = bind_udp(spec, host, port)
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None

    @property
    def address(self) -> tuple[str, int]:
        """Where a sender on this machine sends to (tests; ``127.0.0.1`` for a wildcard bind)."""
        host = "127.0.0.1" if self.host in ("", "0.0.0.0") else self.host
        return host, self.port

    def _receive(self) -> bytes | None:
        data, peer = self.sock.recvfrom(MAX_PACKET)
        self.peer = peer
        return data

    def _close_transport(self) -> None:
        self.sock.close()

    def describe(self) -> str:
        return f"{self.kind} on UDP {self.host}:{self.port}"


def wait_for(predicate: Any, timeout: float = 2.0) -> bool:
    """Poll ``predicate()`` until true or ``timeout`` seconds (tests and senders' handshakes)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return bool(predicate())
