"""What an operator found in the window (issue 24, findings 9 and 11), each kept fixed: the Emotions
page says what the head shows after Compute and refuses a bad AU model file at once; the pages pass
results on (the model just trained to the Mirror page, the Train page's dataset to the Emotions
page); a typed dataset path is read without Enter; the Train page starts at distances + ridge; help
texts speak to the operator, not in command-line flags; the heatmap's row labels are whole; F1 lists
Ctrl+1..5 and they switch pages; an error is said once; "1 frame".

Offscreen Qt with pytest-qt, real child processes, real model files on synthetic datasets."""
from __future__ import annotations

import re
import time
import zipfile

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QCoreApplication, QEvent, QObject, Qt  # noqa: E402
from PySide6.QtGui import QFont, QFontMetrics  # noqa: E402
from PySide6.QtWidgets import QAbstractButton, QLabel, QLineEdit, QWidget  # noqa: E402

from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from faceapp.util.errors import UserError  # noqa: E402
from faceapp.util.settings import Settings  # noqa: E402
from synthetic_dataset import write_synthetic_dataset  # noqa: E402

COMPUTE_TIMEOUT_MS = 300_000
"""Generous: Compute and Train take seconds on a quiet machine, minutes on a loaded one."""
FLAG = re.compile(r"--[a-z]|`faceapp |see faceapp\.|faceapp\.[a-z]+\.")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    # 30 random holds, the fewest the learning stage takes, one frame each: Compute stays short
    return write_synthetic_dataset(tmp_path_factory.mktemp("round24") / "ds", n_random=30, hold_frames=1,
                                   frames=False)


def window(qtbot, head: str = "alab-android", connect: bool = False) -> MainWindow:
    reg = registries()
    w = MainWindow(reg.heads.get(head), reg, settings=Settings(), remember=False, autostart=False)
    qtbot.addWidget(w)
    w.resize(1280, 800)
    w.show()
    w.activateWindow()
    if connect:
        w.connection.set_head(w.session.head, kind="null")
        w.connection.connect_head()
        qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)
    return w


def assert_whole(*labels: QLabel) -> None:
    """Each wrapped label is as tall as its text needs at its width (no line cut off)."""
    for label in labels:
        need = label.heightForWidth(label.width())
        assert label.height() >= need, (label.text(), label.height(), need)


def compute(qtbot, page) -> None:
    with qtbot.waitSignal(page.computed, timeout=COMPUTE_TIMEOUT_MS) as sig:
        assert page.compute() is not None
    assert sig.args[0] == "returned", page.progress_label.text()


# -- 9: the Emotions page after Compute, and a bad AU model file ------------------------------------------
def test_after_compute_the_page_says_what_the_head_shows(qtbot, dataset):
    w = window(qtbot, connect=True)
    page = w.pages.show("emotions")
    assert page.set_dataset(str(dataset))
    compute(qtbot, page)
    assert page.shown_label.text() == "neutral"          # nothing chosen yet: the head is at neutral
    page.choose("happy")
    shown = page.sent
    assert shown is not None and "Happy" in page.shown_label.text()

    compute(qtbot, page)                                 # again: the head still shows happy
    text = page.shown_label.text()
    assert "neutral" not in text and "Happy" in text, text
    assert page.current is not None and page.current.name == "happy"
    head = w.session.head
    assert np.allclose(w.session.values, [page.sent[a.name] for a in head.actuators])   # what the page says
    assert page.save_button.isEnabled()

    w.session.set_value(head.actuators[0].name, head.actuators[0].max)    # moved elsewhere, then computed
    compute(qtbot, page)
    assert "neutral" not in page.shown_label.text(), page.shown_label.text()
    w.shutdown()


def test_paper_method_refuses_a_bad_model_file_before_any_work(qtbot, dataset, tmp_path):
    from faceapp.learn.modelfile import FORMAT, MANIFEST

    w = window(qtbot)
    page = w.pages.show("emotions")
    corrupt = tmp_path / "corrupt.faceapp"
    corrupt.write_bytes(b"PK\x03\x04 half a model file, the rest lost")
    distances = tmp_path / "distances.faceapp"
    with zipfile.ZipFile(distances, "w") as zf:
        zf.writestr(MANIFEST, '{"format": "%s", "format_version": 1, "meta": {"feature_kind": "distances"}}'
                    % FORMAT)
    assert page.set_dataset(str(dataset))
    page.method.setCurrentIndex(page.method.findData("paper"))
    for model, said in ((corrupt, "not a ZIP archive"), (distances, "'distances' features")):
        page.model.setText(str(model))
        errors_before = len(w.messages.texts("error"))
        t0 = time.monotonic()
        assert page.compute() is None                     # no child process, no dataset read
        assert time.monotonic() - t0 < 2.0
        assert not page.busy and page.compute_button.isEnabled()
        label = page.progress_label.text()
        assert str(model) in label and said in label, label
        errors = w.messages.texts("error")[errors_before:]
        assert len(errors) == 1 and str(model) in errors[0]          # said once in the messages too
        assert "File is not a zip file" not in label + errors[0]     # no raw exception text
    w.shutdown()


