"""The simulated head's plugins as the registries see them: head, transport, camera, extractor."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.clock import RealClock, VirtualClock
from faceapp.util.errors import TransportError
from faceapp.features.extractor import Extractor
from faceapp.plugins import registries
from faceapp.hardware.rig import DEFAULT_HEAD, default_camera, open_camera, open_transport
from faceapp.hardware.transport import Transport
from faceapp_head_sim.world import SimWorld


@pytest.fixture
def reg():
    return registries()


def test_simulated_head_has_the_alab_layout(reg):
    sim, alab = reg.heads.get("simulated"), reg.heads.get("alab-android")
    assert DEFAULT_HEAD == "simulated"
    keys = ("name", "label", "channel", "min", "max", "neutral", "learn", "group")
    assert [tuple(getattr(a, k) for k in keys) for a in sim.actuators] == \
           [tuple(getattr(a, k) for k in keys) for a in alab.actuators]
    assert sim.transport_kind == "sim" and sim.transport["rate_hz"] == 50
    assert default_camera(sim) == "sim" and sim.settle == alab.settle
    assert reg.heads.entry("simulated").plugin == "faceapp_head_sim"


def test_sim_transport_drives_a_world_on_a_virtual_clock(reg):
    head = reg.heads.get("simulated")
    kind = reg.transports.get("sim")
    assert not kind.needs_port and kind.validate(head.transport, head) == []
    t = open_transport(head)
    assert isinstance(t, Transport) and isinstance(t.world, SimWorld)
    assert isinstance(t.clock, VirtualClock) and t.clock is t.world.clock
    sent = t.send_now(head.vector({"jaw_down": 400}))          # clamped like any transport
    assert sent[head.index("jaw_down")] == 255 and t.world.commands == 1
    t.clock.sleep(head.settle)                                   # costs no wall time
    assert t.world.positions()[head.index("jaw_down")] > 200
    t.close()


def test_sim_transport_options(reg):
    head = reg.heads.get("simulated")
    kind = reg.transports.get("sim")
    real = kind.open(head, clock=RealClock())
    assert isinstance(real.clock, RealClock) and real.world.clock is real.clock
    assert kind.open(head, seed=7).world.seed == 7
    with pytest.raises(TransportError, match="no serial port"):
        kind.open(head, port="/dev/ttyUSB0")
    problems = kind.validate({"kind": "sim", "rate_hz": 50, "speed": 3, "seed": -1}, head)
    assert [p[0] for p in problems] == ["transport.speed", "transport.seed"]


def test_sim_camera_kind(reg):
    kind = reg.frame_sources.get("sim")
    assert kind.accepts("sim") and kind.accepts("sim:stale=2") and kind.live
    assert not kind.accepts("0") and not kind.accepts("simulation.mp4") and not kind.accepts("video.sim")
    head = reg.heads.get("simulated")
    t = open_transport(head)
    cam = open_camera("sim", head, t)
    assert isinstance(cam, FrameSource) and cam.fps == 30 and cam.frame_count is None
    assert cam.world is t.world


def test_sim_extractor_passes_truth_through(reg):
    kind = reg.extractors.get("sim")
    assert kind.description == "ground truth of the simulated head" and kind.available() is None
    ex = kind.create()
    assert isinstance(ex, Extractor)
    head = reg.heads.get("simulated")
    cam = open_camera("sim", head, open_transport(head))
    f = cam.read()
    cam.read()
    obs = ex.extract(f)
    assert obs.success and obs.frame == f.index and obs.timestamp == f.t
    np.testing.assert_array_equal(obs.landmarks_2d, f.truth.landmarks_2d)
    bare = ex.extract(Frame(image=f.image, t=2.0, index=5))   # a bare image has no truth
    assert not bare.success and bare.frame == 5 and np.isnan(bare.landmarks_2d).all()


def test_shipped_face_and_its_provenance():
    import json
    from importlib.resources import files

    import cv2

    root = files("faceapp_head_sim")
    raw = np.frombuffer((root / "face.png").read_bytes(), np.uint8)
    img = cv2.imdecode(raw, cv2.IMREAD_COLOR)
    assert img.shape == (200, 267, 3) and len((root / "face.png").read_bytes()) < 150_000
    data = json.loads((root / "face_landmarks.json").read_text())
    assert len(data["landmarks"]) == 68 and data["frame_size"] == [640, 480]
    text = (root / "PROVENANCE.md").read_text()
    assert "public domain" in text and "astronaut" in text
