"""The camera view with its controls: source, extractor, overlay toggles and live figures.

A display timer on the GUI thread picks up the newest frame and features from the
:class:`~faceapp.gui.camera_worker.CameraWorker` and draws them; the worker threads never touch a
widget.  The figures under the picture say whether the view is live: frames shown per second,
frames the camera delivered per second, and the extractor's time per frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QHBoxLayout, QLabel, QLineEdit,
                               QPushButton, QSizePolicy, QSpinBox, QStackedWidget, QVBoxLayout, QWidget)

from faceapp.hardware.camera import MAX_WEBCAM_INDEX, FrameSource, webcam_index
from faceapp.hardware.head import Head
from faceapp.hardware.rig import open_camera
from faceapp.hardware.transport import Transport
from faceapp.gui.camera_view import OVERLAY_LABELS, OVERLAYS, CameraView
from faceapp.gui.camera_worker import CameraRequest, CameraWorker
from faceapp.gui.session import Session

SOURCES = (("sim", "Simulated camera"), ("webcam", "Webcam"), ("video", "Video file"), ("folder", "Image folder"))
NO_EXTRACTOR = "none"
DISPLAY_INTERVAL_MS = 10
FOLDER_FPS = 5.0
"""An image folder plays at this rate, looping, so each picture can be seen (30 fps flashed by)."""


@dataclass(frozen=True)
class CameraChoice:
    """The operator's camera choice, as remembered in the settings."""

    source: str = "sim"
    index: int = 0
    path: str = ""
    extractor: str = ""

    @classmethod
    def from_spec(cls, spec: str, extractor: str = "") -> "CameraChoice":
        """A ``--camera`` spec: ``sim`` (or ``sim:options``), a webcam index, a folder, a video."""
        spec = str(spec).strip()
        if spec == "sim" or spec.startswith("sim:"):
            return cls("sim", 0, "" if spec == "sim" else spec, extractor)
        index = webcam_index(spec)  # None if not a number; UserError above the largest index
        if index is not None:
            return cls("webcam", index, "", extractor)
        return cls("folder" if Path(spec).is_dir() else "video", 0, spec, extractor)

    def spec(self) -> str:
        if self.source == "sim":
            return self.path if self.path.startswith("sim") else "sim"
        if self.source == "webcam":
            return str(self.index)
        return self.path


