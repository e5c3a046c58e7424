"""The Record wizard's protocol page: one field per ``RECORD_PARAMS`` declaration, and the estimates.

:func:`param_widget` / :func:`widget_value` make a form field from a :class:`~faceapp.util.params.Param`
(type, range, unit, choices, help); the Mirror page's form uses them too.
"""
from __future__ import annotations

import re
from typing import Any

from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QFormLayout, QHBoxLayout, QLabel, QLineEdit,
                               QSpinBox, QVBoxLayout, QWidget, QWizardPage)

from faceapp.data.record import RECORD_PARAMS
from faceapp.data.record.estimate import Estimate, estimate
from faceapp.gui.record_host import WizardHost, complete_changed
from faceapp.gui.record_rig import format_bytes
from faceapp.learn.training import MIN_HOLDS
from faceapp.util.errors import UserError
from faceapp.util.params import Param
from faceapp.util.progress import format_duration, frames_text



INT_LIMIT = 2 ** 31 - 1


FLAG = re.compile(r"`?--([a-z][a-z0-9-]*)(?: ([a-z0-9][a-z0-9.-]*))?`?")
SOURCE_NOTE = re.compile(r"\s*\(see faceapp\.[\w.]+\)")


def operator_text(text: str) -> str:
    """A parameter's help as the operator reads it in a form, not as the command line's: a flag
    (``--smoothing one-euro``) becomes the field and its choice (smoothing “one-euro”), and a
    pointer into the source code ("(see faceapp.live.alignment)") is left out; the window's Stop
    stands for the terminal's Ctrl-C."""
    def field(m: re.Match[str]) -> str:
        name = m.group(1).replace("-", " ")
        return f"{name} “{m.group(2)}”" if m.group(2) else name
    return FLAG.sub(field, SOURCE_NOTE.sub("", text)).replace(" or Ctrl-C", " or Stop")


def field_help(p: Param) -> str:
    """A parameter's help beside its form field.  A choice the command line makes with a switch
    (``--sobol``: "draw random poses from a scrambled Sobol sequence ... instead of uniform") has a
    help that describes the switch, so in the form it is said as the help of that choice
    (“sobol”: draw ...), not of the field, whose default is the other choice."""
    text = operator_text(p.help)
    return f"“{p.switch}”: {text}" if p.switch is not None and p.choices else text


def param_widget(p: Param, value: Any) -> QWidget:
    """A form field for a parameter declaration: spin box, combo box or check box."""
    if p.choices:
        w = QComboBox()
        for c in p.choices:
            w.addItem(str(c), c)
        w.setCurrentIndex(max(0, list(p.choices).index(value) if value in p.choices else 0))
    elif p.type is bool:
        w = QCheckBox()
        w.setChecked(bool(value))
    elif p.type is int:
        w = QSpinBox()
        w.setRange(int(max(p.vmin if p.vmin is not None else -INT_LIMIT, -INT_LIMIT)),
                   int(min(p.vmax if p.vmax is not None else INT_LIMIT, INT_LIMIT)))
        w.setValue(int(value))
        w.setKeyboardTracking(True)
    elif p.type is float:
        w = QDoubleSpinBox()
        w.setDecimals(3)
        step = 0.05 if (p.vmax or 10) <= 1 else 0.05
        w.setSingleStep(step)
        hi = p.vmax if p.vmax is not None else 1e9
        if p.vmax_open:
            hi -= 10 ** -w.decimals()
        w.setRange(p.vmin if p.vmin is not None else -1e9, hi)
        w.setValue(float(value))
    else:
        w = QLineEdit(str(value))
    if p.unit and isinstance(w, (QSpinBox, QDoubleSpinBox)):
        w.setSuffix(f" {p.unit}")
    w.setToolTip(field_help(p))
    w.setObjectName(f"param_{p.name}")
    return w


def widget_value(p: Param, w: QWidget) -> Any:
    if isinstance(w, QComboBox):
        return w.currentData()
    if isinstance(w, QCheckBox):
        return w.isChecked()
    if isinstance(w, (QSpinBox, QDoubleSpinBox)):
        return p.coerce(w.value())
    return p.coerce(w.text())



