"""The operator window: sliders, linked sliders, Esc, the pose library, connection errors, closing.

Offscreen Qt with pytest-qt; real transports (``null``, the ``frame`` transport on a pty), real
pose files.  Waits are ``qtbot.waitUntil`` on the state that must change, never fixed sleeps.
"""
from __future__ import annotations

import os
import threading
import time
from importlib.resources import files

import numpy as np
import pytest

pytest.importorskip("PySide6")   # the GUI tests skip where Qt (or pytest-qt) is not installed
pytest.importorskip("pytestqt")

from PySide6.QtCore import Qt, QTimer  # noqa: E402

from faceapp.gui.app import pick_head  # noqa: E402
from faceapp.gui.main_window import MainWindow  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from faceapp.hardware.poses import PoseLibrary  # noqa: E402
from faceapp.util.settings import Settings  # noqa: E402


def make_window(qtbot, head_name: str = "alab-android", kind: str = "null", connect: bool = True) -> MainWindow:
    reg = registries()
    w = MainWindow(reg.heads.get(head_name), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.show()
    if connect:
        w.connection.set_head(w.session.head, kind=kind)
        w.connection.connect_head()
        qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)
    return w


def sent(w: MainWindow, name: str) -> float:
    t = w.session.link.transport
    return float("nan") if t is None or t.last_sent is None else float(t.last_sent[w.session.head.index(name)])


def test_slider_drag_sends_newest_value_within_rate_limit(qtbot):
    w = make_window(qtbot)
    transport = w.session.link.transport
    qtbot.waitUntil(lambda: transport.writes == 1, timeout=3000)   # the pose sent on connecting
    rate = 1.0 / transport.min_interval            # 30 poses/s from the alab head file
    row = w.actuators.rows["jaw_down"]
    writes0, requests0, t0 = transport.writes, transport.requests, time.monotonic()
    steps = iter(range(0, 256, 6))

    def drag():                                    # like a mouse drag: a new value every 4 ms
        try:
            row.slider.setValue(next(steps))
        except StopIteration:
            timer.stop()
            row.slider.setValue(255)

    timer = QTimer()
    timer.timeout.connect(drag)
    timer.start(4)
    qtbot.waitUntil(lambda: not timer.isActive() and transport.last_sent is not None
                    and sent(w, "jaw_down") == 255.0, timeout=5000)
    elapsed = time.monotonic() - t0
    writes = transport.writes - writes0
    requests = transport.requests - requests0
    # the drag asked for many sends and the writes kept to the rate limit, so moves were coalesced
    # (how many depends on how fast the drag ran: a stalled machine drags slower, not the head faster)
    assert requests >= 20 and writes < requests
    assert 2 <= writes <= elapsed * rate + 2
    assert w.actuators.rows["jaw_down"].spin.value() == 255


def test_a_slider_jump_arrives_as_a_ramp_and_esc_eases_back(qtbot):
    """The GUI goes through the safety stage: a full-range jump of one slider reaches the head as
    steps of at most max_speed per transport interval, and Esc ramps back to neutral."""
    w = make_window(qtbot)
    transport = w.session.link.transport
    qtbot.waitUntil(lambda: transport.writes == 1, timeout=3000)
    log: list[np.ndarray] = []
    write = transport._write
    transport._write = lambda pose: (log.append(pose.copy()), write(pose))
    jaw = w.session.head.index("jaw_down")
    w.actuators.rows["jaw_down"].slider.setValue(255)
    qtbot.waitUntil(lambda: sent(w, "jaw_down") == 255.0, timeout=5000)
    jaws = [p[jaw] for p in log]
    step = w.session.head.safety.max_speed[jaw] * transport.min_interval
    assert len(jaws) >= 255 / step - 1 and jaws[0] < 255                 # several intermediate frames
    assert max(abs(b - a) for a, b in zip([0.0] + jaws, jaws)) <= step + 1e-6
    qtbot.keyClick(w, Qt.Key.Key_Escape)
    qtbot.waitUntil(lambda: sent(w, "jaw_down") == 0.0, timeout=5000)
    back = [p[jaw] for p in log[len(jaws):]]
    assert len(back) >= 255 / step - 1 and 0 < back[0] < 255


