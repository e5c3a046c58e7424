"""The window fits a 1280x800 screen (issue 24, findings 3 and 4): it opens no larger than the
screen, never widens itself on a page switch or a camera choice, and the Control page's camera row
shows every button whole, with the figures' frame rates kept."""
from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QRect  # noqa: E402
from PySide6.QtWidgets import QApplication, QWidget  # noqa: E402

from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.gui.pages import PAGE_NAMES  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from faceapp.util.settings import Settings  # noqa: E402

SCREEN = (1280, 800)


def window(qtbot) -> MainWindow:
    reg = registries()
    w = MainWindow(reg.heads.get("simulated"), reg, settings=Settings(), remember=False, autostart=False)
    qtbot.addWidget(w)
    return w


def shown_at(qtbot, size: tuple[int, int] = SCREEN) -> MainWindow:
    w = window(qtbot)
    w.resize(*size)
    w.show()
    settle()
    return w


def settle() -> None:
    """Let the posted layout requests run (a widening happens there)."""
    for _ in range(4):
        QApplication.processEvents()


def camera_row(w: MainWindow) -> list[QWidget]:
    c = w.camera
    widgets = [c.source, c.index, c.path, c.browse, c.start_button, c.stop_button, c.pause_button,
               c.back_button, c.next_button, c.extractor]
    return [x for x in widgets if x.isVisibleTo(w)]


def in_panel(w: MainWindow, widget: QWidget) -> QRect:
    return QRect(widget.mapTo(w.camera, widget.rect().topLeft()), widget.size())


def kinds(w: MainWindow) -> list[int]:
    model = w.camera.source.model()
    return [i for i in range(w.camera.source.count()) if model.item(i).isEnabled()]


def test_the_window_is_made_no_larger_than_the_screen(qtbot):
    w = window(qtbot)            # offscreen: the default 1400x900, fitted to a laptop's screen
    w.fit_to_screen(QRect(0, 0, *SCREEN))
    assert (w.width(), w.height()) == SCREEN
    w.resize(1000, 700)
    w.fit_to_screen(QRect(0, 0, *SCREEN))
    assert (w.width(), w.height()) == (1000, 700)          # a smaller window is left as it is


def test_page_switches_and_camera_kinds_never_widen_the_window(qtbot):
    w = shown_at(qtbot)
    for name in ("mirror", "control", *PAGE_NAMES, "control"):
        w.pages.show(name)
        settle()
        assert w.width() <= SCREEN[0], f"page {name}"
    for i in kinds(w):
        w.camera.source.setCurrentIndex(i)
        settle()
        assert w.width() <= SCREEN[0], w.camera.source.currentText()
        w.pages.show("mirror")
        settle()
        w.pages.show("control")
        settle()
        assert w.width() <= SCREEN[0], f"back from Mirror with {w.camera.source.currentText()}"
        dock = w.actuator_dock
        assert dock.isVisible() and dock.geometry().right() < w.width()    # on screen, whole


def test_every_camera_row_widget_is_whole_and_apart_at_1280(qtbot):
    w = shown_at(qtbot)
    w.pages.show("mirror")
    settle()
    w.pages.show("control")
    settle()
    panel = w.camera.rect()
    for i in kinds(w):
        w.camera.source.setCurrentIndex(i)
        settle()
        what = w.camera.source.currentText()
        row = camera_row(w)
        for x in row:
            r = in_panel(w, x)
            assert panel.contains(r), f"{what}: {x.__class__.__name__} {r} outside the panel {panel}"
            if x is not w.camera.path:   # the path field may shrink; buttons and pickers may not
                floor = x.minimumWidth() or x.minimumSizeHint().width()     # as Qt's layouts take it
                assert x.width() >= floor, f"{what}: {x.__class__.__name__} squashed to {x.width()} < {floor}"
        for a, b in itertools.combinations(row, 2):
            assert not in_panel(w, a).intersects(in_panel(w, b)), \
                f"{what}: {a.__class__.__name__} overlaps {b.__class__.__name__}"
        if w.camera.path.isVisibleTo(w):
            assert w.camera.path.width() >= 120 and w.camera.browse.text() == "Browse…"


