"""The camera view: frames from a worker thread, the 68-point overlay, slow extractors, files.

Uses the simulated head, its camera and its ``sim`` extractor when they are registered; the
synthetic source below stands in only for the slow-extractor and failure cases, where the test
needs an extractor that misbehaves on purpose.
"""
from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

pytest.importorskip("PySide6")   # the GUI tests skip where Qt (or pytest-qt) is not installed
pytest.importorskip("pytestqt")

from PySide6.QtCore import QTimer  # noqa: E402
from PySide6.QtGui import QImage  # noqa: E402

from faceapp.hardware.camera import Frame, FrameSource, FrameSourceKind  # noqa: E402
from faceapp.features.extractor import Extractor, ExtractorKind  # noqa: E402
from faceapp.gui.camera_panel import CameraChoice  # noqa: E402
from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.gui.overlay_geometry import CONTOURS, contour_polyline, pose_axes  # noqa: E402
from faceapp.gui.overlay_item import BOX_COLOR, DOT_COLOR  # noqa: E402
from faceapp.data.observation import Observation  # noqa: E402
from faceapp.plugins import registries  # noqa: E402


class SyntheticFace(FrameSource):
    """A drawn oval that drifts, with its 68 'landmarks' on the outline as ground truth."""

    kind = "synthetic"
    fps = 60.0

    def __init__(self):
        self.i = 0

    def read(self) -> Frame:
        t = self.i / self.fps
        img = np.full((240, 320, 3), 40, np.uint8)
        cx, cy = 160 + 30 * np.sin(t), 120.0
        cv2.ellipse(img, (int(cx), int(cy)), (60, 80), 0, 0, 360, (120, 160, 210), -1)
        ang = np.linspace(0, 2 * np.pi, 68, endpoint=False)
        pts = np.c_[cx + 55 * np.cos(ang), cy + 75 * np.sin(ang)]
        truth = Observation(success=True, confidence=1.0, landmarks_2d=pts, pose_r=np.zeros(3),
                            pose_t=np.array([0.0, 0.0, 600.0]), face_box=(cx - 60, cy - 80, 120, 160))
        self.i += 1
        return Frame(img, t, self.i, truth=truth)


class Truth(Extractor):
    threads: set[str] = set()  # names of the threads extract() ran on

    def __init__(self, delay: float = 0.0, fail: bool = False):
        self.delay, self.fail = delay, fail

    def extract(self, frame: Frame) -> Observation:
        Truth.threads.add(threading.current_thread().name)
        if self.fail:
            raise RuntimeError("model file is corrupt")
        if self.delay:
            time.sleep(self.delay)
        return frame.truth


def registries_with_synthetic():
    reg = registries()
    reg.frame_sources.add(FrameSourceKind("synthetic", "test oval", lambda s: s == "synthetic",
                                          lambda spec, head=None, transport=None, **o: SyntheticFace()),
                          plugin="test")
    reg.extractors.add(ExtractorKind("truth", "ground truth", lambda **o: Truth()), plugin="test")
    reg.extractors.add(ExtractorKind("slow", "0.25 s per frame", lambda **o: Truth(delay=0.25)), plugin="test")
    reg.extractors.add(ExtractorKind("broken", "raises", lambda **o: Truth(fail=True)), plugin="test")
    reg.extractors.add(ExtractorKind("absent", "not installed", lambda **o: Truth(),
                                     available=lambda: "install the absent package"), plugin="test")
    return reg


