"""The Record wizard's first two pages: head and connection (a test pose seen), and the camera check.

Both run their check on a worker through :meth:`RecordWizard.check_on_rig`, which opens the rig the
checks share; the GUI thread only shows the result.
"""
from __future__ import annotations

import threading
from typing import Any, Callable

import cv2
from PySide6.QtCore import QTimer
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFormLayout, QHBoxLayout, QLabel, QLineEdit, QPushButton,
                               QVBoxLayout, QWizardPage)

from faceapp.data.record.rigcheck import CameraCheck, PoseCheck, camera_check, test_pose_seen
from faceapp.gui.camera_view import CameraView
from faceapp.gui.camera_worker import Shown
from faceapp.gui.messages import error_text
from faceapp.gui.record_host import WizardHost, complete_changed
from faceapp.gui.record_rig import Rig, frame_pixmap, pick_extractor
from faceapp.hardware.head import Head
from faceapp.hardware.rig import default_camera



class HeadPage(QWizardPage):
    def __init__(self, wizard: WizardHost):
        super().__init__()
        self.w = wizard
        self.setTitle("Head and connection")
        self.setSubTitle("Choose the head, how it is reached and the camera; send a test pose and check it was seen.")
        self.head = QComboBox()
        for h in wizard.reg.heads:
            self.head.addItem(f"{h.label or h.name} ({h.name})", h.name)
        self.transport = QComboBox()
        self.transport.addItem("the head file's", "")
        for k in wizard.reg.transports:
            self.transport.addItem(k.name, k.name)
        self.port = QLineEdit()
        self.port.setPlaceholderText("the head file's (e.g. /dev/ttyUSB0)")
        self.camera = QLineEdit()
        self.test_button = QPushButton("Send test pose")
        self.skip = QCheckBox("skip the checks (not recommended)")
        self.status = QLabel("not tested yet")
        self.status.setWordWrap(True)
        self.neutral_img, self.pose_img = QLabel(), QLabel()
        form = QFormLayout()
        form.addRow("Head", self.head)
        form.addRow("Transport", self.transport)
        form.addRow("Port", self.port)
        form.addRow("Camera", self.camera)
        pics = QHBoxLayout()
        for title, img in (("neutral", self.neutral_img), ("test pose", self.pose_img)):
            col = QVBoxLayout()
            col.addWidget(QLabel(title))
            col.addWidget(img)
            pics.addLayout(col)
        pics.addStretch(1)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        row = QHBoxLayout()
        row.addWidget(self.test_button)
        row.addWidget(self.skip)
        row.addStretch(1)
        lay.addLayout(row)
        lay.addWidget(self.status)
        lay.addLayout(pics)
        lay.addStretch(1)
        self.result: PoseCheck | None = None
        self.head.currentIndexChanged.connect(self._head_changed)
        for sig in (self.transport.currentIndexChanged, self.port.textChanged, self.camera.textChanged):
            sig.connect(self._invalidate)
        self.skip.toggled.connect(lambda _on: complete_changed(self))
        self.test_button.clicked.connect(self.run_test)

    def select_head(self, head: Head) -> None:
        i = self.head.findData(head.name)
        if i >= 0:
            self.head.setCurrentIndex(i)
        self._head_changed()

    def current_head(self) -> Head:
        return self.w.reg.heads.get(self.head.currentData())

    def _head_changed(self, *_: Any) -> None:
        self.camera.setText(default_camera(self.current_head()))
        self._invalidate()

    def _invalidate(self, *_: Any) -> None:
        self.result = None
        self.w.close_rig()
        self.status.setText("not tested yet")
        complete_changed(self)

    def settings(self) -> tuple[Head, str | None, str | None, str]:
        return (self.current_head(), self.transport.currentData() or None, self.port.text().strip() or None,
                self.camera.text().strip() or default_camera(self.current_head()))

    def run_test(self) -> None:
        head, kind, port, spec = self.settings()
        self.status.setText("opening the rig and sending the test pose…")
        self.test_button.setEnabled(False)

        def job(*, on_progress: Callable[..., None], stop: threading.Event) -> tuple[Rig, PoseCheck]:
            return self.w.check_on_rig((head, kind, port, spec),
                                       lambda rig: test_pose_seen(rig.transport, rig.camera, head, stop=stop))

        self.w.start_job(job, self._tested, self._failed, done=lambda: self.test_button.setEnabled(True),
                         stopped=lambda: self.status.setText("stopped (Esc)"))

    def _tested(self, value: tuple[Rig, PoseCheck]) -> None:
        rig, check = value
        self.w.rig, self.result = rig, check
        self.status.setText(check.text() + ("; the head is back at neutral." if check.seen else
                                            ". Check the connection (port, transport) and that the camera films the head."))
        self.status.setStyleSheet("" if check.seen else "color: #d1242f;")
        self.neutral_img.setPixmap(frame_pixmap(check.neutral_frame.image, 240))
        self.pose_img.setPixmap(frame_pixmap(check.pose_frame.image, 240))
        complete_changed(self)

    def _failed(self, exc: BaseException) -> None:
        self.status.setText(f"test failed: {error_text(exc)}")
        self.status.setStyleSheet("color: #d1242f;")

    def isComplete(self) -> bool:  # noqa: N802 - Qt name
        return self.skip.isChecked() or (self.result is not None and self.result.seen)


