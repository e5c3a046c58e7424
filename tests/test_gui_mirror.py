"""The Mirror page: a simulated person drives the simulated head through the page, live.

The model is fitted here in about a second, as in ``tests/test_mirror.py``: ridge on the
``distances`` of the simulator's ground truth for 60 settled random poses, with the ``sim``
extractor (the frames' truth), so the person renders no pixels (``sim-person:render=0``) and no
face detector runs.  The page runs on the real clock (as an operator sees it), so the person's short
neutral phase and a 10-frame calibration keep each session to a second or two.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")


from faceapp.gui.mirror_page import MirrorPage  # noqa: E402
from faceapp.hardware.rig import resolve_head  # noqa: E402
from faceapp.learn.modelfile import save_model  # noqa: E402
from faceapp.live.mirror_files import STAGES  # noqa: E402
from faceapp.live.mirror_settings import MIRROR_PARAMS  # noqa: E402
from faceapp.live.playback import read_pose_stream  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from helpers import LoopGaps, tiny_mirror_model  # noqa: E402
from mirror_pages import PAGES, open_page  # noqa: E402

PERSON = "sim-person:identity=1,render=0,neutral=0.4,hold=0.3,neck=0"


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    est, meta = tiny_mirror_model(60, seed=11)
    return save_model(tmp_path_factory.mktemp("gui_mirror") / "tiny.faceapp", est, meta)


def make_page(qtbot, model_file=None, source: str = PERSON, **values) -> MirrorPage:
    return open_page(qtbot, model_file, source, (1200, 700), calibrate_frames=10, **values)


def test_form_comes_from_the_declarations(qtbot):
    page = make_page(qtbot)
    assert list(page.form.fields) == [p.name for p in MIRROR_PARAMS if p.name != "clock"]
    page.form.set_values({"smoothing": "ema"})
    assert not page.form.settings_form.isRowVisible(page.form.fields["ema_tau"])   # behind More settings
    page.form.more.setChecked(True)
    assert not page.form.settings_form.isRowVisible(page.form.fields["beta"])      # a one-euro parameter
    assert page.form.settings_form.isRowVisible(page.form.fields["ema_tau"])
    assert page.form.values()["smoothing"] == "ema" and page.form.values()["calibrate_frames"] == 10


def record_threads(monkeypatch) -> dict[str, set[threading.Thread]]:
    """The threads that open the session and do each frame's work (read the frame, extract the face,
    predict, send to the head) and that open and read the robot's renderer, by stage: the page keeps
    up with the camera only if none of it runs on the GUI thread, whose handlers only show."""
    import faceapp.gui.mirror_page as mirror_page
    import faceapp.gui.mirror_run as mirror_run

    threads: dict[str, set[threading.Thread]] = {}

    def traced(stage: str, fn):
        def call(*args, **kwargs):
            threads.setdefault(stage, set()).add(threading.current_thread())
            return fn(*args, **kwargs)
        return call

    def open_session(*args, **kwargs):
        threads.setdefault("open", set()).add(threading.current_thread())
        session = real_open_session(*args, **kwargs)
        loop = session.loop
        loop.feed.source.read = traced("read", loop.feed.source.read)
        loop.extractor.extract = traced("extract", loop.extractor.extract)
        loop.model.predict = traced("predict", loop.model.predict)
        loop.transport.send = traced("send", loop.transport.send)
        return session

    def open_camera(*args, **kwargs):
        threads.setdefault("robot open", set()).add(threading.current_thread())
        camera = real_open_camera(*args, **kwargs)
        camera.read = traced("robot render", camera.read)
        return camera

    real_open_session, real_open_camera = mirror_run.open_session, mirror_page.open_camera
    monkeypatch.setattr(mirror_run, "open_session", open_session)
    monkeypatch.setattr(mirror_page, "open_camera", open_camera)
    return threads


def test_page_mirrors_the_person_and_stops_at_neutral(qtbot, model_file, monkeypatch):
    threads = record_threads(monkeypatch)
    page = make_page(qtbot, model_file)
    assert "simulated" in page.form.model_info.text()          # the model's head, read from the manifest
    assert page.start() is not None
    seen: list[np.ndarray] = []

    def mirrored_a_while() -> bool:
        if page.bars.values is not None and (not seen or not np.array_equal(seen[-1], page.bars.values)):
            seen.append(page.bars.values.copy())
        return page._mirrored >= 25 and page.robot_view.frames_shown > 0

    # Opening imports the learning stack and builds the simulator's face model (then the robot view's
    # camera opens); mirroring reads, extracts, predicts and sends every frame.  All of it runs off
    # the GUI thread, whose handlers only show the newest row: checked by the threads each stage ran
    # on, not by timing the event loop (the gaps are printed only: they depend on the machine's load).
    with LoopGaps() as opening:
        qtbot.waitUntil(lambda: page.live.snapshot().rows > 0 and page.robot_view.frames_shown > 0, timeout=20000)
    with LoopGaps() as running:
        qtbot.waitUntil(mirrored_a_while, timeout=20000)
    print(f"mirror: opening {opening.report()}; running {running.report()} (not asserted)")
    gui = threading.main_thread()
    assert threading.current_thread() is gui                   # the test (and the page) run on the GUI thread
    stages = ("open", "read", "extract", "predict", "send", "robot open", "robot render")
    assert set(threads) == set(stages), threads                # each stage ran (and was seen)
    on_gui = [stage for stage in stages if gui in threads[stage]]
    assert not on_gui, f"on the GUI thread: {on_gui}"
    assert threads["open"] == {page.worker._thread}            # the session's own worker opened it
    session = page.live.session
    head = session.loop.head
    learned = [head.index(a) for a in session.loop.model.actuators]
    # the bars moved with the commands, away from neutral, and the latency of each stage is shown
    moved = np.array([v[learned] for v in seen])
    assert len(seen) >= 10 and np.ptp(moved, axis=0).max() > 20, moved
    assert np.abs(moved - head.neutral[learned]).max() > 20
    for stage in ("extract", "align", "predict", "smooth", "safety", "send", "total"):
        assert stage in STAGES and page.latency.median[stage].text() != "–", stage
    assert float(page.latency.median["total"].text()) > 0
    assert "frames/s" in page.latency.rate.text()
    assert page.bars.truth_marks.data.size > 0           # the person's true values are marked
    assert page.robot_view.landmark_frames_shown > 0     # the rendered robot face, with its landmarks

    # Calibrate neutral: the loop calibrates again, then mirrors again
    page.calibrate()
    qtbot.waitUntil(lambda: "calibrating the neutral face" in page.status.text(), timeout=5000)
    assert page.live.snapshot().row.state == "calibrating"
    mirrored = page._mirrored
    qtbot.waitUntil(lambda: page._mirrored > mirrored + 3, timeout=10000)

    # Esc stops; the loop eases the head to neutral before the worker ends
    assert page.escape() is True
    qtbot.waitUntil(lambda: not page.running and page.summary is not None, timeout=15000)
    assert page.escape() is False
    s = page.summary
    assert s["ended"] == "stopped" and s["eased_to_neutral"] is True, s
    assert s["calibration_frames"] == 10
    transport = session.loop.transport
    assert np.allclose(transport.safety.target, head.neutral)
    # the safety stage's last target is neutral; the simulated actuators get there a moment later
    # (to within their jitter and repeatability, about 2 units of 255)
    assert np.allclose(transport.world.actuators.commanded, head.neutral)
    qtbot.waitUntil(lambda: np.abs(transport.world.positions() - head.neutral).max() < 5.0, timeout=10000)
    assert "back at neutral" in page.status.text()
    np.testing.assert_allclose(page.bars.values, head.neutral)     # the bars show where the head went
    assert page.start_button.isEnabled() and not page.stop_button.isEnabled()
    # the robot view follows the head settling at neutral, then lets its renderer go (found in the
    # walk of 2026-12-25: one picture 600 ms after the end showed the head half way to neutral)
    shown = page.robot_view.frames_shown
    qtbot.waitUntil(lambda: page.robot is None or not page.robot.running, timeout=10000)
    assert page.robot_view.frames_shown >= shown + 10, (shown, page.robot_view.frames_shown)


def test_bad_model_and_missing_video_are_messages(qtbot, model_file, tmp_path):
    page = make_page(qtbot, tmp_path / "nope.faceapp")
    messages: list[tuple[str, str]] = []
    page.message.connect(lambda level, text: messages.append((level, text)))
    assert page.start() is None
    assert "does not exist" in page.error_label.text() and "nope.faceapp" in page.error_label.text()

    junk = tmp_path / "junk.faceapp"
    junk.write_text("not a model")
    page.form.set_model(str(junk))
    assert "not a faceapp model file" in page.form.model_info.text()
    assert page.start() is not None
    qtbot.waitUntil(lambda: not page.running and bool(page.error), timeout=10000)
    assert "junk.faceapp" in page.error and "not a faceapp model file" in page.error
    assert "Traceback" not in page.error and messages[-1][0] == "error"

    page.form.set_model(str(model_file))
    page.form.set_source(str(tmp_path / "clip.mp4"))
    assert page.start() is not None
    qtbot.waitUntil(lambda: not page.running and "clip.mp4" in page.error, timeout=10000)
    assert "no such file" in page.error
    assert page.start_button.isEnabled()


def test_recording_writes_a_pose_stream(qtbot, model_file, tmp_path):
    out = tmp_path / "session"
    page = make_page(qtbot, model_file, frames=30, alignment="displacement", smoothing="ema", ema_tau=0.05)
    page.form.record.setChecked(True)
    page.form.out_edit.setText(str(out))
    assert page.start() is not None
    qtbot.waitUntil(lambda: not page.running and page.summary is not None, timeout=20000)
    assert page.summary["ended"] == "frames" and page.summary["out"] == str(out)
    # the form's choices are the session's
    assert page.summary["alignment"] == "displacement" and page.summary["smoothing"] == "ema"
    assert page.summary["settings"]["ema_tau"] == 0.05 and page.summary["clock"] == "real"
    lines = (out / "mirror.csv").read_text().splitlines()
    assert len(lines) == 31
    head = resolve_head("simulated")
    stream = read_pose_stream(out / "mirror.csv", head)     # what `faceapp play` replays
    assert len(stream.times) == 30 and stream.duration > 0.5
    assert (out / "summary.json").is_file() and (out / "neutral.json").is_file()
    assert f"faceapp play {out / 'mirror.csv'}" in page.status.text()
    # the same folder again is refused, with the reason
    assert page.start() is not None
    qtbot.waitUntil(lambda: not page.running and bool(page.error), timeout=10000)
    assert "already holds a mirror session" in page.error


def test_window_has_the_page_and_esc_stops_it(qtbot, model_file):
    """``faceapp.gui.pages`` builds the page through ``make_page``; the window's Esc reaches it and
    its messages reach the Messages panel."""
    from faceapp.gui.main_window import MainWindow

    reg = registries()
    w = MainWindow(reg.heads.get("simulated"), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    page = w.pages.show("mirror")
    assert isinstance(page, MirrorPage)
    PAGES.append(page)
    from faceapp.gui.screenshots import open_page

    open_page(w, "mirror", model=str(model_file))          # what `faceapp gui --page mirror --model` does
    assert page.form.model_edit.text() == str(model_file)
    page.form.set_source(PERSON)
    page.form.set_values({"calibrate_frames": 10})
    assert page.start() is not None
    qtbot.waitUntil(lambda: page.live.snapshot().rows > 5, timeout=20000)
    w._escape()
    qtbot.waitUntil(lambda: page.summary is not None, timeout=15000)
    assert page.summary["ended"] == "stopped" and page.summary["eased_to_neutral"]
    assert any(t.startswith("mirror: stopped") for t in w.messages.texts("info")), w.messages.texts()
    w.shutdown()


def test_rows_carry_their_frames_picture(model_file):
    """Each row the loop yields carries its own frame's picture (the page shows it beside the
    robot); a blank too small to be a picture (sim-person:render=0) shows none."""
    from faceapp.gui.mirror_run import picture
    from faceapp.live.mirror_job import open_session, run_session
    from faceapp.live.mirror_settings import MirrorSettings

    session = open_session(model_file, "sim-person:identity=1,frames=4", MirrorSettings.from_values({}))
    source, rows = session.loop.feed.source, []
    read = source.read
    frames = {}

    def remember():
        frame = read()
        if frame is not None:
            frames[frame.index] = frame
        return frame

    source.read = remember
    run_session(session, rows.append)
    assert rows and all(r.image is frames[r.frame].image for r in rows)
    rgb = picture(rows[-1].image)
    assert rgb.shape == rows[-1].image.shape and np.array_equal(rgb[..., 0], rows[-1].image[..., 2])
    assert picture(np.zeros((8, 8, 3), np.uint8)) is None     # sim-person:render=0's blank
