"""Frames and features off the GUI thread.

Two threads per camera: ``faceapp-camera`` opens the source and reads frames at the source's pace
(a video file plays at its frame rate, a live camera as fast as it delivers), and
``faceapp-extractor`` runs the extractor on the newest frame.  Frames reach the extractor through
a :class:`~faceapp.util.latest.Latest` (a frame it has not taken yet is replaced by the next), and
both threads leave their results in one shared :class:`Shown` that the next result overwrites, so
nothing queues: a slow extractor only makes the overlay update less often, the picture stays live,
and the GUI's display timer picks up whatever is newest (:meth:`CameraWorker.latest`).
"""
from __future__ import annotations

import queue
import statistics
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import cv2
import numpy as np
from PySide6.QtCore import QObject, Signal

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.errors import UserError
from faceapp.util.latest import Latest
from faceapp.data.observation import Observation
from faceapp.plugins import Registries, registries
from faceapp.gui.messages import error_text

DEFAULT_FPS = 30.0


@dataclass
class Shown:
    """What the view should show: the newest frame (RGB for display) and the newest features."""

    frame: Frame | None = None
    rgb: np.ndarray | None = None
    frame_seq: int = 0
    observation: Observation | None = None
    observation_frame: int = -1
    obs_seq: int = 0


@dataclass
class Stats:
    camera_fps: float = 0.0
    extractor_ms: float = float("nan")
    extractions: int = 0
    frames_read: int = 0


@dataclass
class CameraRequest:
    """How to open the camera: ``opener()`` returns a :class:`FrameSource` (run on the worker)."""

    opener: Callable[[], FrameSource]
    describe: str
    extractor: str | None = None
    extractor_options: dict[str, Any] = field(default_factory=dict)


