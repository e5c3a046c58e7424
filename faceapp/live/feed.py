"""Frames for a live loop: the newest one from a live camera, every one from a recording.

A webcam delivers frames whether or not the loop keeps up; a loop that read them one by one would
fall ever further behind the face.  For a live source on a real clock, :class:`Feed` reads on its
own thread into a :class:`~faceapp.util.latest.Latest`, so the loop always gets the newest frame and
never a backlog (the frames it skipped are counted in :attr:`Feed.dropped`).

A recording (a video file, an image folder, an OpenFace CSV, a simulated person on a virtual clock)
is read frame by frame on the loop's thread, paced to the frames' timestamps on the clock: on a
virtual clock pacing costs no wall time, on a real clock a recording replays at its own speed.
A loop slower than the recording does not drag the replay out: a frame already more than one frame
period past its time on the clock is skipped (read, counted in :attr:`Feed.skipped` and in
:attr:`Feed.dropped`, never processed), and :attr:`Feed.behind` says how far behind the recording's
clock the loop was when it asked for its newest frame.  On a virtual clock (where only sleeps advance
time, so a measuring run handles every frame) nothing is skipped unless ``keep_pace=True``.
A source counts as live when it does not know its length (``frame_count is None``).

A live feed may also **prepare** each frame one ahead of the loop (``prepare=``, e.g. the
extraction): a second thread takes the newest frame as soon as the loop has taken the previous
one, calls ``prepare`` on it and hands both on (``frame.meta[PREPARED]``).  While the loop aligns,
predicts and sends frame N, frame N+1 is being extracted, so the loop's rate is set by the slower
of the two stages, not by their sum (issue 24: an extractor in its own process waits without the
GIL, so the two overlap on two cores).  Exactly one frame is prepared ahead: none is prepared and
then thrown away (that would cost a busy machine the CPU the loop lacks), and a frame waits at
most one loop step between its preparation and its use.  An exception in ``prepare`` is raised
by :meth:`Feed.next`, on the loop's thread, as if the loop had called it.

Frame times are not trusted (an OpenFace CSV may hold ``nan``, ``inf``, ``1e12``, constant or
backwards timestamps): :class:`FrameTimes` makes every frame time finite and strictly increasing,
with no gap beyond :data:`MAX_GAP`, and the feed applies it to every frame (a source that repairs
its own times, like the OpenFace CSV camera, names the lines; the feed then finds nothing to do).
Every wait is bounded and cut into slices of at most :data:`WAIT_SLICE` that check ``stop``, so
Ctrl-C or SIGTERM ends a session whatever the frames' times say.
"""
from __future__ import annotations

import math
import queue
import threading
from typing import Any, Callable

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.clock import Clock
from faceapp.util.latest import Latest

_END = object()

MAX_GAP = 3600.0
"""Longest accepted step between two frame times, seconds: a longer one is a damaged timestamp (a
replay would wait for it), and the frame is put one frame period after the previous one instead."""
MAX_TIME = 1e10
"""Largest accepted frame time, seconds (317 years; Unix times, 1.7e9, pass): far beyond it a frame
period is lost in float rounding, so the times could not increase."""
DEFAULT_FPS = 30.0
"""Frame rate assumed when a source's own rate is unknown or implausible."""
WAIT_SLICE = 0.1
"""Longest single sleep of the feed, seconds; ``stop`` is checked between slices."""
PREPARED = "prepared"
"""The key of ``frame.meta`` under which a preparing feed hands on what ``prepare`` returned."""


class _Failed:
    """What ``prepare`` raised, handed to the loop's thread to raise there."""

    def __init__(self, exc: BaseException):
        self.exc = exc


class FrameTimes:
    """Frame times made safe to pace on and to filter with: finite, strictly increasing, no gap
    beyond :data:`MAX_GAP`.  :meth:`fix` returns the time to use and, when it had to change the
    given one, why (``"not a number"``, ``"implausible"``, ``"not increasing"``, ``"gap"``); a
    changed time is one frame period after the previous frame (the first frame's is 0)."""

    def __init__(self, fps: float | None = None):
        self.period = 1.0 / (fps if fps is not None and 1.0 <= fps <= 1000.0 else DEFAULT_FPS)
        self.last: float | None = None

    def fix(self, t: Any) -> tuple[float, str | None]:
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        why = None
        if not math.isfinite(t):
            why = "not a number"
        elif abs(t) > MAX_TIME:
            why = "implausible"
        elif self.last is not None and t <= self.last:
            why = "not increasing"
        elif self.last is not None and t - self.last > MAX_GAP:
            why = "gap"
        if why is not None:
            t = 0.0 if self.last is None else self.last + self.period
        self.last = t
        return t, why


