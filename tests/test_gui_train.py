"""The Train page: a small synthetic dataset is analysed, evaluated (event loop kept free), cancelled,
and one configuration is trained and saved; the results come back when the dataset is reopened."""
from __future__ import annotations

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QTimer  # noqa: E402

from faceapp.gui.train_page import TrainPage  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from helpers import LoopGaps  # noqa: E402
from synthetic_dataset import write_synthetic_dataset  # noqa: E402


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("ds") / "small", n_random=30, frames=False)


def make_page(qtbot) -> TrainPage:
    page = TrainPage(registries())
    qtbot.addWidget(page)
    page.resize(1200, 800)
    page.show()
    return page


def run_and_measure(qtbot, page: TrainPage, start, timeout_ms: int = 120000) -> LoopGaps:
    """Run a job of the page; returns its event-loop gaps (:class:`helpers.LoopGaps`)."""
    with LoopGaps() as loop:
        with qtbot.waitSignal(page.job_finished, timeout=timeout_ms) as sig:
            assert start() is not None
    assert sig.args[1] == "returned", page.progress_label.text()
    return loop


def test_train_page_analyzes_evaluates_and_trains(qtbot, small_dataset, tmp_path):
    page = make_page(qtbot)
    assert page.set_dataset(small_dataset)
    assert "30 random holds" in page.summary.text() and "sim" in page.summary.text()
    assert page.evaluate_button.isEnabled()

    run_and_measure(qtbot, page, page.analyze)
    assert page.analysis is not None and "AU10" in page.analysis["uncorrelated_aus"]
    assert len(page.heatmap.marks.data) == len(page.analysis["actuators"])   # the AU10 column is marked

    loop = run_and_measure(qtbot, page, page.evaluate)
    print(f"evaluate: {loop.report()}")
    assert max(loop.blocked()) < 0.25, f"event loop blocked: {loop.report()}"
    d = page.results
    assert d is not None and "distances+lr" in d["configurations"]
    assert page.table.rowCount() == len(d["configurations"]) + 4     # a paper row under each of the four
    assert page.table.item(0, page.table.columnCount() - 1).text() == f"{d['configurations']['aus+lr']['mean_rmse']:.1f}"
    assert page.table.item(1, 0).text() == "43.0"                    # the paper's AUs + LR, actuator 1
    assert len(page.sweep.listDataItems()) >= 1 and page.bars.listDataItems() is not None
    assert (small_dataset / "evaluation" / "results.json").is_file()

    page.kind.setCurrentIndex(page.kind.findData("distances"))
    page.pca.setValue(10)    # 24 training holds here
    out = tmp_path / "model.faceapp"
    page.model_out.setText(str(out))
    run_and_measure(qtbot, page, page.train)
    assert out.is_file() and str(out) in page.train_status.text()

    # reopened, the page shows what was computed before without running anything
    page2 = make_page(qtbot)
    page2.set_dataset(small_dataset)
    assert page2.analysis is not None and page2.results is not None and not page2.busy


def test_evaluation_can_be_cancelled(qtbot, small_dataset, tmp_path):
    import shutil

    ds = tmp_path / "copy"
    shutil.copytree(small_dataset, ds, ignore=shutil.ignore_patterns("evaluation", "analysis"))
    page = make_page(qtbot)
    page.set_dataset(ds)
    with qtbot.waitSignal(page.job_finished, timeout=120000) as sig:
        page.evaluate()
        QTimer.singleShot(300, page.cancel)
    assert sig.args[1] == "aborted"
    assert page.results is None and not (ds / "evaluation").exists()
    assert "cancelled" in page.progress_label.text()
    assert page.evaluate_button.isEnabled()


def test_bad_dataset_is_explained(qtbot, tmp_path):
    page = make_page(qtbot)
    assert not page.set_dataset(tmp_path / "nothing")
    assert not page.evaluate_button.isEnabled()
    assert page.summary.text()