def synthetic_window(qtbot, extractor: str) -> MainWindow:
    reg = registries_with_synthetic()
    w = MainWindow(reg.heads.get("alab-android"), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.show()
    w.camera.extractor.setCurrentText(extractor)
    w.camera.start(opener=SyntheticFace, describe="synthetic")
    return w


def sim_window(qtbot) -> MainWindow:
    """The window as ``faceapp gui`` opens it: simulated head, sim transport on real time, sim
    camera, sim extractor (all chosen by default)."""
    reg = registries()
    w = MainWindow(reg.heads.get("simulated"), reg, remember=False)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitUntil(lambda: w.camera.view.landmark_frames_shown > 0, timeout=20000)
    return w


def test_camera_view_shows_the_simulated_camera_with_68_landmarks(qtbot):
    w = sim_window(qtbot)
    view = w.camera.view
    assert w.camera.choice() == CameraChoice(source="sim", extractor="sim")
    assert w.connection.state == "connected" and "sim" in w.connection.status.text()
    assert view.image.image.shape == (480, 640, 3)
    obs = view.last_observation
    assert obs.success and obs.landmarks_2d.shape == (68, 2)
    np.testing.assert_allclose(view.overlay.landmarks, obs.landmarks_2d)
    assert all(view.overlay.shows(k) for k in ("landmarks", "contours", "box"))
    shown = view.frames_shown
    qtbot.waitUntil(lambda: view.frames_shown >= shown + 10, timeout=5000)     # it is live


def test_landmarker_frames_draw_their_face_box_and_no_dots(qtbot):
    """The landmarker gives blendshapes and a face box, no 68 points: the view draws the box only."""
    w = sim_window(qtbot)
    view = w.camera.view
    w.camera.extractor.setCurrentText("landmarker")
    qtbot.waitUntil(lambda: view.last_observation is not None and view.last_observation.has_blendshapes,
                    timeout=20000)
    obs = view.last_observation
    assert obs.success and not np.isfinite(obs.landmarks_2d).any()
    assert view.overlay.shows("box") and not view.overlay.shows("landmarks") and not view.overlay.shows("pose")
    qtbot.waitUntil(lambda: overlay_pixels(view, BOX_COLOR) > 200, timeout=3000)
    assert overlay_pixels(view, DOT_COLOR) < 10


def test_slider_moves_the_simulated_face_on_camera(qtbot):
    w = sim_window(qtbot)

    def lip_gap() -> float:
        pts = w.camera.view.last_observation.landmarks_2d
        return float(pts[66, 1] - pts[62, 1])                   # inner lips, bottom minus top

    before = lip_gap()
    w.actuators.rows["jaw_down"].slider.setValue(255)
    transport = w.session.link.transport
    qtbot.waitUntil(lambda: transport.last_sent[w.session.head.index("jaw_down")] == 255, timeout=3000)
    qtbot.waitUntil(lambda: lip_gap() > before + 15, timeout=5000)


def test_slow_extractor_never_holds_up_the_picture_or_the_window(qtbot):
    Truth.threads.clear()
    w = synthetic_window(qtbot, "slow")
    view, worker = w.camera.view, w.camera.worker
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.monotonic()))
    timer.start(10)
    qtbot.waitUntil(lambda: worker.stats().extractions >= 3, timeout=10000)
    timer.stop()
    frames, extractions = view.frames_shown, worker.stats().extractions
    # (a picture waiting for the features would show one frame per extraction; the camera gives
    # about six per 200 ms extraction, fewer on a loaded machine)
    assert frames > 2 * extractions                  # the picture ran ahead of the features
    assert view.overlay.landmarks.shape == (68, 2)   # and the features still arrived
    assert len(ticks) > 3 * extractions              # the event loop kept running meanwhile
    assert Truth.threads and threading.main_thread().name not in Truth.threads  # never on the GUI thread
    assert worker.stats().extractor_ms > 200


def test_broken_and_missing_extractors_are_reported_and_the_picture_goes_on(qtbot):
    w = synthetic_window(qtbot, "broken")
    qtbot.waitUntil(lambda: any("model file is corrupt" in m for m in w.messages.texts("error")), timeout=5000)
    shown = w.camera.view.frames_shown
    qtbot.waitUntil(lambda: w.camera.view.frames_shown > shown + 5, timeout=5000)
    assert not w.camera.view.overlay.shows("landmarks")
    assert not w.camera.extractor.model().item(w.camera.extractor.findText("absent")).isEnabled()
    w.camera.worker.set_extractor("absent")
    qtbot.waitUntil(lambda: any("install the absent package" in m for m in w.messages.texts("error")),
                    timeout=5000)


def overlay_pixels(view, color) -> int:
    """Pixels of the view on the screen within a few levels of ``color``."""
    img = view.grab().toImage().convertToFormat(QImage.Format.Format_RGB888)
    arr = np.frombuffer(img.constBits(), np.uint8).reshape(img.height(), img.bytesPerLine())
    rgb = arr[:, :img.width() * 3].reshape(img.height(), img.width(), 3).astype(int)
    return int((np.abs(rgb - np.array(color[:3])).max(axis=2) <= 12).sum())


def test_overlays_are_drawn_and_can_be_toggled(qtbot):
    w = synthetic_window(qtbot, "truth")
    view = w.camera.view
    qtbot.waitUntil(lambda: view.landmark_frames_shown > 0, timeout=5000)
    obs = view.last_observation
    np.testing.assert_allclose(view.overlay.landmarks, obs.landmarks_2d)
    lines = view.overlay.contour_lines()
    assert sum(len(line) for line in lines) == sum(len(i) + c for _, i, c in CONTOURS)
    assert view.overlay.shows("box") and view.overlay.shows("pose")
    assert overlay_pixels(view, DOT_COLOR) > 68 * 4          # the dots are on the screen, ...
    assert overlay_pixels(view, BOX_COLOR) > 200             # ... and the box
    for name in ("landmarks", "contours", "box", "pose"):
        w.camera.toggles[name].setChecked(False)
    assert not any(view.overlay.shows(k) for k in ("landmarks", "contours", "box", "pose"))
    qtbot.wait(50)
    assert overlay_pixels(view, DOT_COLOR) < 10 and overlay_pixels(view, BOX_COLOR) < 10
    w.camera.toggles["landmarks"].setChecked(True)
    qtbot.waitUntil(lambda: view.overlay.shows("landmarks") and overlay_pixels(view, DOT_COLOR) > 68 * 4,
                    timeout=3000)
    qtbot.waitUntil(lambda: "ms/frame · face found" in w.camera.figures.text(), timeout=3000)


