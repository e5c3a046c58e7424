"""``faceapp gui --page NAME [--screenshot FILE]``: open a page with real content, and picture it.

- ``record``: the wizard sends its test pose, checks the camera, and stops on the protocol page,
  whose estimates are then measured on the given head's camera;
- ``train`` (``--dataset DIR``): the dataset's correlation heatmap and evaluation, computed (and saved
  in the dataset) when not there yet;
- ``mirror``, ``emotions``: a page that provides ``prepare_screenshot(done)`` is given the time it
  asks for (it calls ``done()``); otherwise, like a placeholder, it is pictured after a short pause.
  A page with ``open_options(dataset=..., model=...)`` gets ``--dataset`` and ``--model``.

The control page's screenshot (the first camera frame with landmarks) is :func:`faceapp.gui.app._screenshot`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from faceapp.util.errors import UserError

SETTLE_MS = 800
POLL_MS = 100


def open_page(window: Any, page: str, dataset: str | None = None, model: str | None = None,
              screenshot: bool = False) -> None:
    """Show ``page`` and hand it ``dataset`` / ``model``; refuse what the page cannot use."""
    pages = window.pages
    widget = pages.show(page)
    if page == "train":
        if dataset is None and screenshot:
            raise UserError("--page train --screenshot needs --dataset DIR (the dataset to show)")
        if dataset is not None and not pages.train.set_dataset(dataset):
            raise UserError(f"--dataset {dataset}: {pages.train.summary.text()}")
    opts = getattr(widget, "open_options", None)
    if callable(opts):
        opts(dataset=dataset, model=model)


def page_screenshot(app: Any, window: Any, page: str, path: Path, timeout: float) -> int:
    from PySide6.QtCore import QTimer

    outcome: dict[str, Any] = {}

    def finish(error: str = "") -> None:
        if outcome:
            return
        if error:
            outcome["error"] = error
        else:
            ok = bool(window.grab().save(str(path)))
            outcome["ok"] = ok
            if not ok:
                outcome["error"] = f"could not write the screenshot to {path}"
        window.close()
        app.quit()

    def ready() -> None:
        QTimer.singleShot(SETTLE_MS, finish)

    steps: Callable[[], str | None]
    if page == "record":
        steps = _record_steps(window.pages.record, ready)
    elif page == "train":
        steps = _train_steps(window.pages.train, ready)
    else:
        widget = window.pages.widgets[page]
        prepare = getattr(widget, "prepare_screenshot", None)
        if callable(prepare):
            prepare(ready)
        else:
            QTimer.singleShot(SETTLE_MS, ready)
        steps = lambda: None  # noqa: E731

    timer = QTimer()
    timer.setInterval(POLL_MS)

    def poll() -> None:
        error = steps()
        if error:
            timer.stop()
            finish(error)

    timer.timeout.connect(poll)
    timer.start()
    QTimer.singleShot(int(timeout * 1000), lambda: finish(f"the {page} page was not ready within {timeout:g} s"))
    app.exec()
    timer.stop()
    if not outcome.get("ok"):
        raise UserError(str(outcome.get("error", "the window closed before the screenshot was taken")))
    print(f"screenshot saved to {path}")
    return 0


def _record_steps(wizard: Any, ready: Callable[[], None]) -> Callable[[], str | None]:
    """Test pose, camera check, then the protocol page."""
    from faceapp.gui.record_page import PAGE_CAMERA

    state = {"stage": "start"}

    def step() -> str | None:
        stage = state["stage"]
        if stage == "start":
            wizard.head_page.run_test()
            state["stage"] = "testing"
        elif stage == "testing" and not wizard.busy():
            if not wizard.head_page.isComplete():
                return f"record page: {wizard.head_page.status.text()}"
            wizard.next()
            state["stage"] = "camera"
        elif stage == "camera" and wizard.currentId() == PAGE_CAMERA and wizard.camera_page.result is not None \
                and not wizard.busy():
            if not wizard.camera_page.isComplete():
                return f"record page: {wizard.camera_page.status.text()}"
            wizard.next()
            state["stage"] = "done"
            ready()
        elif stage == "camera" and wizard.currentId() == PAGE_CAMERA and not wizard.busy() \
                and wizard.camera_page.status.text().startswith("camera check failed"):
            return f"record page: {wizard.camera_page.status.text()}"
        return None

    return step


def _train_steps(train: Any, ready: Callable[[], None]) -> Callable[[], str | None]:
    """Analyze and evaluate the dataset unless it holds both results already."""
    state = {"stage": "start"}

    def step() -> str | None:
        if train.busy:
            return None
        if train.worker is not None and train.worker.outcome == "errored":
            return f"train page: {train.job_name} failed: {train.worker.error}"
        if state["stage"] == "done":
            return None
        if train.dataset is None:
            return "train page: no dataset"
        if train.analysis is None:
            if state["stage"] == "analyzing":
                return "train page: the analysis did not finish"
            state["stage"] = "analyzing"
            train.analyze()
        elif train.results is None:
            if state["stage"] == "evaluating":
                return "train page: the evaluation did not finish"
            state["stage"] = "evaluating"
            train.evaluate()
        else:
            state["stage"] = "done"
            ready()
        return None

    return step
