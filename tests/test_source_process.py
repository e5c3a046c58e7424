"""Issue 24: a standalone camera (the simulated person) in a process of its own.

Real parts: real spawned processes rendering the real simulated person, its pictures through shared
memory, a real mirror session reading from it; a process killed for real."""
from __future__ import annotations

import os
import signal

import numpy as np
import pytest

from faceapp.hardware.source_process import ProcessSource, sources_in_processes
from faceapp.plugins import registries
from faceapp.util.clock import RealClock, VirtualClock
from faceapp.util.errors import UserError


def test_the_person_in_its_process_gives_rendered_frames_with_their_truth():
    src = ProcessSource("sim-person", "sim-person:identity=2")
    try:
        assert src.fps == 30.0 and src.frame_count is None and src.carries_truth
        assert src.describe().startswith("sim-person (identity 2")
        frames = [src.read() for _ in range(8)]
    finally:
        src.close()
    assert not src._child.proc.is_alive()
    times = [f.t for f in frames]
    assert times == sorted(times) and len(set(times)) == 8
    assert [f.index for f in frames] == list(range(8))
    for f in frames:
        assert f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8
        assert f.truth.success and f.meta["identity"] == 2 and "truth_values" in f.meta
    # the pictures are the person's, not one block seen eight times: the face moves between frames
    assert any(not np.array_equal(frames[0].image, f.image) for f in frames[1:])


def test_the_registry_opens_it_apart_on_the_real_clock_only():
    reg = sources_in_processes(registries(), ["sim-person"])
    head = reg.heads.get("simulated")
    kind = reg.frame_sources.get("sim-person")
    real = reg.transports.get("sim").open(head, clock=RealClock())
    virtual = reg.transports.get("sim").open(head, clock=VirtualClock())
    apart = kind.open("sim-person:identity=1", head=head, transport=real)
    here = kind.open("sim-person:identity=1", head=head, transport=virtual)
    try:
        assert isinstance(apart, ProcessSource)
        assert not isinstance(here, ProcessSource)           # one process keeps a virtual clock
        assert apart.read().image.shape == (480, 640, 3)
    finally:
        apart.close()
        here.close()
        real.close()
        virtual.close()
    # kinds that need the head's transport (the robot's own camera) are never moved
    assert reg.frame_sources.get("sim").open is registries().frame_sources.get("sim").open


def test_a_bad_spec_is_the_sources_own_message():
    with pytest.raises(UserError, match="identity"):
        ProcessSource("sim-person", "sim-person:identity=banana")


def test_a_process_that_dies_is_reported_not_waited_for():
    src = ProcessSource("sim-person", "sim-person:identity=1")
    try:
        src.read()
        os.kill(src.pid, signal.SIGKILL)
        src._child.proc.join(10)
        with pytest.raises(UserError, match="sim-person camera's process ended"):
            src.read()
    finally:
        src.close()


def test_a_mirror_session_reads_the_person_from_its_process(tmp_path):
    from faceapp.bench.stage_mirror import _tiny_model
    from faceapp.features.extract_process import in_process_registries
    from faceapp.learn.modelfile import save_model
    from faceapp.live.mirror_job import open_session
    from faceapp.live.mirror_settings import MirrorSettings

    reg = registries()
    model, _ = _tiny_model(reg, 40)
    path = save_model(tmp_path / "m.faceapp", model.estimator, model.meta)
    reg = sources_in_processes(in_process_registries(reg, ["sim"]), ["sim-person"])
    session = open_session(path, "sim-person:identity=1", MirrorSettings(calibrate_frames=5, frames=20,
                                                                            extractor="sim"),
                           reg=reg, clock=RealClock())
    try:
        assert isinstance(session.loop.feed.source, ProcessSource)
        rows = list(session.loop.frames())
    finally:
        session.close()
    assert len(rows) == 20
    mirrored = [r for r in rows if r.state == "mirroring"]
    assert len(mirrored) >= 10 and all(r.human.success and r.image.shape == (480, 640, 3) for r in mirrored)
    assert not session.loop.feed.source._child.proc.is_alive()
