"""What the simulated camera shows: landmarks per actuator, pixels that agree with ground truth,
closing eyes, a dark open mouth, neck pose, and a face OpenCV's Haar cascade finds.

Landmark groups (0-based iBUG-68): upper lids 37, 38, 43, 44; lower lids 40, 41, 46, 47; brows 17-26
(inner 20-23); mouth corners 48, 54, 60, 64; lips 48-67 (lower 55-59, 65-67); chin 6-10.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from faceapp.plugins import registries
from faceapp_head_sim.camera import SimCamera
from faceapp_head_sim.face import REGIONS, load_face
from faceapp_head_sim.transport import open_sim

CORNERS = (48, 54, 60, 64)
LIPS = tuple(range(48, 68))
# actuator -> (landmarks it must move, landmarks exempt from "the others" because of a coupling)
EXPECTED = {
    "upper_eyelid_down": (REGIONS["upper_lids"], REGIONS["brows"] + LIPS),
    "lower_eyelid_up": (REGIONS["lower_lids"], ()),
    "eyebrow_up": (REGIONS["brows"], REGIONS["upper_lids"]),
    "eyebrow_shrink": (REGIONS["inner_brows"], REGIONS["brows"]),
    "mouth_corner_up": (CORNERS, LIPS + REGIONS["lower_lids"] + REGIONS["nostrils"] + REGIONS["jaw_line"]),
    "mouth_corner_back": (CORNERS, LIPS),
    "lip_shrink": (CORNERS, LIPS),
    "lips_open": (REGIONS["lower_lip"], LIPS),
    "jaw_down": (REGIONS["chin"] + REGIONS["lower_lip"], REGIONS["jaw_line"] + LIPS),
}


@pytest.fixture(scope="module")
def head():
    return registries().heads.get("simulated")


@pytest.fixture
def rig(head):
    """Transport and a noise-free camera sharing one virtual clock; ``shot(pose)`` settles and films."""
    transport = open_sim(head, seed=0)
    camera = SimCamera(transport.world, noise=0.0, flicker=0.0)

    def shot(pose, settle=1.5):
        transport.send_now(pose)
        transport.clock.sleep(settle)
        camera.flush()
        return camera.read()

    return shot


def _pose(head, **values):
    return head.vector(values)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_facial_actuator_moves_its_own_landmarks(head, rig, name):
    a = head.actuator(name)
    lo = rig(_pose(head, **{name: a.min})).truth.landmarks_2d
    hi = rig(_pose(head, **{name: a.max})).truth.landmarks_2d
    moved = np.linalg.norm(hi - lo, axis=1)
    own, coupled = EXPECTED[name]
    others = [i for i in range(68) if i not in own and i not in coupled]
    assert moved[list(own)].mean() > 5.0, moved[list(own)]
    assert moved[list(own)].mean() > 8 * moved[others].mean() + 1e-9, (moved[list(own)].mean(), moved[others].mean())
    assert moved[others].max() < 0.5 * moved[list(own)].mean()


@pytest.mark.parametrize("name", ["eyeball_left_right", "eyeball_up_down"])
def test_eyeballs_move_the_iris_not_the_face(head, rig, name):
    a = head.actuator(name)
    lo = rig(_pose(head, **{name: a.min}))
    hi = rig(_pose(head, **{name: a.max}))
    assert np.abs(hi.truth.landmarks_2d - lo.truth.landmarks_2d).max() < 0.5
    diff = cv2.absdiff(hi.image, lo.image).max(axis=2)
    lm = lo.truth.landmarks_2d
    eye = np.zeros(diff.shape, np.uint8)
    for idx in ((36, 37, 38, 39, 40, 41), (42, 43, 44, 45, 46, 47)):
        cv2.fillPoly(eye, [np.round(lm[list(idx)]).astype(np.int32)], 1)
    assert diff[eye > 0].mean() > 15            # the iris moved inside the eye opening
    assert diff[eye == 0].mean() < 1.0          # and nothing else did (but the neck's wobble)


def test_neutral_frame_is_the_photo_and_its_landmarks(head, rig):
    f = rig(head.neutral)
    face = load_face()
    assert f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8
    np.testing.assert_allclose(f.truth.landmarks_2d, face.landmarks, atol=0.3)
    assert cv2.absdiff(f.image, face.image).mean() < 1.0


def test_pixels_move_with_the_ground_truth(head, rig):
    """Patches around landmarks in a deformed frame look like the same patches at neutral."""
    rng = np.random.default_rng(7)
    face = load_face()
    learn = [head.index(a.name) for a in head.learned]
    for _ in range(4):
        pose = head.neutral.copy()
        pose[learn] = rng.uniform(0, 255, len(learn))
        pose[head.index("nod")] = rng.uniform(60, 200)
        pose[head.index("tilt_head")] = rng.uniform(60, 200)
        f = rig(pose)
        gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY).astype(np.float32)
        ref = cv2.cvtColor(face.image, cv2.COLOR_BGR2GRAY).astype(np.float32)
        for i in (30, 33, 27, 29, 31, 35, 19, 24):   # nose, bridge, nostrils, brows
            x0, y0 = np.round(face.landmarks[i]).astype(int)
            x1, y1 = np.round(f.truth.landmarks_2d[i]).astype(int)
            patch_ref = ref[y0 - 6:y0 + 7, x0 - 6:x0 + 7]
            best = min(np.abs(gray[y1 - 6 + dy:y1 + 7 + dy, x1 - 6 + dx:x1 + 7 + dx] - patch_ref).mean()
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1))
            wrong = np.abs(gray[y1 + 6:y1 + 19, x1 - 6:x1 + 7] - patch_ref).mean()
            assert best < 12 and best < 0.5 * wrong, (i, best, wrong)


def test_dlib_sees_the_ground_truth_landmarks(head, rig):
    """A real 68-point model on rendered frames agrees with the truth (mean < 3 % of the outer
    inter-ocular distance) at random facial poses."""
    import dlib

    from faceapp_dlib.extractor import predictor_path   # not face_recognition_models: it imports pkg_resources

    detector = dlib.get_frontal_face_detector()
    predictor = dlib.shape_predictor(str(predictor_path()))
    rng = np.random.default_rng(11)
    learn = [head.index(a.name) for a in head.learned]
    errors = []
    for _ in range(8):
        pose = head.neutral.copy()
        pose[learn] = rng.uniform(0, 255, len(learn))
        f = rig(pose)
        rgb = cv2.cvtColor(f.image, cv2.COLOR_BGR2RGB)
        rects = detector(rgb, 0)
        assert len(rects) == 1
        shape = predictor(rgb, rects[0])
        pts = np.array([[p.x, p.y] for p in shape.parts()], float)
        gt = f.truth.landmarks_2d
        errors.append(np.linalg.norm(pts - gt, axis=1).mean() / np.linalg.norm(gt[45] - gt[36]))
    assert np.mean(errors) < 0.03, errors


def _dark_fraction(img, lm, idx, level=70):
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillPoly(mask, [np.round(lm[list(idx)]).astype(np.int32)], 1)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return float((gray[mask > 0] < level).mean()), float(gray[mask > 0].mean())


def test_upper_lids_close_over_the_iris(head, rig):
    face = load_face()
    neutral = rig(head.neutral)
    closed = rig(_pose(head, upper_eyelid_down=255))
    # the neutral eye opening, dark with iris, is covered by lid skin once the lids are down
    for idx in ((36, 37, 38, 39, 40, 41), (42, 43, 44, 45, 46, 47)):
        open_dark, open_mean = _dark_fraction(neutral.image, face.landmarks, idx)
        shut_dark, shut_mean = _dark_fraction(closed.image, face.landmarks, idx)
        assert open_dark > 0.2 and shut_dark < 0.5 * open_dark, (open_dark, shut_dark)
        assert shut_mean > open_mean + 8
    lm = closed.truth.landmarks_2d
    assert (lm[[41, 40, 47, 46], 1] - lm[[37, 38, 43, 44], 1]).max() < 2.0   # lids meet


def test_open_mouth_is_dark_inside(head, rig):
    neutral = rig(head.neutral)
    for values in ({"lips_open": 255}, {"jaw_down": 255}):
        f = rig(_pose(head, **values))
        lm = f.truth.landmarks_2d
        gap = np.zeros(f.image.shape[:2], np.uint8)
        # between the closed lips' meet line (neutral inner lower lip) and the dropped inner lower lip
        poly = np.vstack([neutral.truth.landmarks_2d[[65, 66, 67]], lm[[67, 66, 65]]])
        cv2.fillPoly(gap, [np.round(poly).astype(np.int32)], 1)
        inner = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)[gap > 0]
        assert inner.size > 100 and inner.mean() < 60, (values, inner.size, inner.mean())
        assert lm[66, 1] - neutral.truth.landmarks_2d[66, 1] > 10


def test_neck_turns_the_head_and_the_pose_follows(head, rig):
    base = rig(head.neutral).truth
    for name, axis in (("nod", 0), ("lean_head", 1), ("tilt_head", 2)):
        a = head.actuator(name)
        lo = rig(_pose(head, **{name: a.min})).truth
        hi = rig(_pose(head, **{name: a.max})).truth
        assert abs(hi.pose_r[axis] - lo.pose_r[axis]) > np.radians(12), name
        others = [k for k in range(3) if k != axis]
        assert np.abs(hi.pose_r[others] - base.pose_r[others]).max() < np.radians(2), name
        assert np.linalg.norm(hi.landmarks_2d - lo.landmarks_2d, axis=1).mean() > 15
    # nodding down is positive pose_Rx, as in OpenFace
    assert rig(_pose(head, nod=255)).truth.pose_r[0] > 0.1


def test_3d_landmarks_project_onto_the_2d_ones(head, rig):
    f = rig(_pose(head, lean_head=220, nod=90, jaw_down=200, mouth_corner_up=150))
    t = f.truth
    proj = t.landmarks_3d[:, :2] / t.landmarks_3d[:, 2:] * 500.0 + [320.0, 240.0]
    np.testing.assert_allclose(proj, t.landmarks_2d, atol=1e-6)
    iod_mm = np.linalg.norm(t.landmarks_3d[45] - t.landmarks_3d[36])
    assert 70 < iod_mm < 110 and 200 < t.pose_t[2] < 500
    assert t.success and t.aus.shape == (17,) and ((t.aus >= 0) & (t.aus <= 5)).all()


def _haar_rate(head, n, neck, seed):
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    assert not cascade.empty()
    transport = open_sim(head, seed=seed)
    camera = SimCamera(transport.world)      # with sensor noise and flicker, as recorded
    rng = np.random.default_rng(seed)
    facial = [i for i, a in enumerate(head.actuators) if a.group != "neck"]
    necks = [i for i, a in enumerate(head.actuators) if a.group == "neck"]
    found = 0
    for _ in range(n):
        pose = head.neutral.copy()
        pose[facial] = rng.uniform(0, 255, len(facial))
        if neck:
            pose[necks] = rng.uniform(0, 255, len(necks))
        transport.send_now(pose)
        transport.clock.sleep(head.settle)
        camera.flush()
        gray = cv2.cvtColor(camera.read().image, cv2.COLOR_BGR2GRAY)
        faces = cascade.detectMultiScale(gray, scaleFactor=1.1, minNeighbors=5, minSize=(100, 100))
        found += len(faces) == 1
    return found / n


def test_haar_cascade_finds_exactly_one_face_at_random_facial_settings(head):
    assert _haar_rate(head, 200, neck=False, seed=21) >= 0.99


def test_haar_cascade_finds_the_face_with_the_neck_moving_too(head):
    assert _haar_rate(head, 60, neck=True, seed=22) >= 0.9


def test_contact_sheet_shows_neutral_and_every_actuator_at_max(head):
    from faceapp_head_sim.contact_sheet import frames, sheet

    tiles = frames(head)
    assert [label for label, _ in tiles][0] == "neutral" and len(tiles) == 1 + len(head.actuators)
    assert tiles[10][0] == "10 lips open = 255"
    neutral = tiles[0][1].astype(int)
    for label, img in tiles[1:]:
        assert np.abs(img.astype(int) - neutral).mean() > 0.05, label   # every actuator shows
    canvas = sheet(tiles)
    assert canvas.shape[1] == 5 * 256 and canvas.shape[0] > 3 * 256 and canvas.dtype == np.uint8


def test_neutral_face_has_closed_lips_and_no_teeth(head, rig):
    """The rest pose is neutral (issue 14): the lips meet, nothing between them is teeth-white or
    mouth-dark, and the mouth corners sit level with the lips' middle; the smile comes only from
    mouth_corner_up."""
    f = rig(head.neutral)
    lm = f.truth.landmarks_2d
    np.testing.assert_allclose(lm[[61, 62, 63], 1], lm[[67, 66, 65], 1], atol=1.0)   # lips meet
    mouth = np.zeros(f.image.shape[:2], np.uint8)
    cv2.fillPoly(mouth, [np.round(lm[48:60]).astype(np.int32)], 1)
    lab = cv2.cvtColor(f.image, cv2.COLOR_BGR2LAB).astype(int)[mouth > 0]
    teeth = (lab[:, 0] > 170) & (lab[:, 1] - 128 < 8)        # bright and grey
    dark = lab[:, 0] < 90
    assert mouth.sum() > 1500 and teeth.mean() < 0.01 and dark.mean() < 0.01, (teeth.mean(), dark.mean())
    tilt = (lm[45, 1] - lm[36, 1]) / (lm[45, 0] - lm[36, 0])     # the head is a little rolled

    def corner_lift(pts):      # how far the outer corners sit above the lips' middle, level-corrected
        mid = (pts[62] + pts[66]) / 2
        return np.mean([mid[1] + tilt * (pts[i, 0] - mid[0]) - pts[i, 1] for i in (48, 54)])

    assert abs(corner_lift(lm)) < 3.0, corner_lift(lm)
    smile = rig(_pose(head, mouth_corner_up=255)).truth.landmarks_2d
    assert corner_lift(smile) > 8.0, corner_lift(smile)