class CameraPage(QWizardPage):
    def __init__(self, wizard: WizardHost):
        super().__init__()
        self.w = wizard
        self.setTitle("Camera check")
        self.setSubTitle("A face is found, the frame rate is what the camera promises, and flushing the "
                         "camera's buffer gives a fresh frame (the recorder flushes after every settle).")
        self.check_button = QPushButton("Check camera")
        self.status = QLabel("not checked yet")
        self.status.setWordWrap(True)
        self.view = CameraView()
        self.view.setMinimumSize(320, 240)
        lay = QVBoxLayout(self)
        row = QHBoxLayout()
        row.addWidget(self.check_button)
        row.addStretch(1)
        lay.addLayout(row)
        lay.addWidget(self.status)
        lay.addWidget(self.view, 1)
        self.result: CameraCheck | None = None
        self._seq = 0
        self.check_button.clicked.connect(self.run_check)

    def initializePage(self) -> None:  # noqa: N802 - Qt name
        if self.result is None and (self.w.rig is not None or self.w.head_page.skip.isChecked()):
            QTimer.singleShot(0, self.run_check)

    def run_check(self) -> None:
        head, kind, port, spec = self.w.head_page.settings()
        extractor = pick_extractor(self.w.reg, spec)
        self.status.setText("reading frames…")
        self.check_button.setEnabled(False)

        def job(*, on_progress: Callable[..., None], stop: threading.Event) -> tuple[Rig, CameraCheck]:
            def check(rig: Rig) -> CameraCheck:
                ex = self.w.reg.extractors.get(extractor).create() if extractor else None
                try:
                    return camera_check(rig.camera, ex.extract if ex else None, clock=rig.transport.clock,
                                        stop=stop, on_frame=lambda f, o: on_progress(f, o))
                finally:
                    if ex is not None:
                        ex.close()

            return self.w.check_on_rig((head, kind, port, spec), check)

        self.w.start_job(job, self._checked, self._failed, progress=self._frame,
                         done=lambda: self.check_button.setEnabled(True),
                         stopped=lambda: self.status.setText("stopped (Esc)"))

    def _frame(self, args: tuple) -> None:
        frame, obs = args
        self._seq += 1
        self.view.show_latest(Shown(frame=frame, rgb=cv2.cvtColor(frame.image, cv2.COLOR_BGR2RGB),
                                    frame_seq=self._seq, observation=obs, obs_seq=self._seq if obs else 0))

    def _checked(self, value: tuple[Rig, CameraCheck]) -> None:
        rig, check = value
        self.w.rig, self.result = rig, check
        self.w.sample_frame = check.frame.image if check.frame is not None else None
        self.w.camera_fps = check.fps_measured or check.fps_declared
        if check.frame is not None:
            self._frame((check.frame, check.observation))
        ok = check.face_found
        self.status.setText("\n".join(("✔ " if ok else "✘ ") + line if i == 1 else "• " + line
                                      for i, line in enumerate(check.lines())))
        self.status.setStyleSheet("" if ok else "color: #d1242f;")
        complete_changed(self)
        # a check that ends after the operator went on (with the checks skipped, Next does not wait
        # for it): the protocol page's estimate now has the measured frame rate and frame size
        self.w.protocol_page.update_estimate()

    def _failed(self, exc: BaseException) -> None:
        self.status.setText(f"camera check failed: {error_text(exc)}")
        self.status.setStyleSheet("color: #d1242f;")

    def isComplete(self) -> bool:  # noqa: N802
        return self.w.head_page.skip.isChecked() or (self.result is not None and self.result.face_found)
