"""The ``sim`` camera: what a webcam pointed at the simulated head would see.

Spec: ``sim`` or ``sim:OPTION=VALUE,...`` (the same options are accepted as keyword arguments of
``open``; the spec wins over a keyword):

``stale=N``
    a driver buffer of N frames, like a USB webcam: the camera keeps capturing at ``fps`` while
    nobody reads, keeps the N oldest unread frames and drops newer ones, so a read after a pause
    returns a frame from just after the previous read; ``flush()`` empties it.  Default 0.
``noise=SD``
    sensor noise, standard deviation in grey levels (default 2.0; 0 turns it off).
``flicker=A``
    relative amplitude of the slow lighting flicker (default 0.012).
``fps=F``
    frame rate (default 30).
``seed=S``
    seed of the sensor noise and, when the camera has to make a world of its own, of its physics.

Time: ``read()`` renders the world at the clock's present (or, from the stale buffer, at the time
that frame was captured).  On a :class:`~faceapp.util.clock.VirtualClock` each ``read()`` then advances
the clock by one frame period (1/fps), as a real camera's read takes a frame period; on a real
clock ``read()`` waits for the next frame slot, so a reader runs at ``fps``.

With the ``sim`` transport (``open(spec, transport=t)``) the camera films ``t.world``; otherwise it
makes its own world at neutral on ``transport.clock`` (or a virtual clock).
"""
from __future__ import annotations

import collections
import dataclasses
import math
from typing import Any

from faceapp.hardware.camera import Frame, FrameSource, FrameSourceKind
from faceapp.util.clock import VirtualClock
from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, is_int
from faceapp.hardware.transport import Transport
from faceapp.util.params import Param

from .cadence import next_due
from .deform import shared_deformer
from .params import CAMERA
from .render import Renderer, geometry_only
from .world import SimWorld

FPS = Param("fps", float, CAMERA.fps, vmin=1, vmax=240, help="frames per second")
"""The frame rate of the simulated cameras: 1..240 (a slower one makes every read a wait of seconds, a
faster one is no webcam; both only hide a typo such as ``fps=0.0000001``)."""

OPTIONS: dict[str, tuple[type, str]] = {
    "stale": (int, "frames in the driver buffer (>= 0)"),
    "noise": (float, "sensor noise SD in grey levels (>= 0)"),
    "flicker": (float, "relative lighting flicker (>= 0)"),
    "fps": (float, "frames per second (1..240)"),
    "seed": (int, "noise/physics seed (>= 0)"),
}


def accepts(spec: str) -> bool:
    return spec == "sim" or spec.startswith("sim:")


def parse_spec(spec: str) -> dict[str, Any]:
    """``sim:stale=4,noise=2.0`` -> ``{"stale": 4, "noise": 2.0}``, with clear errors."""
    if not accepts(spec):
        raise UserError(f"camera spec {spec!r} is not a sim camera (expected 'sim' or 'sim:key=value,...')")
    out: dict[str, Any] = {}
    body = spec[4:] if spec.startswith("sim:") else ""
    for part in filter(None, (p.strip() for p in body.split(","))):
        if "=" not in part:
            raise UserError(f"camera {spec!r}: {part!r} is not key=value; options: {_known()}")
        key, text = (s.strip() for s in part.split("=", 1))
        out[key] = text
    return check_options(out, where=f"camera {spec!r}")


def check_options(opts: dict[str, Any], where: str = "sim camera") -> dict[str, Any]:
    clean: dict[str, Any] = {}
    for key, raw in opts.items():
        if key not in OPTIONS:
            raise UserError(f"{where}: unknown option {key!r}; options: {_known()}")
        typ, what = OPTIONS[key]
        try:
            if isinstance(raw, bool):
                raise ValueError
            value = typ(raw) if isinstance(raw, str) or typ is float else raw
            if typ is int and not is_int(value):
                raise ValueError
        except (TypeError, ValueError):
            raise UserError(f"{where}: {key}={raw!r} is not {'an integer' if typ is int else 'a number'} "
                            f"({what})") from None
        if not math.isfinite(value) or value < 0 or (key == "fps" and not FPS.vmin <= value <= FPS.vmax):
            raise UserError(f"{where}: {key}={raw!r} is out of range ({what})")
        clean[key] = value
    return clean


