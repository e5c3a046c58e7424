"""The Record wizard's last two pages: the run (progress, preview, pause, abort, resume) and the summary.

The recording itself is :func:`faceapp.gui.record_rig.record_job` on a worker; this page shows its
progress and keeps Back and a second start away while it records.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import QHBoxLayout, QLabel, QProgressBar, QPushButton, QVBoxLayout, QWizardPage

from faceapp.gui.camera_view import CameraView
from faceapp.gui.messages import error_text
from faceapp.gui.record_host import WizardHost, complete_changed
from faceapp.gui.record_output import recording_status
from faceapp.gui.record_rig import LatestSource, format_bytes, pick_extractor, record_job
from faceapp.gui.worker import Worker
from faceapp.util.latest import Latest
from faceapp.util.progress import format_duration, frames_text



PREVIEW_MS = 50


def readback_text(warnings: list[str]) -> str:
    """What the operator must know when the head did not reach its commands at some steps: the
    recorded actuator values of those steps are the commands, not where the head was (found in the
    walk of 2026-12-25: jaw_down missed at 46 of 180 steps with a settle time below the head's,
    and only dataset.json said so)."""
    n = len(warnings)
    return (f"{n} step{'' if n == 1 else 's'} where the head did not reach its command (read back from the "
            f"head; a longer settle time helps): {warnings[0]}" + (f" (and {n - 1} more, listed in "
                                                                    "dataset.json)" if n > 1 else ""))


class RunPage(QWizardPage):
    def __init__(self, wizard: WizardHost):
        super().__init__()
        self.w = wizard
        self.setTitle("Recording")
        self.setSubTitle("Pause holds the head at the current pose between steps; Abort (or Esc) stops "
                         "after the frames in flight, keeps a consistent dataset and eases the head to neutral.")
        self.bar = QProgressBar()
        self.bar.setFormat("%v / %m frames (%p%)")
        self.eta = QLabel("starting…")
        self.pause_button = QPushButton("Pause")
        self.pause_button.setCheckable(True)
        self.abort_button = QPushButton("Abort (Esc)")
        self.resume_button = QPushButton("Resume recording")
        self.resume_button.setVisible(False)
        self.info = QLabel()
        self.info.setWordWrap(True)
        self.view = CameraView()
        self.view.setMinimumSize(320, 240)
        row = QHBoxLayout()
        row.addWidget(self.pause_button)
        row.addWidget(self.abort_button)
        row.addWidget(self.resume_button)
        row.addStretch(1)
        lay = QVBoxLayout(self)
        lay.addWidget(self.bar)
        lay.addWidget(self.eta)
        lay.addLayout(row)
        lay.addWidget(self.info)
        lay.addWidget(self.view, 1)
        self.paused = threading.Event()
        self.worker: Worker | None = None
        self.outcome: dict[str, Any] | None = None
        self.error: str = ""
        self.preview = None
        self._t0 = 0.0
        self._rows0 = 0
        self._summary: dict[str, Any] | None = None
        self._warnings: list[str] = []
        self._timer = QTimer(self)
        self._timer.setInterval(PREVIEW_MS)
        self._timer.timeout.connect(self._show_preview)
        self.pause_button.toggled.connect(self._pause)
        self.abort_button.clicked.connect(self.abort)
        self.resume_button.clicked.connect(lambda: self.start(resume=True))

    def initializePage(self) -> None:  # noqa: N802
        if self.running:   # back on this page while it records (Back is disabled; the wizard's back() is not)
            return
        self.w.close_rig()
        self.start(resume=self.w.output_page.resume.isChecked())

    @property
    def running(self) -> bool:
        return self.worker is not None and self.worker.is_running

    def _hold_back(self, on: bool) -> None:
        """Disable *Back* while a recording runs: on the output page the operator could start a
        second one that fails on the folder's lock and takes the first one's place here, leaving the
        first beyond Pause and Abort.  QWizard recomputes its buttons whenever a page's completeness
        changes, so disabling the button itself would not last; it keeps Back disabled on the page
        after a *commit page*, which the output page is while the recording runs."""
        self.w.output_page.setCommitPage(on)
        complete_changed(self)

    def start(self, resume: bool) -> None:
        """Start the recording, unless one runs already (one job at a time: it holds the folder)."""
        from faceapp.gui.camera_worker import CameraRequest, CameraWorker

        if self.running:
            return
        self.outcome, self.error = None, ""
        self.resume_button.setVisible(False)
        self.abort_button.setEnabled(True)
        self.pause_button.setEnabled(True)
        self.info.setText("")
        self.info.setStyleSheet("")
        self.eta.setText("opening the head and the camera…")
        request = self.w.output_page.request(resume=resume)
        frames: Latest = Latest()
        self._frames = frames
        before = self.w.release_head(request.head) if self.w.release_head is not None else None
        if self.preview is None:
            self.preview = CameraWorker(self.w.reg, parent=self)
        source = LatestSource(frames)
        self.preview.start(CameraRequest(opener=lambda: source, describe="recording",
                                         extractor=pick_extractor(self.w.reg, request.camera or "")))
        self._timer.start()
        self._t0 = time.monotonic()
        self._rows0 = -1
        self._summary, self._warnings = None, []
        self.worker = self.w.start_job(record_job, self._returned, self._failed, progress=self._progress,
                                       aborted=self._aborted, done=self._finished,
                                       args=(request, self.w.reg, frames, self.paused, before))
        self._hold_back(True)

    def _progress(self, args: tuple) -> None:
        done, total, summary, warnings = args
        if summary is not None:
            self.bar.setRange(0, total)
            self._t0, self._rows0 = time.monotonic(), done
            self._summary, self._warnings = summary, list(warnings or ())
        if self._summary is not None:
            self.info.setText(self._run_line(done, total))
        self.bar.setMaximum(total)
        self.bar.setValue(done)
        elapsed = time.monotonic() - self._t0
        rows = done - max(self._rows0, 0)
        if self.paused.is_set():
            self.eta.setText("paused")
        elif rows > 0 and elapsed > 0:
            rate = rows / elapsed
            self.eta.setText(f"{rate:.1f} frames/s, elapsed {format_duration(elapsed)}, "
                             f"ETA {format_duration((total - done) / rate)}")

    def _run_line(self, done: int, total: int) -> str:
        """The line under the bar, counted down as frames are committed: what is left to record
        and the start's estimate on the head's clock, scaled to what is left."""
        summary = self._summary or {}
        to_go = max(total - done, 0)
        at_start = max(int(summary.get("to_go", to_go)), 1)
        left = float(summary.get("estimated_head_seconds", 0.0)) * min(to_go / at_start, 1.0)
        return (("resuming " if summary.get("resuming") else "recording ")
                + f"{summary.get('head', '')} into {summary.get('path', '')}: {to_go:,} of "
                + f"{frames_text(total)} to go, about {format_duration(left)} on the head"
                + "".join(f"\nwarning: {w}" for w in self._warnings))

    def _show_preview(self) -> None:
        if self.preview is not None:
            self.view.show_latest(self.preview.latest())

    def _pause(self, on: bool) -> None:
        if on:
            self.paused.set()
            self.pause_button.setText("Continue")
            self.eta.setText("paused (the head holds its pose)")
        else:
            self.paused.clear()
            self.pause_button.setText("Pause")

    def abort(self) -> None:
        """Stop after the frames in flight; the head eases to neutral (the job does it)."""
        if self.running:
            self.eta.setText("aborting: finishing the frames in flight, then easing to neutral…")
            self.worker.quit()
            self.paused.clear()

    def _returned(self, value: dict[str, Any]) -> None:
        self.outcome = value
        res = value["result"]
        self.bar.setMaximum(res.total)
        self.bar.setValue(res.rows)
        if res.status == "complete":
            self.eta.setText(f"complete: {frames_text(res.rows_this_run)} recorded in this session in "
                             f"{format_duration(res.wall_seconds)}; the dataset holds {frames_text(res.rows)}")
        else:
            self.eta.setText(f"aborted: {frames_text(res.rows_this_run)} recorded in this session; the dataset "
                             f"keeps {res.rows:,} of {frames_text(res.total)}; the head is at neutral")
        if res.warnings:
            self.info.setText(readback_text(res.warnings))
            self.info.setStyleSheet("color: #b35900;")

    def _aborted(self) -> None:
        # record_job returns normally after a stop; the worker reports that as aborted
        w = self.worker
        if w is not None and isinstance(w.result, dict):
            self._returned(w.result)

    def _failed(self, exc: BaseException) -> None:
        self.error = error_text(exc)
        self.eta.setText("the recording stopped with an error")
        self.info.setText(self.error)
        self.info.setStyleSheet("color: #d1242f;")

    def _finished(self) -> None:
        self._timer.stop()
        self._frames.close()
        if self.preview is not None:
            self.preview.stop()
        self._show_preview()
        self.pause_button.setChecked(False)
        self.pause_button.setEnabled(False)
        self.abort_button.setEnabled(False)
        res = (self.outcome or {}).get("result")
        out = self.w.output_page.request().out
        self.resume_button.setVisible((res is not None and res.status != "complete")
                                      or (bool(self.error) and recording_status(out) == "aborted"))
        self._hold_back(False)
        self.w.run_finished.emit(res)

    def status(self) -> str:
        res = (self.outcome or {}).get("result")
        return res.status if res is not None else ("error" if self.error else "")

    def isComplete(self) -> bool:  # noqa: N802
        return not self.running and (self.outcome is not None or bool(self.error))

    def shutdown(self) -> None:
        if self.worker is not None:
            self.worker.quit()
            self.paused.clear()
            self.worker.wait(10.0)
        if self.preview is not None:
            self.preview.stop()


class DonePage(QWizardPage):
    def __init__(self, wizard: WizardHost):
        super().__init__()
        self.w = wizard
        self.setTitle("Done")
        self.summary = QLabel()
        self.summary.setWordWrap(True)
        self.summary.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.open_train = QPushButton("Open in Train")
        self.again = QPushButton("Record another")
        row = QHBoxLayout()
        row.addWidget(self.open_train)
        row.addWidget(self.again)
        row.addStretch(1)
        lay = QVBoxLayout(self)
        lay.addWidget(self.summary)
        lay.addLayout(row)
        lay.addStretch(1)
        self.open_train.clicked.connect(self._open)
        self.again.clicked.connect(self.w.restart)
        self.path: Path | None = None

    def initializePage(self) -> None:  # noqa: N802
        run = self.w.run_page
        res = (run.outcome or {}).get("result")
        if res is None:
            self.path = None
            self.summary.setText(f"The recording did not finish: {run.error}")
            self.open_train.setEnabled(False)
            return
        self.path = Path(res.path)
        status = "complete" if res.status == "complete" else "aborted (resume it from the output page)"
        self.summary.setText(
            f"<b>{res.path}</b>: {status}<br>{res.rows:,} of {frames_text(res.total)}, {res.rows_this_run:,} in this run<br>"
            f"{format_bytes(res.bytes)} on disk; {format_duration(res.wall_seconds)} wall time, "
            f"{format_duration(res.head_seconds)} on the head's clock<br>"
            "Next: extract features and train (Open in Train).")
        self.open_train.setEnabled(True)

    def _open(self) -> None:
        if self.path is not None:
            self.w.open_in_train.emit(str(self.path))
