"""The Record wizard's output-folder page: :func:`faceapp.data.record.preflight.plan_recording` decides.

A folder in use is refused, an unfinished recording is offered for resuming, a complete one is told so.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from PySide6.QtWidgets import (QCheckBox, QFileDialog, QHBoxLayout, QLabel, QLineEdit, QPushButton, QVBoxLayout,
                               QWizardPage)

from faceapp.data.dataset import META_FILE, read_meta
from faceapp.data.record import RecordRequest, plan_recording
from faceapp.gui.record_host import WizardHost, complete_changed
from faceapp.util.errors import UserError
from faceapp.util.progress import frames_text


class OutputPage(QWizardPage):
    def __init__(self, wizard: WizardHost):
        super().__init__()
        self.w = wizard
        self.setTitle("Output folder")
        self.setSubTitle("A new (or empty) folder for the dataset. An unfinished recording can be resumed; "
                         "nothing is ever overwritten.")
        self.path = QLineEdit()
        self.path.setPlaceholderText("folder for the new dataset")
        browse = QPushButton("Browse…")
        self.resume = QCheckBox("resume the unfinished recording in this folder")
        self.resume.setVisible(False)
        self.status = QLabel()
        self.status.setWordWrap(True)
        row = QHBoxLayout()
        row.addWidget(self.path, 1)
        row.addWidget(browse)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addWidget(self.resume)
        lay.addWidget(self.status)
        lay.addStretch(1)
        self.plan = None
        browse.clicked.connect(self._browse)
        self.path.textChanged.connect(self.check)
        self.resume.toggled.connect(self.check)

    def _browse(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Dataset folder", self.path.text())
        if folder:
            self.path.setText(folder)

    def initializePage(self) -> None:  # noqa: N802
        self.check()

    def request(self, resume: bool | None = None) -> RecordRequest:
        head, kind, port, spec = self.w.head_page.settings()
        resume = self.resume.isChecked() if resume is None else resume
        return RecordRequest(out=Path(self.path.text().strip()).expanduser(), resume=resume, head=head,
                             params={} if resume else self.w.protocol_page.values(), camera=spec,
                             port=port, transport=kind)

    def check(self, *_: Any) -> None:
        self.plan = None
        text = self.path.text().strip()
        if not text:
            self.status.setText("choose a folder")
            self.resume.setVisible(False)
            complete_changed(self)
            return
        out = Path(text).expanduser()
        status = recording_status(out) if (out / META_FILE).is_file() else None
        unfinished = status not in ("complete", None)
        if status == "complete":
            self._refuse(f"{out} holds a complete recording ({frames_text(recorded_rows(out))}); nothing to record "
                         "there. Open it in Train, or choose a new folder to record another.")
            return
        if status is None and (out / META_FILE).is_file():
            self._refuse(f"{out} holds a dataset whose {META_FILE} cannot be read, so it can be neither resumed "
                         f"nor recorded into: {meta_error(out)}\nChoose a new folder.")
            return
        self.resume.setVisible(unfinished)
        if not unfinished and self.resume.isChecked():
            self.resume.setChecked(False)
        try:
            self.plan = plan_recording(self.request(), reg=self.w.reg)
        except (UserError, OSError) as exc:
            msg = str(exc)
            if unfinished and not self.resume.isChecked():
                msg += "\nIt holds an unfinished recording: tick “resume” to continue it."
            self.status.setText(msg)
            self.status.setStyleSheet("color: #d1242f;")
        else:
            if self.plan.resume:
                counts = (self.plan.meta or {}).get("counts", {})
                self.status.setText(f"resuming: {counts.get('rows', 0):,} of {counts.get('planned_rows', '?'):,} "
                                    f"rows recorded; the dataset's own protocol continues (the protocol page "
                                    "does not apply)")
            else:
                self.status.setText(f"a new dataset will be recorded into {self.plan.out}")
            self.status.setStyleSheet("")
        complete_changed(self)

    def _refuse(self, message: str) -> None:
        """A folder neither resume nor a new recording can use: say why, offer no resume."""
        self.resume.setVisible(False)
        self.resume.setChecked(False)
        self.status.setText(message)
        self.status.setStyleSheet("color: #d1242f;")
        complete_changed(self)

    def isComplete(self) -> bool:  # noqa: N802
        return self.plan is not None


def recording_status(out: Path) -> str | None:
    try:
        return str(read_meta(out).get("status"))
    except (UserError, OSError, ValueError):
        return None


def meta_error(out: Path) -> str:
    """Why ``dataset.json`` in ``out`` cannot be read (empty if it can)."""
    try:
        read_meta(out)
    except (UserError, OSError, ValueError) as exc:
        return str(exc)
    return ""


def recorded_rows(out: Path) -> int:
    """Rows a dataset's ``dataset.json`` says it holds (0 if it does not say)."""
    try:
        return int(read_meta(out).get("counts", {}).get("rows", 0))
    except (UserError, OSError, ValueError, TypeError, AttributeError):
        return 0
