"""Frames for a live loop: the newest one from a live camera, every one from a recording.

A webcam delivers frames whether or not the loop keeps up; a loop that read them one by one would
fall ever further behind the face.  For a live source on a real clock, :class:`Feed` reads on its
own thread into a :class:`~faceapp.util.latest.Latest`, so the loop always gets the newest frame and
never a backlog (the frames it skipped are counted in :attr:`Feed.dropped`).

A recording (a video file, an image folder, an OpenFace CSV, a simulated person on a virtual clock)
is read frame by frame on the loop's thread, paced to the frames' timestamps on the clock: on a
virtual clock pacing costs no wall time, on a real clock a recording replays at its own speed.
A source counts as live when it does not know its length (``frame_count is None``).
"""
from __future__ import annotations

import threading
from typing import Any

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.clock import Clock
from faceapp.util.latest import Latest

_END = object()


class Feed:
    """``next()`` returns the next frame to process, or ``None`` when the source has ended (or
    failed: then :attr:`error` says why)."""

    def __init__(self, source: FrameSource, clock: Clock, threaded: bool | None = None):
        self.source = source
        self.clock = clock
        live = getattr(source, "frame_count", None) is None
        self.threaded = (live and not clock.virtual) if threaded is None else bool(threaded)
        self.error: BaseException | None = None
        self._latest: Latest[Any] = Latest()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0: tuple[float, float] | None = None    # (clock time, frame time) of the first frame
        self._paced = not live
        self._done = False

    @property
    def dropped(self) -> int:
        return self._latest.dropped

    def start(self) -> "Feed":
        if self.threaded and self._thread is None:
            self._thread = threading.Thread(target=self._reader, name="mirror-feed", daemon=True)
            self._thread.start()
        return self

    def next(self, timeout: float = 5.0) -> Frame | None:
        if self._done:
            return None
        if self.threaded:
            while not self._stop.is_set():
                item = self._latest.get(timeout=timeout)
                if item is None:
                    if self._latest.closed:
                        break
                    continue
                if item is _END:
                    break
                return item
            self._done = True
            return None
        try:
            frame = self.source.read()
        except Exception as exc:  # noqa: BLE001 - a failing source ends the session, with its reason
            self.error = exc
            frame = None
        if frame is None:
            self._done = True
            return None
        if self._paced:
            self._pace(frame)
        return frame

    def _pace(self, frame: Frame) -> None:
        if self._t0 is None:
            self._t0 = (self.clock.now(), float(frame.t))
            return
        due = self._t0[0] + (float(frame.t) - self._t0[1])
        wait = due - self.clock.now()
        if wait > 0:
            self.clock.sleep(wait)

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