@pytest.mark.parametrize("head_name, kind", [("alab-android", "null"), ("simulated", "sim")])
def test_values_beyond_the_range_are_clamped_before_sending(qtbot, head_name, kind):
    w = make_window(qtbot, head_name, kind)
    w.session.set_value("eyebrow_up", 400)
    qtbot.waitUntil(lambda: sent(w, "eyebrow_up") == 255.0, timeout=3000)
    w.session.set_value("eyebrow_up", -30)
    qtbot.waitUntil(lambda: sent(w, "eyebrow_up") == 0.0, timeout=3000)
    head = w.session.head
    assert np.all(w.session.link.transport.last_sent >= head.mins)
    assert np.all(w.session.link.transport.last_sent <= head.maxs)
    assert w.actuators.rows["eyebrow_up"].slider.value() == 0


def test_spin_box_moves_slider_and_head(qtbot):
    w = make_window(qtbot)
    row = w.actuators.rows["lips_open"]
    row.spin.setValue(77)
    qtbot.waitUntil(lambda: sent(w, "lips_open") == 77.0, timeout=3000)
    assert row.slider.value() == 77


def test_the_window_follows_its_qt_free_session_model(qtbot):
    """Whatever changes the model (a future mirror loop, a script) shows in the sliders and the
    messages: the Qt session only bridges the model's events to signals."""
    w = make_window(qtbot)
    w.session.model.set_value("lips_open", 42)
    assert w.actuators.rows["lips_open"].spin.value() == 42
    qtbot.waitUntil(lambda: sent(w, "lips_open") == 42.0, timeout=3000)
    w.session.model.note("warning", "from the model")
    assert w.messages.texts("warning")[-1].endswith("from the model")


def test_linked_sliders_follow_each_other(qtbot):
    w = make_window(qtbot, "auflem-prototype")
    rows = w.actuators.rows
    rows["nose_left"].slider.setValue(200)          # nose_right mirrors nose_left, inverted
    assert rows["nose_right"].spin.value() == 55
    qtbot.waitUntil(lambda: sent(w, "nose_right") == 55.0, timeout=3000)
    rows["cheek_right"].slider.setValue(255)        # dragging the follower moves the leader
    assert rows["cheek_left"].spin.value() == 0
    qtbot.waitUntil(lambda: sent(w, "cheek_left") == 0.0 and sent(w, "cheek_right") == 255.0, timeout=3000)
    assert "⇄" in rows["nose_right"].link_note.text() and not rows["nose_left"].link_note.text()


def test_escape_key_stops_jobs_and_sends_neutral(qtbot):
    w = make_window(qtbot)
    w.activateWindow()
    qtbot.waitUntil(w.isActiveWindow, timeout=3000)
    w.actuators.walk_button.click()                 # a running job: a random pose every 1.5 s
    assert w.actuators.random_walk.running
    w.session.set_value("mouth_corner_up", 200)
    qtbot.waitUntil(lambda: sent(w, "mouth_corner_up") == 200.0, timeout=3000)
    w.actuators.rows["jaw_down"].slider.setFocus()
    qtbot.keyClick(w.actuators.rows["jaw_down"].slider, Qt.Key.Key_Escape)
    assert not w.actuators.random_walk.running
    assert not w.actuators.walk_button.isChecked()
    head = w.session.head
    qtbot.waitUntil(lambda: np.array_equal(w.session.link.transport.last_sent, head.neutral), timeout=3000)
    assert [r.spin.value() for r in w.actuators.rows.values()] == list(head.neutral)


def test_randomize_moves_only_learned_actuators(qtbot):
    w = make_window(qtbot)
    head = w.session.head
    values = w.session.randomize(np.random.default_rng(3))
    fixed = [i for i, a in enumerate(head.actuators) if not a.learn]
    assert np.array_equal(values[fixed], head.neutral[fixed])
    assert not np.array_equal(values, head.neutral)
    qtbot.waitUntil(lambda: np.array_equal(w.session.link.transport.last_sent, values), timeout=3000)