# -- 11: results passed on between the pages ---------------------------------------------------------------
def test_train_page_passes_its_dataset_to_emotions_and_its_model_to_mirror(qtbot, tmp_path):
    ds = write_synthetic_dataset(tmp_path / "ds", n_random=30, frames=False)
    w = window(qtbot, head="simulated")
    emotions, mirror = w.pages.widgets["emotions"], w.pages.widgets["mirror"]
    train = w.pages.show("train")
    assert train.set_dataset(ds)
    assert emotions.path.text() == str(ds) and str(ds.name) in emotions.summary.text()

    out = tmp_path / "fresh.faceapp"
    train.model_out.setText(str(out))
    train.kind.setCurrentIndex(train.kind.findData("distances"))
    with qtbot.waitSignal(train.job_finished, timeout=COMPUTE_TIMEOUT_MS) as sig:
        assert train.train() is not None
    assert sig.args == ["Train", "returned"], train.progress_label.text()
    named = [label.text() for label in train.findChildren(QLabel) if str(out) in label.text()]
    assert named == [train.train_status.text()], named           # the file named once on the page
    qtbot.wait(50)
    assert_whole(train.progress_label, train.train_status)
    assert mirror.form.model_edit.text() == str(out)
    assert mirror.form.model_info.text()                        # its manifest was read
    assert any("model just trained" in t for t in w.messages.texts("info"))

    other = write_synthetic_dataset(tmp_path / "other", n_random=6, frames=False)
    emotions.path.setText("")
    compute_started = emotions.busy
    assert train.set_dataset(other) and emotions.path.text() == str(other) and not compute_started
    w.shutdown()


def test_a_typed_dataset_path_is_read_without_enter(qtbot, tmp_path):
    ds = write_synthetic_dataset(tmp_path / "typed", n_random=6, frames=False)
    w = window(qtbot)
    for name in ("train", "emotions"):
        page = w.pages.show(name)
        page.path.clear()
        page.path.setFocus()
        qtbot.keyClicks(page.path, str(ds))                  # no Enter, and the focus stays
        qtbot.waitUntil(lambda p=page: str(ds.name) in p.summary.text(), timeout=5000)
    assert w.pages.train.dataset is not None and w.pages.train.dataset.path == ds
    half = str(ds)[:-2]                                      # half-typed: no error shown meanwhile
    page = w.pages.show("train")
    page.path.clear()
    qtbot.keyClicks(page.path, half)
    qtbot.wait(1200)
    assert "color" not in page.summary.text()
    w.shutdown()


def test_train_page_defaults_to_the_readme_model(qtbot):
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert "defaults to distances +\nridge" in readme or "defaults to distances + ridge" in readme
    w = window(qtbot)
    page = w.pages.train
    assert (page.kind.currentData(), page.model.currentData(), page.pca.value()) == ("distances", "ridge", 0)
    page.model.setCurrentIndex(page.model.findData("linear"))       # the paper's configuration
    assert page.pca.value() == 27
    w.shutdown()