def test_video_file_plays_at_its_rate_and_reports_its_end(qtbot, tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 50.0, (160, 120))
    for i in range(12):
        img = np.zeros((120, 160, 3), np.uint8)
        img[:, : 10 * (i + 1)] = (0, 0, 255)
        writer.write(img)
    writer.release()
    reg = registries()
    w = MainWindow(reg.heads.get("alab-android"), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.camera.set_choice(CameraChoice(source="video", path=str(path), extractor=""))
    w.camera.start()
    qtbot.waitUntil(lambda: any("no more frames" in m for m in w.messages.texts("info")), timeout=10000)
    assert w.camera.worker.stats().frames_read == 12
    rgb = w.camera.view.image.image
    assert rgb.shape == (120, 160, 3) and rgb[60, 100, 0] > 200 and rgb[60, 100, 2] < 60   # red, as RGB


def test_missing_video_file_is_an_error_in_the_window(qtbot, tmp_path):
    reg = registries()
    w = MainWindow(reg.heads.get("alab-android"), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    missing = tmp_path / "nope.mp4"
    w.camera.set_choice(CameraChoice(source="video", path=str(missing), extractor=""))
    w.camera.start()
    qtbot.waitUntil(lambda: any(str(missing) in m or "nope.mp4" in m for m in w.messages.texts("error")),
                    timeout=5000)
    assert not w.camera.worker.running


def test_closing_stops_camera_and_extractor_threads(qtbot):
    w = synthetic_window(qtbot, "slow")
    qtbot.waitUntil(lambda: len(w.camera.worker.threads) == 2, timeout=5000)
    threads = w.worker_threads()
    w.close()
    assert not any(t.is_alive() for t in threads)
    assert not [t for t in threading.enumerate() if t.name.startswith("faceapp-")]


def test_contour_polyline_and_pose_axes():
    pts = np.arange(136, dtype=float).reshape(68, 2)
    poly = contour_polyline(pts)
    parts = np.split(poly, np.flatnonzero(np.isnan(poly[:, 0])))
    assert len(parts) == len(CONTOURS)
    right_eye = parts[5][~np.isnan(parts[5][:, 0])]
    np.testing.assert_array_equal(right_eye[0], right_eye[-1])       # eyes are closed loops
    np.testing.assert_array_equal(right_eye[:6], pts[36:42])
    axes = pose_axes(np.zeros(3), np.array([100.0, 50.0]), 10.0)
    np.testing.assert_allclose(axes[0, 1], [110, 50])                 # x to the right
    np.testing.assert_allclose(axes[1, 1], [100, 60])                 # y down
    turned = pose_axes(np.array([0.0, np.pi / 2, 0.0]), np.array([0.0, 0.0]), 10.0)
    np.testing.assert_allclose(turned[0, 1], [0, 0], atol=1e-9)       # yaw 90°: x axis seen end-on
    assert pose_axes(np.full(3, np.nan), np.zeros(2), 1.0) is None


def _gui(*args: str):
    """``faceapp gui`` in its own process: its app.exec()/quit() must not leave this test process's
    QApplication in a state that stalls later tests' event processing."""
    import os
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "faceapp", "gui", *args], capture_output=True, text=True,
                          timeout=240, env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})


def test_screenshot_command_saves_the_window_with_landmarks(tmp_path):
    out = tmp_path / "shot.png"
    r = _gui("--screenshot", str(out))
    assert r.returncode == 0, r.stderr
    img = cv2.imread(str(out))
    assert img.shape == (900, 1400, 3)
    landmark_pink = np.all(np.abs(img.astype(int) - (200, 90, 255)) < 40, axis=2)   # BGR of the dots
    assert landmark_pink.sum() > 68 * 4
    assert "screenshot saved" in r.stdout


def test_screenshot_gives_up_with_a_clear_error(tmp_path):
    out = tmp_path / "shot.png"
    r = _gui("--screenshot", str(out), "--timeout", "0.05")
    assert r.returncode == 2
    assert "no camera frame with landmarks was shown within 0.05 s" in r.stderr
    assert not out.exists()

