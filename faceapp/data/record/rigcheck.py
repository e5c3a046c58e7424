"""Checks of the rig before a recording: is the head moved by its transport, and does the camera see it?

A recording wizard asks these on its first pages, and they are worth asking before hours of
recording: a transport that is connected but moves nothing (the wrong port, the wrong kind), a camera
that films something else, a face the extractor cannot find, a camera slower than expected, a driver
buffer that would hand the recorder frames from before the pose was commanded.

- :func:`test_pose_seen`: send a test pose, film it, compare with neutral, return to neutral;
- :func:`camera_check`: the frame rate, whether an extractor finds a face, and the stale-buffer
  flush at work (the age of the frame a read returns after a pause, without and with ``flush()``).

Both are plain functions of an open transport and camera; they wait on the transport's clock
(virtual for the simulated head, so they cost no wall time there) and honour a ``stop`` event.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.hardware.head import Head
from faceapp.hardware.transport import Transport
from faceapp.util.errors import UserError

TEST_POSE_SHARE = 0.7
"""The test pose moves every learned actuator this share of the way from neutral to its far limit."""
SEEN_FACTOR = 3.0
"""A pose is seen when it changes the picture this many times more than the camera's own noise does."""
SEEN_MIN_GREY = 0.5
"""... and by at least this many grey levels on average."""


class Stopped(Exception):
    """The check's ``stop`` event was set."""


def test_pose(head: Head, share: float = TEST_POSE_SHARE) -> np.ndarray:
    """Every learned actuator moved ``share`` of the way from neutral to its farther limit."""
    pose = head.neutral.copy()
    for i, a in enumerate(head.actuators):
        if a.learn:
            far = a.max if a.max - a.neutral >= a.neutral - a.min else a.min
            pose[i] = a.neutral + share * (far - a.neutral)
    return head.resolve(pose)


@dataclass
class PoseCheck:
    """What :func:`test_pose_seen` found: the frames, how much the pose changed the picture."""

    pose: np.ndarray
    neutral_frame: Frame
    pose_frame: Frame
    noise: float          # mean |grey difference| between two neutral frames
    change: float         # mean |grey difference| between neutral and the pose
    seen: bool

    def text(self) -> str:
        verdict = "seen" if self.seen else "NOT seen"
        return (f"test pose {verdict}: it changed the picture by {self.change:.1f} grey levels on average "
                f"(camera noise {self.noise:.1f})")


def _grey(frame: Frame) -> np.ndarray:
    img = frame.image.astype(np.float32)
    return img.mean(axis=2) if img.ndim == 3 else img


def _wait(clock: Any, seconds: float, stop: threading.Event | None) -> None:
    if stop is not None and stop.is_set():
        raise Stopped
    if getattr(clock, "virtual", False) or stop is None:
        clock.sleep(seconds)
    elif stop.wait(seconds):
        raise Stopped


def _read(camera: FrameSource) -> Frame:
    frame = camera.read()
    if frame is None:
        raise UserError(f"camera {camera.describe()} gave no frame")
    return frame


def _film(transport: Transport, camera: FrameSource, pose: np.ndarray, settle: float,
          stop: threading.Event | None) -> Frame:
    transport.send_now(pose)
    _wait(transport.clock, max(settle, transport.min_interval), stop)
    camera.flush()
    return _read(camera)


def test_pose_seen(transport: Transport, camera: FrameSource, head: Head, settle: float | None = None,
                   stop: threading.Event | None = None) -> PoseCheck:
    """Film neutral twice (the camera's noise), then the test pose; back to neutral at the end."""
    settle = head.settle if settle is None else settle
    pose = test_pose(head)
    try:
        n1 = _film(transport, camera, head.neutral, settle, stop)
        n2 = _read(camera)
        p = _film(transport, camera, pose, settle, stop)
    finally:
        try:
            transport.ease_to_neutral()
        except Exception:  # noqa: BLE001 - a closed transport: nothing to ease
            pass
    noise = float(np.mean(np.abs(_grey(n1) - _grey(n2))))
    change = float(np.mean(np.abs(_grey(n1) - _grey(p))))
    seen = change > max(SEEN_FACTOR * noise, SEEN_MIN_GREY)
    return PoseCheck(pose=pose, neutral_frame=n1, pose_frame=p, noise=noise, change=change, seen=seen)


