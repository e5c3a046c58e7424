"""The dlib68 extractor on real pixels: the simulated head's face photo, moved, rotated, cut and hidden."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import faceapp_head_sim
from faceapp.hardware.camera import Frame
from faceapp.util.errors import UserError
from faceapp.features.facemodel import camera_matrix, inter_ocular
from faceapp.data.observation import AU_NAMES
from faceapp.plugins import registries
from faceapp_dlib.extractor import Dlib68Extractor

ASSETS = Path(faceapp_head_sim.__file__).parent


@pytest.fixture(scope="module")
def face():
    """The simulated head's photo at the camera size (640x480), and its 68 reference landmarks."""
    img = cv2.resize(cv2.imread(str(ASSETS / "face.png")), (640, 480), interpolation=cv2.INTER_CUBIC)
    truth = np.array(json.loads((ASSETS / "face_landmarks.json").read_text())["landmarks"], dtype=float)
    return img, truth


def _shift(img: np.ndarray, dx: float, dy: float = 0.0) -> np.ndarray:
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, m, (img.shape[1], img.shape[0]), borderValue=(90, 90, 90))


def test_registered_and_available():
    kind = registries().extractors.get("dlib68")
    assert kind.available() is None and kind.estimates_aus
    assert "estimate" in kind.description


def test_landmarks_pose_and_3d_on_the_face(face):
    img, truth = face
    obs = Dlib68Extractor().extract(Frame(img, t=0.5, index=3))
    assert obs.success and obs.frame == 3 and obs.timestamp == 0.5 and 0.5 < obs.confidence <= 1
    err = np.linalg.norm(obs.landmarks_2d - truth, axis=1).mean() / inter_ocular(truth)
    assert err < 0.01
    # 3D landmarks lie on the camera rays of the 2D ones (OpenFace's camera guess for 640x480).
    k = camera_matrix(640, 480)
    proj = obs.landmarks_3d[:, :2] / obs.landmarks_3d[:, 2:] * k[0, 0] + k[:2, 2]
    np.testing.assert_allclose(proj, obs.landmarks_2d, atol=0.05)
    assert 150 < obs.pose_t[2] < 600  # a face filling a third of a webcam frame is a few dm away
    assert np.abs(obs.pose_r).max() < np.radians(15)  # the photo is nearly frontal
    assert 75 < inter_ocular(obs.landmarks_3d) < 105  # mm: the generic face's scale
    assert obs.aus.shape == (17,) and ((obs.aus >= 0) & (obs.aus <= 5)).all()


def test_in_plane_rotation_shows_as_roll(face):
    img, _ = face
    ex = Dlib68Extractor(tracking=False)
    base = ex.extract(Frame(img)).pose_r
    rot = cv2.warpAffine(img, cv2.getRotationMatrix2D((320, 280), 12, 1.0), (640, 480))
    turned = ex.extract(Frame(rot)).pose_r
    # cv2 turns the picture counter-clockwise on screen, which is -12 degrees about the camera z axis.
    assert np.degrees(turned[2] - base[2]) == pytest.approx(-12, abs=3)
    assert np.degrees(abs(turned[0] - base[0])) < 4 and np.degrees(abs(turned[1] - base[1])) < 4


def test_aus_of_the_same_face_stay_at_rest_and_respond_to_an_open_mouth(face):
    img, truth = face
    ex = Dlib68Extractor()
    rest = np.array([ex.extract(Frame(img, index=i)).aus for i in range(12)])
    assert rest[:, [0, 1, 2, 15]].max() < 1.0   # brows and jaw at rest on the neutral face
    # Stretch the lower face downwards: the jaw-drop and lips-part estimates must rise.
    lm = truth
    mouth_y = lm[51, 1]
    h, w = img.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    stretch = np.where(ys > mouth_y, mouth_y + (ys - mouth_y) / 1.25, ys).astype(np.float32)
    opened = cv2.remap(img, xs, stretch, cv2.INTER_LINEAR)
    jaw = ex.extract(Frame(opened, index=12)).aus
    assert jaw[AU_NAMES.index("AU26")] > rest[:, AU_NAMES.index("AU26")].max() + 1.0


