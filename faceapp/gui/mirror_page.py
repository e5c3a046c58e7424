"""The Mirror page: a human face drives the robot head, live.

A thin view over :mod:`faceapp.live.mirror_job` (what ``faceapp mirror`` runs):

- choose a model file, a human source (webcam, video, image folder, OpenFace CSV, sim-person, a
  network sender), the head (default: the model's own) and a folder to record the session into;
- the loop's settings (alignment, smoothing, neck, calibration...) are a form made from
  :data:`~faceapp.live.mirror_settings.MIRROR_PARAMS`, the declarations the command line uses;
- *Start* runs the session on a worker (:mod:`faceapp.gui.mirror_run`, on the real clock); the
  first frames calibrate the human's neutral face, *Calibrate neutral* takes it again;
  *Stop* (or Esc) ends it and the loop eases the head to neutral;
- the human's picture with landmarks beside the robot's (for the simulated head, its rendered face,
  filmed by a ``sim`` camera on the session's own transport), a bar per actuator for the commanded
  values, and each stage's latency, refreshed by a display timer from the newest row;
- a network sender of ARKit blendshapes (Live Link Face...) has no picture: its blendshapes are
  bars in the picture's place (:mod:`faceapp.gui.blendshape_view`), its packets counted beside.

Every command goes through the session's transport and so its safety stage; errors (a bad model
file, a missing video) are shown as messages.
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (QGridLayout, QHBoxLayout, QLabel, QPushButton, QScrollArea, QSizePolicy,
                               QVBoxLayout, QWidget)

from faceapp.gui.blendshape_view import HumanSide
from faceapp.gui.camera_view import CameraView
from faceapp.gui.camera_worker import CameraRequest, CameraWorker
from faceapp.gui.messages import error_text
from faceapp.gui.mirror_form import MirrorForm
from faceapp.gui.mirror_run import (LiveState, MirrorRequest, alignment_text, counts_packets, mirror_job,
                                    model_head, summary_text)
from faceapp.gui.mirror_screenshot import prepare
from faceapp.gui.mirror_views import BARS_LEGEND, BARS_TIP, ActuatorBars, LatencyPanel, PacketPanel
from faceapp.gui.worker import Worker
from faceapp.hardware.rig import open_camera
from faceapp.plugins import Registries
from faceapp.util.errors import UserError

DISPLAY_MS = 16
"""The display timer looks for a new row about once a screen refresh (60 Hz) and draws only when
there is one, so a 30 fps source is drawn frame by frame (a 33 ms timer beat against a 30 fps
source and skipped frames) and nothing is drawn twice."""
NUMBERS_S = 0.1
"""The numbers (latencies, values beside the bars) are rewritten at most this often: readable, and
text is the dearest thing to redraw."""
ROBOT_CAMERA = "sim:noise=0,flicker=0,fps=15"
"""How the robot view films the simulated head (no sensor noise: it shows the face, not a camera)."""
SETTLE_VIEW_S = 3.0
"""Seconds the robot view stays live after a session: the head is seen settling (its ease: 1.6 s)."""
STATE_TEXT = {"mirroring": "mirroring", "holding": "face lost: holding the last command",
              "neutral": "no face: the head is at neutral"}


class MirrorPage(QWidget):
    message = Signal(str, str)
    """(level, text) for the window's messages panel."""
    session_finished = Signal(object)
    """A session ended; argument: its summary (None after an error)."""

    def __init__(self, reg: Registries, window: Any = None, parent: QWidget | None = None):
        super().__init__(parent)
        self.reg = reg
        self.window = window
        self.worker: Worker | None = None
        self.live: LiveState | None = None
        self.robot: CameraWorker | None = None
        self.summary: dict[str, Any] | None = None
        self.error = ""
        self._seq = 0
        self._mirrored = 0
        self._active = False
        self._last_numbers = 0.0

        self.form = MirrorForm(reg)
        self.form.model_changed.connect(lambda head, learned: None if self.running else
                                        self.bars.set_head(head, learned))

        self.start_button = QPushButton("Start")
        self.start_button.setObjectName("mirror_start")
        self.stop_button = QPushButton("Stop (Esc)")
        self.stop_button.setToolTip("end the session; the head eases to neutral")
        self.calibrate_button = QPushButton("Calibrate neutral")
        self.calibrate_button.setToolTip("the next frames with a face become the human's neutral face (look "
                                         "neutral); Start calibrates first too, unless a neutral file is given")
        self.start_button.clicked.connect(self.start)
        self.stop_button.clicked.connect(self.stop)
        self.calibrate_button.clicked.connect(self.calibrate)
        buttons = QHBoxLayout()
        for b in (self.start_button, self.stop_button, self.calibrate_button):
            buttons.addWidget(b)
        self.status = QLabel("Choose a model and a human source, then Start.")
        self.status.setObjectName("mirror_status")
        self.status.setWordWrap(True)
        self.status.setStyleSheet("font-weight: bold;")
        self.error_label = QLabel("")
        self.error_label.setObjectName("mirror_error")
        self.error_label.setWordWrap(True)
        self.error_label.setStyleSheet("color: #d1242f;")
        self.error_label.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)

        left = QWidget()
        lay = QVBoxLayout(left)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addWidget(self.form.session_box([buttons]))
        lay.addWidget(self.status)
        lay.addWidget(self.error_label)
        lay.addWidget(self.form.settings_box)
        lay.addStretch(1)
        scroll = QScrollArea()
        scroll.setWidget(left)
        scroll.setWidgetResizable(True)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        scroll.setFixedWidth(380)

        # -- live views ---------------------------------------------------------------------------
        self.human = HumanSide()        # the picture, or a blendshape sender's bars in its place
        self.human_view = self.human.picture
        self.human_view.set_message("the human's face appears here")
        self.robot_view = CameraView()
        self.robot_view.set_message("the robot's face appears here")
        for v in (self.human_view, self.robot_view):
            v.setMinimumSize(240, 180)
            v.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.human_title = QLabel("<b>Human</b>")
        self.robot_title = QLabel("<b>Robot</b>")
        for title in (self.human_title, self.robot_title):
            # A long source path must not widen the window past the screen (issue 24, finding 3):
            # the title wraps at spaces, is cut where a path has none, and says it all in its tooltip.
            title.setWordWrap(True)
            title.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.bars = ActuatorBars()
        self.bars.setMinimumHeight(250)   # 14 readable rows and the axis; the pictures get the rest
        self.bars.setMaximumHeight(270)
        self.bars.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Minimum)
        self.latency = LatencyPanel()
        self.packets = PacketPanel()     # shown for a network sender
        self.packets.hide()
        grid = QGridLayout()
        grid.setContentsMargins(0, 0, 0, 0)
        grid.addWidget(self.human_title, 0, 0)
        grid.addWidget(self.robot_title, 0, 1)
        grid.addWidget(self.human, 1, 0)
        grid.addWidget(self.robot_view, 1, 1)
        bars_box = QVBoxLayout()
        legend = QLabel(BARS_LEGEND)
        legend.setWordWrap(True)
        legend.setToolTip(BARS_TIP)
        self.bars.setToolTip(BARS_TIP)
        bars_box.addWidget(legend)
        bars_box.addWidget(self.bars, 1)
        bottom = QHBoxLayout()
        bottom.addLayout(bars_box, 1)
        bottom.addWidget(self.latency, 0, Qt.AlignmentFlag.AlignTop)
        bottom.addWidget(self.packets, 0, Qt.AlignmentFlag.AlignTop)
        grid.addLayout(bottom, 2, 0, 1, 2)
        grid.setRowStretch(1, 1)
        grid.setRowStretch(2, 0)
        outer = QHBoxLayout(self)
        outer.setContentsMargins(2, 2, 2, 2)
        outer.addWidget(scroll)
        outer.addLayout(grid, 1)

        self.timer = QTimer(self)
        self.timer.setInterval(DISPLAY_MS)
        self.timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.timer.timeout.connect(self._tick)
        head = getattr(getattr(window, "session", None), "head", None)
        if head is not None:
            self.bars.set_head(head, head.learned_names)
        self._update_buttons()

    # -- running ------------------------------------------------------------------------------------
    @property
    def running(self) -> bool:
        """A session was started and its worker's ``finished`` has not been handled yet."""
        return self._active

    def start(self) -> Worker | None:
        """Open and run a session; None when the choices are refused (the message says why)."""
        if self.running:
            return None
        self._set_error("")
        try:
            request = self.form.request()
        except UserError as exc:
            self._fail(exc)
            return None
        self.summary = None
        self._seq = self._mirrored = 0
        self.latency.clear()
        self.human.start("opening…")
        self.packets.hide()
        _set_title(self.human_title, f"<b>Human</b>: {request.camera}")
        self.live = LiveState()
        self.worker = Worker(mirror_job, request, self.live, self.reg, self._release_port(request), parent=self)
        self.worker.yielded.connect(self._opened)
        self.worker.errored.connect(self._fail)
        self.worker.finished.connect(self._finished)
        self.status.setText("opening the model, the head and the human source "
                            "(the first session takes a few seconds)…")
        self._active = True
        self.worker.start("faceapp-mirror")
        self.timer.start()
        self._update_buttons()
        return self.worker

    def _release_port(self, request: MirrorRequest) -> Callable[[], None] | None:
        """A hardware head's port may be held by the Control page: the window lets go of it (as
        for a recording) and returns how to wait until it is free."""
        release = getattr(getattr(self.window, "pages", None), "release_head", None)
        if not callable(release):
            return None
        try:
            head = self.reg.heads.get(request.head) if request.head else model_head(request.model, self.reg)[0]
        except (UserError, KeyError, TypeError, ValueError):
            return None      # the session itself says what is wrong with the model file
        return None if head.transport_kind == "sim" else release(head)

    def stop(self) -> None:
        """End the session; the loop eases the head to neutral before the worker ends."""
        if self.running:
            self.worker.quit()
            self.status.setText("stopping: the head eases to neutral…")
            self.stop_button.setEnabled(False)

    def calibrate(self) -> None:
        if self.running and self.live is not None:
            self.live.recalibrate.set()
            self.status.setText("calibrating: look neutral…")

    def escape(self) -> bool:
        """Esc: stop a running session (True if there was one)."""
        if self.running:
            self.stop()
            return True
        return False

    def _opened(self, args: Any) -> None:
        session = self.live.session if self.live is not None else None
        if session is None:
            return
        loop = session.loop
        self.human.opened(loop.signals_from)          # the landmarker: its blendshapes, as a sender's
        self.packets.setVisible(counts_packets(loop.feed.source))
        learned = list(loop.model.actuators) + [n.actuator for n in loop.neck]
        self.bars.set_head(loop.head, learned)
        d = session.describe
        _set_title(self.human_title, f"<b>Human</b>: {d.get('source', d.get('camera'))}"
                   + (f", extractor {d['extractor']}" if d.get("extractor") else ""))
        _set_title(self.robot_title, f"<b>Robot</b>: {loop.head.name}, transport {d.get('transport')}")
        if self.robot is not None:
            self.robot.stop()
        self.robot = None
        if loop.head.transport_kind == "sim":
            head, transport, reg = loop.head, loop.transport, self.reg
            self.robot = CameraWorker(reg, parent=self)
            self.robot.failed.connect(lambda text: self.message.emit("warning", f"robot view: {text}"))
            self.robot.start(CameraRequest(opener=lambda: open_camera(ROBOT_CAMERA, head=head, transport=transport,
                                                                      reg=reg),
                                           describe="the simulated head", extractor="sim"))
        else:
            self.robot_view.reset()
            self.robot_view.set_message(f"{loop.head.name}: no picture of the robot here (see the bars)")
        self.message.emit("info", f"mirror: {d.get('model')} → {loop.head.name}, human {d.get('camera')}, "
                                  f"{alignment_text(loop)}, smoothing {loop.settings.smoothing}")

    def _tick(self) -> None:
        if self.robot is not None:
            self.robot_view.show_latest(self.robot.latest())
        if self.live is None:
            return
        now = time.monotonic()
        numbers = now - self._last_numbers >= NUMBERS_S
        snap = self.live.snapshot(figures=numbers)
        if snap.seq == self._seq or snap.row is None:
            return
        self._seq = snap.seq
        row = snap.row
        self.human.show_row(snap.seq, snap.rgb, row.human, numbers)
        self.bars.show_command(row.command, row.truth, numbers=numbers)
        session = self.live.session
        if numbers:
            self._last_numbers = now
            self.latency.show_times(row.times, snap.medians, snap.fps, snap.rows, snap.dropped,
                                    snap.behind, snap.skipped)
            if snap.packets is not None:
                self.packets.show_counts(snap.packets, snap.silent, self.running)
        if row.state == "calibrating":
            k = session.loop.settings.calibrate_frames if session is not None else "?"
            self.status.setText(f"calibrating the neutral face: {snap.calibrated} of {k} frames (look neutral)")
        else:
            text = STATE_TEXT.get(row.state, row.state)
            if row.state == "mirroring" and session is not None:
                st = session.loop.settings
                text += f" ({alignment_text(session.loop)}, smoothing {st.smoothing})"
            self.status.setText(text)
            self._mirrored += row.state == "mirroring"

    def _fail(self, exc: BaseException) -> None:
        text = error_text(exc)
        self._set_error(text)
        self.message.emit("error", f"mirror: {text}")

    def _set_error(self, text: str) -> None:
        self.error = text
        self.error_label.setText(text)

    def _finished(self) -> None:
        w = self.worker
        self._active = False
        self._last_numbers, self._seq = 0.0, -1    # draw the last row again, numbers and all
        self._tick()
        self.timer.stop()
        summary = w.result if w is not None and isinstance(w.result, dict) else None
        self.summary = summary
        if summary is None:
            text = "the session did not start" if self.live is None or self.live.session is None \
                else "the session stopped with an error"
            self.status.setText(text)
            if self._seq <= 0:
                self.human_view.set_message(text)
        else:
            self.status.setText(summary_text(summary))
            self.message.emit("info", "mirror: " + summary_text(summary).replace("<br>", "; "))
            if summary.get("eased_to_neutral") and self.bars.head is not None:
                # the loop's last command was neutral: the bars say so, not the last mirrored frame
                self.bars.show_command(np.asarray(self.bars.head.neutral, dtype=float))
        if self.robot is not None:   # show the head settling at neutral, then let the renderer go
            robot, until = self.robot, time.monotonic() + SETTLE_VIEW_S
            QTimer.singleShot(0, self, lambda: self._release_robot(robot, until))
        self._update_buttons()
        self.session_finished.emit(summary)

    def _release_robot(self, robot: CameraWorker, until: float) -> None:
        if robot is self.robot and not self.running:
            self.robot_view.show_latest(robot.latest())
            if time.monotonic() < until:
                QTimer.singleShot(50, self, lambda: self._release_robot(robot, until))
            else:
                robot.stop()

    def _update_buttons(self) -> None:
        running = self.running
        self.start_button.setEnabled(not running)
        self.stop_button.setEnabled(running)
        self.calibrate_button.setEnabled(running)
        self.form.set_enabled(not running)

    # -- window hooks -------------------------------------------------------------------------------
    def open_options(self, dataset: str | None = None, model: str | None = None) -> None:
        if model:
            self.form.set_model(model)

    def prepare_screenshot(self, done: Callable[[], None]) -> None:
        """Mirror a simulated person until the robot shows its expression, then ``done``
        (see :mod:`faceapp.gui.mirror_screenshot`)."""
        prepare(self, done)

    @property
    def mirrored_frames(self) -> int:
        """Rows drawn in the "mirroring" state since Start."""
        return self._mirrored

    def shutdown(self) -> None:
        self.timer.stop()
        if self.worker is not None:
            self.worker.quit()
            self.worker.wait(10.0)
        if self.robot is not None:
            self.robot.stop()
            self.robot = None

    def offer_model(self, path: str) -> bool:
        """A model was just trained (on the Train page): take it unless a mirror runs (True if taken)."""
        if self.running:
            self.message.emit("info", f"model {path} trained; the Mirror page keeps its model while it runs")
            return False
        self.form.set_model(str(path))
        self.message.emit("info", f"the Mirror page will use the model just trained: {path}")
        return True


def make_page(window: Any) -> MirrorPage:
    page = MirrorPage(window.reg, window)
    note = getattr(window, "note", None)
    if callable(note):
        page.message.connect(note)
    return page


def _set_title(label: QLabel, text: str) -> None:
    """A view's title, and the same in its tooltip (the label may be cut where a path has no space)."""
    label.setText(text)
    label.setToolTip(text)