@dataclass
class CameraCheck:
    """What :func:`camera_check` found."""

    frames: int
    fps_measured: float | None       # from the frames' time stamps
    fps_declared: float | None
    face_found: bool
    face_frames: int                  # frames of the ones extracted with a face
    extracted: int
    observation: Any = None           # the last observation (for the landmarks in a preview)
    frame: Frame | None = None        # the frame it belongs to
    stale_age: float = 0.0            # age of the frame a read returns after a pause, without flush
    flushed_age: float = 0.0          # ... and after flush()
    pause: float = 0.0
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        fps = f"{self.fps_measured:.1f} fps measured" if self.fps_measured else "frame rate not measurable"
        if self.fps_declared:
            fps += f" (the camera declares {self.fps_declared:g})"
        face = (f"face found in {self.face_frames} of {self.extracted} frames" if self.extracted
                else "no extractor run")
        flush = (f"after a {self.pause * 1000:.0f} ms pause a read returns a frame {self.stale_age * 1000:.0f} ms old; "
                 f"after flush() {self.flushed_age * 1000:.0f} ms old")
        if self.stale_age <= self.flushed_age + 1e-3:
            flush += " (this camera buffers no stale frames)"
        else:
            flush += " (the flush drops the stale frames, as the recorder does after every settle)"
        return [fps, face, flush, *self.notes]


def camera_check(camera: FrameSource, extract: Callable[[Frame], Any] | None = None, frames: int = 20,
                 extract_every: int = 5, pause: float = 0.5, clock: Any = None,
                 stop: threading.Event | None = None,
                 on_frame: Callable[[Frame, Any], None] | None = None) -> CameraCheck:
    """Read ``frames`` frames (the frame rate from their time stamps), run ``extract`` on every
    ``extract_every``-th one (a face found?), then show the flush at work: pause ``pause`` seconds on
    ``clock`` (default the camera's), read, pause again, flush, read, and compare the frames' ages.
    ``on_frame(frame, observation or None)`` sees every frame (a live preview)."""
    clock = clock or camera.clock
    times: list[float] = []
    wall: list[float] = []
    found = extracted = 0
    obs = last = None
    for i in range(frames):
        if stop is not None and stop.is_set():
            raise Stopped
        last = _read(camera)
        times.append(last.t)
        wall.append(time.monotonic())
        o = None
        if extract is not None and i % extract_every == extract_every - 1:
            o = extract(last)
            extracted += 1
            if getattr(o, "success", False):
                found += 1
                obs = o
        if on_frame is not None:
            on_frame(last, o)
    span = times[-1] - times[0] if len(times) > 1 else 0.0
    if span <= 0 and len(wall) > 1:
        span = wall[-1] - wall[0]
    fps = (len(times) - 1) / span if span > 0 else None
    _wait(clock, pause, stop)
    stale = _read(camera)
    stale_age = max(0.0, clock.now() - stale.t)
    _wait(clock, pause, stop)
    camera.flush()
    fresh = _read(camera)
    flushed_age = max(0.0, clock.now() - fresh.t)
    notes = []
    if extract is not None and not found:
        notes.append("no face found: check the camera points at the face and the light")
    return CameraCheck(frames=frames, fps_measured=fps, fps_declared=camera.fps, face_found=found > 0,
                       face_frames=found, extracted=extracted, observation=obs, frame=last,
                       stale_age=stale_age, flushed_age=flushed_age, pause=pause, notes=notes)