def test_help_texts_speak_to_the_operator(qtbot, tmp_path):
    import json

    from faceapp.gui.record_page import param_widget          # the Mirror page's form fields too
    from faceapp.learn.modelfile import FORMAT, MANIFEST
    from faceapp.live.mirror_settings import MIN_CUTOFF, MIRROR_PARAMS

    for p in MIRROR_PARAMS:
        tip = param_widget(p, p.default).toolTip()
        assert not FLAG.search(tip), (p.name, tip)
    assert param_widget(MIN_CUTOFF, MIN_CUTOFF.default).toolTip() == "cutoff of a still face (smoothing “one-euro”)"
    w = window(qtbot)
    form = w.pages.widgets["mirror"].form                      # the Mirror form's labels say the same
    labels = {form.settings_form.labelForField(field).toolTip(): name for name, field in form.fields.items()}
    assert "cutoff of a still face (smoothing “one-euro”)" in labels
    assert "Record to" in form.record.text() and "mirror.csv" in form.record.toolTip()
    model = tmp_path / "m.faceapp"                             # a model's test RMSE: one decimal
    head = registries().heads.get("simulated")
    meta = {"head": head.to_dict(), "feature_kind": "distances", "model": "ridge", "extractor": "sim",
            "actuators": list(head.learned_names), "test_mean_rmse": 15.5427}
    with zipfile.ZipFile(model, "w") as zf:
        zf.writestr(MANIFEST, json.dumps({"format": FORMAT, "format_version": 1, "meta": meta}))
    form.set_model(str(model))
    assert "test RMSE 15.5" in form.model_info.text() and "15.54" not in form.model_info.text(), form.model_info.text()
    for name in ("record", "train", "mirror", "emotions"):
        page = w.pages.widgets[name]
        texts = []
        for widget in page.findChildren(QWidget):
            texts.append(widget.toolTip())
            if isinstance(widget, (QLabel, QAbstractButton)):
                texts.append(widget.text())
            if isinstance(widget, QLineEdit):
                texts.append(widget.placeholderText())
        page_texts = [t for t in texts if FLAG.search(t or "")]
        assert not page_texts, (name, page_texts)
    # a switch's help ("--sobol": "... instead of uniform") said as the help of the choice it makes,
    # beside a field whose default is the other choice
    protocol = w.pages.record.protocol_page
    for param, choice in (("sampler", "sobol"), ("image_format", "png")):
        field = protocol.fields[param]
        rows = [protocol.form.itemAt(i, protocol.form.ItemRole.FieldRole).layout() for i in range(protocol.form.rowCount())]
        row = next(r for r in rows if r is not None and r.indexOf(field) >= 0)
        beside = [row.itemAt(i).widget().text() for i in range(row.count())
                  if isinstance(row.itemAt(i).widget(), QLabel)]
        assert len(beside) == 1 and beside[0].startswith(f"“{choice}”: "), (param, beside)
        assert field.toolTip() == beside[0]
    assert not FLAG.search(w.pages.widgets["emotions"].summary.text() or "")
    w.shutdown()


def test_heatmap_row_labels_are_whole(qtbot):
    from faceapp.gui.train_page import HeatmapView

    view = HeatmapView()
    qtbot.addWidget(view)
    view.resize(600, 400)
    view.show()
    qtbot.wait(50)
    for side in ("left", "bottom"):                            # empty: no numbers, no "(x0.001)" scale
        empty = view.plot.getAxis(side)
        assert empty._tickLevels == [[]] and "x0." not in empty.labelString(), (side, empty.labelString())
    head = registries().heads.get("auflem-prototype")          # the longest labels of the heads
    acts, aus = [a.name for a in head.actuators], ["AU01", "AU02", "AU12"]
    labels = {a.name: a.label for a in head.actuators}
    view.show_analysis({"actuators": acts, "aus": aus, "uncorrelated_aus": [],
                        "correlation": {a: {u: 0.3 for u in aus} for a in acts}}, labels)
    qtbot.wait(50)
    axis = view.plot.getAxis("left")
    shown = [text for _pos, text in axis._tickLevels[0]]
    assert shown == [labels[a] for a in acts]                  # whole, no "…"
    font = axis.style.get("tickFont") or QFont()
    widest = max(QFontMetrics(font).horizontalAdvance(t) for t in shown)
    assert axis.width() >= widest + axis.style["tickTextOffset"][0]
    view.clear_analysis()
    assert axis.fixedWidth is None and axis._tickLevels == [[]]


def test_f1_lists_the_page_shortcuts_and_they_switch_pages(qtbot):
    from faceapp.gui.pages import PAGE_NAMES, TITLES

    w = window(qtbot)
    listed = dict(w.SHORTCUTS)
    key = next((k for k in listed if k.startswith("Ctrl+1")), None)
    assert key is not None and key.endswith(f"Ctrl+{len(PAGE_NAMES)}")
    assert all(TITLES[n] in listed[key] for n in PAGE_NAMES)
    w.pages.show("train")
    w.pages.train.path.setFocus()                                # typing focus in a field
    qtbot.waitUntil(w.pages.train.path.hasFocus, timeout=2000)
    for i, name in enumerate(PAGE_NAMES):
        qtbot.keyClick(w.focusWidget() or w, getattr(Qt.Key, f"Key_{i + 1}"), Qt.KeyboardModifier.ControlModifier)
        assert w.pages.current == name
    w.shutdown()


