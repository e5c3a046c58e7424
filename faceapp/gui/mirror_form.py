"""What the operator chooses on the Mirror page: the session (model, human source, head, recording
folder) and the loop's settings, a form made from
:data:`~faceapp.live.mirror_settings.MIRROR_PARAMS` (the declarations ``faceapp mirror`` makes its
options from), so the window and the command line cannot drift apart.  :meth:`MirrorForm.request`
turns the choices into a checked :class:`~faceapp.gui.mirror_run.MirrorRequest`."""
from __future__ import annotations

from typing import Any, Callable

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QFormLayout, QGroupBox, QHBoxLayout, QLabel,
                               QLineEdit, QPushButton, QSizePolicy, QToolButton, QVBoxLayout, QWidget)

from faceapp.gui.messages import error_text
from faceapp.gui.mirror_run import MirrorRequest, check_request, model_head
from faceapp.gui.mirror_views import SourceFields
from faceapp.gui.record_protocol import field_help, param_widget, widget_value
from faceapp.live.mirror_settings import CLOCK, MIRROR_PARAMS, MirrorSettings
from faceapp.plugins import Registries
from faceapp.util.errors import UserError

SOURCES = (("sim-person:identity=1", "simulated person, another face"),
           ("sim-person", "simulated person, the robot's own face"),
           ("0", "webcam 0"),
           ("livelink:11111", "Live Link Face (iPhone) sending to UDP port 11111"),
           ("ifacialmocap", "iFacialMocap (iPhone): give the phone's address"),
           ("vmc:39539", "a VMC sender (VSeeFace, Warudo...) on UDP port 39539"),
           ("facsvatar", "FACSvatar's ZeroMQ bridge"))
MODEL_HEAD = "(the model's head)"
FIELD_WIDTH = 150
FORM_PARAMS = tuple(p for p in MIRROR_PARAMS if p is not CLOCK)
"""The form leaves out ``clock``: the page always runs on the real clock (an operator watches)."""
SMOOTHING_FIELDS = {"ema_tau": ("ema",), "min_cutoff": ("one-euro", "auto"), "beta": ("one-euro", "auto"),
                    "d_cutoff": ("one-euro", "auto")}
"""Fields shown only for the smoothing they tune (``auto`` is one-euro for every source but a
blendshape stream)."""
MORE_FIELDS = ("frames", "neutral", "extractor", *SMOOTHING_FIELDS)
"""Fields behind *More settings* (the form stays short enough for a 1280x720 window)."""


