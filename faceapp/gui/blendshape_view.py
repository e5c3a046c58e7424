"""The human side of the Mirror page for a source that sends ARKit blendshapes and no picture (Live
Link Face, iFacialMocap, VMC, a Live Link Face CSV): a bar per blendshape instead of an empty picture.

52 bars do not fit beside the robot's face, so the view shows :data:`SHOWN` of them: a few that
an operator always looks at (:data:`PINNED`) and the most active others so far in the session (by
the highest value each reached), drawn in a fixed order grouped by region (brow, eye, cheek and
nose, jaw, mouth, tongue) so a bar stays where the operator found it.
Before anything moved, the ones that matter most for a robot face (:data:`FIRST`) are shown.  A shape
takes a row from a shown one only when its peak is :data:`HYSTERESIS` above that row's, so the rows
settle within the first seconds and then keep still.

Like :class:`~faceapp.gui.mirror_views.ActuatorBars`, a fixed set of items whose data is replaced:
drawing a frame creates no graphics item."""
from __future__ import annotations

from typing import Any

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QStackedWidget

from faceapp.data.observation import BLENDSHAPE_NAMES, Observation
from faceapp.gui.camera_view import CameraView
from faceapp.gui.camera_worker import Shown
from faceapp.gui.mirror_views import still_bars, value_labels
from faceapp.live.au_route import source_signals

SHOWN = 16
"""Rows shown (their names stay readable in the ~200 px a 1280x720 window leaves the picture)."""
PINNED = ("JawOpen", "MouthSmileLeft", "MouthSmileRight", "BrowInnerUp", "EyeBlinkLeft", "EyeBlinkRight")
"""Always shown, however little they moved: what an operator checks first (the mouth opens, the
person smiles, frowns, blinks)."""
HYSTERESIS = 0.05
GROUPS: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("Brow", (150, 90, 200)), ("Eye", (0, 150, 170)), ("Cheek", (220, 120, 40)), ("Nose", (220, 120, 40)),
    ("Jaw", (200, 60, 60)), ("Mouth", (40, 150, 90)), ("Tongue", (120, 120, 120)))
"""Regions in the order drawn, and their bars' colour (a shape's region is its name's prefix)."""
FIRST = ("JawOpen", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight", "BrowInnerUp",
         "BrowDownLeft", "BrowDownRight", "BrowOuterUpLeft", "BrowOuterUpRight", "EyeBlinkLeft", "EyeBlinkRight",
         "EyeWideLeft", "EyeWideRight", "MouthPucker", "MouthFunnel", "MouthStretchLeft", "MouthStretchRight",
         "CheekSquintLeft", "CheekSquintRight", "MouthUpperUpLeft", "MouthUpperUpRight", "JawForward", "CheekPuff")
"""Shown first, in this priority, until the sender moved others more."""
NO_FACE = (170, 170, 175)


def _group(name: str) -> int:
    return next(i for i, (prefix, _) in enumerate(GROUPS) if name.startswith(prefix))


ORDER = np.array(sorted(range(len(BLENDSHAPE_NAMES)), key=lambda i: (_group(BLENDSHAPE_NAMES[i]), i)))
"""The 52 shapes in drawing order: by region, then as ARKit lists them (left before right)."""
_PRIORITY = np.array([-(FIRST.index(n) if n in FIRST else len(FIRST) + i)
                      for i, n in enumerate(BLENDSHAPE_NAMES)], dtype=float) * 1e-6 + \
    np.array([10.0 * (n in PINNED) for n in BLENDSHAPE_NAMES])
"""Added to the peaks: keeps :data:`PINNED` shown, and breaks ties between equal peaks (at the start
all are 0): earlier in :data:`FIRST` wins."""


