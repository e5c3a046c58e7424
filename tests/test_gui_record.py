"""The Record page: the wizard records a tiny simulated dataset end to end, and resumes after an abort.

The simulated head runs on its virtual clock (``prepare_recording`` opens the ``sim`` transport,
whose world keeps virtual time, so settle times cost no wall time).  The protocol is tiny: 2 random
poses, 1 frame per hold, 1 interpolation step: 12 frames.  Also: the worker keeps the event loop
free while a job runs, and the protocol form is made from ``RECORD_PARAMS``.
"""
from __future__ import annotations

import json
import threading
import time

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QTimer  # noqa: E402

from faceapp.data.record import RECORD_PARAMS  # noqa: E402
from faceapp.gui.record_page import PAGE_CAMERA, PAGE_DONE, PAGE_OUTPUT, PAGE_PROTOCOL, PAGE_RUN  # noqa: E402
from faceapp.gui.worker import Worker  # noqa: E402
from faceapp.plugins import registries  # noqa: E402
from helpers import TINY_RECORDING as TINY  # noqa: E402
from helpers import LoopGaps  # noqa: E402
from helpers import make_record_wizard as make_wizard  # noqa: E402

TINY_ROWS = 12   # 6 neutral + 2 random holds of 1 frame, 2 x 2 x 1 interpolation frames


def test_protocol_form_comes_from_the_declarations(qtbot):
    w = make_wizard(qtbot)
    page = w.protocol_page
    assert list(page.fields) == [p.name for p in RECORD_PARAMS]
    page.initializePage()
    before = page.current
    page.set_values({"random_frames": 100})
    assert page.current.frames < before.frames and page.current.bytes < before.bytes
    assert f"{page.current.frames:,} frames" in page.estimate_label.text()
    page.fields["image_format"].setCurrentIndex(page.fields["image_format"].findData("png"))
    assert page.current.bytes > 5 * before.bytes * 100 / 500 and page.fields["jpeg_quality"].isEnabled() is False


def test_wizard_records_tiny_dataset_then_resumes_after_abort(qtbot, tmp_path, monkeypatch):
    import faceapp.gui.record_page as rp

    w = make_wizard(qtbot)
    run = w.run_page
    reads = [0]
    original_read = rp._WatchedCamera.read

    def read(self):   # pause (as the operator would) once 3 frames are filmed
        frame = original_read(self)
        reads[0] += 1
        if reads[0] == 3:
            run.paused.set()   # what the Pause button sets (from this worker thread: no widget)
        return frame

    monkeypatch.setattr(rp._WatchedCamera, "read", read)
    # 1. head and connection: the test pose is sent and seen
    w.head_page.run_test()
    qtbot.waitUntil(lambda: w.head_page.result is not None, timeout=30000)
    assert w.head_page.result.seen and w.head_page.isComplete()
    w.next()
    # 2. camera check: starts by itself, finds a face, measures the rate
    assert w.currentId() == PAGE_CAMERA
    qtbot.waitUntil(lambda: w.camera_page.result is not None, timeout=30000)
    check = w.camera_page.result
    assert check.face_found and check.fps_measured == pytest.approx(30, rel=0.1)
    assert "flush" in w.camera_page.status.text()
    w.next()
    # 3. protocol
    assert w.currentId() == PAGE_PROTOCOL
    w.protocol_page.set_values(TINY)
    assert w.protocol_page.current.frames == TINY_ROWS and w.protocol_page.current.measured
    w.next()
    # 4. output folder: a folder in use is refused
    assert w.currentId() == PAGE_OUTPUT
    used = tmp_path / "used"
    used.mkdir()
    (used / "something.txt").write_text("keep me")
    w.output_page.path.setText(str(used))
    assert not w.output_page.isComplete()
    out = tmp_path / "ds"
    w.output_page.path.setText(str(out))
    assert w.output_page.isComplete()
    # 5. run: paused after 3 frames, then aborted (as Esc does)
    w.next()
    assert w.currentId() == PAGE_RUN
    qtbot.waitUntil(lambda: run.running, timeout=5000)
    qtbot.waitUntil(lambda: reads[0] >= 3, timeout=30000)
    assert w.escape()
    qtbot.waitUntil(lambda: run.isComplete(), timeout=30000)
    assert run.status() == "aborted", run.error
    aborted = run.outcome["result"]
    assert 3 <= aborted.rows < TINY_ROWS
    assert json.loads((out / "dataset.json").read_text())["status"] == "aborted"
    assert run.resume_button.isVisible()
    # resume from the run page: it completes
    run.resume_button.click()
    qtbot.waitUntil(lambda: run.isComplete() and run.outcome is not None, timeout=30000)
    assert run.status() == "complete", run.error
    assert run.outcome["result"].rows == TINY_ROWS and run.outcome["summary"]["resuming"]
    assert run.outcome["result"].rows_this_run == TINY_ROWS - aborted.rows
    assert json.loads((out / "dataset.json").read_text())["status"] == "complete"
    assert run.view.frames_shown > 0
    # 6. done: the summary, and Open in Train
    w.next()
    assert w.currentId() == PAGE_DONE
    assert "complete" in w.done_page.summary.text()
    with qtbot.waitSignal(w.open_in_train, timeout=1000) as sig:
        w.done_page.open_train.click()
    assert sig.args == [str(out)]
    # the output page now offers nothing to resume: the folder is complete and refused
    w.output_page.check()
    assert not w.output_page.isComplete()
    w.shutdown()