def _known() -> str:
    return ", ".join(f"{k} ({v[1]})" for k, v in OPTIONS.items())


class SimCamera(FrameSource):
    """Renders a :class:`SimWorld`; see the module docstring for timing and the stale buffer."""

    kind = "sim"
    carries_truth = True

    def __init__(self, world: SimWorld, stale: int = 0, noise: float = CAMERA.noise,
                 flicker: float = CAMERA.flicker, fps: float = CAMERA.fps, seed: int | None = None):
        self.world = world
        self.clock = world.clock
        self.fps = float(fps)
        self.period = 1.0 / self.fps
        self.stale = int(stale)
        params = dataclasses.replace(CAMERA, noise=float(noise), flicker=float(flicker), fps=self.fps)
        self.renderer = Renderer(shared_deformer(), params, seed=world.seed if seed is None else seed)
        self._index = 0
        self._buffer: collections.deque[float] = collections.deque()
        self._next_capture = self.clock.now()
        self._next_due = -math.inf
        self.closed = False

    def describe(self) -> str:
        extra = f", stale={self.stale}" if self.stale else ""
        return f"sim ({self.fps:g} fps{extra})"

    # -- FrameSource --------------------------------------------------------------------------------
    def read(self) -> Frame:
        return self._frame(pixels=True)

    def grab(self) -> Frame:
        """The next frame's time and ground truth, not rendered (a recording that keeps no pixels
        of interpolation frames skips the render, the most expensive part of a frame)."""
        return self._frame(pixels=False)

    def _frame(self, pixels: bool) -> Frame:
        if self.closed:
            raise UserError("sim camera: read() after close()")
        now = self.clock.now()
        if not self.clock.virtual and now < self._next_due:
            self.clock.sleep(self._next_due - now)
            now = self.clock.now()
        t = self._take(now)
        ch = self.world.channels(t)
        if pixels:
            image, geo = self.renderer.render(ch, t=t, frame_index=self._index)
        else:
            image, geo = None, geometry_only(self.renderer.deformer, ch, self.renderer.cam)
        truth = self.world.observation(ch, geo, t, frame=self._index)
        frame = Frame(image=image, t=t, index=self._index, truth=truth,
                      meta={"camera": "sim", "seed": self.world.seed})
        self._index += 1
        self._next_due = next_due(self._next_due, now, self.period)
        if self.clock.virtual:
            self.clock.sleep(self.period)
        return frame

    def flush(self) -> None:
        """Drop buffered frames: the next read shows the present."""
        self._buffer.clear()
        self._next_capture = self.clock.now()

    def close(self) -> None:
        self.closed = True
        self._buffer.clear()

    # -- the driver buffer --------------------------------------------------------------------------
    def _take(self, now: float) -> float:
        """Time of the frame a read at ``now`` returns."""
        if self.stale <= 0:
            return now
        if now >= self._next_capture - 1e-9:
            n = int(math.floor((now - self._next_capture) / self.period + 1e-9)) + 1
            free = self.stale - len(self._buffer)
            for k in range(min(n, max(free, 0))):
                self._buffer.append(self._next_capture + k * self.period)
            self._next_capture += n * self.period
        if self._buffer:
            return self._buffer.popleft()
        self._next_capture = max(self._next_capture, now + self.period)
        return now


def open_camera(spec: str, head: Head | None = None, transport: Transport | None = None,
                **options: Any) -> SimCamera:
    opts = check_options(options)
    opts.update(parse_spec(spec))
    world = getattr(transport, "world", None)
    if not isinstance(world, SimWorld):
        if head is None:
            from faceapp.hardware.rig import resolve_head

            head = resolve_head("simulated")
        clock = transport.clock if transport is not None else VirtualClock()
        world = SimWorld(head, clock=clock, seed=opts.get("seed", 0))
    return SimCamera(world, stale=opts.get("stale", 0), noise=opts.get("noise", CAMERA.noise),
                     flicker=opts.get("flicker", CAMERA.flicker), fps=opts.get("fps", CAMERA.fps),
                     seed=opts.get("seed"))


KIND = FrameSourceKind(
    name="sim",
    description="simulated webcam filming the simulated head (spec sim[:stale=N,noise=SD,flicker=A,fps=F,seed=S])",
    accepts=accepts,
    open=open_camera,
    live=True,
)
