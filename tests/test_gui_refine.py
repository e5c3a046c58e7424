"""The Emotions page's Refine button (issue 21, item 4): it asks the method's child process for the
closed-loop rounds and sends the best pose to the head through the window's session (the safety
stage), showing the distance per round; a head other than the simulated one the dataset was
recorded on is refused with the command that refines there.

The child is replaced by an object answering ``refine`` at once (the rounds themselves are tested
in tests/test_refine.py), so no dataset is computed here."""
from __future__ import annotations

import threading

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import Qt  # noqa: E402

from faceapp.gui.emotions_job import Entry, Prepared  # noqa: E402
from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.plugins import registries  # noqa: E402


class Child:
    """Stands in for SolverProcess: ``refine`` returns a fixed best pose and its rounds."""

    def __init__(self, best: dict[str, float]):
        self.best = best
        self.asked: list[tuple[str, int]] = []

    def refine(self, spec, rounds, *, on_progress=None, stop: threading.Event | None = None):
        self.asked.append((spec, rounds))
        return dict(self.best), {"distances": [0.3, 0.25, 0.2, 0.18], "best_round": 3, "rounds": [],
                                 "verified": {"shots": 3, "computed": 0.31, "refined": 0.22, "returned": "refined"}}

    def close(self) -> None:
        pass

    def kill(self) -> None:
        pass


def page_on(qtbot, head_name: str, data_head_name: str):
    reg = registries()
    w = MainWindow(reg.heads.get(head_name), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.show()
    w.connection.set_head(w.session.head, kind="null")
    w.connection.connect_head()
    qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)
    page = w.pages.show("emotions")
    data_head = reg.heads.get(data_head_name)
    learned = list(data_head.learned_names)
    neutral = {a: float(data_head.actuator(a).neutral) for a in learned}
    full = {a: 100.0 for a in learned}
    entry = Entry("happy", "Happy", full, ["AU06", "AU12"], ["AU06", "AU12"])
    page.prep = Prepared("solve", "D", data_head, neutral, {"happy": entry})
    page.cache["happy"] = entry
    best = {a.name: float(a.neutral) for a in data_head.actuators}
    best.update({a: 140.0 + i for i, a in enumerate(learned)})
    page.solver = Child(best)
    page.choose("happy")
    return w, page, best


def test_refine_sends_the_best_pose_through_the_session(qtbot):
    w, page, best = page_on(qtbot, "simulated", "simulated")
    assert page.refine_button.isEnabled()
    writes: list[np.ndarray] = []
    t = w.session.link.transport
    write = t._write
    t._write = lambda pose: (writes.append(np.array(pose, float)), write(pose))[1]
    qtbot.mouseClick(page.refine_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: page.refine_worker is not None and not page.refine_worker.is_running, timeout=10000)
    qtbot.waitUntil(lambda: "refined" in page.shown_label.text(), timeout=5000)
    assert page.solver.asked == [("happy", 3)]
    head = w.session.head
    want = [best[a.name] for a in head.actuators]
    assert np.allclose(np.asarray(w.session.values, float), want)     # the page's command: the best pose
    assert "0.300 → 0.250 → 0.200 → 0.180" in page.shown_label.text()
    assert "shown again 3× each: computed 0.310, refined 0.220; kept the refined pose" in page.shown_label.text()
    # it reached the transport through the safety stage (ramped: the speed limit held on every write)
    qtbot.waitUntil(lambda: bool(writes) and np.allclose(writes[-1], want, atol=1.0), timeout=10000)
    assert len(writes) > 1
    page.solver = None


def test_refine_on_another_head_is_refused(qtbot):
    w, page, _ = page_on(qtbot, "alab-android", "alab-android")
    before = np.asarray(w.session.values, float).copy()
    assert page.refine() is None
    assert "faceapp emotions --refine" in page.shown_label.text()
    assert page.solver.asked == []
    assert np.allclose(np.asarray(w.session.values, float), before)
    page.solver = None


def test_refine_is_off_below_full_intensity(qtbot):
    w, page, _ = page_on(qtbot, "simulated", "simulated")
    page.intensity.setValue(60)
    assert not page.refine_button.isEnabled()
    page.intensity.setValue(100)
    assert page.refine_button.isEnabled()
    page.solver = None
