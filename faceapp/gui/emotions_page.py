"""The Emotions page: FACS expressions of the table on the robot, at an intensity, blended, saved as poses.

A thin view over :mod:`faceapp.gui.emotions_job` (Qt-free, after :mod:`faceapp.live.emotions`):

- *dataset and method*: a recorded dataset with AU features, ``solve`` (ours) or ``paper`` (with
  an optional AU model file); **Compute** prepares the method in a child process (it trains the
  forward map or the AUs+MLP model) with progress and Cancel, and solves every table entry;
- *expressions*: one button per entry of the FACS table (``expressions.toml`` and the user's file),
  **Neutral**, an **intensity** slider (0 = neutral, 1 = the full expression, applied per actuator
  as in ``faceapp emotion --intensity``), a **blend** with a second expression at a mix weight
  (solved on a worker thread with the prepared method, about a second), and **Save as pose**
  (into the head's pose library, so the Control page's pose list shows it);
- *on the robot*: the target and reachable AUs of what is shown, the commanded value of each
  actuator beside what the transport last sent (after the safety stage), and the head's camera.

The values go to the window's :class:`~faceapp.gui.session.Session`, the same path as the sliders:
clamped, then the transport's safety stage; so the Control page's sliders follow, and the
simulated head's camera shows the face.
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (QFileDialog, QGroupBox, QHBoxLayout, QInputDialog, QLabel, QMessageBox,
                               QVBoxLayout, QWidget)

from faceapp.data.dataset import Dataset
from faceapp.gui.emotions_job import (Entry, JobError, Prepared, SolverProcess, blend_spec, dataset_problem,
                                      shared_actuators, values_at)
from faceapp.gui.emotions_views import (SENT_MS, ExpressionBox, RobotView, SourceBox, ValuesTable,
                                        aus_html)
from faceapp.gui.messages import error_text
from faceapp.gui.train_page import dataset_summary
from faceapp.gui.worker import Worker
from faceapp.hardware.head import Head
from faceapp.live.emotions import ExpressionResult, file_stem, save_poses
from faceapp.live.expressions import ExpressionTable, load_table
from faceapp.util.errors import UserError

METHODS = (("solve", "solve (ours)", "bounded least squares on an actuators → AUs map learned from the dataset"),
           ("paper", "paper (AUs+MLP)", "the paper's way: the expression's AUs at their training maximum, the "
                                        "others at their minimum, through an AUs → actuators MLP"))
SCREENSHOT_EXPRESSION = "happy"
RED = "#d1242f"


class EmotionsPage(QWidget):
    """See the module docstring."""

    computed = Signal(str)
    """Compute ended: returned, errored or aborted."""
    expression_shown = Signal(str)
    """A request (``happy``, ``happy=0.60,surprise=0.40``) was sent to the head."""

    def __init__(self, window: Any, parent: QWidget | None = None):
        super().__init__(parent)
        self.window = window
        self.session = window.session
        self.prep: Prepared | None = None
        self.solver: SolverProcess | None = None      # the child holding the method of ``prep``
        self._new_solver: SolverProcess | None = None  # the one being prepared
        self.worker: Worker | None = None
        self.blend_worker: Worker | None = None
        self._pending_spec: str | None = None
        self.cache: dict[str, Entry] = {}
        self.primary: str | None = None          # the button last chosen
        self.current: Entry | None = None        # what the head was last sent from this page
        self.sent: dict[str, float] | None = None
        self.table = self._load_table()
        self._started = 0.0
        self._running = False

        # -- dataset and method -------------------------------------------------------------------
        src = SourceBox(METHODS)
        self.source = src
        self.path, self.summary, self.method, self.model = src.path, src.summary, src.method, src.model
        self.compute_button, self.cancel_button = src.compute_button, src.cancel_button
        self.progress, self.progress_label = src.progress, src.progress_label
        src.browse.clicked.connect(self._browse)
        src.model_browse.clicked.connect(self._browse_model)

        # -- what is shown -------------------------------------------------------------------------
        self.shown_label = QLabel("")
        self.shown_label.setWordWrap(True)
        self.aus_label = QLabel("")
        self.aus_label.setWordWrap(True)
        self.aus_label.setTextFormat(Qt.TextFormat.RichText)
        info = QGroupBox("Shown on the robot")
        il = QVBoxLayout(info)
        il.addWidget(self.shown_label)
        il.addWidget(self.aus_label)
        il.addStretch(1)
        hint = QLabel("Values go through the head's safety stage (speed limits), like the Control page's "
                      "sliders, which follow. Esc: stop and ease to neutral.")
        hint.setWordWrap(True)
        hint.setStyleSheet("color: #57606a;")
        il.addWidget(hint)

        left_w = _column((src, 0), (info, 1), width=290)

        # -- expressions ---------------------------------------------------------------------------
        expr = ExpressionBox(self.table)
        self.expressions = expr
        self.buttons, self.group, self.neutral_button = expr.buttons, expr.group, expr.neutral_button
        self.intensity, self.intensity_text = expr.intensity, expr.intensity_text
        self.second, self.mix, self.mix_value, self.save_button = expr.second, expr.mix, expr.mix_value, expr.save
        for name, b in self.buttons.items():
            b.clicked.connect(lambda _c=False, n=name: self.choose(n))
        self.neutral_button.clicked.connect(self.neutral)
        self.save_button.clicked.connect(lambda: self.save_pose())

        self.values = ValuesTable()
        vals = QGroupBox("Actuator values")
        vl = QVBoxLayout(vals)
        vl.setContentsMargins(4, 4, 4, 4)
        vl.addWidget(self.values)

        mid_w = _column((expr, 0), (vals, 1), width=360)

        self.robot = RobotView(window)

        lay = QHBoxLayout(self)
        lay.addWidget(left_w)
        lay.addWidget(mid_w)
        lay.addWidget(self.robot, 1)

        # -- wiring --------------------------------------------------------------------------------
        self.path.editingFinished.connect(lambda: self.set_dataset(self.path.text()))
        self.method.currentIndexChanged.connect(self._method_changed)
        self.compute_button.clicked.connect(lambda: self.compute())
        self.cancel_button.clicked.connect(self.cancel)
        self.intensity.valueChanged.connect(self._intensity_changed)
        self.second.currentIndexChanged.connect(lambda _i: self._blend_changed())
        self.mix.valueChanged.connect(self._mix_changed)
        self.session.head_changed.connect(self._head_changed)
        self.session.stop_requested.connect(self._stop_requested)
        self.session.values_changed.connect(self._values_changed)
        self.sent_timer = QTimer(self)
        self.sent_timer.setInterval(SENT_MS)
        self.sent_timer.timeout.connect(self._update_sent)
        self.sent_timer.start()
        self.values.set_head(self.session.head)
        self._method_changed()
        self._show_info()
        self._enable()

    # -- table and dataset --------------------------------------------------------------------------
    def _load_table(self) -> ExpressionTable | None:
        self.user_table = True
        try:
            return load_table()
        except UserError as exc:
            self.window.note("error", f"expression table: {exc}\nusing the built-in table")
            self.user_table = False
            try:
                return load_table(include_user=False)
            except UserError:
                return None

    def _browse(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Dataset folder", self.path.text())
        if folder:
            self.set_dataset(folder)

    def _browse_model(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "AU model file", self.model.text(),
                                              "faceapp models (*.faceapp);;All files (*)")
        if path:
            self.model.setText(path)

    def set_dataset(self, folder: str) -> bool:
        """Take ``folder`` as the dataset (nothing is computed yet); False, with the reason shown,
        when it cannot be used."""
        text = str(folder).strip()
        if self.path.text() != text:
            self.path.setText(text)
        problem = dataset_problem(text)
        if problem:
            self.summary.setText(f"<span style='color:{RED}'>{problem}</span>")
            self._enable()
            return False
        self.summary.setText(dataset_summary(Dataset.open(text)))
        self._enable()
        return True

    def _method_changed(self, *_args) -> None:
        paper = self.method.currentData() == "paper"
        self.model.setEnabled(paper)
        self.source.model_browse.setEnabled(paper)

    def open_options(self, dataset: str | None = None, model: str | None = None) -> None:
        """``faceapp gui --page emotions [--dataset DIR] [--model FILE]``: a model selects the paper
        method; with a dataset the page computes at once."""
        if model:
            self.method.setCurrentIndex(self.method.findData("paper"))
            self.model.setText(str(model))
        if dataset is not None:
            if not self.set_dataset(dataset):
                raise UserError(f"--dataset {dataset}: {dataset_problem(str(dataset))}")
            self.compute()

    # -- computing ----------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """A computation runs (until its ``finished`` signal has been handled here)."""
        return self._running

    def compute(self) -> Worker | None:
        """Prepare the chosen method on the dataset in a child process (see the module docstring)."""
        if self.busy:
            return None
        folder = self.path.text().strip()
        problem = dataset_problem(folder)
        if problem:
            self.summary.setText(f"<span style='color:{RED}'>{problem}</span>")
            self.progress_label.setText(f"<span style='color:{RED}'>nothing computed: {problem}</span>")
            return None
        method = self.method.currentData()
        model = self.model.text().strip() or None if method == "paper" else None
        self.progress.setRange(0, 0)
        self.progress_label.setText(f"computing {method}: starting a process…")
        proc = self._new_solver = SolverProcess(folder, method, model, user_table=self.user_table)
        self._started = time.monotonic()
        w = Worker(proc.prepare, parent=self)
        w.yielded.connect(self._progress)
        w.returned.connect(self._prepared)
        w.errored.connect(self._errored)
        w.aborted.connect(lambda: self.progress_label.setText("cancelled; the expressions of before are kept"
                                                              if self.prep else "cancelled"))
        w.finished.connect(self._compute_finished)
        self.worker = w
        self._running = True
        w.start("faceapp-emotions")
        self._enable()
        return w

    def cancel(self) -> None:
        if self.busy:
            self.progress_label.setText("cancelling…")
            self.worker.quit()

    def _progress(self, args: tuple) -> None:
        done, total = int(args[0]), int(args[1])
        self.progress.setRange(0, max(total, 1))
        self.progress.setValue(done)
        what = args[2] if len(args) > 2 else ""
        self.progress_label.setText(f"step {min(done + 1, total)} of {total}: {what}" if done < total else what)

    def _prepared(self, prep: Prepared | None) -> None:
        if prep is None:
            return
        if self.solver is not None:
            self.solver.close()
        self.solver, self._new_solver = self._new_solver, None
        self.prep = prep
        self.cache = dict(prep.entries)
        self.current = None
        head = self.session.head
        shared = shared_actuators(prep, head)
        r2 = prep.describe.get("forward_cv_r2")
        fit = ""
        if isinstance(r2, dict) and r2:
            fit = f"; forward map CV R² median {np.median(list(r2.values())):.2f}"
        elif prep.describe.get("test_mean_rmse") is not None:
            fit = f"; AU model test RMSE {prep.describe['test_mean_rmse']:.1f}"
        text = (f"{prep.method}: {len(prep.entries)} expressions in {time.monotonic() - self._started:.0f} s "
                f"(dataset head {prep.data_head.name}, {len(prep.neutral)} learned actuators{fit})")
        if not shared:
            text += (f"<br><span style='color:{RED}'>head {head.name} has none of these actuators: pick the "
                     f"dataset's head ({prep.data_head.name})</span>")
        elif prep.data_head.name != head.name:
            text += f"<br>carried over by name to head {head.name} ({len(shared)} actuators)"
        self.progress_label.setText(text)
        self._show_info()

    def _errored(self, exc: BaseException) -> None:
        msg = error_text(exc, plain=(UserError, JobError))
        self.progress_label.setText(f"<span style='color:{RED}'>compute failed: {msg}</span>")
        self.window.note("error", f"emotions: compute failed: {msg}")

    def _compute_finished(self) -> None:
        w = self.worker
        self._running = False
        if self._new_solver is not None:          # cancelled or failed: the child ends, the old one stays
            self._new_solver.kill()
            self._new_solver = None
        self.progress.setRange(0, 1)
        self.progress.setValue(1 if w is not None and w.outcome == "returned" else 0)
        self._enable()
        self.computed.emit(w.outcome if w is not None else "")

    def _enable(self) -> None:
        busy = self.busy
        ready = self.prep is not None and bool(shared_actuators(self.prep, self.session.head))
        self.compute_button.setEnabled(not busy)
        self.cancel_button.setEnabled(busy)
        for b in self.buttons.values():
            b.setEnabled(ready)
        for w in (self.intensity, self.second, self.mix):
            w.setEnabled(ready)
        self.mix.setEnabled(ready and self.second.currentData() is not None)
        self.save_button.setEnabled(ready and self.current is not None)

    # -- expressions --------------------------------------------------------------------------------
    def intensity_value(self) -> float:
        return self.intensity.value() / 100.0

    def spec(self) -> str | None:
        """The request the controls describe: the chosen expression, maybe blended."""
        if self.primary is None:
            return None
        return blend_spec(self.primary, self.second.currentData(), self.mix.value() / 100.0)

    def choose(self, name: str) -> None:
        """The button of ``name``: show it (blended as the controls say) on the robot."""
        self.primary = name
        b = self.buttons.get(name)
        if b is not None and not b.isChecked():
            b.setChecked(True)
        self._request()

    def _request(self) -> None:
        spec = self.spec()
        if spec is None or self.prep is None:
            return
        if spec in self.cache:
            self.show_entry(self.cache[spec])
            return
        self._pending_spec = spec
        if self.blend_worker is not None and self.blend_worker.is_running:
            return                              # the newest request is solved when this one ends
        self._solve_next()

    def _solve_next(self) -> None:
        spec, self._pending_spec = self._pending_spec, None
        if spec is None or self.prep is None or self.solver is None:
            return
        self.shown_label.setText(f"solving the blend {spec}…")
        w = Worker(self.solver.solve, spec, parent=self)
        w.returned.connect(lambda e, s=spec, p=self.prep: self._blend_solved(s, e, p))
        w.errored.connect(lambda exc, s=spec: self._blend_failed(s, exc))
        w.finished.connect(self._blend_finished)
        self.blend_worker = w
        w.start("faceapp-blend")

    def _blend_solved(self, spec: str, entry: Entry | None, prep: Prepared | None) -> None:
        if entry is None or prep is not self.prep:      # given up, or solved by a method since replaced
            return
        self.cache[spec] = entry
        if self._pending_spec is None and self.spec() == spec:
            self.show_entry(entry)

    def _blend_failed(self, spec: str, exc: BaseException) -> None:
        msg = error_text(exc, plain=(UserError, JobError))
        self.shown_label.setText(f"<span style='color:{RED}'>{spec}: {msg}</span>")
        self.window.note("error", f"emotions: {spec}: {msg}")

    def _blend_finished(self) -> None:
        if self._pending_spec is not None:
            spec = self._pending_spec
            if spec in self.cache:
                self._pending_spec = None
                self.show_entry(self.cache[spec])
            else:
                self._solve_next()

    def show_entry(self, entry: Entry) -> dict[str, float] | None:
        """Send ``entry`` at the slider's intensity to the head through the window's session."""
        if self.prep is None:
            return None
        head = self.session.head
        if not shared_actuators(self.prep, head):
            self.shown_label.setText(f"<span style='color:{RED}'>head {head.name} has none of the dataset's "
                                     "actuators</span>")
            return None
        values = values_at(self.prep, entry, head, self.intensity_value())
        resolved = head.resolve(head.vector(values, base=self.session.values))   # what set_values makes of it
        self.current = entry
        self.sent = {a.name: float(v) for a, v in zip(head.actuators, resolved)}
        self.session.set_values(values)
        self._show_info()
        self._enable()
        self.expression_shown.emit(entry.name)
        return values

    def neutral(self) -> None:
        self.expressions.uncheck()
        self.primary = None
        self.current = None
        self.sent = None
        self.session.neutral()
        self._show_info()
        self._enable()

    def _intensity_changed(self, v: int) -> None:
        self.intensity_text.setText(f"{v} %")
        if self.current is not None:
            self.show_entry(self.current)

    def _mix_changed(self, v: int) -> None:
        self.mix_value.setText(f"{v} %")
        self._blend_changed()

    def _blend_changed(self) -> None:
        self._enable()
        if self.primary is not None:
            self._request()

    # -- pose library -------------------------------------------------------------------------------
    def default_pose_name(self) -> str:
        e = self.current
        if e is None:
            return ""
        pct = self.intensity.value()
        return file_stem(e.name) + ("" if pct == 100 else f"_{pct}")

    def save_pose(self, name: str | None = None, overwrite: bool | None = None) -> str | None:
        """Save what the head shows as pose ``name`` (asked when None) in the head's pose library;
        an existing pose is replaced when ``overwrite`` (asked when None)."""
        if self.current is None or self.sent is None:
            return None
        if name is None:
            name, ok = QInputDialog.getText(self, "Save as pose", "Name of the pose:", text=self.default_pose_name())
            if not ok:
                return None
        name = name.strip()
        head = self.session.head
        poses = self.window.poses
        exists = name in poses.library and name != "neutral"
        if exists and not (overwrite if overwrite is not None else QMessageBox.question(
                self, "Pose library", f"Replace the pose {name!r}?") == QMessageBox.StandardButton.Yes):
            return None
        e = self.current
        result = ExpressionResult(name, e.label, self.intensity_value(), self.sent, e.target_aus, e.reachable_aus)
        try:
            save_poses(head, [result], path=poses.library.path)
        except UserError as exc:
            self.window.note("error", str(exc))
            return None
        poses.set_head(head)                 # re-read the library: the Control page's list shows it
        poses.refresh(select=name)
        self.window.note("info", f"pose {name!r} saved ({e.label}, intensity {self.intensity.value()} %)")
        return name

    # -- what is shown -------------------------------------------------------------------------------
    def label_of(self, entry: Entry) -> str:
        """``Happy 60 % + Surprise 40 %`` for an ad-hoc blend, else the entry's label."""
        if "=" not in entry.name or self.table is None:
            return entry.label
        parts = []
        for item in entry.name.split(","):
            name, _, w = item.partition("=")
            label = self.table.get(name).label if name in self.table.expressions else name
            parts.append(f"{label} {float(w) * 100:.0f} %")
        return " + ".join(parts)

    def _show_info(self) -> None:
        e = self.current
        if e is None:
            self.shown_label.setText("neutral" if self.prep is not None else
                                     "Compute first: pick a dataset and a method")
            self.aus_label.setText("")
        else:
            text = (f"<b>{self.label_of(e)}</b> at intensity {self.intensity.value()} % "
                    f"({self.prep.method if self.prep else ''})")
            if not self.session.link.is_open:
                text += ("<br><span style='color:#b35900'>the head is not connected: the sliders show it, "
                         "the head does not (Connect on the toolbar)</span>")
            self.shown_label.setText(text)
            self.aus_label.setText(aus_html(e.target_aus, e.reachable_aus))
        self.values.show_command(self.sent)

    def _update_sent(self) -> None:
        if self.isVisible():
            self.values.show_sent(self.session.link.transport)

    def _values_changed(self, values: Any) -> None:
        """Something else moved the head (a slider, a pose, Esc): this page no longer shows it."""
        if self.sent is None:
            return
        mine = np.array(list(self.sent.values()))
        if len(values) != len(mine) or not np.allclose(np.asarray(values, dtype=float), mine, atol=1e-6):
            self.current = None
            self.sent = None
            self.expressions.uncheck()
            self.primary = None
            self._show_info()
            self.shown_label.setText("the head was moved elsewhere (sliders, a pose or Esc)")
            self._enable()

    def _head_changed(self, head: Head) -> None:
        self.current = None
        self.sent = None
        self.primary = None
        self.values.set_head(self.session.head)
        self._show_info()
        self._enable()
        if self.prep is not None and not shared_actuators(self.prep, head):
            self.shown_label.setText(f"<span style='color:{RED}'>head {head.name} has none of the actuators "
                                     f"learned in {self.prep.dataset}: compute with a dataset of this head</span>")

    # -- the window ----------------------------------------------------------------------------------
    def _stop_requested(self) -> None:
        self.cancel()
        self._pending_spec = None

    def escape(self) -> bool:
        """Esc: cancel a computation (True); the window then eases the head to neutral."""
        if self.busy:
            self.cancel()
            return True
        return False

    def prepare_screenshot(self, done: Callable[[], None]) -> None:
        """``--screenshot``: once computed, show one expression and call ``done`` when the head has
        reached it and the camera has filmed it."""
        state = {"stage": "computing", "frames": 0, "seq": 0}
        timer = QTimer(self)
        timer.setInterval(100)

        def step() -> None:
            if state["stage"] == "computing":
                if self.busy:
                    return
                if self.prep is None:
                    if self.worker is not None:     # a computation failed: say why beside the picture
                        import sys

                        print(f"emotions page: nothing to show: {self.progress_label.text()}", file=sys.stderr)
                    timer.stop()
                    done()
                    return
                name = SCREENSHOT_EXPRESSION if SCREENSHOT_EXPRESSION in self.buttons else next(iter(self.buttons))
                self.choose(name)
                state["stage"] = "moving"
            elif state["stage"] == "moving":
                t = self.session.link.transport
                if t is not None and not t.settled():
                    return
                seq = self.window.camera.worker.latest().frame_seq
                if seq != state["seq"]:
                    state["seq"] = seq
                    state["frames"] += 1
                if state["frames"] >= 8 or not self.window.camera.worker.running:
                    timer.stop()
                    done()

        timer.timeout.connect(step)
        timer.start()
        self._screenshot_timer = timer

    def shutdown(self) -> None:
        self.robot.stop()
        self.sent_timer.stop()
        for w in (self.worker, self.blend_worker):
            if w is not None:
                w.quit()
                w.wait(10.0)
        for proc in (self.solver, self._new_solver):
            if proc is not None:
                proc.close()


def make_page(window: Any) -> QWidget:
    """The page for :mod:`faceapp.gui.pages`."""
    return EmotionsPage(window)


def _column(*widgets: tuple[QWidget, int], width: int) -> QWidget:
    """A fixed-width column of ``(widget, stretch)`` pairs, top to bottom."""
    lay = QVBoxLayout()
    lay.setContentsMargins(0, 0, 0, 0)
    for w, stretch in widgets:
        lay.addWidget(w, stretch)
    box = QWidget()
    box.setLayout(lay)
    box.setFixedWidth(width)
    return box
