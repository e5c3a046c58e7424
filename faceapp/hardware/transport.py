"""Transports: how commanded actuator values reach a head.

A :class:`Transport` is the only way values reach hardware, and it enforces the two rules every
head needs: values are clamped to each actuator's [min, max] (and mirror links applied) before they
are encoded, and at most ``rate_hz`` commands per second go out.  Between slots only the newest pose
is kept (coalescing, in a :class:`~faceapp.util.latest.Latest`), so a burst of slider moves never
queues up stale poses; the last pose always goes out when its slot opens.

Serial transports open their port with :func:`open_serial`, which uses ``serial.serial_for_url`` so
that device paths, ``loop://``, ``socket://`` and ``rfc2217://`` all work, and which turns a missing,
busy or forbidden port into a :class:`~faceapp.util.errors.TransportError` naming the port.
"""
from __future__ import annotations

import errno
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from faceapp.util.clock import Clock, RealClock
from faceapp.util.errors import TransportError
from faceapp.util.latest import Latest
from faceapp.hardware.head import Head

DEFAULT_RATE_HZ = 50.0


class Transport:
    """Base class: clamping, rate limiting with coalescing, statistics.

    Subclasses implement :meth:`_write` (encode and send one full, clamped pose in channel order)
    and optionally :meth:`_close`.  ``send`` never blocks on the rate limit; ``send_now`` waits for
    the next slot and returns after the pose has been written (used by the recorder).
    """

    kind = "base"

    def __init__(self, head: Head, rate_hz: float | None = None, clock: Clock | None = None):
        self.head = head
        self.clock = clock or RealClock()
        rate = rate_hz if rate_hz is not None else head.transport.get("rate_hz", DEFAULT_RATE_HZ)
        self.min_interval = 0.0 if not rate else 1.0 / float(rate)
        self._lock = threading.RLock()
        self._pending: Latest[np.ndarray] = Latest()   # the pose waiting for the next slot
        self._scheduled = False
        self._last_write_t = -float("inf")
        self.last_sent: np.ndarray | None = None
        self.writes = 0
        self.requests = 0
        self.closed = False
        self.error: Exception | None = None
        self.on_error: Callable[[Exception], None] | None = None

    # -- public -----------------------------------------------------------------------------------
    def send(self, values: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """Queue a pose; it goes out now if the rate allows, else as soon as the slot opens
        (replacing any pose still waiting).  Returns the clamped pose."""
        pose = self.head.resolve(values)
        with self._lock:
            self._check_open()
            self.requests += 1
            self._pending.put(pose)
            now = self.clock.now()
            due = self._last_write_t + self.min_interval
            if now >= due:
                self._flush_locked()
            elif not self._scheduled:
                self._scheduled = True
                self.clock.call_at(due, self._on_slot)
        return pose

    def send_now(self, values: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """Send a pose, waiting for the rate limit if needed; returns once it is written."""
        pose = self.head.resolve(values)
        with self._lock:
            self._check_open()
            self.requests += 1
            self._pending.take()   # a pose still waiting from ``send`` is older than this one
        # Loop: while we sleep, a pose sent meanwhile from another thread may take the slot; then we
        # wait for the next slot instead of writing two commands inside one interval.
        while True:
            with self._lock:
                self._check_open()
                wait = self._last_write_t + self.min_interval - self.clock.now()
                if wait <= 0:
                    self._pending.take()   # nor may one sent meanwhile go out after this one
                    self._write_locked(pose)
                    return pose
            self.clock.sleep(wait)

    def flush(self) -> None:
        """Write a waiting pose immediately, ignoring the rate limit (used before closing)."""
        with self._lock:
            if not self.closed:
                self._flush_locked()

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self.closed = True
            self._pending.close()
        self._close()

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def describe(self) -> str:
        return self.kind

    @property
    def coalesced(self) -> int:
        """How many poses from :meth:`send` were replaced by a newer one before their slot opened."""
        return self._pending.dropped

    # -- for subclasses ---------------------------------------------------------------------------
    def _write(self, pose: np.ndarray) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        pass

    # -- internals --------------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self.closed:
            raise TransportError(f"{self.describe()}: transport is closed")

    def _on_slot(self) -> None:
        with self._lock:
            self._scheduled = False
            if not self._pending.has_value or self.closed:
                return
            due = self._last_write_t + self.min_interval
            if self.clock.now() < due:   # a timer that woke early must not break the rate limit
                self._scheduled = True
                self.clock.call_at(due, self._on_slot)
                return
            try:
                self._flush_locked()
            except Exception as exc:  # noqa: BLE001 - reported to the owner, never lost on a thread
                self.error = exc
                if self.on_error:
                    self.on_error(exc)

    def _flush_locked(self) -> None:
        pose = self._pending.take()
        if pose is not None:
            self._write_locked(pose)

    def _write_locked(self, pose: np.ndarray) -> None:
        # Clamp again right before encoding: nothing outside [min, max] may reach hardware.
        pose = np.clip(pose, self.head.mins, self.head.maxs)
        self._write(pose)
        self._last_write_t = self.clock.now()
        self.last_sent = pose
        self.writes += 1


class NullTransport(Transport):
    """Sends nothing and keeps the last values: dry runs, tests, working without hardware."""

    kind = "null"

    def _write(self, pose: np.ndarray) -> None:
        pass


class SerialTransport(Transport):
    """A transport that encodes each pose as bytes and writes them to a serial port or pyserial URL.

    Subclasses set ``layout_type``: a class with ``from_head(head)`` (parse and check the kind's
    settings; it raises before the port is opened) and ``encode(pose) -> bytes``.  The port comes
    from ``port`` or the head file's ``[transport] port``, with the serial settings of
    ``[transport]`` (see :func:`serial_settings`).
    """

    kind = "serial"
    layout_type: Any = None

    def __init__(self, head: Head, port: str | None = None, rate_hz: float | None = None,
                 clock: Clock | None = None):
        super().__init__(head, rate_hz=rate_hz, clock=clock)
        self.layout = self.layout_type.from_head(head)   # bad settings fail before the port opens
        self.url = str(port or head.transport.get("port", "") or "")
        self.port = open_serial(self.url, **serial_settings(head.transport))

    @classmethod
    def open(cls, head: Head, port: str | None = None, **options: Any) -> "SerialTransport":
        """What a :class:`TransportKind` calls; ``port`` overrides ``[transport] port``.  Options
        used: ``rate_hz`` (overrides the head file) and ``clock``; others are ignored."""
        return cls(head, port=port, rate_hz=options.get("rate_hz"), clock=options.get("clock"))

    def encode(self, pose: np.ndarray) -> bytes:
        """The bytes that command ``pose`` (clamped, channel order of ``head.actuators``)."""
        return self.layout.encode(pose)

    def describe(self) -> str:
        return f"{self.kind} on {self.url}"

    def _write(self, pose: np.ndarray) -> None:
        write_all(self.port, self.encode(pose), self.describe())

    def _close(self) -> None:
        self.port.close()


@dataclass(frozen=True)
class TransportKind:
    """A registered way to reach a head.

    ``open(head, port, **options)`` returns a live :class:`Transport`; ``port`` overrides the head
    file's ``[transport] port``.  ``validate(transport_table, head)`` returns ``(field_path, message)``
    problems for ``faceapp head validate``.  ``needs_port`` tells the GUI whether to show a port
    picker.
    """

    name: str
    description: str
    open: Callable[..., Transport]
    validate: Callable[[Mapping[str, Any], Head], list[tuple[str, str]]] = field(default=lambda t, h: [])
    needs_port: bool = True


def serial_settings(transport_table: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments for :func:`open_serial` from a head file's ``[transport]`` table:
    ``baudrate`` (115200), ``parity`` ("N"), ``stopbits`` (1), ``bytesize`` (8), ``timeout``
    (0.5 s) and ``write_timeout`` (defaults to ``timeout``)."""
    t = transport_table
    timeout = float(t.get("timeout", 0.5))
    return {"baudrate": int(t.get("baudrate", 115200)), "parity": str(t.get("parity", "N")),
            "stopbits": t.get("stopbits", 1), "bytesize": int(t.get("bytesize", 8)),
            "timeout": timeout, "write_timeout": float(t.get("write_timeout", timeout))}


def open_serial(url: str, *, baudrate: int = 115200, parity: str = "N", stopbits: float = 1,
                bytesize: int = 8, timeout: float = 0.5, write_timeout: float = 0.5) -> Any:
    """Open a serial port or pyserial URL, with clear messages for the usual failures."""
    import serial

    if not url:
        raise TransportError("no serial port given: set [transport] port in the head file or choose a port")
    try:
        return serial.serial_for_url(url, baudrate=baudrate, parity=parity, stopbits=stopbits,
                                     bytesize=bytesize, timeout=timeout, write_timeout=write_timeout,
                                     exclusive=True if "://" not in url else None)
    except serial.SerialException as exc:
        raise TransportError(_explain_serial_error(url, exc)) from None
    except (ValueError, OSError) as exc:
        raise TransportError(f"cannot open serial port {url!r}: {exc}") from None


def _explain_serial_error(url: str, exc: Exception) -> str:
    code = getattr(exc, "errno", None)
    text = str(exc)
    if code == errno.ENOENT or "No such file" in text or "could not open port" in text and "No such" in text:
        return (f"serial port {url!r} does not exist: check the cable and the port name "
                "(`python -m serial.tools.list_ports` lists the ports on this machine)")
    if code == errno.EACCES or "Permission denied" in text:
        return (f"no permission to open serial port {url!r}: add your user to the group that owns it "
                "(often 'dialout') and log in again")
    if code == errno.EBUSY or "busy" in text.lower() or "exclusively lock" in text:
        return f"serial port {url!r} is busy: another program (or another faceapp) has it open"
    return f"cannot open serial port {url!r}: {text}"


def write_all(port: Any, data: bytes, where: str) -> None:
    """Write bytes and turn a write timeout or a vanished port into a TransportError."""
    import serial

    try:
        n = port.write(data)
        port.flush()
    except serial.SerialTimeoutException:
        raise TransportError(f"{where}: write timed out (device not reading?)") from None
    except (serial.SerialException, OSError) as exc:
        raise TransportError(f"{where}: port failed: {exc}") from None
    if n is not None and n != len(data):
        raise TransportError(f"{where}: wrote {n} of {len(data)} bytes")