def test_no_face_is_a_failed_observation_not_an_error():
    ex = Dlib68Extractor()
    for img in (np.zeros((480, 640, 3), np.uint8), np.full((480, 640, 3), 200, np.uint8),
                np.random.default_rng(1).integers(0, 255, (480, 640, 3), dtype=np.uint8)):
        obs = ex.extract(Frame(img, index=7, t=1.0))
        assert not obs.success and obs.frame == 7 and np.isnan(obs.landmarks_2d).all()


def test_grey_bgra_odd_sized_and_small_images(face):
    img, _ = face
    ex = Dlib68Extractor(tracking=False)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert ex.extract(Frame(grey)).success
    assert ex.extract(Frame(grey[:, :, None])).success
    assert ex.extract(Frame(cv2.cvtColor(img, cv2.COLOR_BGR2BGRA))).success
    odd = img[3:476, 5:634]  # 473 x 629, a non-contiguous view
    assert not odd.flags["C_CONTIGUOUS"] and ex.extract(Frame(odd)).success
    small = cv2.resize(img, (213, 160), interpolation=cv2.INTER_AREA)  # face ~75 px: needs upsampling
    obs = ex.extract(Frame(small))
    assert obs.success and obs.face_box[2] > 50
    for tiny in (np.zeros((8, 8, 3), np.uint8), np.zeros((1, 500, 3), np.uint8), np.zeros((0, 0, 3), np.uint8)):
        assert not ex.extract(Frame(tiny)).success


def test_unsupported_images_fail_clearly():
    ex = Dlib68Extractor()
    with pytest.raises(UserError, match="8-bit"):
        ex.extract(Frame(np.zeros((480, 640, 3), np.float32)))
    with pytest.raises(UserError, match="shape"):
        ex.extract(Frame(np.zeros((480, 640, 2), np.uint8)))


def test_tracking_follows_a_moving_face_and_recovers_after_it_leaves(face):
    img, truth = face
    ex = Dlib68Extractor()
    path = [0] * 8 + list(range(0, 400, 40)) + [400] * 4 + list(range(400, -1, -40)) + [0] * 6
    found = []
    for i, dx in enumerate(path):
        obs = ex.extract(Frame(_shift(img, dx), index=i))
        found.append(obs.success)
        if obs.success and dx < 200:
            err = np.linalg.norm(obs.landmarks_2d - (truth + [dx, 0]), axis=1).mean()
            assert err / inter_ocular(truth) < 0.02, (i, dx)
    found = np.array(found)
    shifts = np.array(path)
    assert found[shifts <= 160].all()          # tracked while in view
    assert not found[shifts == 400].any()      # gone: no ghost face
    assert found[-6:].all()                    # and found again when it is back
    assert ex.stats["track"] > 10 and ex.stats["lost"] >= 1
    assert ex.stats["full"] < len(path) / 2    # most frames were not full-frame searches


def test_without_tracking_every_frame_is_a_full_search(face):
    img, _ = face
    ex = Dlib68Extractor(tracking=False)
    for i in range(3):
        assert ex.extract(Frame(img, index=i)).success
    assert ex.stats["full"] == 3 and ex.stats["track"] == 0


def test_tracking_matches_full_detection(face):
    img, _ = face
    tracked, full = Dlib68Extractor(), Dlib68Extractor(tracking=False)
    for i, dx in enumerate([0, 6, 12, 18, 24, 30]):
        a = tracked.extract(Frame(_shift(img, dx, dx / 2), index=i))
        b = full.extract(Frame(_shift(img, dx, dx / 2), index=i))
        assert np.abs(a.landmarks_2d - b.landmarks_2d).mean() < 1.5