class CameraPanel(QWidget):
    """Source and extractor pickers, the view, overlay toggles and the fps readout."""

    frame_with_landmarks_shown = Signal()
    """Emitted once per start, when the first frame with a face has been drawn (its 68 landmarks, or
    its box alone for an extractor that gives no landmarks)."""

    def __init__(self, session: Session, parent: QWidget | None = None):
        super().__init__(parent)
        self.session = session
        self.reg = session.reg
        self.worker = CameraWorker(self.reg, parent=self)
        self.worker.opened.connect(lambda d: self._note("info", f"camera open: {d}"))
        self.worker.failed.connect(self._on_failed)
        self.worker.ended.connect(self._on_ended)
        self.worker.extractor_failed.connect(lambda m: self._note("error", m))
        self._announced = False
        self._sim_spec = ""  # "sim:options" given on the command line, kept for the sim source

        self.source = QComboBox()
        for key, text in SOURCES:
            self.source.addItem(text, key)
        if "sim" not in self.reg.frame_sources:
            self.source.model().item(0).setEnabled(False)
            self.source.setItemData(0, "no 'sim' camera kind is registered", Qt.ItemDataRole.ToolTipRole)
        self.index = QSpinBox()
        self.index.setRange(0, MAX_WEBCAM_INDEX)
        self.index.setPrefix("index ")
        self.path = QLineEdit()
        self.path.setPlaceholderText("path…")
        self.browse = QPushButton("Browse…")
        self.browse.clicked.connect(self._browse)
        path_box = QWidget()
        pl = QHBoxLayout(path_box)
        pl.setContentsMargins(0, 0, 0, 0)
        pl.addWidget(self.path, 1)
        pl.addWidget(self.browse)
        self.detail = QStackedWidget()
        self.detail.addWidget(QWidget())
        self.detail.addWidget(self.index)
        self.detail.addWidget(path_box)
        self.source.currentIndexChanged.connect(self._source_changed)
        self.index.editingFinished.connect(self._choice_changed)
        self.path.returnPressed.connect(self._choice_changed)

        self.extractor = QComboBox()
        self.extractor.addItem(NO_EXTRACTOR)
        self.extractor.setToolTip("Feature extractor run on every frame it can keep up with")
        for kind in self.reg.extractors:
            self.extractor.addItem(kind.name)
            i = self.extractor.count() - 1
            missing = _available(kind)
            tip = kind.description + (f" — unavailable: {missing}" if missing else "")
            self.extractor.setItemData(i, tip, Qt.ItemDataRole.ToolTipRole)
            if missing:
                self.extractor.model().item(i).setEnabled(False)
        self.extractor.currentTextChanged.connect(self._extractor_changed)
        self.start_button = QPushButton("Start")
        self.start_button.setToolTip("(Re)open the camera with these settings")
        self.start_button.clicked.connect(lambda: self.start())
        self.stop_button = QPushButton("Stop")
        self.stop_button.clicked.connect(self.stop)

        # Files and folders: hold the picture and step through it frame by frame.
        self.pause_button = QPushButton("Pause")
        self.pause_button.setCheckable(True)
        self.pause_button.setToolTip("Hold the picture of a video file or image folder")
        self.pause_button.toggled.connect(self._pause_toggled)
        self.back_button = QPushButton("◀")
        self.back_button.setToolTip("Previous frame (pauses)")
        self.back_button.clicked.connect(lambda: self.step(-1))
        self.next_button = QPushButton("▶")
        self.next_button.setToolTip("Next frame (pauses)")
        self.next_button.clicked.connect(lambda: self.step(1))
        for b in (self.back_button, self.next_button):
            b.setFixedWidth(b.fontMetrics().horizontalAdvance("◀") + 24)

        # Two lines, so the row fits the Control page beside its docks on a 1280-pixel screen:
        # what is filmed (the path field takes the room left and shrinks), then how it runs.
        top = QHBoxLayout()
        top.addWidget(QLabel("Camera"))
        top.addWidget(self.source)
        top.addWidget(self.detail, 1)
        top.addStretch(0)                       # the room, when no path field takes it
        controls = QHBoxLayout()
        for b in (self.start_button, self.stop_button, self.pause_button, self.back_button, self.next_button):
            controls.addWidget(b)
        controls.addStretch(1)
        controls.addWidget(QLabel("Extractor"))
        controls.addWidget(self.extractor)

        self.view = CameraView()
        self.toggles: dict[str, QCheckBox] = {}
        bottom = QHBoxLayout()
        bottom.addWidget(QLabel("Show"))
        for name in OVERLAYS:
            cb = QCheckBox(OVERLAY_LABELS[name])
            cb.setChecked(True)
            cb.toggled.connect(lambda on, name=name: self.view.set_overlay(name, on))
            self.toggles[name] = cb
            bottom.addWidget(cb)
        self.figures = QLabel("camera stopped")
        self.figures.setAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        # The live figures have a line of their own, as wide as the panel; they never widen the window.
        self.figures.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        bottom.addStretch(1)

        layout = QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)
        layout.addLayout(top)
        layout.addLayout(controls)
        layout.addWidget(self.view, 1)
        layout.addLayout(bottom)
        layout.addWidget(self.figures)

        self.display_timer = QTimer(self)
        self.display_timer.setTimerType(Qt.TimerType.PreciseTimer)
        self.display_timer.setInterval(DISPLAY_INTERVAL_MS)
        self.display_timer.timeout.connect(self._display)
        self.display_timer.start()
        self.figures_timer = QTimer(self)
        self.figures_timer.setInterval(500)
        self.figures_timer.timeout.connect(self._update_figures)
        self.figures_timer.start()
        self._source_changed()

    # -- choice --------------------------------------------------------------------------------
    def choice(self) -> CameraChoice:
        extractor = self.extractor.currentText()
        source = self.source.currentData()
        path = self._sim_spec if source == "sim" else self.path.text().strip()
        return CameraChoice(source, self.index.value(), path, "" if extractor == NO_EXTRACTOR else extractor)

    def set_choice(self, choice: CameraChoice) -> None:
        i = self.source.findData(choice.source)
        if i >= 0 and self.source.model().item(i).isEnabled():
            self.source.setCurrentIndex(i)
        elif self.source.currentIndex() == 0 and not self.source.model().item(0).isEnabled():
            self.source.setCurrentIndex(1)
        self.index.setValue(choice.index)
        self.path.setText("" if choice.source == "sim" else choice.path)
        self._sim_spec = choice.path if choice.source == "sim" else ""
        self.set_extractor_choice(choice.extractor)
        if choice.source != "sim" and self.extractor.currentText() in ("sim", NO_EXTRACTOR) \
                and choice.extractor != NO_EXTRACTOR:
            # The sim extractor reads the simulator's ground truth: a video, folder or webcam needs
            # one that sees pixels.
            self.set_extractor_choice(self.default_extractor())

    def set_extractor_choice(self, name: str) -> None:
        """Select extractor ``name`` in the picker (if registered and available)."""
        j = self.extractor.findText(name or NO_EXTRACTOR)
        if j >= 0 and self.extractor.model().item(j).isEnabled():
            self.extractor.setCurrentIndex(j)

    def default_extractor(self) -> str:
        """``sim`` for the simulated camera (ground truth, instant), else the first available."""
        names = [self.extractor.itemText(i) for i in range(1, self.extractor.count())
                 if self.extractor.model().item(i).isEnabled()]
        if self.choice().source == "sim" and "sim" in names:
            return "sim"
        for preferred in ("dlib68", "sim"):
            if preferred in names:
                return preferred
        return names[0] if names else ""

    # -- running -------------------------------------------------------------------------------
    def start(self, opener=None, describe: str | None = None) -> None:
        """Open the chosen camera (or ``opener()``, a callable returning a FrameSource)."""
        choice = self.choice()
        if opener is None:
            spec = choice.spec()
            if not spec:
                self.worker.stop()                  # no old camera left running under the new label
                self._on_failed("pick a video file or an image folder first")
                return
            head: Head = self.session.head
            transport: Transport | None = self.session.link.transport

            # what the path is, not the picker: "Image folder" chosen while a video's path is still
            # in the field must not hand a video the folder's options
            options = {"fps": FOLDER_FPS, "loop": True} if choice.source != "sim" and Path(spec).is_dir() else {}

            def opener(spec=spec, head=head, transport=transport, options=options) -> FrameSource:
                return open_camera(spec, head=head, transport=transport, reg=self.reg, **options)

            describe = describe or spec
        self.view.reset()
        self.view.set_message("opening the camera…")
        self._announced = False
        self.pause_button.blockSignals(True)
        self.pause_button.setChecked(False)
        self.pause_button.setText("Pause")
        self.pause_button.blockSignals(False)
        self.worker.start(CameraRequest(opener, describe or "camera", choice.extractor or None))

    def stop(self) -> None:
        self.worker.stop()
        self.view.set_message("camera stopped")
        self.figures.setText("camera stopped")

    def films_session_head(self) -> bool:
        """True when the picture depends on the head and transport (the simulated camera)."""
        return self.choice().source == "sim"

    def shutdown(self) -> None:
        self.display_timer.stop()
        self.figures_timer.stop()
        self.worker.stop()

    # -- internals -----------------------------------------------------------------------------
    def _display(self) -> None:
        # a face drawn: its landmarks, or only its box for an extractor without 68 points (landmarker)
        if self.view.show_latest(self.worker.latest()) and not self._announced \
                and (self.view.landmark_frames_shown > 0 or self.view.overlay.shows("box")):
            self._announced = True
            self.frame_with_landmarks_shown.emit()

    def _update_figures(self) -> None:
        if not self.worker.running:
            # No old numbers once the camera stopped: they would read as a live view.
            if self.figures.text() != "camera stopped":
                self.figures.setText("camera stopped")
            return
        st = self.worker.stats()
        # (priority, text) in display order; what does not fit goes, least important first
        parts: list[tuple[int, str]] = []
        if self.worker.paused:
            parts.append((0, "paused"))
        meta = getattr(self.worker.latest().frame, "meta", None) or {}
        shorter: dict[str, str] = {}
        if "position" in meta and meta.get("count"):
            where = f"frame {int(meta['position']) + 1}/{int(meta['count'])}"
            if meta.get("file"):
                shorter[f"{where} {meta['file']}"] = where      # the path field names the folder
            parts.append((1, f"{where} {meta['file']}" if meta.get("file") else where))
        parts += [(5, f"view {self.view.display_fps():.1f} fps"), (4, f"camera {st.camera_fps:.1f} fps")]
        name = self.worker.extractor_name
        if name:
            ms = "–" if math.isnan(st.extractor_ms) else f"{st.extractor_ms:.1f}"
            obs = self.view.last_observation
            parts.append((3, f"{name} {ms} ms/frame"))
            parts.append((2, "face found" if obs is not None and obs.success else "no face"))
        self._show_figures(parts, shorter)

    def _show_figures(self, parts: list[tuple[int, str]], shorter: dict[str, str] | None = None) -> None:
        """The figures that fit the label: first a part's ``shorter`` form (a frame's file name
        goes), then the least important parts (the view's rate, then the camera's) instead of
        letting Qt clip the line's start; all of them in the tooltip."""
        full = " · ".join(text for _, text in parts)
        room = self.figures.width() - 4
        metrics = self.figures.fontMetrics()
        shown = list(parts)
        short = dict(shorter or {})
        while len(shown) > 1 and metrics.horizontalAdvance(" · ".join(t for _, t in shown)) > room:
            long = next((i for i, (_, t) in enumerate(shown) if t in short), None)
            if long is not None:
                priority, text = shown[long]
                shown[long] = (priority, short.pop(text))
            else:
                shown.remove(max(shown, key=lambda pt: pt[0]))
        self.figures.setText(" · ".join(t for _, t in shown))
        self.figures.setToolTip(full)

    def step(self, delta: int) -> None:
        """Show the frame ``delta`` frames away from the one shown (a file or folder; pauses)."""
        if not self.pause_button.isChecked():
            self.pause_button.setChecked(True)
        self.worker.step(delta)

    def _pause_toggled(self, on: bool) -> None:
        self.pause_button.setText("Play" if on else "Pause")
        self.worker.pause(on)

    def _source_changed(self, *_args) -> None:
        key = self.source.currentData()
        page = {"webcam": 1, "video": 2, "folder": 2}.get(key, 0)
        self.detail.setCurrentIndex(page)
        self.detail.setVisible(page != 0)
        for b in (self.pause_button, self.back_button, self.next_button):
            b.setVisible(key in ("video", "folder"))
        # Only as wide as the current detail needs (a webcam index), or the room left (a path):
        # a fixed width here widened the window past a 1280-pixel screen.
        self.detail.setMaximumWidth(self.index.sizeHint().width() if page == 1 else 16777215)
        if key != "sim" and self.extractor.currentText() == "sim":
            # The sim extractor reads the simulator's ground truth; other cameras have none.
            self.set_extractor_choice(self.default_extractor())
        self.path.setPlaceholderText("image folder…" if key == "folder" else "video file…")
        self._choice_changed()

    def _choice_changed(self, *_args) -> None:
        """A new camera choice takes effect: a running camera is reopened with it; a stopped one
        shows no old picture under the new label."""
        if not hasattr(self, "view"):
            return                              # still building the panel
        label = self.source.currentText().lower()
        if self.worker.running and self.choice().spec():
            self.start()
            return
        # a file or folder not named yet is no error: the operator is about to name it
        self.worker.stop()
        self.view.reset(seen=self.worker.latest())
        self.view.set_message(f"{label}: press Start" if self.choice().spec() else
                              f"{label}: type its path or Browse…, then Start")

    def _extractor_changed(self, text: str) -> None:
        if self.worker.running:
            self.worker.set_extractor(None if text == NO_EXTRACTOR else text)

    def _browse(self) -> None:
        if self.source.currentData() == "folder":
            path = QFileDialog.getExistingDirectory(self, "Image folder", self.path.text())
        else:
            path, _ = QFileDialog.getOpenFileName(self, "Video file", self.path.text(),
                                                  "Videos (*.mp4 *.avi *.mov *.mkv *.webm);;All files (*)")
        if path:
            self.path.setText(str(Path(path)))

    def _on_failed(self, message: str) -> None:
        self.view.set_message("camera error — see Messages")
        self._note("error", message)

    def _on_ended(self, message: str) -> None:
        self.view.set_message("end of the frames")
        self._note("info", message)

    def _note(self, level: str, text: str) -> None:
        self.session.note(level, text)


def _available(kind) -> str | None:
    try:
        return kind.available()
    except Exception as exc:  # noqa: BLE001 - a broken check means unavailable, with the reason
        return f"{type(exc).__name__}: {exc}"
