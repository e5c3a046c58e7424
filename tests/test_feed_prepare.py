"""Issue 24: a live feed prepares (extracts) one frame ahead of the loop.

Real parts: a live source on the real clock (the feed's own threads), a real extractor in its own
process (`sim`, the ground truth) inside a real mirror session.  What is checked is ordering and
hand-over, with events, never wall-clock durations."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.live.feed import PREPARED, Feed
from faceapp.util.clock import RealClock


class Counting(FrameSource):
    """A live camera (no length) of ``n`` frames, one every 2 ms."""

    kind = "counting"

    def __init__(self, n: int):
        self.n, self.i, self.clock = n, 0, RealClock()
        self.frame_count = None

    def read(self) -> Frame | None:
        if self.i >= self.n:
            return None
        self.i += 1
        self.clock.sleep(0.002)
        return Frame(image=np.full((4, 4, 3), self.i % 256, np.uint8), t=self.i / 30, index=self.i)


def test_each_frame_comes_with_what_was_prepared_on_another_thread():
    threads, prepared = set(), []

    def prepare(frame):
        threads.add(threading.current_thread().name)
        prepared.append(frame.index)
        return ("face of", frame.index)

    feed = Feed(Counting(40), RealClock(), prepare=prepare).start()
    taken = []
    try:
        while (frame := feed.next()) is not None:
            assert frame.meta[PREPARED] == ("face of", frame.index)
            taken.append(frame.index)
    finally:
        feed.close()
    assert taken and taken == sorted(taken)
    assert threads == {"mirror-prepare"}
    assert prepared == taken                    # none prepared and thrown away, none twice


def test_the_next_frame_is_prepared_while_the_loop_still_holds_the_last():
    calls = []
    second_started = threading.Event()

    def prepare(frame):
        calls.append(frame.index)
        if len(calls) >= 2:
            second_started.set()
        return frame.index

    feed = Feed(Counting(100), RealClock(), prepare=prepare).start()
    try:
        first = feed.next()
        # the loop has not asked again: the next frame is being prepared meanwhile
        assert second_started.wait(5.0), "nothing was prepared while the loop held a frame"
        second = feed.next()
        assert second.index > first.index and second.meta[PREPARED] == second.index
    finally:
        feed.close()


def test_at_most_one_frame_is_prepared_ahead():
    calls = []
    feed = Feed(Counting(1000), RealClock(), prepare=lambda f: calls.append(f.index) or f.index).start()
    try:
        feed.next()
        for _ in range(50):                    # the loop is away: the preparer must wait for it
            threading.Event().wait(0.005)
        assert len(calls) <= 2
    finally:
        feed.close()


def test_an_error_in_prepare_is_raised_on_the_loops_thread():
    def prepare(frame):
        if frame.index >= 3:
            raise RuntimeError("extractor broke at frame 3")
        return frame.index

    feed = Feed(Counting(10), RealClock(), prepare=prepare).start()
    try:
        with pytest.raises(RuntimeError, match="frame 3"):
            for _ in range(10):
                feed.next()
        assert feed.next() is None              # and the feed has ended
    finally:
        feed.close()


def test_a_recording_is_not_prepared_ahead():
    src = Counting(5)
    src.frame_count = 5                         # a recording: read on the loop's thread, in order
    feed = Feed(src, RealClock(), prepare=lambda f: 1).start()
    try:
        frame = feed.next()
        assert PREPARED not in frame.meta and feed.prepare is None
    finally:
        feed.close()


def test_a_mirror_session_extracts_ahead_with_an_extractor_in_its_process(tmp_path):
    """A live simulated person, on the real clock, mirrored with the `sim` extractor in its own
    process: the loop's feed prepares ahead, and each row has the face from the process."""
    from faceapp.bench.stage_mirror import _tiny_model
    from faceapp.features.extract_process import in_process_registries
    from faceapp.learn.modelfile import save_model
    from faceapp.live.mirror_job import open_session
    from faceapp.live.mirror_settings import MirrorSettings
    from faceapp.plugins import registries

    reg = registries()
    model, _ = _tiny_model(reg, 40)
    path = save_model(tmp_path / "m.faceapp", model.estimator, model.meta)
    session = open_session(path, "sim-person:identity=1", MirrorSettings(calibrate_frames=5, frames=25,
                                                                            extractor="sim"),
                           reg=in_process_registries(reg, ["sim"]), clock=RealClock())
    try:
        loop = session.loop
        assert loop.extractor.runs_apart and loop.feed.prepare is not None
        rows = list(loop.frames())
    finally:
        session.close()
    assert len(rows) == 25
    assert all(r.times["extract"] is not None and r.times["extract"] > 0 for r in rows)
    mirrored = [r for r in rows if r.state == "mirroring"]
    assert len(mirrored) >= 15 and all(r.human.success for r in mirrored)