def test_output_page_offers_resume_of_unfinished_recording(qtbot, tmp_path):
    from faceapp.data.record import RecordRequest, prepare_recording

    reg = registries()
    head = reg.heads.get("simulated")
    out = tmp_path / "half"
    stop = threading.Event()
    with prepare_recording(RecordRequest(out=out, head=head, params=TINY), reg=reg) as prep:
        prep.run(stop=stop, on_progress=lambda done, total: stop.set() if done >= 3 else None)
    w = make_wizard(qtbot)
    w.output_page.path.setText(str(out))
    assert w.output_page.resume.isVisibleTo(w.output_page) and not w.output_page.isComplete()
    assert "resume" in w.output_page.status.text()
    w.output_page.resume.setChecked(True)
    assert w.output_page.isComplete() and w.output_page.plan.resume
    assert "resuming" in w.output_page.status.text()


def _busy_job(seconds: float, *, on_progress, stop):
    """CPU work in small pieces with a progress call after each (the shape of the core's jobs)."""
    end = time.perf_counter() + seconds
    n = 0
    while time.perf_counter() < end and not stop.is_set():
        sum(i * i for i in range(20000))
        n += 1
        on_progress(n, 0)
    return n


def _busy_until(ticked: threading.Event, cap: float, *, on_progress, stop):
    """:func:`_busy_job` that goes on until the GUI thread has ticked enough (or ``cap`` seconds)."""
    end = time.perf_counter() + cap
    n = 0
    while not ticked.is_set() and time.perf_counter() < end and not stop.is_set():
        sum(i * i for i in range(20000))
        n += 1
        on_progress(n, 0)
    return n


def test_worker_keeps_event_loop_free_and_cancels(qtbot):
    # The job works until the GUI thread's 10 ms timer has fired 20 times, so the event loop must
    # run while the job is busy; no wall-clock bound (a stalled machine once gave the 1.5 s job no
    # tick at all, and the old "no gap over 0.25 s" check failed on an empty list)
    ticked, ticks = threading.Event(), []

    def tick() -> None:
        ticks.append(w.is_running)
        if sum(ticks) >= 20:
            ticked.set()

    w = Worker(_busy_until, ticked, 60.0)
    yielded = []
    w.yielded.connect(yielded.append)
    timer = QTimer()
    timer.setInterval(10)
    timer.timeout.connect(tick)
    t0 = time.perf_counter()
    w.start()
    timer.start()
    try:
        qtbot.waitUntil(lambda: not w.is_running and bool(w.outcome), timeout=70000)
    finally:
        timer.stop()
    elapsed = time.perf_counter() - t0
    assert w.outcome == "returned" and yielded
    assert ticked.is_set(), f"the GUI thread ticked {sum(ticks)} times while the job ran"
    assert len(yielded) <= elapsed * 20 + 5        # progress is throttled to ~20 Hz
    w2 = Worker(_busy_job, 30.0)
    with qtbot.waitSignal(w2.aborted, timeout=5000):
        w2.start()
        QTimer.singleShot(200, w2.quit)


def test_recording_keeps_event_loop_free(qtbot, tmp_path):
    """A whole wizard run (open the simulated head, record, ease to neutral) with the preview live."""
    w = make_wizard(qtbot)
    w.head_page.skip.setChecked(True)
    w.protocol_page.set_values({"random_frames": 4, "hold_frames": 2, "interp_steps": 1})
    w.output_page.path.setText(str(tmp_path / "gap"))
    w.setStartId(PAGE_OUTPUT)
    w.restart()
    w.next()
    assert w.currentId() == PAGE_RUN
    with LoopGaps() as loop:
        qtbot.waitUntil(lambda: w.run_page.isComplete(), timeout=60000)
    assert w.run_page.status() == "complete", w.run_page.error
    print(f"record: {loop.report()}")
    assert max(loop.blocked()) < 0.25, f"event loop blocked: {loop.report()}"
    w.shutdown()