def test_pose_save_apply_rename_delete_round_trip(qtbot, tmp_path):
    w = make_window(qtbot)
    head = w.session.head
    w.session.set_values({"upper_eyelid_down": 90, "mouth_corner_up": 180, "jaw_down": 40})
    wanted = w.session.values.copy()
    w.poses.save_current("smile")
    assert "smile" in [w.poses.list.item(i).text() for i in range(w.poses.list.count())]
    assert np.array_equal(PoseLibrary(head).get("smile"), wanted)   # on disk, for `faceapp send --pose`

    w.session.neutral()
    qtbot.waitUntil(lambda: np.array_equal(w.session.link.transport.last_sent, head.neutral), timeout=3000)
    w.poses.list.setCurrentItem(w.poses.list.findItems("smile", Qt.MatchFlag.MatchExactly)[0])
    qtbot.mouseClick(w.poses.buttons["Apply"], Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: np.array_equal(w.session.link.transport.last_sent, wanted), timeout=3000)
    assert w.actuators.rows["mouth_corner_up"].spin.value() == 180

    w.poses.rename("grin")
    assert w.poses.library.names() == ["neutral", "grin"]
    out = tmp_path / "poses.json"
    w.poses.export_file(out)
    w.poses.delete("grin", confirm=False)
    assert PoseLibrary(head).names() == ["neutral"]
    w.poses.import_file(out)
    assert np.array_equal(PoseLibrary(head).get("grin"), wanted)


def test_pose_errors_are_shown_not_raised(qtbot):
    w = make_window(qtbot, connect=False)
    w.poses.save_current("neutral")
    assert "reserved" in w.messages.texts("error")[-1]
    w.poses.import_file("/nonexistent/poses.json")
    assert "not found" in w.messages.texts("error")[-1]
    assert not w.poses.buttons["Delete"].isEnabled()        # neutral is selected: it cannot go


def test_connecting_to_a_missing_port_shows_the_error(qtbot):
    w = make_window(qtbot, connect=False)
    w.connection.set_head(w.session.head, kind="frame", port="/dev/ttyFACEAPP_MISSING")
    assert w.connection.port.isVisible() and w.connection.baud.isVisible()
    w.connection.connect_head()
    qtbot.waitUntil(lambda: w.connection.state == "error", timeout=5000)
    assert "does not exist" in w.connection.status.text()
    assert any("/dev/ttyFACEAPP_MISSING" in m for m in w.messages.texts("error"))
    assert not w.session.link.is_open


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pty")
def test_vanished_port_goes_to_the_status_area_and_window_stays_responsive(qtbot):
    master, slave = os.openpty()
    w = make_window(qtbot, connect=False)
    w.connection.set_head(w.session.head, kind="frame", port=os.ttyname(slave), baudrate=57600)
    w.connection.connect_head()
    qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)
    transport = w.session.link.transport
    assert transport.port.baudrate == 57600                  # the baud rate field reached the port
    w.session.set_value("jaw_down", 10)
    qtbot.waitUntil(lambda: transport.writes >= 1, timeout=3000)
    write_threads = set()
    real_write = transport._write

    def write_and_note_thread(pose):
        write_threads.add(threading.current_thread().name)
        return real_write(pose)

    transport._write = write_and_note_thread                 # before the cable goes: every later write
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.monotonic()))
    timer.start(10)
    os.read(master, 4096)
    os.close(master)                                         # the cable is pulled
    os.close(slave)
    for v in range(20, 120, 10):
        w.session.set_value("jaw_down", v)
    qtbot.waitUntil(lambda: w.connection.state == "error" and not w.session.link.is_open
                    and "disconnected" in w.connection.status.text(), timeout=5000)
    timer.stop()
    status = w.connection.status.text()
    assert "port failed" in status or "write timed out" in status
    assert any("frame on" in m for m in w.messages.texts("error"))
    assert w.connection.connect_button.text() == "Connect"
    assert len(ticks) >= 1                                    # the event loop ran meanwhile (the failure may come within one 10 ms tick)
    assert write_threads and threading.main_thread().name not in write_threads  # I/O off the GUI thread


def test_closing_the_window_stops_every_worker_thread(qtbot):
    w = make_window(qtbot)
    threads = w.worker_threads()
    assert threads and all(t.is_alive() for t in threads)
    transport = w.session.link.transport
    w.close()
    assert not any(t.is_alive() for t in threads)
    assert transport.closed
    assert not [t for t in threading.enumerate() if t.name.startswith("faceapp-")]


