"""The Train page: a dataset, its features, what the head can express, and models.

A thin view over the learning stage's jobs, each run on a :class:`~faceapp.gui.worker.Worker`:

- *dataset*: pick a folder; its summary (head, status, frames, holds, features) is shown, and the
  analysis and evaluation saved in it earlier (``analysis/analysis.json``, ``evaluation/results.json``)
  are shown at once;
Jobs run in a child process (:mod:`faceapp.gui.jobs`: fitting holds the GIL too long for a thread of
the GUI process); a plugin registered only in this process (not through an entry point) is not seen
there.

- *extract*: :func:`faceapp.features.extraction.extract_dataset` with progress and cancel;
- *analyze*: :func:`faceapp.learn.jobs.analyze_to_folder`, drawn as the actuator x AU heatmap
  (labelled axes, colour bar, the AUs no actuator moves marked);
- *evaluate*: :func:`faceapp.learn.jobs.evaluate_to_folder` with progress and cancel; the RMSE table
  beside the paper's figures (:mod:`faceapp.learn.paper`), a per-actuator bar chart and the PCA sweep;
- *train*: :func:`faceapp.learn.jobs.train_to_file`, one configuration saved as a model file; an
  existing file is refused at once (the reason under the button) unless *Replace* is ticked.

Choosing another dataset clears what the page showed of the last one (plots, model file,
*Replace*); Esc cancels the running job as *Cancel* does.

The page is an assembly: the views are in :mod:`~faceapp.gui.train_views`, the jobs in
:mod:`~faceapp.gui.train_jobs` (a mixin); this module lays out the form and follows the dataset.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QCheckBox, QComboBox, QFileDialog, QFormLayout, QFrame, QGridLayout, QGroupBox,
                               QHBoxLayout, QLabel, QLineEdit, QProgressBar, QPushButton, QScrollArea, QSpinBox,
                               QVBoxLayout, QWidget)

from faceapp.data.dataset import META_FILE, Dataset
from faceapp.gui.messages import error_text
from faceapp.gui.train_jobs import TrainJobs
from faceapp.gui.typed_path import follow_typed_path
from faceapp.gui.train_views import (BarChart, HeatmapView, RmseTable, SweepChart, WrappedLabel, dataset_summary, red,
                                     title_label, titled)
from faceapp.gui.worker import Worker
from faceapp.plugins import Registries
from faceapp.util.errors import UserError


ANALYSIS_JSON = Path("analysis") / "analysis.json"
RESULTS_JSON = Path("evaluation") / "results.json"
FEATURE_KINDS = ("distances", "landmarks", "aus", "appearance")
DEFAULT_MODEL = "ridge"
"""With the first feature kind (distances): the README's recommendation for a model to mirror with."""
PAPER_PCA = {"distances": 27, "landmarks": 17}
"""The paper's PCA dimensions, for its linear-regression configurations."""


def pca_default(kind: str, model: str) -> int:
    """PCA dimensions for a configuration (0: none): the paper's with linear regression, else all
    features (ridge regression copes with 2278 distances; distances + ridge is the README's model)."""
    return PAPER_PCA.get(kind, 0) if model == "linear" else 0
LEFT_WIDTH = 285


