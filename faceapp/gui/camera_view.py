"""The camera picture with the face overlays, in one pyqtgraph view.

Following pyqtgraph's VideoSpeedTest: one :class:`pyqtgraph.ImageItem` in row-major order gets each
frame with ``setImage(rgb, levels=None)``, and the overlays are one hand-painted item
(:class:`~faceapp.gui.overlay_item.FaceOverlay`) whose arrays are replaced, so drawing a frame
allocates no graphics items and re-indexes nothing.
"""
from __future__ import annotations

import time
from collections import deque

import pyqtgraph as pg

from faceapp.data.observation import Observation
from faceapp.gui.camera_worker import Shown
from faceapp.gui.overlay_item import OVERLAYS, FaceOverlay

OVERLAY_LABELS = {"landmarks": "68 landmarks", "contours": "contours", "box": "face box",
                  "pose": "head-pose axes"}
__all__ = ["OVERLAYS", "OVERLAY_LABELS", "CameraView"]


class CameraView(pg.GraphicsLayoutWidget):
    """Shows frames and overlays; counts what it showed (for the fps readout and for tests)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setBackground((24, 24, 28))
        self.ci.setContentsMargins(0, 0, 0, 0)
        # No mouse zoom or pan: a wheel over the picture used to zoom it with no way back.
        self.viewbox = self.addViewBox(lockAspect=True, invertY=True, enableMouse=False)
        self.viewbox.setMenuEnabled(False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.viewbox.addItem(self.image)
        self.overlay = FaceOverlay()
        self.viewbox.addItem(self.overlay, ignoreBounds=True)
        self.placeholder = pg.TextItem("waiting for the camera…", color=(200, 200, 200), anchor=(0.5, 0.5))
        self.viewbox.addItem(self.placeholder)
        self.placeholder.setPos(320, 240)
        self.viewbox.setRange(xRange=(0, 640), yRange=(0, 480), padding=0.02)
        self.frames_shown = 0
        self.landmark_frames_shown = 0
        self.last_observation: Observation | None = None
        self.shown_log: list[float] | None = None
        """When a list, the time of every frame shown is appended (the bench uses it)."""
        self._image_shape: tuple[int, int] | None = None
        self._shown_times: deque[float] = deque(maxlen=90)
        self._frame_seq = 0
        self._obs_seq = 0

    # -- overlays on/off ------------------------------------------------------------------------
    @property
    def visible(self) -> dict[str, bool]:
        """Which overlays are switched on."""
        return self.overlay.visible

    def set_overlay(self, name: str, on: bool) -> None:
        self.overlay.set_part(name, on)

    def set_message(self, text: str) -> None:
        """A line over the picture (before the first frame, or when the camera stopped)."""
        self.placeholder.setText(text)
        self.placeholder.setVisible(bool(text))

    # -- frames ---------------------------------------------------------------------------------
    def show_latest(self, shown: Shown) -> bool:
        """Draw ``shown`` if it holds a newer frame or newer features; True when something changed."""
        new_frame = shown.rgb is not None and shown.frame_seq != self._frame_seq
        new_obs = shown.obs_seq != self._obs_seq
        if not (new_frame or new_obs):
            return False
        if new_frame:
            self._frame_seq = shown.frame_seq
            rgb = shown.rgb
            # levels=None: a uint8 picture goes to the QImage as it is (levels=(0, 255) made pyqtgraph
            # rescale every frame: 0.66 ms against 0.01 ms a 640x480 frame, same pixels)
            self.image.setImage(rgb, autoLevels=False, levels=None)
            if not self.image.isVisible():
                self.image.setVisible(True)
            h, w = rgb.shape[:2]
            if self._image_shape != (h, w):
                self._image_shape = (h, w)
                self.viewbox.setRange(xRange=(0, w), yRange=(0, h), padding=0.0)
                self.overlay.set_frame_size(w, h)
                self.placeholder.setPos(w / 2, h / 2)
            if self.placeholder.isVisible():
                self.set_message("")
            self.frames_shown += 1
            now = time.monotonic()
            self._shown_times.append(now)
            if self.shown_log is not None:
                self.shown_log.append(now)
        if new_obs:
            self._obs_seq = shown.obs_seq
            self.last_observation = shown.observation
            self.overlay.show_face(shown.observation)
        if new_frame and self._landmarks_drawn():
            self.landmark_frames_shown += 1
        return True

    def reset(self, seen: Shown | None = None) -> None:
        """Forget the last frame (a new camera is opening).  Not named ``clear``: the
        GraphicsLayoutWidget forwards ``clear`` to its layout, which would remove the view.
        ``seen``: what the old camera's worker holds, so that it is not drawn afterwards."""
        self.image.setVisible(False)
        self._image_shape = None
        # a stopped camera's newest frame (maybe not drawn yet) must not come back under a new label
        self._frame_seq, self._obs_seq = (seen.frame_seq, seen.obs_seq) if seen is not None else (0, 0)
        self.last_observation = None
        self.overlay.show_face(None)
        self._shown_times.clear()

    def display_fps(self) -> float:
        """Frames shown per second over the last ~3 s."""
        t = [x for x in self._shown_times if x > time.monotonic() - 3.0]
        return (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 and t[-1] > t[0] else 0.0

    def _landmarks_drawn(self) -> bool:
        return self.overlay.shows("landmarks")