class MirrorForm(QWidget):
    """The session box and the settings box of the page's left column."""

    model_changed = Signal(object, list)
    """A readable model file was chosen; arguments: its head and the actuators it drives."""

    def __init__(self, reg: Registries, parent: QWidget | None = None):
        super().__init__(parent)
        self.reg = reg
        self.model_edit = QLineEdit()
        self.model_edit.setPlaceholderText("model file (.faceapp)")
        self.model_edit.setObjectName("mirror_model")
        self.model_edit.editingFinished.connect(self._model_changed)
        self.source = QComboBox()
        self.source.setEditable(True)
        for spec, text in SOURCES:
            self.source.addItem(spec, spec)
            self.source.setItemData(self.source.count() - 1, text, Qt.ItemDataRole.ToolTipRole)
        self.source.setToolTip("a webcam index, a video file, an image folder, an OpenFace CSV, or "
                               "sim-person[:identity=1] (a simulated person whose true values are known)")
        self.source.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.head_combo = QComboBox()
        self.head_combo.addItem(MODEL_HEAD, None)
        for name in reg.heads.names():
            self.head_combo.addItem(name, name)
        self.head_combo.setToolTip("the head to drive; by default the one the model was trained for")
        self.record = QCheckBox("Record to")
        self.record.setToolTip("keep the session in a new folder: the poses sent to the head (mirror.csv, "
                               "which can be played back on the head), the human's and the robot's faces "
                               "(human.csv, robot.csv), the neutral faces (neutral.json) and a summary "
                               "(summary.json)")
        self.out_edit = QLineEdit()
        self.out_edit.setPlaceholderText("a new folder")
        self.out_edit.setObjectName("mirror_out")
        self.session_form = QFormLayout()
        self.session_form.setFieldGrowthPolicy(QFormLayout.FieldGrowthPolicy.AllNonFixedFieldsGrow)
        self.session_form.addRow("Model", with_browse(self.model_edit, self._browse_model))
        self.session_form.addRow("Human", with_browse(self.source, self._browse_source))
        self.source_fields = SourceFields(self.source)   # the source's help line; a network sender's port
        self.source_fields.add_rows(self.session_form)
        self.session_form.addRow("Head", self.head_combo)
        self.session_form.addRow(self.record, with_browse(self.out_edit, self._browse_out))
        self.model_info = QLabel("")
        self.model_info.setWordWrap(True)
        # room for the model's two lines from the start, so Start does not move when they appear
        self.model_info.setMinimumHeight(2 * self.model_info.fontMetrics().lineSpacing() + 4)
        self.model_info.setStyleSheet("color: #555;")

        self.fields: dict[str, QWidget] = {}
        self.settings_form = QFormLayout()
        self.settings_form.setVerticalSpacing(2)
        for p in FORM_PARAMS:
            w = self._extractor_field() if p.name == "extractor" else param_widget(p, p.default)
            if isinstance(w, QLineEdit) and p.default_text:
                w.setPlaceholderText(p.default_text)
            w.setFixedWidth(FIELD_WIDTH)
            self.fields[p.name] = w
            label = QLabel(p.label[0].upper() + p.label[1:])
            label.setToolTip(field_help(p))      # the field's own help, as the operator reads it
            self.settings_form.addRow(label, w)
        self.more = QToolButton()
        self.more.setText("More settings")
        self.more.setCheckable(True)
        self.more.setToolButtonStyle(Qt.ToolButtonStyle.ToolButtonTextBesideIcon)
        self.more.setArrowType(Qt.ArrowType.RightArrow)
        self.more.setAutoRaise(True)
        self.more.setToolTip("frames, a neutral file, the extractor and the smoothing's parameters")
        self.more.toggled.connect(self._rows_changed)
        self.settings_form.addRow(self.more)
        self.fields["smoothing"].currentIndexChanged.connect(self._rows_changed)
        self._rows_changed()
        self.settings_box = QGroupBox("Loop settings (hover for help)")
        self.settings_box.setLayout(self.settings_form)
        for combo in self.findChildren(QComboBox):   # long items must not widen the column
            combo.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
            combo.setMinimumContentsLength(8)

    def session_box(self, extra: list[Any]) -> QGroupBox:
        """The session choices, the model's summary and ``extra`` layouts/widgets below them."""
        box = QGroupBox("Session")
        lay = QVBoxLayout(box)
        lay.addLayout(self.session_form)
        lay.addWidget(self.model_info)
        for item in extra:
            if isinstance(item, QWidget):
                lay.addWidget(item)
            else:
                lay.addLayout(item)
        return box

    def _extractor_field(self) -> QComboBox:
        w = QComboBox()
        w.addItem("(the model's)", "")
        for name in self.reg.extractors.names():
            w.addItem(name, name)
        w.setObjectName("param_extractor")
        return w

    def _rows_changed(self, *_: Any) -> None:
        more = self.more.isChecked()
        self.more.setArrowType(Qt.ArrowType.DownArrow if more else Qt.ArrowType.RightArrow)
        chosen = self.fields["smoothing"].currentData()
        for name in MORE_FIELDS:
            shown = more and chosen in SMOOTHING_FIELDS.get(name, (chosen,))
            self.settings_form.setRowVisible(self.fields[name], shown)

    # -- choosing ---------------------------------------------------------------------------------------
    def _browse_model(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Model file", self.model_edit.text(),
                                              "faceapp models (*.faceapp);;All files (*)")
        if path:
            self.set_model(path)

    def _browse_source(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Human source: a video or an OpenFace CSV", "",
                                              "Videos and OpenFace CSVs (*.mp4 *.avi *.mov *.mkv *.webm *.csv);;"
                                              "All files (*)")
        if path:
            self.set_source(path)

    def _browse_out(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Record the session into", self.out_edit.text())
        if path:
            self.out_edit.setText(path)
            self.record.setChecked(True)

    def set_model(self, path: str) -> None:
        self.model_edit.setText(str(path))
        self._model_changed()

    def set_source(self, spec: str) -> None:
        self.source.setCurrentText(str(spec))
        self.source.lineEdit().setCursorPosition(0)   # a long spec shows its beginning

    def set_values(self, values: dict[str, Any]) -> None:
        """Set loop settings by parameter name (tests, the screenshot)."""
        for name, value in values.items():
            w = self.fields[name]
            if isinstance(w, QComboBox):
                w.setCurrentIndex(max(0, w.findData(value)))
            elif isinstance(w, QCheckBox):
                w.setChecked(bool(value))
            elif isinstance(w, QLineEdit):
                w.setText(str(value))
            else:
                w.setValue(value)

    def _model_changed(self) -> None:
        """Show what the model file is (from its manifest: no pipeline is loaded)."""
        path = self.model_edit.text().strip()
        if not path:
            return
        try:
            head, meta = model_head(path, self.reg)
        except (UserError, KeyError, TypeError, ValueError) as exc:
            self.model_info.setText(f"<span style='color:#d1242f'>{error_text(exc)}</span>")
            return
        rmse = meta.get("test_mean_rmse")
        fit = f", test RMSE {rmse:.1f}" if isinstance(rmse, (int, float)) else ""   # 15.5, not 15.5427
        self.model_info.setText(f"{meta.get('feature_kind', '?')} + {meta.get('model', '?')} for "
                                f"<b>{head.name}</b>, {len(meta.get('actuators', []))} actuators, extractor "
                                f"{meta.get('extractor', '?')}{fit}")
        self.model_changed.emit(head, list(meta.get("actuators", head.learned_names)))

    def set_enabled(self, on: bool) -> None:
        """Choices are fixed while a session runs (they are the session's)."""
        for w in (self.model_edit, self.source, self.source_fields.field, self.head_combo, self.record, self.out_edit,
                  *self.fields.values()):
            w.setEnabled(on)
        for b in self.findChildren(QPushButton):
            b.setEnabled(on)

    # -- the result -------------------------------------------------------------------------------------
    def values(self) -> dict[str, Any]:
        return {p.name: widget_value(p, self.fields[p.name]) for p in FORM_PARAMS}

    def request(self) -> MirrorRequest:
        """The operator's choices, checked (raises :class:`UserError` naming the field and value)."""
        settings = MirrorSettings.from_values({**self.values(), "clock": "real"})
        out = None
        if self.record.isChecked():
            out = self.out_edit.text().strip()
            if not out:
                raise UserError("Record to: choose a folder for the session (mirror.csv and the rest)")
        req = MirrorRequest(model=self.model_edit.text().strip(), camera=self.source.currentText().strip(),
                            settings=settings, head=self.head_combo.currentData(), out=out)
        check_request(req)
        return req


def with_browse(field: QWidget, browse: Callable[[], None]) -> QWidget:
    """``field`` with a "…" button after it."""
    box = QWidget()
    row = QHBoxLayout(box)
    row.setContentsMargins(0, 0, 0, 0)
    row.addWidget(field, 1)
    b = QPushButton("…")
    b.setFixedWidth(28)
    b.setToolTip("browse")
    b.clicked.connect(browse)
    row.addWidget(b)
    return box