class CameraWorker(QObject):
    """Runs one camera (and optionally one extractor) until :meth:`stop`."""

    opened = Signal(str)
    """The source is open; argument: its description."""
    failed = Signal(str)
    """Opening or reading the camera failed; argument: the message for the operator."""
    extractor_failed = Signal(str)
    """The extractor could not start or raised; the picture goes on without features."""
    ended = Signal(str)
    """The source has no more frames (end of a video file or image folder)."""

    def __init__(self, reg: Registries | None = None, parent: QObject | None = None):
        super().__init__(parent)
        self.reg = reg or registries()
        self._lock = threading.Lock()   # guards _shown
        self._shown = Shown()
        self._stop = threading.Event()
        self._extractor_stop = threading.Event()
        self._reader: threading.Thread | None = None
        self._extractor: threading.Thread | None = None
        self._frame_times: deque[float] = deque(maxlen=60)
        self._extract_ms: deque[float] = deque(maxlen=30)
        self._extractions = 0
        self._frames_read = 0
        # Frames for the extractor, one hand-over per camera run: closed when the camera stops or
        # ends (which ends the extractor too), woken when only the extractor is to stop.
        self._frames: Latest[Frame] = Latest()
        self._frames.close()   # no camera runs yet
        self.source: FrameSource | None = None
        self.extractor_name: str | None = None
        # Pausing and stepping a file or folder: the read loop holds while paused and takes one
        # frame per step (a number of frames to move, negative for back).
        self._paused = threading.Event()
        self._steps: queue.SimpleQueue[int] = queue.SimpleQueue()

    # -- GUI thread ----------------------------------------------------------------------------
    def start(self, request: CameraRequest) -> None:
        """Stop what runs and start ``request``."""
        self.stop()
        self._stop = threading.Event()
        self._frames = Latest()
        with self._lock:  # sequence numbers keep counting, so the view never mistakes old for new
            self._shown = Shown(frame_seq=self._shown.frame_seq, obs_seq=self._shown.obs_seq)
        self._frame_times.clear()
        self._frames_read = 0
        self._paused.clear()
        self._steps = queue.SimpleQueue()
        self._reader = threading.Thread(target=self._read_loop, args=(request, self._stop, self._frames),
                                        name="faceapp-camera", daemon=True)
        self._reader.start()
        self.set_extractor(request.extractor, request.extractor_options)

    def set_extractor(self, name: str | None, options: dict[str, Any] | None = None) -> None:
        """Replace the extractor (None: no features) without reopening the camera."""
        self._stop_extractor()
        self._extract_ms.clear()
        self._extractions = 0
        self.extractor_name = name
        with self._lock:
            self._shown.observation, self._shown.observation_frame = None, -1
            self._shown.obs_seq += 1
        if not name or self._reader is None or not self._reader.is_alive():
            return
        self._extractor_stop = threading.Event()
        self._extractor = threading.Thread(target=self._extract_loop,
                                           args=(name, dict(options or {}), self._stop, self._extractor_stop,
                                                 self._frames),
                                           name="faceapp-extractor", daemon=True)
        self._extractor.start()

    def pause(self, on: bool) -> None:
        """Hold the picture (files and folders; a live camera keeps its own pace regardless)."""
        if on:
            self._paused.set()
        else:
            self._paused.clear()
        self._steps.put(0)   # wake the read loop

    @property
    def paused(self) -> bool:
        return self._paused.is_set()

    def step(self, delta: int) -> None:
        """Show the frame ``delta`` frames from the one shown (pauses first)."""
        self._paused.set()
        self._steps.put(int(delta))

    def stop(self, timeout: float = 5.0) -> None:
        """Stop both threads and close the source; returns once they have ended (or ``timeout``)."""
        _end_camera(self._stop, self._frames)
        if self._reader is not None:
            self._reader.join(timeout)
        self._stop_extractor(timeout)

    def _stop_extractor(self, timeout: float = 5.0) -> None:
        """Stop the extractor alone; the camera (and the frames waiting for the next extractor) go on."""
        self._extractor_stop.set()
        self._frames.wake()
        if self._extractor is not None:
            self._extractor.join(timeout)

    @property
    def threads(self) -> list[threading.Thread]:
        """The worker threads started so far that are still alive."""
        return [t for t in (self._reader, self._extractor) if t is not None and t.is_alive()]

    @property
    def running(self) -> bool:
        return self._reader is not None and self._reader.is_alive()

    def latest(self) -> Shown:
        with self._lock:
            return replace(self._shown)

    def stats(self) -> Stats:
        times = list(self._frame_times)
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0
        ms = statistics.median(self._extract_ms) if self._extract_ms else float("nan")
        return Stats(fps, ms, self._extractions, self._frames_read)

    # -- worker threads ------------------------------------------------------------------------
    def _read_loop(self, request: CameraRequest, stop: threading.Event, frames: Latest[Frame]) -> None:
        try:
            source = request.opener()
        except Exception as exc:  # noqa: BLE001 - shown to the operator
            text = _message(exc)
            # The camera's own message often names the camera already ("cannot open camera 0: ...").
            self.failed.emit(text if text.startswith("cannot open camera") else
                             f"cannot open camera {request.describe}: {text}")
            _end_camera(stop, frames)
            return
        self.source = source
        self.opened.emit(source.describe())
        interval = 1.0 / float(source.fps or DEFAULT_FPS)
        next_due = time.monotonic()
        shown: int | None = None    # position of the frame on screen, for stepping
        try:
            while not stop.is_set():
                if self._paused.is_set():
                    delta = self._next_step(stop)
                    if delta is None:
                        continue
                    if source.seekable and shown is not None:
                        source.seek(shown + delta)
                try:
                    frame = source.read()
                except Exception as exc:  # noqa: BLE001
                    self.failed.emit(f"camera {source.describe()} failed: {_message(exc)}")
                    break
                if frame is None:
                    self.ended.emit(f"{source.describe()}: no more frames ({self._frames_read} shown)")
                    break
                rgb = cv2.cvtColor(frame.image, cv2.COLOR_BGR2RGB)
                now = time.monotonic()
                self._frame_times.append(now)
                self._frames_read += 1
                with self._lock:
                    self._shown.frame, self._shown.rgb = frame, rgb
                    self._shown.frame_seq += 1
                frames.put(frame)
                shown = (frame.meta or {}).get("position", shown)
                # Pace files and folders to their frame rate; a live source blocks in read() anyway.
                next_due = max(next_due + interval, now)
                delay = next_due - time.monotonic()
                if delay > 0:
                    stop.wait(delay)
        finally:
            try:
                source.close()
            except Exception as exc:  # noqa: BLE001
                self.failed.emit(f"closing camera {source.describe()} failed: {_message(exc)}")
            _end_camera(stop, frames)

    def _next_step(self, stop: threading.Event) -> int | None:
        """While paused: the next step asked for, or None (woken, unpaused or stopping)."""
        try:
            delta = self._steps.get(timeout=0.1)
        except queue.Empty:
            return None
        if stop.is_set() or not self._paused.is_set() or delta == 0:
            return None
        return delta

    def _extract_loop(self, name: str, options: dict[str, Any], stop: threading.Event,
                      own_stop: threading.Event, frames: Latest[Frame]) -> None:
        try:
            kind = self.reg.extractors.get(name)
            missing = kind.available()
            if missing:
                raise RuntimeError(missing)
            extractor = kind.create(**options)
        except Exception as exc:  # noqa: BLE001
            self.extractor_failed.emit(f"extractor {name} unavailable: {_message(exc)}")
            return
        failed_once = False
        try:
            while True:
                frame = frames.get()   # None: woken to stop (or the camera ended)
                if stop.is_set() or own_stop.is_set():
                    return
                if frame is None:
                    continue
                t0 = time.perf_counter()
                try:
                    obs = extractor.extract(frame)
                except Exception as exc:  # noqa: BLE001 - the contract says never raise; be safe
                    if not failed_once:
                        self.extractor_failed.emit(f"extractor {name} failed on frame {frame.index}: "
                                                   f"{_message(exc)}")
                        failed_once = True
                    obs = Observation.failed(frame.index, frame.t)
                self._extract_ms.append((time.perf_counter() - t0) * 1000.0)
                self._extractions += 1
                with self._lock:
                    if own_stop.is_set():
                        return
                    self._shown.observation = obs
                    self._shown.observation_frame = frame.index
                    self._shown.obs_seq += 1
        finally:
            try:
                extractor.close()
            except Exception:  # noqa: BLE001 - closing an extractor is best effort
                pass


def _end_camera(stop: threading.Event, frames: Latest[Frame]) -> None:
    """The camera run is over: the reader stops, and so does the extractor waiting for frames."""
    stop.set()
    frames.close()


def _message(exc: Exception) -> str:
    # RuntimeError too: an extractor's ``available()`` reason arrives as one, worded for the operator.
    return error_text(exc, plain=(UserError, RuntimeError))