def test_the_figures_keep_the_view_rate_at_1280(qtbot):
    w = shown_at(qtbot)
    w.camera.source.setCurrentIndex(w.camera.source.findData("video"))
    settle()
    # everything a playing video file with an extractor shows, as _update_figures builds it
    parts = [(1, "frame 1234/9000 operator_session_03.mp4"), (5, "view 29.8 fps"), (4, "camera 30.0 fps"),
             (3, "dlib68 21.4 ms/frame"), (2, "face found")]
    w.camera._show_figures(parts)
    assert w.camera.figures.text() == " · ".join(t for _, t in parts)


def test_a_long_frame_file_name_goes_before_the_view_rate(qtbot):
    w = shown_at(qtbot)
    where = "frame 2/3 " + "a_very_long_recording_session_name_" * 3 + "001.png"
    parts = [(0, "paused"), (1, where), (5, "view 29.8 fps"), (4, "camera 5.0 fps"),
             (3, "dlib68 21.4 ms/frame"), (2, "no face")]
    w.camera._show_figures(parts, {where: "frame 2/3"})
    assert w.camera.figures.text() == ("paused · frame 2/3 · view 29.8 fps · camera 5.0 fps · "
                                       "dlib68 21.4 ms/frame · no face")
    assert where in w.camera.figures.toolTip()


# -- what the Xvfb walk found in the same row ------------------------------------------------------------
def test_a_camera_kind_without_a_path_stops_the_old_camera(qtbot):
    w = shown_at(qtbot)
    w.camera.start()                                        # the simulated camera
    qtbot.waitUntil(lambda: w.camera.worker.running, timeout=5000)
    errors = len(w.messages.texts("error"))
    w.camera.source.setCurrentIndex(w.camera.source.findData("video"))
    assert not w.camera.worker.running                      # not the sim picture under "Video file"
    # and no error yet (walk of 2026-12-25: it was said in red before anything could be typed): a hint
    assert len(w.messages.texts("error")) == errors
    assert "Browse" in w.camera.view.placeholder.toPlainText()
    qtbot.wait(100)                                         # the display timer runs: the old picture stays away
    assert not w.camera.view.image.isVisible() and w.camera.view.placeholder.isVisible()
    w.camera.start()                                        # Start with no path named: that is told
    assert "pick a video file" in w.messages.texts("error")[-1]


def test_image_folder_chosen_over_a_video_path_still_opens_it(qtbot, tmp_path):
    video = tmp_path / "clip.mp4"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 30, (64, 48))
    for k in range(10):
        out.write(np.full((48, 64, 3), 20 * k, np.uint8))
    out.release()
    w = shown_at(qtbot)
    w.camera.source.setCurrentIndex(w.camera.source.findData("video"))
    w.camera.path.setText(str(video))
    w.camera.start()
    qtbot.waitUntil(lambda: w.camera.view.frames_shown > 0, timeout=5000)
    w.camera.source.setCurrentIndex(w.camera.source.findData("folder"))     # reopens the running camera
    def opened() -> int:
        return sum("camera open" in m for m in w.messages.texts("info"))

    def refused() -> list[str]:
        return [m for m in w.messages.texts("error") if "clip.mp4" in m]

    qtbot.waitUntil(lambda: opened() >= 2 or bool(refused()), timeout=5000)
    assert not refused() and opened() == 2


def test_a_long_mirror_source_title_does_not_widen_the_window(qtbot):
    """Found in the Xvfb walk: the Mirror page's Human title, a video path with the extractor's name,
    widened the window to 1322 px at 1280x800 and stayed so."""
    from faceapp.gui.mirror_page import _set_title

    w = shown_at(qtbot)
    w.pages.show("mirror")
    settle()
    mirror = next(p for p in w.findChildren(QWidget) if hasattr(p, "human_title"))
    text = "<b>Human</b>: /work/shared/data/video/" + "a_rather_long_clip_name_" * 6 + ".mp4, extractor dlib68"
    _set_title(mirror.human_title, text)
    _set_title(mirror.robot_title, "<b>Robot</b>: simulated, transport sim (virtual clock, 50 Hz)")
    settle()
    assert w.width() <= SCREEN[0] and w.minimumSizeHint().width() <= SCREEN[0]
    assert mirror.human_title.toolTip() == text
