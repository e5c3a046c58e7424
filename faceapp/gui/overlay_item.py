"""The face overlays (68 landmarks, contours, face box, head-pose axes) as one graphics item.

Why one hand-painted item and not a pyqtgraph item per overlay: replacing the data of a
``ScatterPlotItem`` and four ``PlotCurveItem`` s every frame cost the GUI thread ~5.5 ms of a
640x480 frame's 6 ms (their bounds, pixel vectors and paths are recomputed on each ``setData``;
the contour curve alone 2.4 ms), against ~0.4 ms for the picture (issue 24: the Mirror page at
camera rate).  This item keeps plain arrays, has a fixed bounding rectangle (so a new frame does not
re-index the scene) and paints them with a few ``QPainter`` calls: each contour and axis a polyline,
the landmarks as 5-pixel dots in screen pixels whatever the zoom.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph.functions as fn
from PySide6.QtCore import QPointF, QRectF, Qt
from PySide6.QtGui import QColor, QPainter, QPen, QPixmap
from PySide6.QtWidgets import QGraphicsItem

from faceapp.data.observation import Observation
from faceapp.gui.overlay_geometry import NOSE_TIP, box_polyline, contour_lines, pose_axes

OVERLAYS = ("landmarks", "contours", "box", "pose")
CONTOUR_COLOR = (0, 230, 255, 190)
BOX_COLOR = (255, 210, 60)
AXIS_COLORS = ((235, 70, 70), (70, 210, 90), (80, 140, 255))  # x red, y green, z blue
DOT_COLOR, DOT_EDGE = (255, 90, 200), (20, 20, 20)
DOT_PX = 5.0
"""Landmark dot diameter in screen pixels."""
CONTOUR_PX = 1.0
"""Contour width in screen pixels: a 1-pixel cosmetic pen takes the raster engine's fast line
path (0.16 ms for the nine contours of a frame, against 0.70 ms at 1.5 px)."""


def _pen(color: tuple[int, ...], width: float) -> QPen:
    pen = QPen(QColor(*color))
    pen.setWidthF(width)
    pen.setCosmetic(True)           # width in screen pixels, whatever the view's scale
    return pen


def _dot_sprite() -> QPixmap:
    """One landmark dot, painted once: 68 copies of it cost 0.08 ms a frame, against 0.3 ms for
    68 edged circles drawn each frame."""
    side = int(DOT_PX) + 4
    sprite = QPixmap(side, side)
    sprite.fill(Qt.GlobalColor.transparent)
    p = QPainter(sprite)
    p.setRenderHint(QPainter.RenderHint.Antialiasing)
    p.setPen(_pen(DOT_EDGE, 0.8))
    p.setBrush(QColor(*DOT_COLOR))
    p.drawEllipse(QRectF((side - DOT_PX) / 2, (side - DOT_PX) / 2, DOT_PX, DOT_PX))
    p.end()
    return sprite


class FaceOverlay(QGraphicsItem):
    """What is drawn over one face; :meth:`show_face` replaces it, :attr:`visible` picks the parts."""

    def __init__(self):
        super().__init__()
        self.visible = {k: True for k in OVERLAYS}
        self.landmarks: np.ndarray | None = None
        """The (68, 2) points drawn (None: no face)."""
        self.box: np.ndarray | None = None
        self.axes: np.ndarray | None = None
        self._rect = QRectF(-640, -480, 3 * 640, 3 * 480)
        self._contour_pen = _pen(CONTOUR_COLOR, CONTOUR_PX)
        self._box_pen = _pen(BOX_COLOR, 2.0)
        self._axis_pens = [_pen(c, 3.0) for c in AXIS_COLORS]
        self._dot: QPixmap | None = None          # made at the first paint (needs the application)

    # -- data -------------------------------------------------------------------------------------
    def show_face(self, obs: Observation | None) -> None:
        """Draw ``obs``'s face (nothing when it has none; only its box when it has no 68 points, as
        the ``landmarker`` extractor's blendshape frames)."""
        seen = obs is not None and obs.success
        self.landmarks = self.box = self.axes = None
        if seen and obs.face_box is not None:
            self.box = box_polyline(obs.face_box)
        if seen and obs.has_2d:
            pts = np.asarray(obs.landmarks_2d, dtype=float)
            self.landmarks = pts
            size = obs.face_box[2] if obs.face_box is not None else float(np.ptp(pts[:, 0]))
            self.axes = pose_axes(obs.pose_r, pts[NOSE_TIP], 0.45 * size)
        self.update()

    def set_part(self, name: str, on: bool) -> None:
        self.visible[name] = bool(on)
        self.update()

    def set_frame_size(self, width: int, height: int) -> None:
        """The picture's size: the item may draw anywhere within a picture's size around it (a
        pose axis can point out of the frame)."""
        rect = QRectF(-width, -height, 3 * width, 3 * height)
        if rect != self._rect:
            self.prepareGeometryChange()
            self._rect = rect

    def shows(self, name: str) -> bool:
        """Whether part ``name`` is drawn now (a face is there, the part is switched on, and for
        the box and axes the face has one)."""
        if not self.visible[name]:
            return False
        if name == "box":
            return self.box is not None
        return self.landmarks is not None and (name != "pose" or self.axes is not None)

    def contour_lines(self) -> list[np.ndarray]:
        """The contour polylines drawn now (empty when not shown)."""
        return contour_lines(self.landmarks) if self.shows("contours") else []

    # -- QGraphicsItem ----------------------------------------------------------------------------
    def boundingRect(self) -> QRectF:
        return self._rect

    def paint(self, painter: QPainter, option=None, widget=None) -> None:
        if self.landmarks is None and self.box is None:
            return
        if self.shows("contours"):
            painter.setPen(self._contour_pen)
            for line in self.contour_lines():
                painter.drawPolyline(fn.arrayToQPolygonF(line[:, 0], line[:, 1]))
        if self.shows("box"):
            painter.setPen(self._box_pen)
            painter.drawPolyline(fn.arrayToQPolygonF(self.box[:, 0], self.box[:, 1]))
        if self.shows("pose"):
            for pen, (a, b) in zip(self._axis_pens, self.axes):
                painter.setPen(pen)
                painter.drawLine(QPointF(*a), QPointF(*b))
        if self.shows("landmarks"):
            self._paint_dots(painter)

    def _paint_dots(self, painter: QPainter) -> None:
        """The landmarks in screen pixels: mapped through the painter's transform, then the
        sprite copied at each, so a dot stays 5 pixels whatever the zoom."""
        if self._dot is None:
            self._dot = _dot_sprite()
        t = painter.worldTransform()
        x, y = self.landmarks[:, 0], self.landmarks[:, 1]
        half = self._dot.width() / 2
        sx = (t.m11() * x + t.m21() * y + t.dx() - half).round().astype(int).tolist()
        sy = (t.m12() * x + t.m22() * y + t.dy() - half).round().astype(int).tolist()
        painter.save()
        painter.resetTransform()
        for px, py in zip(sx, sy):
            painter.drawPixmap(px, py, self._dot)
        painter.restore()
