"""Timed pose streams: read a CSV of poses over time and play it on a head through its safety stage.

A pose stream has a time column (``t`` or ``timestamp``, seconds) and one column per actuator, named
as in the head file; other columns are ignored, so the ``mirror.csv`` that mirror mode writes plays
as it is.  A missing actuator column keeps that actuator where it is; an empty or NaN cell holds the
previous value.  Every pose goes through the transport's safety stage, so a stream with full-range
jumps, holes or values far outside the limits still moves the head only as fast and as far as the
head file allows.
"""
from __future__ import annotations

import csv
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from faceapp.hardware.head import Head
from faceapp.hardware.transport import Transport
from faceapp.util.errors import UserError

TIME_COLUMNS = ("t", "timestamp")
MAX_ROWS = 10_000_000


@dataclass
class PoseStream:
    """Rows of a pose stream: times in seconds from the first row, values in channel order (NaN:
    hold the previous value)."""

    times: np.ndarray
    values: np.ndarray
    columns: list[str]
    source: str = ""

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0

    def last_pose(self, start: np.ndarray) -> np.ndarray:
        """The pose the stream ends on (holes filled from earlier rows, then from ``start``)."""
        pose = np.asarray(start, dtype=float).copy()
        for row in self.values:
            pose = np.where(np.isfinite(row), row, pose)
        return pose


def read_pose_stream(path: str | Path, head: Head) -> PoseStream:
    """Read a pose-stream CSV; every problem names the file and line."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such file" if not path.exists() else f"{path}: not a regular file")
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise UserError(f"{path}: empty file (expected a header with t or timestamp and actuator names)")
            header = [h.strip() for h in header]
            tcol = next((header.index(c) for c in TIME_COLUMNS if c in header), None)
            if tcol is None:
                raise UserError(f"{path}, line 1: no time column (name one 't' or 'timestamp', in seconds)")
            cols = {name: header.index(name) for name in head.names if name in header}
            if not cols:
                raise UserError(f"{path}, line 1: no column names an actuator of head {head.name!r} "
                                f"({', '.join(head.names)})")
            times: list[float] = []
            rows: list[list[float]] = []
            for line_no, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(rows) >= MAX_ROWS:
                    raise UserError(f"{path}: more than {MAX_ROWS:,} rows; split the stream")
                if len(row) < len(header):
                    row = row + [""] * (len(header) - len(row))
                t = _number(row[tcol], path, line_no, header[tcol])
                if t is None or not math.isfinite(t):
                    raise UserError(f"{path}, line {line_no}: {header[tcol]} must be a finite number of seconds, "
                                    f"got {row[tcol]!r}")
                if times and t < times[-1]:
                    raise UserError(f"{path}, line {line_no}: time goes backwards ({t:g} after {times[-1]:g})")
                values = [math.nan] * len(head)
                for name, c in cols.items():
                    v = _number(row[c], path, line_no, name)
                    values[head.index(name)] = math.nan if v is None else v
                times.append(t)
                rows.append(values)
    except UnicodeDecodeError as exc:
        raise UserError(f"{path}: not a text CSV file ({exc.reason})") from None
    except csv.Error as exc:
        raise UserError(f"{path}: not a readable CSV file: {exc}") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not rows:
        raise UserError(f"{path}: no poses after the header")
    t = np.asarray(times, dtype=float)
    return PoseStream(times=t - t[0], values=np.asarray(rows, dtype=float), columns=list(cols), source=str(path))


def _number(cell: str, path: Path, line_no: int, column: str) -> float | None:
    """A cell as a float; empty or NaN is None (hold); anything else non-numeric is an error."""
    text = cell.strip()
    if not text or text.lower() in ("nan", "na", "none"):
        return None
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{path}, line {line_no}: {column} must be a number, got {text!r}") from None
    return value          # +-inf in an actuator column holds like NaN (the safety stage's rule)


@dataclass
class PlayResult:
    """What a playback did."""

    rows: int = 0
    loops: int = 0
    seconds: float = 0.0
    stopped: str = ""                       # "" (played to the end), "stop" or "e-stop"
    last_pose: list[float] = field(default_factory=list)
    writes: int = 0


def play(stream: PoseStream, transport: Transport, *, speed: float = 1.0, loop: bool = False,
         neutral_at_end: bool = False, stop: threading.Event | None = None,
         estop: threading.Event | None = None,
         on_row: Callable[[int, int, float], None] | None = None) -> PlayResult:
    """Play ``stream`` on ``transport`` in (clock) real time times ``speed``.

    ``stop`` ends at once, holding where the head is; ``estop`` eases to neutral within the speed
    limits and then ends.  At the end the head holds the stream's last pose (or eases to neutral
    with ``neutral_at_end``) and the call returns once the safety stage has settled there.
    """
    if not (math.isfinite(speed) and speed > 0):
        raise UserError(f"playback speed must be a finite number > 0, got {speed!r}")
    clock = transport.clock
    stop = stop or threading.Event()
    estop = estop or threading.Event()
    result = PlayResult()
    transport.arm_watchdog(True)
    t_begin = t_start = last_sent_t = clock.now()
    watchdog = transport.head.safety.watchdog_s if transport.head.safety else 0.0
    heartbeat = watchdog / 2 if watchdog > 0 else float("inf")
    n = len(stream.times)
    try:
        while True:
            for i in range(n):
                due = t_start + stream.times[i] / speed
                while True:
                    if stop.is_set() or estop.is_set():
                        break
                    wait = due - clock.now()
                    if wait <= 0:
                        break
                    if i and clock.now() - last_sent_t >= heartbeat:
                        # a pause in the file is not a stalled producer: keep the watchdog fed
                        transport.send(stream.values[i - 1])
                        last_sent_t = clock.now()
                    clock.sleep(min(wait, 0.05))
                if stop.is_set() or estop.is_set():
                    break
                transport.send(stream.values[i])
                last_sent_t = clock.now()
                result.rows += 1
                if on_row:
                    on_row(i, n, clock.now() - t_start)
            else:
                result.loops += 1
                if loop and not (stop.is_set() or estop.is_set()):
                    # the next loop starts one mean row interval after the last row
                    gap = stream.duration / max(n - 1, 1) if n > 1 else 0.1
                    t_start = clock.now() + gap / speed
                    continue
            break
    finally:
        transport.arm_watchdog(False)
    if estop.is_set():
        result.stopped = "e-stop"
        transport.ease_to_neutral()
        transport.wait_settled(stop=stop)
    elif stop.is_set():
        result.stopped = "stop"
    else:
        if neutral_at_end:
            transport.ease_to_neutral()
        transport.wait_settled(stop=stop)
    result.seconds = clock.now() - t_begin
    result.writes = transport.writes
    last = transport.last_sent
    result.last_pose = [] if last is None else [float(v) for v in last]
    return result