class TrainPage(TrainJobs, QWidget):
    """Dataset, extraction, analysis, evaluation and training (see the module docstring)."""

    dataset_chosen = Signal(str)
    """A dataset was opened here (its folder): the Emotions page is offered it."""
    model_saved = Signal(str)
    """A model file was trained and saved here (its path): the Mirror page is offered it."""
    job_finished = Signal(str, str)
    """A job ended: its name and its outcome (returned, errored, aborted)."""
    message = Signal(str, str)
    """(level, text) for the window's messages panel."""

    def __init__(self, reg: Registries, parent: QWidget | None = None):
        super().__init__(parent)
        self.reg = reg
        self.dataset: Dataset | None = None
        self.worker: Worker | None = None
        self.job_name = ""
        self.analysis: dict[str, Any] | None = None
        self.results: dict[str, Any] | None = None
        self.trained: tuple[Path, dict[str, Any]] | None = None
        self._running = False

        # dataset
        self.path = QLineEdit()
        self.path.setPlaceholderText("dataset folder")
        browse = QPushButton("Browse…")
        self.summary = WrappedLabel("no dataset chosen")
        # features
        self.extractor = QComboBox()
        for k in reg.extractors:
            if k.feature_file:          # a blendshape-only extractor has no feature file to write
                self.extractor.addItem(k.name, k.name)
        self.extract_button = QPushButton("Extract")
        self.extract_button.setToolTip("extract features of every frame with this extractor (resumes a partial file)")
        self.features_from = QComboBox()
        self.features_from.setToolTip("which feature file the analysis, evaluation and training use")
        # jobs
        self.analyze_button = QPushButton("Analyze")
        self.evaluate_button = QPushButton("Evaluate")
        self.evaluate_button.setToolTip("fit and score the paper's configurations, the baseline and ours, and the PCA sweep")
        self.progress = QProgressBar()
        self.progress.setTextVisible(True)
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress_label = WrappedLabel("")
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.setEnabled(False)
        # train
        self.kind = QComboBox()
        for k in FEATURE_KINDS:
            self.kind.addItem(k, k)
        self.model = QComboBox()
        for k in reg.regressors:
            self.model.addItem(k.name, k.name)
        if self.model.findData(DEFAULT_MODEL) >= 0:    # what the README recommends for mirroring
            self.model.setCurrentIndex(self.model.findData(DEFAULT_MODEL))
        self.pca = QSpinBox()
        self.pca.setRange(0, 500)
        self.pca.setValue(pca_default(self.kind.currentData(), self.model.currentData()))
        self.pca.setSpecialValueText("none")
        self.pca.setToolTip("reduce the features to this many dimensions first; none: all of them "
                            "(the paper used 27 for distances and 17 for landmarks with linear regression)")
        self.model_out = QLineEdit()
        self.model_out.setPlaceholderText("model file (.faceapp)")
        self.replace = QCheckBox("Replace an existing model file")
        self.replace.setToolTip("without it, training refuses a model file that exists (nothing is overwritten)")
        self.train_button = QPushButton("Train and save model")
        self.train_status = WrappedLabel("")

        left = QVBoxLayout()
        box = QGroupBox("Dataset")
        bl = QVBoxLayout(box)
        row = QHBoxLayout()
        row.addWidget(self.path, 1)
        row.addWidget(browse)
        bl.addLayout(row)
        bl.addWidget(self.summary)
        left.addWidget(box)
        box = QGroupBox("Features and evaluation")
        fl = QFormLayout(box)
        row = QHBoxLayout()
        row.addWidget(self.extractor, 1)
        row.addWidget(self.extract_button)
        fl.addRow("Extractor", row)
        fl.addRow("Use features of", self.features_from)
        row = QHBoxLayout()
        row.addWidget(self.analyze_button)
        row.addWidget(self.evaluate_button, 1)
        fl.addRow(row)
        row = QHBoxLayout()
        row.addWidget(self.progress, 1)
        row.addWidget(self.cancel_button)
        fl.addRow(row)
        fl.addRow(self.progress_label)
        left.addWidget(box)
        box = QGroupBox("Train one configuration")
        tl = QFormLayout(box)
        tl.addRow("Features", self.kind)
        tl.addRow("Model", self.model)
        tl.addRow("PCA dimensions", self.pca)
        tl.addRow("Save to", self.model_out)
        tl.addRow(self.replace)
        tl.addRow(self.train_button)
        tl.addRow(self.train_status)
        left.addWidget(box)
        left.addStretch(1)
        left_w = QWidget()
        left_w.setLayout(left)
        left_w.setFixedWidth(LEFT_WIDTH)
        # scrolled rather than squeezed: on a short screen the wrapped messages (a refused model
        # file's) would otherwise be cut to a line or two
        self.left_scroll = left_scroll = QScrollArea()
        left_scroll.setWidget(left_w)
        left_scroll.setWidgetResizable(True)
        left_scroll.setFrameShape(QFrame.Shape.NoFrame)
        left_scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        left_scroll.setFixedWidth(LEFT_WIDTH + left_scroll.verticalScrollBar().sizeHint().width())

        self.heatmap = HeatmapView()
        self.table = RmseTable()
        self.table.setToolTip("test RMSE on 0-255 (the paper's Table 2 in brackets; green: ours is lower)")
        self.bars = BarChart()
        self.sweep = SweepChart()
        self.eval_note = QLabel("")
        self.eval_note.setWordWrap(True)
        grid = QGridLayout()
        heat_title = title_label(self.heatmap.title)
        self.heatmap.title_changed.connect(heat_title.setText)
        grid.addLayout(titled(heat_title, self.heatmap), 0, 0)
        table_box = titled(title_label("<b>Test RMSE</b> (0-255) by actuator number; grey rows: the paper's Table 2"),
                            self.table)
        table_box.addWidget(self.eval_note)
        grid.addLayout(table_box, 0, 1)
        grid.addLayout(titled(title_label("<b>Per actuator</b>: ours (bars), the paper's (black dashes), "
                                      "mean baseline (dashed line)"), self.bars), 1, 0)
        grid.addLayout(titled(title_label("<b>PCA sweep</b>: distances + PCA <i>n</i> + linear regression"),
                               self.sweep), 1, 1)
        grid.setColumnStretch(0, 5)
        grid.setColumnStretch(1, 6)
        grid.setRowStretch(0, 1)
        grid.setRowStretch(1, 1)
        lay = QHBoxLayout(self)
        lay.addWidget(left_scroll)
        lay.addLayout(grid, 1)

        browse.clicked.connect(self._browse)
        self.path.editingFinished.connect(lambda: self.set_dataset(self.path.text()))
        follow_typed_path(self.path, self._typed_dataset)
        self.extract_button.clicked.connect(self.extract)
        self.analyze_button.clicked.connect(self.analyze)
        self.evaluate_button.clicked.connect(self.evaluate)
        self.cancel_button.clicked.connect(self.cancel)
        self.train_button.clicked.connect(self.train)
        self.kind.currentIndexChanged.connect(self._kind_changed)
        self.model.currentIndexChanged.connect(self._model_changed)
        self._enable()

    # -- dataset ----------------------------------------------------------------------------------
    def _kind_changed(self) -> None:
        kind = self.kind.currentData()
        if kind == "appearance" and self.model.findData("ridge") >= 0:
            self.model.setCurrentIndex(self.model.findData("ridge"))
        self._model_changed()

    def _model_changed(self) -> None:
        self.pca.setValue(pca_default(self.kind.currentData(), self.model.currentData()))

    def _typed_dataset(self, text: str) -> None:
        """A path typed and left alone: opened once it names a dataset folder (a half-typed one is
        not an error yet; Enter or leaving the field says why it cannot be opened)."""
        if (Path(text) / META_FILE).is_file() and (self.dataset is None or self.dataset.path != Path(text)):
            self.set_dataset(text)

    def _browse(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Dataset folder", self.path.text())
        if folder:
            self.set_dataset(folder)

    def set_dataset(self, folder: str | Path) -> bool:
        """Open a dataset, show its summary and whatever was computed on it before.  Another
        dataset than the last one clears what the page showed of the last one (its plots, its model
        file, "replace"), so nothing of it is taken for the new one's."""
        text = str(folder).strip()
        if self.path.text() != text:
            self.path.setText(text)
        before = self.dataset.path if self.dataset is not None else None
        self._clear_results()
        if not text:
            self.dataset = None
            self.summary.setText("no dataset chosen")
            self._forget_model(before, None)
            self._enable()
            return False
        try:
            ds = Dataset.open(text)
        except (UserError, OSError, ValueError) as exc:
            self.dataset = None
            self.summary.setText(red(error_text(exc)))
            self._forget_model(before, None)
            self._enable()
            return False
        self.dataset = ds
        self.summary.setText(dataset_summary(ds))
        if ds.path != before:
            self.dataset_chosen.emit(str(ds.path))
        self._fill_features()
        self._forget_model(before, ds)
        for rel, show in ((ANALYSIS_JSON, self.show_analysis), (RESULTS_JSON, self.show_results)):
            p = ds.path / rel
            if p.is_file():
                try:
                    show(json.loads(p.read_text(encoding="utf-8")))
                except (ValueError, KeyError, TypeError, OSError) as exc:
                    self.message.emit("warning", f"{p} cannot be shown: {exc}")
        self._enable()
        return True

    def _clear_results(self) -> None:
        self.analysis = self.results = None
        if not self.busy:   # the last job's outcome was the last dataset's
            self.progress_label.setText("")
            self.progress.setValue(0)
        self.heatmap.clear_analysis()
        for view in (self.table, self.bars, self.sweep):
            view.clear_results()
        self.eval_note.setText("")

    def _forget_model(self, before: Path | None, ds: Dataset | None) -> None:
        """A dataset other than ``before``: its own default model file, "replace" off again."""
        if ds is not None and ds.path == before and self.model_out.text():
            return
        self.model_out.setText(str(ds.path.parent / f"{ds.path.name}.faceapp") if ds is not None else "")
        self.replace.setChecked(False)
        self.trained = None
        self.train_status.setText("")

    def _fill_features(self) -> None:
        have = self.dataset.feature_extractors() if self.dataset is not None else []
        current = self.features_from.currentData()
        self.features_from.clear()
        self.features_from.addItem("automatic", None)
        for name in have:
            self.features_from.addItem(name, name)
        if current in have:
            self.features_from.setCurrentIndex(self.features_from.findData(current))

    def feature_extractor(self) -> str | None:
        return self.features_from.currentData()

    def labels(self) -> dict[str, str]:
        if self.dataset is None:
            return {}
        return {a.name: a.label for a in self.dataset.head.actuators}

    # -- jobs -------------------------------------------------------------------------------------
    @property
    def busy(self) -> bool:
        """A job runs (until its ``finished`` signal has been handled here)."""
        return self._running

    def _enable(self) -> None:
        has = self.dataset is not None
        has_features = has and bool(self.dataset.feature_extractors())
        for b in (self.extract_button,):
            b.setEnabled(has and not self.busy)
        for b in (self.analyze_button, self.evaluate_button, self.train_button):
            b.setEnabled(has_features and not self.busy)
        self.cancel_button.setEnabled(self.busy)