def test_a_failed_training_is_said_once(qtbot, tmp_path):
    ds = write_synthetic_dataset(tmp_path / "ds", n_random=6, frames=False)
    w = window(qtbot)
    page = w.pages.show("train")
    assert page.set_dataset(ds)
    reason = "model file x.faceapp: the disk is full"
    def failing(*, on_progress, stop) -> None:   # as the training's child process reports a failure
        raise UserError(reason)

    before = len(w.messages.texts("error"))
    with qtbot.waitSignal(page.job_finished, timeout=10_000):
        page._run("Train", failing, done=page._trained)
    shown = [label.text() for label in page.findChildren(QLabel) if reason in label.text()]
    assert shown == [page.train_status.text()], shown             # under the Train button only
    errors = w.messages.texts("error")[before:]
    assert len(errors) == 1 and reason in errors[0]
    qtbot.wait(50)
    assert_whole(page.progress_label, page.train_status)          # wrapped, not cut to a line
    w.shutdown()


def test_one_frame_is_one_frame(tmp_path):
    from faceapp.data.dataset import Dataset
    from faceapp.gui.train_page import dataset_summary

    ds = write_synthetic_dataset(tmp_path / "one", n_random=1, hold_frames=1, frames=False)
    text = dataset_summary(Dataset.open(ds))
    assert "hold 1 frame," in text and "1 random hold," in text and "1 frames" not in text, text


def test_rmse_table_cells_are_whole(qtbot):
    from faceapp.gui.train_page import RmseTable

    table = RmseTable()
    qtbot.addWidget(table)
    table.resize(470, 240)                                    # its size beside the heatmap at 1280 px
    table.show()
    acts = [f"a{i}" for i in range(1, 10)]
    rmse = {a: 101.44 + i for i, a in enumerate(acts)}
    table.show_results({"actuators": acts, "actuator_labels": acts, "best": "mean",
                        "configurations": {"mean": {"label": "mean", "rmse": rmse, "mean_rmse": 105.0}}})
    qtbot.wait(50)
    metrics = table.fontMetrics()
    for c in range(table.columnCount()):
        item = table.item(0, c)
        assert metrics.horizontalAdvance(item.text()) + 4 <= table.columnWidth(c), (item.text(), table.columnWidth(c))




