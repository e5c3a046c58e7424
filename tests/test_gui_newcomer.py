"""What a newcomer hit in the operator window (issue 15's list), each kept fixed."""
from __future__ import annotations

import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QPoint, QPointF, Qt  # noqa: E402
from PySide6.QtGui import QWheelEvent  # noqa: E402
from PySide6.QtWidgets import QApplication, QPlainTextEdit  # noqa: E402

from faceapp.gui import app as gui_app  # noqa: E402
from faceapp.gui.camera_panel import FOLDER_FPS, CameraChoice  # noqa: E402
from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.plugins import registries  # noqa: E402


def window(qtbot, head: str = "alab-android") -> MainWindow:
    reg = registries()
    w = MainWindow(reg.heads.get(head), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.show()
    return w


def connect(qtbot, w: MainWindow, kind: str) -> None:
    w.connection.set_head(w.session.head, kind=kind)
    w.connection.connect_head()
    qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)


def test_a_video_or_folder_camera_gets_an_extractor_that_sees_pixels(qtbot, tmp_path):
    w = window(qtbot, "simulated")
    w.camera.set_choice(CameraChoice.from_spec("sim", extractor="sim"))
    assert w.camera.extractor.currentText() == "sim"
    w.camera.set_choice(CameraChoice.from_spec(str(tmp_path / "clip.mp4"), extractor="sim"))
    assert w.camera.extractor.currentText() not in ("sim", "none")
    w.camera.set_choice(CameraChoice.from_spec(str(tmp_path), extractor="sim"))      # a folder
    assert w.camera.choice().source == "folder" and w.camera.extractor.currentText() != "sim"


def test_sim_transport_is_refused_for_a_real_head(qtbot):
    w = window(qtbot, "alab-android")
    w.connection.kind.setCurrentText("sim")
    w.connection.connect_head()
    assert w.connection.state == "error" and "only the simulated head" in w.connection.status.toolTip()
    assert not w.session.link.busy and not w.session.link.is_open
    w.connection.kind.setCurrentText("null")          # a new choice clears the old error
    assert w.connection.state == "disconnected"


def test_switching_heads_names_the_head_that_was_disconnected(qtbot):
    w = window(qtbot, "alab-android")
    connect(qtbot, w, "null")
    w.set_head(registries().heads.get("auflem-prototype"))
    qtbot.waitUntil(lambda: any("disconnected" in t for t in w.messages.texts()), timeout=20000)
    said = [t for t in w.messages.texts() if "disconnected" in t]
    assert said[-1].startswith("alab-android disconnected")


def test_wheel_moves_a_slider_only_when_it_has_focus(qtbot):
    w = window(qtbot)
    slider = w.actuators.rows["jaw_down"].slider
    w.actuators.rows["eyebrow_up"].spin.setFocus()

    def wheel():
        ev = QWheelEvent(QPointF(5, 5), QPointF(slider.mapToGlobal(QPoint(5, 5))), QPoint(0, 0), QPoint(0, 120),
                         Qt.MouseButton.NoButton, Qt.KeyboardModifier.NoModifier, Qt.ScrollPhase.NoScrollPhase,
                         False)
        QApplication.sendEvent(slider, ev)

    wheel()
    assert slider.value() == 0
    slider.setFocus()
    qtbot.waitUntil(slider.hasFocus, timeout=2000)
    wheel()
    assert slider.value() > 0


def test_typing_beyond_the_range_says_so_and_takes_the_limit(qtbot):
    w = window(qtbot)
    spin = w.actuators.rows["jaw_down"].spin
    spin.setFocus()
    spin.lineEdit().selectAll()
    qtbot.keyClicks(spin.lineEdit(), "300")
    assert spin.lineEdit().text() == "300"             # not silently 30
    qtbot.keyClick(spin.lineEdit(), Qt.Key.Key_Return)
    assert spin.value() == 255
    assert any("300 is above its limit 255" in t for t in w.messages.texts("warning"))


def test_a_new_camera_choice_clears_the_old_picture_and_folders_play_slowly(qtbot, tmp_path):
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.full((60, 80, 3), 40 * k, np.uint8))
    w = window(qtbot, "simulated")
    w.camera.set_choice(CameraChoice.from_spec(str(tmp_path), extractor="none"))
    w.camera.start()
    qtbot.waitUntil(lambda: w.camera.view.frames_shown > 0, timeout=5000)
    src = w.camera.worker.source
    assert src.fps == FOLDER_FPS and src.loop               # each picture stays, and the folder loops
    w.camera.stop()
    qtbot.waitUntil(lambda: not w.camera.worker.running, timeout=5000)
    w.camera._update_figures()
    assert w.camera.figures.text() == "camera stopped"      # no old frame rates
    w.camera.source.setCurrentIndex(w.camera.source.findData("webcam"))
    assert not w.camera.view.image.isVisible()               # the old picture is gone