class ProtocolPage(QWizardPage):
    """One field per ``RECORD_PARAMS`` declaration, and the estimates."""

    def __init__(self, wizard: WizardHost):
        super().__init__()
        self.w = wizard
        self.setTitle("Protocol")
        self.setSubTitle("The paper's random-motion protocol: random poses with neutral holds and "
                         "interpolation between them. Hover a field for its help.")
        self.fields: dict[str, QWidget] = {}
        self.form = QFormLayout()
        self.form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        self.form.setVerticalSpacing(2)
        for p in RECORD_PARAMS:
            w = param_widget(p, p.default)
            w.setFixedWidth(170)
            self.fields[p.name] = w
            label = QLabel(p.label[0].upper() + p.label[1:])
            text = field_help(p)
            label.setToolTip(text)
            help_label = QLabel(text)
            help_label.setStyleSheet("color: #666;")
            help_label.setToolTip(text)
            help_label.setWordWrap(True)
            row = QHBoxLayout()
            row.setSpacing(8)
            row.addWidget(w)
            row.addWidget(help_label, 1)
            self.form.addRow(label, row)
            for sig in ("valueChanged", "currentIndexChanged", "toggled", "textChanged"):
                if hasattr(w, sig):
                    getattr(w, sig).connect(self.update_estimate)
                    break
        # the settle time follows the head until the operator sets it (initializePage sets it with the
        # box's signals blocked, so only an edit lands here); Back, Next or "Record another" keep it
        self.fields["settle"].valueChanged.connect(self._settle_set)
        self.estimate_label = QLabel()
        self.estimate_label.setObjectName("estimate")
        self.estimate_label.setStyleSheet("font-size: 11pt; padding: 4px; background: #eef4fb; border-radius: 4px;")
        self.estimate_label.setWordWrap(True)
        self.error = QLabel()
        self.error.setStyleSheet("color: #d1242f;")
        self.error.setWordWrap(True)
        lay = QVBoxLayout(self)
        lay.addLayout(self.form)
        lay.addWidget(self.estimate_label)
        lay.addWidget(self.error)
        lay.addStretch(1)
        self.current: Estimate | None = None

    def initializePage(self) -> None:  # noqa: N802
        head = self.w.head_page.current_head()
        settle = self.fields["settle"]
        if isinstance(settle, QDoubleSpinBox) and not self.w.protocol_touched:
            settle.blockSignals(True)
            settle.setValue(head.settle)
            settle.blockSignals(False)
        self.update_estimate()

    def _settle_set(self, *_: Any) -> None:
        self.w.protocol_touched = True

    def set_values(self, values: dict[str, Any]) -> None:
        for name, v in values.items():
            w = self.fields[name]
            if isinstance(w, QComboBox):
                w.setCurrentIndex(w.findData(v))
            elif isinstance(w, QCheckBox):
                w.setChecked(bool(v))
            elif isinstance(w, (QSpinBox, QDoubleSpinBox)):
                w.setValue(v)
            else:
                w.setText(str(v))
        self.w.protocol_touched = True
        self.update_estimate()

    def values(self) -> dict[str, Any]:
        return {p.name: widget_value(p, self.fields[p.name]) for p in RECORD_PARAMS}

    def update_estimate(self, *_: Any) -> None:
        """Recompute the estimates; ``completeChanged`` only when the page's completeness changed.
        On that signal QWizard re-lays out its buttons with its page area hidden for a moment, and a
        spin box hidden while it is typed in rewrites its text from its value: typing "0.3" into a
        field whose every keystroke changed the value became "0.000 s" after the "0" (the rest
        refused).  See :func:`~faceapp.gui.record_host.complete_changed` for the other pages'."""
        was = self.current is not None
        self._estimate()
        if (self.current is not None) != was:
            complete_changed(self)

    def _estimate(self) -> None:
        head = self.w.head_page.current_head()
        fmt = self.values()["image_format"]
        self.fields["jpeg_quality"].setEnabled(fmt == "jpg")
        self.fields["png_compression"].setEnabled(fmt == "png")
        try:
            est = estimate(head, self.values(), fps=self.w.camera_fps or 30.0, sample=self.w.sample_frame)
        except UserError as exc:
            self.current = None
            self.error.setText(str(exc))
            self.estimate_label.setText("")
            return
        self.current = est
        self.error.setText("")
        size = format_bytes(est.bytes) + ("" if est.measured else " (typical frame size; the camera check measures it)")
        fps = self.w.camera_fps or 30.0
        self.estimate_label.setText(
            f"<b>{frames_text(est.frames)}</b> ({est.hold_frames:,} in static holds, {est.interp_frames:,} "
            f"interpolation) in {est.steps:,} step{'' if est.steps == 1 else 's'}<br>"
            f"<b>about {format_duration(est.seconds)}</b> on the head (settle per step + frames at {fps:.1f} fps "
            "+ the safety stage's ramps between poses)"
            + (" — the simulator's clock is virtual, so it takes less wall time" if head.name == "simulated" else "")
            + f"<br><b>about {size}</b> on disk ({format_bytes(est.frame_bytes)} per frame) for {head.name}"
            + self._too_few_note())

    def _too_few_note(self) -> str:
        """A warning (not a refusal: a short recording may be resumed or added to) when the random
        poses are fewer than training needs."""
        n = int(self.values()["random_frames"])
        if n >= MIN_HOLDS:
            return ""
        return (f"<br><span style='color:#b35900'>{n} random pose{'' if n == 1 else 's'}: training needs at "
                f"least {MIN_HOLDS} (each with a face found); record more, or resume this dataset later to add "
                "to it</span>")

    def isComplete(self) -> bool:  # noqa: N802
        return self.current is not None