# -- 1: typed values kept in the Record wizard ----------------------------------------------------------------
class _Hides(QObject):
    """Counts the hide events a widget gets: QWizard hides its page area around every button update
    (each ``completeChanged``), and a spin box hidden while it is typed in rewrites its text from its
    value ("0.1" became "0.100 s", so the "5" of "0.15" landed after the unit and was refused)."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def eventFilter(self, obj, event) -> bool:  # noqa: N802 - Qt's name
        if event.type() == QEvent.Type.Hide:
            self.count += 1
        return False


def type_into(qtbot, window, field, typed: str, target=None) -> None:
    target = target or field
    field.setFocus()
    if hasattr(field, "lineEdit"):
        field.lineEdit().selectAll()
    else:
        field.selectAll()
    qtbot.waitUntil(window.isActiveWindow, timeout=5000)
    assert field.hasFocus()
    for ch in typed:
        qtbot.keyClick(target, ch)
        qtbot.wait(20)


def test_typing_a_decimal_in_the_record_protocol_keeps_it(qtbot, tmp_path):
    from faceapp.gui.record_page import PAGE_CAMERA, PAGE_OUTPUT, PAGE_PROTOCOL

    QCoreApplication.sendPostedEvents(None, QEvent.Type.DeferredDelete)
    w = window(qtbot, head="simulated")
    qtbot.waitUntil(w.isActiveWindow, timeout=5000)
    wizard = w.pages.show("record")
    wizard.head_page.skip.setChecked(True)
    wizard.next()
    assert wizard.currentId() == PAGE_CAMERA
    camera = wizard.camera_page
    qtbot.waitUntil(lambda: camera.result is not None and not wizard.busy(), timeout=30000)   # it checks itself
    wizard.next()
    assert wizard.currentId() == PAGE_PROTOCOL
    page = wizard.protocol_page
    for name, typed, value in (("settle", "0.3", 0.3), ("neutral_ratio", "0.5", 0.5), ("settle", "0.15", 0.15),
                               ("random_frames", "200", 200), ("hold_frames", "12", 12), ("seed", "345", 345)):
        field = page.fields[name]
        hides = _Hides()
        field.installEventFilter(hides)
        type_into(qtbot, w, field, typed, field.lineEdit())
        field.removeEventFilter(hides)
        assert field.value() == pytest.approx(value), (name, field.lineEdit().text())
        assert field.hasFocus(), name
        assert hides.count == 0, name                 # the page area was not hidden under the typing
    values = page.values()
    assert (values["settle"], values["neutral_ratio"], values["random_frames"], values["hold_frames"],
            values["seed"]) == (pytest.approx(0.15), pytest.approx(0.5), 200, 12, 345)
    assert "frames" in page.estimate_label.text() and page.isComplete()

    # a camera check that ends while the operator types on (with the checks skipped, Next does not
    # wait for the one the camera page starts): its result reaches the estimate, not the field
    field = page.fields["settle"]
    type_into(qtbot, w, field, "0.1", field.lineEdit())
    camera.result = None
    camera.run_check()
    qtbot.waitUntil(lambda: camera.result is not None and not wizard.busy(), timeout=30000)
    assert field.lineEdit().text() == "0.1 s" and field.hasFocus()
    qtbot.keyClick(field.lineEdit(), "5")
    assert field.value() == pytest.approx(0.15), field.lineEdit().text()
    assert wizard.currentId() == PAGE_PROTOCOL and page.isComplete()

    wizard.next()                                     # the output folder, typed (each key re-checks it)
    assert wizard.currentId() == PAGE_OUTPUT
    out = tmp_path / "typed ds"
    path = wizard.output_page.path
    path.clear()
    type_into(qtbot, w, path, str(out))
    assert path.text() == str(out) and path.hasFocus()
    assert wizard.output_page.isComplete(), wizard.output_page.status.text()
    assert wizard.output_page.request().params["settle"] == pytest.approx(0.15)

    # found in the walk of 2026-12-25: Back and Next again put the head's settle time (0.25 s) back
    wizard.back()
    wizard.back()
    assert wizard.currentId() == PAGE_CAMERA
    wizard.next()
    assert wizard.currentId() == PAGE_PROTOCOL
    assert page.fields["settle"].value() == pytest.approx(0.15)
    w.shutdown()


def test_the_protocol_page_warns_when_training_would_have_too_few_poses(qtbot):
    """Found in the walk of 2026-12-25: 8 random poses recorded without a word, then training refused
    with "only 8 of 8 random holds have a detected face", which reads like a face-detection fault."""
    from faceapp.gui.record_page import PAGE_PROTOCOL
    from faceapp.learn.training import MIN_HOLDS

    w = window(qtbot, head="simulated")
    wizard = w.pages.show("record")
    wizard.head_page.skip.setChecked(True)
    wizard.next()
    qtbot.waitUntil(lambda: wizard.camera_page.result is not None and not wizard.busy(), timeout=30000)
    wizard.next()
    assert wizard.currentId() == PAGE_PROTOCOL
    page = wizard.protocol_page
    page.set_values({"random_frames": 8})
    assert f"training needs at least {MIN_HOLDS}" in page.estimate_label.text()
    assert page.isComplete()                      # a warning, not a refusal
    page.set_values({"random_frames": MIN_HOLDS})
    assert "training needs" not in page.estimate_label.text()
    w.shutdown()


def test_the_run_page_tells_when_the_head_missed_its_commands(qtbot, tmp_path):
    """Found in the walk of 2026-12-25: read-back mismatches were written to dataset.json only."""
    from faceapp.data.record.loop import RecordResult

    w = window(qtbot, head="simulated")
    run = w.pages.show("record").run_page
    said = ["step 12: jaw_down at 140, commanded 190 (tolerance 8)", "step 30: jaw_down at 90, commanded 60"]
    res = RecordResult(tmp_path, "complete", 64, 64, 64, 1.0, 5.0, 1000, warnings=said)
    run._returned({"result": res, "summary": {}, "warnings": []})
    text = run.info.text()
    assert "2 steps where the head did not reach its command" in text and said[0] in text
    assert "1 more, listed in dataset.json" in text
    res = RecordResult(tmp_path, "complete", 64, 64, 64, 1.0, 5.0, 1000)
    run.info.setText("")
    run._returned({"result": res, "summary": {}, "warnings": []})
    assert "did not reach" not in run.info.text()
    w.shutdown()