def test_settings_remember_head_port_camera_and_layout(qtbot):
    reg = registries()
    w = MainWindow(reg.heads.get("alab-android"), reg, autostart=False)
    qtbot.addWidget(w)
    w.connection.set_head(w.session.head, kind="frame", port="loop://", baudrate=57600)
    w.camera.index.setValue(2)
    w.camera.source.setCurrentIndex(w.camera.source.findData("webcam"))
    w.camera.toggles["box"].setChecked(False)
    w.show()
    w.messages_dock.hide()                          # a layout change the operator made
    w.close()

    s = Settings()
    assert s.get("head") == "alab-android"
    assert s.get("heads.alab-android") == {"transport": "frame", "port": "loop://", "baudrate": 57600}
    assert s.get("camera.source") == "webcam" and s.get("camera.index") == 2
    assert pick_head(reg, s, None, None)[0].name == "alab-android"        # the last head opens again
    w2 = MainWindow(reg.heads.get("alab-android"), reg, settings=s, autostart=False)
    qtbot.addWidget(w2)
    assert w2.connection.current_port() == "loop://" and w2.connection.current_baudrate() == 57600
    assert w2.camera.choice().source == "webcam" and w2.camera.choice().index == 2
    assert not w2.camera.toggles["box"].isChecked()
    assert s.get("window.geometry")
    w2.show()
    assert w2.actuator_dock.isVisible() and not w2.messages_dock.isVisible()


def test_head_picker_switches_head_and_rebuilds_sliders(qtbot, tmp_path):
    w = make_window(qtbot)
    assert len(w.actuators.rows) == 14
    w.head_picker.combo.setCurrentIndex([h.name for h in w.head_picker._heads].index("auflem-prototype"))
    assert w.session.head.name == "auflem-prototype"
    assert set(w.actuators.rows) == set(w.session.head.names)

    def old_link_closed() -> bool:   # the link closes the old head's transport on its own thread
        t = w.session.link.transport
        return t is None or t.closed or t.head.name == "auflem-prototype"

    qtbot.waitUntil(old_link_closed, timeout=3000)

    mine = tmp_path / "my-head.toml"
    text = files("faceapp_head_auflem").joinpath("head.toml").read_text(encoding="utf-8")
    mine.write_text(text.replace('name = "auflem-prototype"', 'name = "my-head"'), encoding="utf-8")
    assert w.head_picker.open_file(mine).name == "my-head"
    assert w.session.head.name == "my-head" and "my-head.toml" in w.head_picker.combo.currentText()
    bad = tmp_path / "bad.toml"
    bad.write_text("[head]\nname = 'x'\n")
    assert w.head_picker.open_file(bad) is None
    assert str(bad) in w.messages.texts("error")[-1]
    assert w.session.head.name == "my-head"


def test_plugin_failures_are_shown_in_a_dialog(qtbot):
    from faceapp.plugins import PluginFailure

    reg = registries()
    failure = PluginFailure("faceapp_broken", "broken-pkg 1.0", "ImportError: No module named 'x'", "Traceback…")
    reg.failures.extend([failure, failure])                 # found twice: shown once
    w = MainWindow(reg.heads.get("alab-android"), reg, remember=False, autostart=False)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitUntil(lambda: w.failure_dialog is not None and w.failure_dialog.isVisible(), timeout=3000)
    assert w.failure_dialog.informativeText().count("faceapp_broken") == 1
    assert "Traceback" in w.failure_dialog.detailedText()
    assert any("failed to load" in m for m in w.messages.texts("warning"))


FLOAT_HEAD = """
[head]
name = "float-head"
label = "Float head"
[transport]
kind = "null"
[[actuators]]
name = "valve"
label = "valve opening"
channel = 0
min = 0.0
max = 1.5
neutral = 0.25
"""


def test_fractional_ranges_get_fine_sliders(qtbot, tmp_path):
    from faceapp.hardware.head import load_head_file

    path = tmp_path / "float.toml"
    path.write_text(FLOAT_HEAD, encoding="utf-8")
    reg = registries()
    w = MainWindow(load_head_file(path), reg, remember=False)      # null needs no port: connects
    qtbot.addWidget(w)
    qtbot.waitUntil(lambda: w.session.link.is_open, timeout=5000)
    row = w.actuators.rows["valve"]
    assert (row.slider.minimum(), row.slider.maximum()) == (0, 1000) and row.spin.decimals() == 2
    assert row.slider.value() == round(0.25 / 1.5 * 1000)
    row.slider.setValue(500)
    qtbot.waitUntil(lambda: abs(sent(w, "valve") - 0.75) < 1e-9, timeout=3000)
    assert row.spin.value() == 0.75
