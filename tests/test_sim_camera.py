"""The ``sim`` camera: frames, time, the stale driver buffer, sensor noise, specs."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.hardware.camera import Frame
from faceapp.util.clock import VirtualClock
from faceapp.util.errors import UserError
from faceapp.data.observation import Observation
from faceapp.plugins import registries
from faceapp.hardware.rig import open_camera, open_transport
from faceapp_head_sim.camera import SimCamera, parse_spec
from faceapp_head_sim.face import load_face
from faceapp_head_sim.transport import open_sim


@pytest.fixture
def head():
    return registries().heads.get("simulated")


def _jaw(head, v):
    return head.vector({"jaw_down": v})


def test_frames_are_bgr_640x480_with_ground_truth(head):
    transport = open_transport(head)
    camera = open_camera("sim", head, transport)
    f = camera.read()
    assert isinstance(f, Frame) and f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8
    assert isinstance(f.truth, Observation) and f.truth.success
    assert f.truth.landmarks_2d.shape == (68, 2) and f.truth.landmarks_3d.shape == (68, 3)
    assert camera.world is transport.world and camera.clock is transport.clock


def test_each_read_takes_one_frame_period_of_virtual_time(head):
    transport = open_sim(head)
    camera = SimCamera(transport.world)
    times = [camera.read().t for _ in range(4)]
    np.testing.assert_allclose(np.diff(times), 1 / 30)
    assert transport.clock.now() == pytest.approx(4 / 30)
    assert [camera.read().index for _ in range(2)] == [4, 5]


def test_stale_buffer_returns_old_poses_until_flushed(head):
    transport = open_transport(head)
    camera = open_camera("sim:stale=3", head, transport)
    chin0 = camera.read().truth.landmarks_2d[8, 1]
    transport.send_now(_jaw(head, 255))
    transport.clock.sleep(0.5)
    old = [camera.read() for _ in range(3)]
    # captured in the first frame periods after the command, while the jaw had barely started
    np.testing.assert_allclose([f.t for f in old], [1 / 30, 2 / 30, 3 / 30])
    camera.flush()
    f = camera.read()
    chin1 = f.truth.landmarks_2d[8, 1]
    assert chin1 - chin0 > 24 and f.t == pytest.approx(0.5 + 4 / 30, abs=1e-9)
    assert old[0].truth.landmarks_2d[8, 1] - chin0 < 1.0
    assert all(chin1 - g.truth.landmarks_2d[8, 1] > 8 for g in old)


def test_unbuffered_camera_shows_the_present(head):
    transport = open_transport(head)
    camera = open_camera("sim", head, transport)
    chin0 = camera.read().truth.landmarks_2d[8, 1]
    transport.send_now(_jaw(head, 255))
    transport.clock.sleep(0.5)
    assert camera.read().truth.landmarks_2d[8, 1] - chin0 > 20


def test_flushed_stale_camera_films_what_an_unbuffered_one_does(head):
    def film(spec):
        transport = open_sim(head, seed=4)
        camera = open_camera(spec, head, transport)
        out = []
        for v in (0, 200, 90):
            transport.send_now(_jaw(head, v))
            transport.clock.sleep(0.25)
            camera.flush()
            out.extend(camera.read().image for _ in range(3))
        return out

    for a, b in zip(film("sim"), film("sim:stale=4")):
        np.testing.assert_array_equal(a, b)


def test_sensor_noise_and_flicker(head):
    transport = open_sim(head)
    noisy = SimCamera(transport.world)
    a, b = noisy.read().image, noisy.read().image
    diff = np.abs(a.astype(int) - b.astype(int))
    assert 0.5 < diff.mean() < 5
    clean = SimCamera(transport.world, noise=0, flicker=0)
    c = clean.read().image
    assert np.abs(c.astype(int) - load_face().image.astype(int)).mean() < 1.0


def test_same_seed_same_frames(head):
    def frames(seed):
        transport = open_sim(head, seed=seed)
        camera = SimCamera(transport.world)
        transport.send_now(head.vector({"mouth_corner_up": 180, "eyebrow_up": 70}))
        return [camera.read().image for _ in range(3)]

    for x, y in zip(frames(9), frames(9)):
        np.testing.assert_array_equal(x, y)
    assert any(not np.array_equal(x, y) for x, y in zip(frames(9), frames(10)))


def test_spec_options_and_errors():
    assert parse_spec("sim") == {}
    assert parse_spec("sim:stale=4,noise=2.5") == {"stale": 4, "noise": 2.5}
    assert parse_spec("sim: fps = 15 , seed=3") == {"fps": 15.0, "seed": 3}
    for bad, words in [("sim:stale=x", "stale"), ("sim:bogus=1", "bogus"), ("sim:noise=-1", "noise"),
                       ("sim:stale", "key=value"), ("sim:fps=0", "fps"), ("sim:stale=2.5", "stale")]:
        with pytest.raises(UserError, match=words):
            parse_spec(bad)


def test_keyword_options_and_a_world_of_its_own(head):
    camera = registries().frame_sources.get("sim").open("sim", head=head, stale=2, noise=0.0)
    assert camera.stale == 2 and isinstance(camera.clock, VirtualClock)
    f = camera.read()
    np.testing.assert_allclose(f.truth.landmarks_2d, load_face().landmarks, atol=0.5)   # neutral
    with pytest.raises(UserError, match="stale"):
        registries().frame_sources.get("sim").open("sim", head=head, stale="many")


def test_close_then_read_is_an_error(head):
    camera = open_camera("sim", head, open_transport(head))
    camera.close()
    with pytest.raises(UserError):
        camera.read()


def test_grab_gives_the_frame_read_would_without_rendering_it(head):
    """``grab()`` (a recording that keeps no interpolation pixels) takes the same time, index and
    ground truth as ``read()``, and leaves the next read's frame unchanged."""
    pose = _jaw(head, 200)
    frames = {}
    for how in ("read", "grab"):
        transport = open_sim(head)
        camera = SimCamera(transport.world)
        transport.send_now(pose)
        transport.clock.sleep(0.5)
        first = getattr(camera, how)()
        frames[how] = (first, camera.read())
    (r, r_next), (g, g_next) = frames["read"], frames["grab"]
    assert g.image is None and r.image is not None
    assert (g.t, g.index) == (r.t, r.index)
    np.testing.assert_array_equal(g.truth.landmarks_2d, r.truth.landmarks_2d)
    np.testing.assert_array_equal(g.truth.aus, r.truth.aus)
    assert r.truth.landmarks_2d[8, 1] > load_face().landmarks[8, 1] + 5   # the jaw moved: not a neutral frame
    np.testing.assert_array_equal(g_next.image, r_next.image)
