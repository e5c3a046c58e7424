"""A camera in a process of its own: its frames are made there, the pictures come back through
shared memory.

Why: the simulated person renders each 640x480 frame with OpenCV and numpy on the reader's thread
(8-11 ms of a core a frame), which in the GUI's process competes with the painting and the mirror
loop for the GIL and the cores (issue 24: the Mirror page at camera rate).  In a process of its own
it renders beside them, and the reading thread waits for the frame without the GIL.

Only for kinds that stand alone (:attr:`~faceapp.hardware.camera.FrameSourceKind.standalone`:
they need neither the head nor its transport) and only on the real clock: on a virtual clock the
source's time is the session's, which one process must keep, so there the kind opens as usual.
The process reads one frame ahead (a camera exposes whether or not its reader is ready): while the
caller handles frame k it is already making frame k+1, so a read returns as soon as that frame is
made.  The frames' times are the process's monotonic clock, the same clock as the caller's.

Core code (no Qt): :class:`ProcessSource` is a :class:`~faceapp.hardware.camera.FrameSource` like
any other, and :func:`sources_in_processes` gives registries whose chosen kinds open it.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Iterable

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.child_process import Child, ImageBlock, InChild, described, requests
from faceapp.util.errors import UserError

START_TIMEOUT_S = 60.0
"""Longest wait for the camera's process to start and open the camera."""
TRAITS = ("kind", "fps", "frame_count", "carries_truth", "gives_observations")
"""What the caller's stand-in copies from the source in the process."""


def _serve(conn: Any, kind: str, spec: str, options: dict[str, Any]) -> None:
    """The process: open the camera, then hand over one frame per request, reading the next one
    as soon as the last is handed over."""
    try:
        from faceapp.plugins import registries
        from faceapp.util.clock import RealClock

        source = registries().frame_sources.get(kind).open(spec, clock=RealClock(), **options)
    except BaseException as exc:  # noqa: BLE001 - told to the caller, who raises it
        conn.send(("error", described(exc)))
        return
    traits = {t: getattr(source, t, None) for t in TRAITS}
    conn.send(("ready", {**traits, "describe": source.describe()}))
    block = ImageBlock()
    try:
        pending = _read(source)
        for _ in requests(conn):       # each one a read
            what, frame = pending
            if what == "frame" and frame is not None:
                picture = None if frame.image is None else block.put(frame.image)
                conn.send(("frame", (picture, frame.t, frame.index, frame.truth, frame.meta)))
            else:
                conn.send((what, frame))
            if what == "error" or frame is None:
                continue               # the answer stays the same: the source has ended
            pending = _read(source)
    finally:
        block.release()
        source.close()


def _read(source: FrameSource) -> tuple[str, Any]:
    try:
        return "frame", source.read()
    except BaseException as exc:  # noqa: BLE001
        return "error", described(exc)


class ProcessSource(InChild, FrameSource):
    """The registered camera ``kind`` opened with ``spec`` (and ``options``) in its own process;
    see the module docstring.  Raises a :class:`UserError` when it cannot open."""

    seekable = False

    def __init__(self, kind: str, spec: str, options: dict[str, Any] | None = None, *,
                 start_timeout: float = START_TIMEOUT_S):
        self._block = ImageBlock()
        self._ended = False
        self._child = Child(_serve, (kind, spec, dict(options or {})), f"faceapp-camera-{kind}",
                            f"the {kind} camera's process", start_timeout)
        info = dict(self._child.info)
        self._describe = str(info.pop("describe"))
        for name, value in info.items():
            setattr(self, name, value)

    @property
    def pid(self) -> int | None:
        return self._child.proc.pid

    def read(self) -> Frame | None:
        if self._ended:
            return None
        if self._child.closed:
            raise UserError(f"{self._describe}: read() after close()")
        answer = self._child.ask(("read",), "reading a frame")
        if answer is None:
            self._ended = True
            return None
        picture, t, index, truth, meta = answer
        image = None if picture is None else self._block.take(*picture)
        return Frame(image=image, t=t, index=index, truth=truth, meta=meta)

    def describe(self) -> str:
        return self._describe


def sources_in_processes(reg: Any, kinds: Iterable[str]) -> Any:
    """``reg`` with each standalone camera kind named in ``kinds`` opening a :class:`ProcessSource`
    when the session runs on the real clock; every other kind, and every other registry, as they are."""
    from faceapp.plugins import Registry

    wanted = set(kinds)
    sources = Registry("frame_sources")
    for entry in reg.frame_sources.entries():
        item = entry.item
        if item.name in wanted and item.standalone:
            item = dataclasses.replace(item, open=_opener(item.name, item.open))
        sources.add(item, entry.plugin, entry.package, entry.version)
    return dataclasses.replace(reg, frame_sources=sources)


def _opener(kind: str, here: Callable[..., FrameSource]) -> Callable[..., FrameSource]:
    def open_apart(spec: str, head: Any = None, transport: Any = None, **options: Any) -> FrameSource:
        clock = options.get("clock") or getattr(transport, "clock", None)
        if clock is None or clock.virtual:       # a virtual clock is kept by one process
            return here(spec, head=head, transport=transport, **options)
        options.pop("clock", None)
        return ProcessSource(kind, spec, options)
    return open_apart
