"""The Emotions page: it computes the solve method on a small synthetic dataset in a child process
(the event loop keeps running), an expression button sends its values through the window's session
and the transport's safety stage (the sliders follow), intensity 0 is neutral, a blend is solved,
"save as pose" reaches the Control page's pose list, a bad dataset is explained, Cancel ends a
computation.

Offscreen Qt with pytest-qt, the ``null`` transport of the A-Lab head (the synthetic dataset's head);
every write of the transport is logged to check the safety stage's speed limit.
"""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import Qt, QTimer  # noqa: E402

from faceapp.gui.emotions_job import blend_spec, values_at  # noqa: E402
from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.hardware.poses import PoseLibrary  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from helpers import LoopGaps  # noqa: E402
from synthetic_dataset import write_synthetic_dataset  # noqa: E402

COMPUTE_TIMEOUT_MS = 300_000
"""A wait, not a bound: a few seconds on an idle machine, over 120 s seen on CI's shared cores."""


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("emo") / "ds", n_random=60, hold_frames=2,
                                   frames=False)


def make_window(qtbot):
    reg = registries()
    w = MainWindow(reg.heads.get("alab-android"), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.resize(1280, 720)
    w.show()
    w.connection.set_head(w.session.head, kind="null")
    w.connection.connect_head()
    qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)
    page = w.pages.show("emotions")
    return w, page


def log_writes(transport) -> list[np.ndarray]:
    """Every pose the transport writes (after its safety stage), in order."""
    log: list[np.ndarray] = []
    write = transport._write

    def logged(pose):
        log.append(np.array(pose, dtype=float))
        write(pose)

    transport._write = logged
    return log


def compute(qtbot, page) -> LoopGaps:
    """Run Compute; returns its event-loop gaps (:class:`helpers.LoopGaps`)."""
    with LoopGaps() as loop:
        with qtbot.waitSignal(page.computed, timeout=COMPUTE_TIMEOUT_MS) as sig:
            qtbot.mouseClick(page.compute_button, Qt.MouseButton.LeftButton)
    assert sig.args[0] == "returned", page.progress_label.text()
    return loop


