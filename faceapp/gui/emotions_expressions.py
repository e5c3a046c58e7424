"""The Emotions page's expressions and pose library (a mixin of :class:`~faceapp.gui.emotions_page.EmotionsPage`).

A button per entry of the FACS table, Neutral, the intensity, a blend solved on a worker thread by
the prepared method, and Save as pose (into the head's pose library).
"""
from __future__ import annotations

from typing import Any

from PySide6.QtWidgets import QInputDialog, QMessageBox

from faceapp.gui.emotions_job import Entry, JobError, Prepared, blend_spec, shared_actuators, values_at
from faceapp.gui.emotions_views import RED, REFINE_ROUNDS
from faceapp.gui.messages import error_text
from faceapp.gui.worker import Worker
from faceapp.live.emotions import ExpressionResult, can_render, file_stem, save_poses
from faceapp.util.errors import UserError


class EmotionsExpressions:
    """The Emotions page's expressions: a button per table entry, Neutral, intensity, a blend solved
    on a worker by the prepared method, and Save as pose.

    A mixin of :class:`~faceapp.gui.emotions_page.EmotionsPage`, whose widgets and session it uses."""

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
        self.robot.verdict.expect("neutral")

    # -- closed-loop refinement ----------------------------------------------------------------------
    def refine(self, rounds: int = REFINE_ROUNDS) -> Worker | None:
        """Refine the expression shown (full intensity) in ``rounds`` closed-loop rounds: the child
        holding the method films the dataset's simulated head through its own transport (safety
        stage) and camera (:func:`faceapp.live.refine.refine_pose`); the best pose then goes to this
        head through the window's session, like any expression of the page."""
        e = self.current
        if e is None or self.prep is None or self.solver is None:
            return None
        head = self.session.head
        data_head = self.prep.data_head
        if not can_render(data_head) or head.name != data_head.name:
            msg = (f"Refine films the simulated head the dataset was recorded on ({data_head.name}); on "
                   f"head {head.name} use `faceapp emotions --refine N` (it films through the head's camera)")
            self.shown_label.setText(f"<span style='color:{RED}'>{msg}</span>")
            return None
        spec = e.name
        self.shown_label.setText(f"refining {self.label_of(e)}: {rounds} rounds of filming the face…")
        w = Worker(self.solver.refine, spec, rounds, parent=self)
        w.returned.connect(lambda out, s=spec, p=self.prep: self._refined(s, out, p))
        w.errored.connect(lambda exc, s=spec: self._blend_failed(s, exc))
        w.finished.connect(self._enable)
        self.refine_worker = w
        w.start("faceapp-refine")
        self._enable()
        return w

    def _refined(self, spec: str, out: Any, prep: Prepared | None) -> None:
        if out is None or prep is not self.prep or self.current is None or self.current.name != spec:
            return                              # given up, or the page moved on meanwhile
        best, rounds = out
        e = self.current
        full = {a: float(best[a]) for a in e.full if a in best}
        refined = Entry(e.name, e.label, full, e.target_aus, e.reachable_aus)
        self.cache[spec] = refined
        self.refine_result = rounds
        self.show_entry(refined)
        d = [x for x in rounds["distances"] if x is not None]
        if d:
            self.shown_label.setText(self.shown_label.text() + "<br>refined: distance to the target AUs per round "
                                     + " → ".join(f"{x:.3f}" for x in d) + verified_text(rounds.get("verified")))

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


def verified_text(verified: dict[str, Any] | None) -> str:
    """What the check after the rounds found (:func:`faceapp.live.refine.verify`), in a line."""
    if not verified or verified.get("computed") is None or verified.get("refined") is None:
        return ""
    kept = "the refined pose" if verified["returned"] == "refined" else "the computed pose (the refined one read worse)"
    return (f"<br>shown again {verified['shots']}× each: computed {verified['computed']:.3f}, "
            f"refined {verified['refined']:.3f}; kept {kept}")