def test_a_folder_pauses_and_steps_frame_by_frame(qtbot, tmp_path):
    """Pause holds the picture; the step buttons show the next and previous picture (wrapping
    around the folder); Play goes on.  Each picture's grey level names it."""
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"f{k}.png"), np.full((60, 80, 3), 40 * (k + 1), np.uint8))
    w = window(qtbot, "simulated")
    w.camera.set_choice(CameraChoice.from_spec(str(tmp_path), extractor="none"))
    assert w.camera.next_button.isVisibleTo(w) and w.camera.pause_button.isVisibleTo(w)
    w.camera.start()
    qtbot.waitUntil(lambda: w.camera.view.frames_shown > 0, timeout=5000)

    def shown() -> int:
        frame = w.camera.worker.latest().frame
        return int(frame.meta["position"])

    def grey() -> int:
        return int(w.camera.worker.latest().frame.image[0, 0, 0])

    qtbot.mouseClick(w.camera.pause_button, Qt.MouseButton.LeftButton)
    assert w.camera.worker.paused and w.camera.pause_button.text() == "Play"
    seq = w.camera.worker.latest().frame_seq
    time.sleep(3 / FOLDER_FPS)
    assert w.camera.worker.latest().frame_seq == seq              # held: no new picture while paused
    here = shown()
    qtbot.mouseClick(w.camera.next_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.camera.worker.latest().frame_seq == seq + 1, timeout=3000)
    assert shown() == (here + 1) % 3 and grey() == 40 * (shown() + 1)
    qtbot.mouseClick(w.camera.back_button, Qt.MouseButton.LeftButton)
    qtbot.mouseClick(w.camera.back_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.camera.worker.latest().frame_seq == seq + 3, timeout=3000)
    assert shown() == (here - 1) % 3 and grey() == 40 * (shown() + 1)
    w.camera._update_figures()
    assert w.camera.figures.text().startswith(f"paused · frame {shown() + 1}/3 f{shown()}.png")
    qtbot.mouseClick(w.camera.pause_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: w.camera.worker.latest().frame_seq >= seq + 5, timeout=5000)   # playing again
    w.camera.source.setCurrentIndex(w.camera.source.findData("webcam"))
    assert not w.camera.next_button.isVisibleTo(w)              # a live camera cannot step
    w.camera.stop()


def test_status_and_messages_fit_a_small_screen(qtbot):
    w = window(qtbot)
    assert w.minimumSizeHint().width() <= 1280
    w.resize(1280, 720)
    assert w.messages.lineWrapMode() == QPlainTextEdit.LineWrapMode.WidgetWidth
    connect(qtbot, w, "null")
    assert w.connection.status.width() > 100 and w.connection.status.x() + w.connection.status.width() <= 1280


def test_menus_have_connect_random_walk_about_and_shortcuts(qtbot):
    w = window(qtbot)
    menus = {m.title().replace("&", ""): [a.text() for a in m.actions()] for m in
             (a.menu() for a in w.menuBar().actions()) if m is not None}
    assert any("Connect" in t for t in menus["Head"]) and any("Random walk" in t for t in menus["Head"])
    assert {"About faceapp", "Keyboard shortcuts"} <= set(menus["Help"])
    assert any(t.startswith("Documentation") for t in menus["Help"])


def test_missing_xcb_libraries_give_a_hint(monkeypatch):
    import ctypes.util

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None if name == "xcb-cursor" else "lib.so")
    assert gui_app.missing_xcb_libraries() == ["libxcb-cursor0"]
    monkeypatch.setenv("QT_QPA_PLATFORM", "offscreen")
    assert gui_app.missing_xcb_libraries() == []


def test_screenshot_with_a_failing_camera_gives_up_at_once(tmp_path):
    start = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "faceapp", "gui", "--camera", "sim:bogus=1", "--timeout", "120",
                        "--screenshot", str(tmp_path / "x.png")], capture_output=True, text=True, timeout=100,
                       env={**__import__("os").environ, "QT_QPA_PLATFORM": "offscreen"})
    assert r.returncode == 2 and "the camera failed" in r.stderr and "unknown option 'bogus'" in r.stderr
    assert time.monotonic() - start < 100                  # it did not wait out --timeout 120