def test_expressions_reach_the_head_through_the_safety_stage(qtbot, dataset):
    w, page = make_window(qtbot)
    head = w.session.head
    assert not page.buttons["happy"].isEnabled()          # nothing computed yet
    assert page.set_dataset(str(dataset))
    loop = compute(qtbot, page)
    print(f"compute: {loop.report()}")
    assert max(loop.blocked()) < 0.25, f"event loop blocked: {loop.report()}"
    prep = page.prep
    assert prep.method == "solve" and set(prep.entries) == set(page.buttons)
    assert page.buttons["happy"].isEnabled() and "6 expressions" in page.progress_label.text()

    # a button: the session's pose (what the sliders show) and, ramped by the safety stage, the transport
    transport = w.session.link.transport
    qtbot.waitUntil(transport.settled, timeout=3000)
    log = log_writes(transport)
    qtbot.mouseClick(page.buttons["happy"], Qt.MouseButton.LeftButton)
    want = head.resolve(values_at(prep, prep.entries["happy"], head, 1.0))
    assert np.allclose(w.session.values, want)
    assert not np.allclose(want, head.neutral, atol=5)    # happy moves the face
    for a in head.actuators:
        assert w.actuators.rows[a.name].spin.value() == pytest.approx(want[head.index(a.name)], abs=0.51)
    qtbot.waitUntil(lambda: transport.settled() and transport.last_sent is not None
                    and np.allclose(transport.last_sent, want, atol=1e-6), timeout=5000)
    poses = np.array(log)
    assert ((poses >= head.mins - 1e-9) & (poses <= head.maxs + 1e-9)).all()
    step_limit = np.array(transport.safety.settings.max_speed) * transport.safety.interval
    steps = np.abs(np.diff(np.vstack([head.neutral, poses]), axis=0))
    assert (steps <= step_limit + 1e-6).all(), "a write jumped further than the speed limit allows"
    assert len(poses) > 1 and not np.allclose(poses[0], want)   # ramped, not slammed
    assert "Happy" in page.shown_label.text() and "12" in page.aus_label.text()
    qtbot.waitUntil(lambda: page.values.item(head.index("mouth_corner_up"), 2).text()
                    == f"{want[head.index('mouth_corner_up')]:.0f}", timeout=2000)

    # intensity: 0 is exactly neutral, 0.5 half way for every actuator
    page.intensity.setValue(0)
    assert np.allclose(w.session.values, head.neutral)
    page.intensity.setValue(50)
    assert np.allclose(w.session.values, head.resolve((head.neutral + want) / 2), atol=1e-6)
    page.intensity.setValue(100)

    # a blend with a second expression, solved on a thread with the prepared method
    spec = blend_spec("happy", "surprise", 0.4)
    assert spec == "happy=0.60,surprise=0.40"
    with qtbot.waitSignal(page.expression_shown, timeout=30_000) as sig:
        page.second.setCurrentIndex(page.second.findData("surprise"))
        page.mix.setValue(40)
    assert sig.args[0] == spec
    blended = page.cache[spec]
    assert set(blended.target_aus) == {"AU01", "AU02", "AU05", "AU06", "AU12", "AU26"}
    assert np.allclose(w.session.values, head.resolve(values_at(prep, blended, head, 1.0)))
    assert not np.allclose(w.session.values, want, atol=2)     # not just happy any more
    page.mix.setValue(0)                                         # weight 0: happy alone again
    assert np.allclose(w.session.values, want)

    # save as pose: into the head's library, listed on the Control page
    page.mix.setValue(40)
    qtbot.waitUntil(lambda: page.current is not None and page.current.name == spec, timeout=30_000)
    page.intensity.setValue(80)
    assert page.save_pose("delight_80") == "delight_80"
    assert w.poses.list.findItems("delight_80", Qt.MatchFlag.MatchExactly)
    saved = PoseLibrary(head).get("delight_80")
    assert np.allclose(saved, w.session.values)

    # something else moves the head (Esc): the page no longer claims to show the blend
    w._escape()
    assert page.current is None and "moved elsewhere" in page.shown_label.text()
    assert not page.save_button.isEnabled()


def test_bad_dataset_is_explained(qtbot, tmp_path):
    w, page = make_window(qtbot)
    assert not page.set_dataset(str(tmp_path / "nothing"))
    assert "no such folder" in page.summary.text()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert page.compute() is None                                 # nothing started for it
    page.set_dataset(str(empty))
    assert page.summary.text() and "color" in page.summary.text()
    assert not page.buttons["anger"].isEnabled() and page.compute_button.isEnabled()


def test_bad_model_file_and_table_are_explained(qtbot, dataset, tmp_path):
    from faceapp.live.expressions import user_table_path

    table = user_table_path()                     # a broken user table: the built-in one is used
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text("[expressions.smirk]\naus = [3]\n")
    w, page = make_window(qtbot)
    assert any("expressions.smirk.aus" in t for t in w.messages.texts("error"))
    assert set(page.buttons) == {"anger", "disgust", "fear", "happy", "sadness", "surprise"}
    page.open_options(dataset=None, model=str(tmp_path / "missing.faceapp"))
    assert page.method.currentData() == "paper" and page.model.isEnabled()
    page.set_dataset(str(dataset))
    assert page.compute() is None                 # refused before any training (issue 24, finding 9)
    assert "missing.faceapp" in page.progress_label.text() and "Traceback" not in page.progress_label.text()
    assert any("missing.faceapp" in t for t in w.messages.texts("error"))
    assert page.prep is None and not page.buttons["happy"].isEnabled()


def test_compute_can_be_cancelled(qtbot, dataset):
    w, page = make_window(qtbot)
    page.set_dataset(str(dataset))
    with qtbot.waitSignal(page.computed, timeout=30_000) as sig:
        assert page.compute() is not None
        assert page.cancel_button.isEnabled() and not page.compute_button.isEnabled()
        QTimer.singleShot(200, w._escape)                        # Esc cancels it
    assert sig.args[0] == "aborted"
    assert page.prep is None and "cancelled" in page.progress_label.text()
    assert page.compute_button.isEnabled() and not page.buttons["happy"].isEnabled()