class BlendshapeBars(pg.PlotWidget):
    """Horizontal bars (0..1) of the :data:`SHOWN` most active blendshapes; ``no face`` over greyed
    bars (the last values seen) when the sender says it lost the face or nothing came."""

    def __init__(self, parent: Any = None):
        super().__init__(parent, background="w")
        p = self.getPlotItem()
        self.tick_font = still_bars(self)
        p.getAxis("bottom").setTicks([[(0, "0"), (0.25, ""), (0.5, "0.5"), (0.75, ""), (1, "1")]])
        n = SHOWN
        self.bars = pg.BarGraphItem(x0=np.zeros(n), y=np.arange(n), height=0.7, width=np.zeros(n),
                                    pens=[pg.mkPen(None)] * n)
        p.addItem(self.bars)
        self.texts = value_labels(p, n, self.tick_font)
        self.note = pg.TextItem("", color=(200, 30, 40), anchor=(0.5, 0.5))
        self.note.setFont(QFont(self.font().family(), 14, QFont.Weight.Bold))
        self.note.setPos(0.5, (n - 1) / 2)
        p.addItem(self.note)
        p.setRange(xRange=(-0.02, 1.14), yRange=(-0.6, n - 0.4), padding=0)
        self.updates = 0
        """Frames drawn (tests: each row once)."""
        self.shown: list[str] = []
        """The names of the rows, top to bottom."""
        self._rows = np.zeros(n, dtype=int)
        self._brushes: dict[bool, list[Any]] = {}
        self._face: bool | None = None
        self.reset()

    def reset(self, message: str = "waiting for the sender's first face") -> None:
        """A new session: rows back to :data:`FIRST`, no values, ``message`` over the bars (until
        the first face: frames without one before it do not say "no face")."""
        self._seen = False
        self.peaks = np.zeros(len(BLENDSHAPE_NAMES))
        self.values = np.zeros(len(BLENDSHAPE_NAMES))
        """The last values received (52, ARKit order); the peaks choose the rows."""
        self._choose(force=True)
        self.bars.setOpts(width=np.zeros(SHOWN))
        for t in self.texts:
            t.setText("")
        self._set_face(False)
        self.note.setText(message)

    def _choose(self, force: bool = False) -> None:
        """Keep the rows, unless a shape not shown peaked clearly above the weakest shown one."""
        score = self.peaks + _PRIORITY
        if not force:
            shown = self._rows
            hidden = np.setdiff1d(np.arange(len(score)), shown)
            if not len(hidden) or score[hidden].max() <= score[shown].min() + HYSTERESIS:
                return
        top = np.argsort(-score, kind="stable")[:SHOWN]
        rows = ORDER[np.isin(ORDER, top)]
        if not force and np.array_equal(rows, self._rows):
            return
        self._rows = rows
        self.shown = [BLENDSHAPE_NAMES[i] for i in rows]
        self.getPlotItem().getAxis("left").setTicks([[(k, name) for k, name in enumerate(self.shown)]])
        self._brushes = {face: [pg.mkBrush(*(GROUPS[_group(nm)][1] if face else NO_FACE)) for nm in self.shown]
                         for face in (True, False)}
        self.bars.setOpts(brushes=self._brushes[bool(self._face)])

    def _set_face(self, face: bool) -> None:
        if face != self._face:
            self._face = face
            self.bars.setOpts(brushes=self._brushes[face])

    def show_observation(self, obs: Observation, numbers: bool = True) -> None:
        """Draw one frame's blendshapes (``numbers=False`` leaves the written values as they are:
        text is the dearest part to redraw); a frame without them says "no face"."""
        self.updates += 1
        if not obs.has_blendshapes:
            self._set_face(False)
            if self._seen:
                self.note.setText("no face")
            return
        self._seen = True
        self.values = np.clip(np.asarray(obs.blendshapes, dtype=float), 0.0, 1.0)
        np.maximum(self.peaks, self.values, out=self.peaks)
        self._choose()
        self._set_face(True)
        if self.note.toPlainText():
            self.note.setText("")
        shown = self.values[self._rows]
        self.bars.setOpts(width=shown)
        if numbers:
            for t, v in zip(self.texts, shown):
                text = f"{v:.2f}"
                if t.toPlainText() != text:
                    t.setText(text)

    def bar(self, name: str) -> float | None:
        """The drawn length of ``name``'s bar (None when it has no row)."""
        if name not in self.shown:
            return None
        return float(np.asarray(self.bars.opts["width"])[self.shown.index(name)])


def gives_blendshapes(source: Any) -> bool:
    """A source that sends blendshapes and no landmarks (nor a picture to find them in), or an
    extractor that makes only blendshapes of the pictures (``landmarker``, through
    :func:`~faceapp.live.au_route.signal_source`): the bars show what drives the head."""
    signals = source_signals(source)
    return "blendshapes" in signals and "landmarks" not in signals


class HumanSide(QStackedWidget):
    """The Mirror page's human side: the source's picture with its landmarks, or, for a source that
    sends blendshapes and no picture, :class:`BlendshapeBars` in its place (the picture is hidden)."""

    def __init__(self, parent: Any = None):
        super().__init__(parent)
        self.picture = CameraView()
        self.blendshapes = BlendshapeBars()
        self.addWidget(self.picture)
        self.addWidget(self.blendshapes)
        self._fit_landmarks = False

    @property
    def showing_blendshapes(self) -> bool:
        return self.currentWidget() is self.blendshapes

    def start(self, message: str) -> None:
        """A new session: the picture, empty, with ``message`` (until the source is known)."""
        self._fit_landmarks = False
        self.picture.reset()
        self.picture.set_message(message)
        self.blendshapes.reset()
        self.setCurrentWidget(self.picture)

    def opened(self, source: Any) -> None:
        """The session's source is open: a blendshape sender's bars take the picture's place."""
        self.setCurrentWidget(self.blendshapes if gives_blendshapes(source) else self.picture)

    def show_row(self, seq: int, rgb: Any, obs: Observation, numbers: bool) -> None:
        """Draw the newest row (``seq``): its picture and landmarks, or its blendshapes.  A row with
        blendshapes and no picture switches to the bars (a source whose groups came with its frames)."""
        if rgb is None and obs.has_blendshapes and not self.showing_blendshapes:
            self.setCurrentWidget(self.blendshapes)
        if self.showing_blendshapes:
            self.blendshapes.show_observation(obs, numbers=numbers)
            return
        if rgb is None and obs.success and not self._fit_landmarks:
            pts = obs.landmarks_2d
            if np.isfinite(pts).all():      # no picture (an OpenFace CSV): frame the landmarks
                lo, hi = pts.min(axis=0), pts.max(axis=0)
                self.picture.viewbox.setRange(xRange=(lo[0], hi[0]), yRange=(lo[1], hi[1]), padding=0.15)
                self.picture.set_message("")
                self._fit_landmarks = True
        self.picture.show_latest(Shown(rgb=rgb, frame_seq=seq if rgb is not None else 0, observation=obs,
                                       obs_seq=seq))