class Feed:
    """``next()`` returns the next frame to process, or ``None`` when the source has ended (or
    failed: then :attr:`error` says why)."""

    def __init__(self, source: FrameSource, clock: Clock, threaded: bool | None = None,
                 stop: threading.Event | None = None, keep_pace: bool | None = None,
                 prepare: Callable[[Frame], Any] | None = None):
        self.source = source
        self.clock = clock
        self.stop = stop or threading.Event()     # the session's stop (Ctrl-C): every wait checks it
        self.times = FrameTimes(getattr(source, "fps", None))
        self.retimed: dict[str, int] = {}          # frames whose time the feed had to change, by why
        live = getattr(source, "frame_count", None) is None
        self.threaded = (live and not clock.virtual) if threaded is None else bool(threaded)
        self.error: BaseException | None = None
        self._latest: Latest[Any] = Latest()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0: tuple[float, float] | None = None    # (clock time, frame time) of the first frame
        self._paced = not live
        self.keep_pace = (not clock.virtual) if keep_pace is None else bool(keep_pace)
        self.skipped = 0
        """Frames of a recording skipped because the loop was behind their time (see the module)."""
        self.behind = 0.0
        """Seconds the newest frame asked for was late on the clock when read (0: on time)."""
        self.behind_max = 0.0
        self._done = False
        self.prepare = prepare if self.threaded else None
        """Called on each frame one ahead of the loop, live feeds only (see the module docstring)."""
        self._ready: queue.Queue[Any] = queue.Queue()
        self._ahead = threading.Semaphore(1)       # frames the preparer may take before the loop takes one
        self._preparer: threading.Thread | None = None

    @property
    def dropped(self) -> int:
        """Frames never processed: a live camera's that came while the loop was busy, and a
        recording's that were skipped to keep to its own speed."""
        return self._latest.dropped + self.skipped

    def start(self) -> "Feed":
        if self.threaded and self._thread is None:
            self._thread = threading.Thread(target=self._reader, name="mirror-feed", daemon=True)
            self._thread.start()
            if self.prepare is not None:
                self._preparer = threading.Thread(target=self._prepare_ahead, name="mirror-prepare", daemon=True)
                self._preparer.start()
        return self

    def next(self, timeout: float = 5.0) -> Frame | None:
        if self._done:
            return None
        if self._preparer is not None:
            return self._next_prepared()
        if self.threaded:
            while not (self._stop.is_set() or self.stop.is_set()):
                item = self._latest.get(timeout=min(timeout, WAIT_SLICE))
                if item is None:
                    if self._latest.closed:
                        break
                    continue
                if item is _END:
                    break
                return self._retime(item)
            self._done = True
            return None
        first = True
        while True:
            try:
                frame = self.source.read()
            except Exception as exc:  # noqa: BLE001 - a failing source ends the session, with its reason
                self.error = exc
                frame = None
            if frame is None:
                self._done = True
                return None
            self._retime(frame)
            if not self._paced:
                return frame
            late = self._pace(frame)
            if first:
                self.behind, first = late, False
                self.behind_max = max(self.behind_max, late)
            if not (self.keep_pace and late > self.times.period) or self.stop.is_set():
                return frame
            self.skipped += 1

    def _next_prepared(self) -> Frame | None:
        while not (self._stop.is_set() or self.stop.is_set()):
            try:
                item = self._ready.get(timeout=WAIT_SLICE)
            except queue.Empty:
                continue
            self._ahead.release()              # the preparer may take the next frame now
            if isinstance(item, _Failed):
                self._done = True
                raise item.exc
            if item is _END:
                break
            return item
        self._done = True
        return None

    def _prepare_ahead(self) -> None:
        """The preparing thread: the newest frame once the loop took the last, prepared."""
        stopped = lambda: self._stop.is_set() or self.stop.is_set()  # noqa: E731
        while not stopped():
            if not self._ahead.acquire(timeout=WAIT_SLICE):
                continue
            item = None
            while item is None and not stopped() and not self._latest.closed:
                item = self._latest.get(timeout=WAIT_SLICE)
            if item is None or item is _END:
                self._ready.put(_END)
                return
            frame = self._retime(item)
            try:
                done = self.prepare(frame)
            except BaseException as exc:  # noqa: BLE001 - raised on the loop's thread
                self._ready.put(_Failed(exc))
                return
            frame.meta = {**(frame.meta or {}), PREPARED: done}
            self._ready.put(frame)

    def _retime(self, frame: Frame) -> Frame:
        frame.t, why = self.times.fix(frame.t)
        if why is not None:
            self.retimed[why] = self.retimed.get(why, 0) + 1
        return frame

    def _pace(self, frame: Frame) -> float:
        """Wait until the frame's time on the clock; returns how late it already was (seconds)."""
        if self._t0 is None:
            self._t0 = (self.clock.now(), float(frame.t))
            return 0.0
        due = self._t0[0] + (float(frame.t) - self._t0[1])
        late = self.clock.now() - due
        if late > 0:
            return late
        self.wait_until(due)
        return 0.0

    def wait_until(self, due: float) -> None:
        """Sleep on the clock until ``due`` (at most :data:`MAX_GAP`), in slices that end early when
        ``stop`` is set."""
        end = min(due, self.clock.now() + MAX_GAP)
        while not self.stop.is_set():
            wait = end - self.clock.now()
            if not wait > 0:
                return
            self.clock.sleep(min(wait, WAIT_SLICE))

    def _reader(self) -> None:
        try:
            while not self._stop.is_set():
                frame = self.source.read()
                if frame is None:
                    break
                self._latest.put(frame)
        except Exception as exc:  # noqa: BLE001
            self.error = exc
        finally:
            if not self._stop.is_set():
                # wait for the loop to take the last frame, then say the source ended
                while self._latest.has_value and not self._stop.is_set():
                    self._stop.wait(0.005)
                self._latest.put(_END)

    def close(self) -> None:
        self._stop.set()
        self._latest.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._preparer is not None:             # before the caller closes what it prepares with
            self._preparer.join(timeout=5.0)
