"""The BlazeFace tracker feeding dlib68 (issue 20 item 1): anchors and decoding, the vendored model
files, and on real pixels: the simulated head's face photo, two faces in one picture (also two
people from the shared real clip), a blank, noise or other picture right after a tracked face, a
face that leaves or slides out of the frame, a box off the face, and frames of the shared clip
(the tests that need it skip when it is absent)."""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import faceapp_head_sim
from faceapp.features.facemodel import inter_ocular
from faceapp.hardware.camera import Frame
from faceapp.util.errors import UserError
from faceapp_dlib import blazeface, extractor
from faceapp_dlib.blazeface import MODELS, BlazeFace, anchors, decode, depth_to_space, weighted_nms
from faceapp_dlib.extractor import Dlib68Extractor
from faceapp_dlib.tracker import FaceFinder, Found, fit_error, fits, hog_like_box, relation

ASSETS = Path(faceapp_head_sim.__file__).parent
VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "video" / "pexels_woman_expressions.mp4"


@pytest.fixture(scope="module")
def face():
    """The simulated head's photo at 640x480 (a real photograph of a face) and its 68 landmarks."""
    img = cv2.resize(cv2.imread(str(ASSETS / "face.png")), (640, 480), interpolation=cv2.INTER_CUBIC)
    truth = np.array(json.loads((ASSETS / "face_landmarks.json").read_text())["landmarks"], dtype=float)
    return img, truth


@pytest.fixture(scope="module")
def short():
    return BlazeFace("short")


# -- model files ----------------------------------------------------------------------------------
def test_vendored_models_match_their_checksums_and_licence():
    models = blazeface.MODELS_DIR
    sums = dict(line.split()[::-1] for line in (models / "SHA256SUMS").read_text().splitlines() if line.strip())
    for spec in MODELS.values():
        data = (models / spec.file).read_bytes()
        assert hashlib.sha256(data).hexdigest() == sums[spec.file], spec.file
    assert "Apache License" in (models / "LICENSE").read_text()


# -- anchors, decoding, NMS ---------------------------------------------------------------------
def test_anchor_layout_is_mediapipes():
    a = anchors(MODELS["short"])
    # 16x16 cells x 2 anchors (stride 8), then 8x8 cells x 6 (three stride-16 layers of 2).
    assert a.shape == (896, 2)
    np.testing.assert_allclose(a[0], a[1])
    np.testing.assert_allclose(a[0], [0.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(a[2], [1.5 / 16, 0.5 / 16])       # cells run along a row first
    np.testing.assert_allclose(a[512:518], [[0.5 / 8, 0.5 / 8]] * 6)
    np.testing.assert_allclose(a[-1], [7.5 / 8, 7.5 / 8])
    f = anchors(MODELS["full"])
    assert f.shape == (2304, 2)
    np.testing.assert_allclose(f[48], [0.5 / 48, 1.5 / 48])


def test_decode_puts_box_and_keypoints_around_the_anchor():
    spec = MODELS["short"]
    a = anchors(spec)
    raw = np.zeros((len(a), 16), dtype=np.float32)
    score = np.full(len(a), -20.0, dtype=np.float32)
    i = 600
    raw[i, :4] = [12.8, -6.4, 32.0, 64.0]          # input pixels: offset (+0.1, -0.05), size (0.25, 0.5)
    raw[i, 4:6] = [-12.8, 0.0]                      # right eye 0.1 left of the anchor
    score[i] = 2.0
    boxes, scores, kps = decode(raw, score, a, spec.size, 0.5)
    assert boxes.shape == (1, 4) and kps.shape == (1, 6, 2)
    cx, cy = a[i, 0] + 0.1, a[i, 1] - 0.05
    np.testing.assert_allclose(boxes[0], [cx - 0.125, cy - 0.25, cx + 0.125, cy + 0.25], atol=1e-6)
    np.testing.assert_allclose(scores[0], 1 / (1 + np.exp(-2.0)))
    np.testing.assert_allclose(kps[0, 0], [a[i, 0] - 0.1, a[i, 1]], atol=1e-6)
    np.testing.assert_allclose(kps[0, 1], a[i], atol=1e-6)
    assert decode(raw, score, a, spec.size, 0.9)[0].shape == (0, 4)   # below the threshold: nothing


def test_depth_to_space_matches_tflite_order():
    c, h, w, b = 3, 2, 2, 2
    x = np.arange(c * b * b * h * w, dtype=np.float32).reshape(1, c * b * b, h, w)   # NCHW
    out = depth_to_space(x, b)
    nhwc = x[0].transpose(1, 2, 0)
    for y in range(h * b):
        for xx in range(w * b):
            for ch in range(c):
                src = nhwc[y // b, xx // b, ((y % b) * b + xx % b) * c + ch]
                assert out[y * w * b + xx, ch] == src


def test_weighted_nms_merges_overlaps_and_keeps_separate_faces():
    boxes = np.array([[0.1, 0.1, 0.3, 0.3], [0.12, 0.1, 0.32, 0.3], [0.6, 0.6, 0.8, 0.8]])
    scores = np.array([0.9, 0.3, 0.7])
    kps = np.zeros((3, 6, 2))
    out = weighted_nms(boxes, scores, kps)
    assert len(out) == 2
    (b0, s0, _), (b1, s1, _) = out
    assert s0 == 0.9 and s1 == 0.7
    np.testing.assert_allclose(b0[0], (0.1 * 0.9 + 0.12 * 0.3) / 1.2)
    np.testing.assert_allclose(b1, boxes[2])


# -- real pixels ----------------------------------------------------------------------------------
def test_finds_the_face_in_a_photo_with_its_eyes_and_mouth(face, short):
    img, truth = face
    for image in (img, cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)):   # extraction decodes to grey
        faces = short.detect(image)
        assert len(faces) == 1 and faces[0].score > 0.8
        kp = faces[0].keypoints
        iod = inter_ocular(truth)
        assert np.linalg.norm(kp[0] - truth[36:42].mean(axis=0)) < 0.15 * iod   # right eye: image left
        assert np.linalg.norm(kp[1] - truth[42:48].mean(axis=0)) < 0.15 * iod
        assert np.linalg.norm(kp[3] - truth[48:68].mean(axis=0)) < 0.2 * iod


def test_no_face_on_a_blank_or_noise_image(short):
    rng = np.random.default_rng(0)
    assert short.detect(np.full((360, 640, 3), 128, np.uint8)) == []
    assert short.detect(rng.integers(0, 256, (360, 640), dtype=np.uint8)) == []
    ex = Dlib68Extractor(detector="blazeface")
    assert not ex.extract(Frame(np.zeros((360, 640), np.uint8))).success


def _two_faces(img: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int, int], tuple[int, int, int, int]]:
    """The photo's face twice on one canvas, one at 0.55 the size of the other: picture and both
    pasted regions (x0, y0, x1, y1)."""
    crop = img[60:460, 120:520]                     # 400x400 around the face
    canvas = np.full((480, 960, 3), 90, np.uint8)
    big = cv2.resize(crop, (380, 380))
    small = cv2.resize(crop, (210, 210))
    canvas[50:430, 40:420] = big
    canvas[120:330, 650:860] = small
    return canvas, (40, 50, 420, 430), (650, 120, 860, 330)


def _inside(lm: np.ndarray, region: tuple[int, int, int, int]) -> bool:
    return bool((lm[:, 0] > region[0]).all() and (lm[:, 0] < region[2]).all()
                and (lm[:, 1] > region[1]).all() and (lm[:, 1] < region[3]).all())


def test_with_two_faces_the_largest_is_taken_then_the_tracked_one_followed(face):
    img, _ = face
    canvas, big, small = _two_faces(img)
    finder = FaceFinder("short")
    assert len(finder.detector.detect(canvas)) == 2
    ex = Dlib68Extractor(detector="blazeface")
    obs = ex.extract(Frame(canvas, index=0))
    assert obs.success and _inside(obs.landmarks_2d, big)
    tracked = finder.search(canvas)
    assert tracked is not None and tracked.box[2] < 480
    # Next: the tracked face, a little smaller where it was, and a bigger face walks in on the right.
    crop = img[60:460, 120:520]
    scene = np.full_like(canvas, 90)
    scene[90:390, 80:380] = cv2.resize(crop, (300, 300))
    scene[50:430, 540:920] = cv2.resize(crop, (380, 380))
    assert finder.search(scene).box[0] > 480                 # with no track the largest wins ...
    followed = finder.follow(scene, tracked.box)
    assert followed is not None and followed.box[2] < 480    # ... the track keeps the tracked face


def test_a_face_that_leaves_is_dropped_not_carried_over(face):
    img, _ = face
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    ex = Dlib68Extractor(detector="blazeface")
    assert ex.extract(Frame(grey, index=0)).success
    gone = np.full_like(grey, int(grey.mean()))
    assert not ex.extract(Frame(gone, index=1)).success     # the very next frame, no grace frames
    assert ex.extract(Frame(grey, index=2)).success          # and found again when it comes back


def test_landmarks_off_the_face_fail_the_fit_check(face):
    img, truth = face
    kp = BlazeFace("short").detect(img)[0].keypoints
    assert fits(truth, kp) and fit_error(truth, kp) < 0.15
    iod = inter_ocular(truth)
    assert not fits(truth + [0.5 * iod, 0.0], kp)            # half an eye distance off: rejected
    assert not fits(truth * 1.5 - truth.mean(axis=0) * 0.5, kp)   # a predictor blown up on a wrong box


def test_points_on_a_box_off_the_detected_face_are_dropped(face, monkeypatch):
    img, _ = face
    ex = Dlib68Extractor(detector="blazeface")
    real = ex._finder.search

    def off_the_face(image):           # a box shifted by 0.6 face widths, the key points where they were
        f = real(image)
        w = f.box[2] - f.box[0]
        return Found(tuple(np.add(f.box, [0.6 * w, 0, 0.6 * w, 0])), f.score, f.keypoints, f.face_box)

    monkeypatch.setattr(ex._finder, "search", off_the_face)
    assert not ex.extract(Frame(img)).success
    assert ex.stats["misfit"] == 1


def test_dlib68_with_blazeface_matches_hog_on_the_photo(face):
    img, truth = face
    iod = inter_ocular(truth)
    for det in ("blazeface", "hog"):
        ex = Dlib68Extractor(detector=det)
        assert ex.detector == det
        obs = ex.extract(Frame(img))
        assert obs.success and 0.5 < obs.confidence <= 1
        assert np.linalg.norm(obs.landmarks_2d - truth, axis=1).mean() / iod < 0.03, det


def test_learnt_relation_reproduces_hogs_box():
    face_box = (100.0, 120.0, 300.0, 320.0)
    hog = (110.0, 118.0, 290.0, 298.0)
    np.testing.assert_allclose(hog_like_box(face_box, relation(face_box, hog)), hog)


def test_detector_option():
    assert Dlib68Extractor().detector == "blazeface"          # the default when its model is there
    with pytest.raises(UserError, match="unknown detector 'cnn'"):
        Dlib68Extractor(detector="cnn")
    with pytest.raises(UserError, match="unknown BlazeFace model"):
        BlazeFace("medium")


@pytest.mark.skipif(not VIDEO.is_file(), reason="the shared real clip is not here")
def test_real_clip_frames_found_and_close_to_hog():
    cap = cv2.VideoCapture(str(VIDEO))
    frames = []
    for i in range(200):
        ok, f = cap.read()
        if not ok:
            break
        if i % 40 == 0:                      # five frames: sad, hand over the mouth, smile ...
            frames.append(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY))
    cap.release()
    assert len(frames) == 5
    for g in frames:
        a = Dlib68Extractor(detector="blazeface", tracking=False).extract(Frame(g))
        b = Dlib68Extractor(detector="hog", tracking=False).extract(Frame(g))
        assert a.success and b.success
        err = np.linalg.norm(a.landmarks_2d - b.landmarks_2d, axis=1).mean() / inter_ocular(b.landmarks_2d)
        assert err < 0.05


def _clip_frames(indices: tuple[int, ...]) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(VIDEO))
    out = {}
    for i in range(max(indices) + 1):
        ok, f = cap.read()
        if not ok:
            break
        if i in indices:
            out[i] = f
    cap.release()
    return [out[i] for i in indices]


def _paste(canvas: np.ndarray, face: np.ndarray, x: int, y: int, side: int) -> tuple[int, int, int, int]:
    canvas[y:y + side, x:x + side] = cv2.resize(face, (side, side), interpolation=cv2.INTER_AREA)
    return x, y, x + side, y + side


def test_cheap_frames_between_confirmations_and_hogs_box_where_hog_sees(face):
    img, truth = face
    ex = Dlib68Extractor(detector="blazeface", verify_every=5)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    for i in range(11):
        assert ex.extract(Frame(grey, index=i)).success
    # One whole-frame search (BlazeFace), then 4 cheap frames per confirmation in a crop; HOG sees
    # this face, so it confirms it and BlazeFace is not asked again.
    assert ex.stats["full"] == 1 and ex.stats["crop"] == 2 and ex.stats["track"] == 8
    assert ex.stats["blaze"] == 0
    every = Dlib68Extractor(detector="blazeface", verify_every=1)
    for i in range(3):
        assert every.extract(Frame(grey, index=i)).success
    assert every.stats["crop"] == 2 and every.stats["track"] == 0


def test_where_hog_misses_blazeface_decides_with_no_grace_frames(face, monkeypatch):
    img, truth = face
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    ex = Dlib68Extractor(detector="blazeface", verify_every=1)
    assert ex.extract(Frame(grey, index=0)).success
    monkeypatch.setattr(ex, "_detect_near", lambda gray, pred: None)      # HOG blind from here on
    for i in range(1, 4):
        obs = ex.extract(Frame(grey, index=i))
        assert obs.success and obs.confidence > 0.5
        assert np.linalg.norm(obs.landmarks_2d - truth, axis=1).mean() / inter_ocular(truth) < 0.05
    assert ex.stats["blaze"] == 3 and ex.stats["coast"] == 0
    # BlazeFace does not see it either: lost at once (the HOG path alone would coast `grace` frames)
    monkeypatch.setattr(ex._finder, "follow", lambda image, near: None)
    monkeypatch.setattr(ex._finder, "search", lambda image: None)
    assert not ex.extract(Frame(grey, index=4)).success
    assert ex.stats["lost"] == 1
    hog = Dlib68Extractor(detector="hog", verify_every=1)
    assert hog.extract(Frame(grey, index=0)).success
    monkeypatch.setattr(hog, "_detect_near", lambda gray, pred: None)
    assert hog.extract(Frame(grey, index=1)).success and hog.stats["coast"] == 1


def test_on_the_simulated_person_the_points_are_hogs():
    """Where HOG sees the face (every frame of the simulated person), the predictor is given HOG's
    box, so the learnt models see the landmarks they were trained on."""
    from faceapp.util.clock import VirtualClock
    from faceapp_head_sim.person import open_person

    src = open_person("sim-person:identity=2,seed=3,frames=40", clock=VirtualClock())
    frames = [f for f in iter(src.read, None)]
    out = {}
    for det in ("blazeface", "hog"):
        ex = Dlib68Extractor(detector=det)
        out[det] = [ex.extract(f) for f in frames]
    assert all(o.success for o in out["blazeface"] + out["hog"])
    diff = [np.linalg.norm(a.landmarks_2d - b.landmarks_2d, axis=1).mean() / inter_ocular(b.landmarks_2d)
            for a, b in zip(out["blazeface"], out["hog"])]
    assert np.median(diff) < 0.01 and max(diff) < 0.03


def test_a_non_face_picture_right_after_a_tracked_face_has_no_face(face):
    img, _ = face
    rng = np.random.default_rng(3)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    # Not a face: smooth random texture with some bright and dark blocks, the photo's mean and contrast.
    texture = cv2.GaussianBlur(rng.normal(0, 1, grey.shape).astype(np.float32), (0, 0), 6)
    texture = (texture - texture.mean()) / texture.std() * grey.std() + grey.mean()
    for _ in range(6):
        x, y = rng.integers(0, 560), rng.integers(0, 400)
        texture[y:y + 80, x:x + 80] = rng.integers(0, 256)
    texture = np.clip(texture, 0, 255).astype(np.uint8)
    noise = rng.integers(0, 256, grey.shape, dtype=np.uint8)
    for other in (texture, noise, np.fliplr(np.roll(texture, 100, axis=0)).copy()):
        for frames_before in (1, 3):        # right after a confirmation and in the cheap frames
            ex = Dlib68Extractor(detector="blazeface")
            for i in range(frames_before):
                assert ex.extract(Frame(grey, index=i)).success
            assert not ex.extract(Frame(other, index=frames_before)).success
            assert ex.stats["lost"] == 1


def test_a_face_sliding_out_of_the_frame_is_followed_then_dropped(face):
    img, _ = face
    crop = cv2.cvtColor(img[60:460, 120:520], cv2.COLOR_BGR2GRAY)
    ex = Dlib68Extractor(detector="blazeface")
    for i, x in enumerate(range(40, 700, 30)):
        canvas = np.full((480, 640), 90, np.uint8)
        region = (x, 60, x + 360, 420)
        visible = canvas[60:420, x:min(640, x + 360)]
        visible[:] = cv2.resize(crop, (360, 360))[:, :visible.shape[1]]
        obs = ex.extract(Frame(canvas, index=i))
        if obs.success:
            # Wherever the face is found, the points are on it (the box never slides off it) ...
            lm = obs.landmarks_2d
            assert (lm[:, 0] > region[0] - 5).all() and (lm[:, 0] < region[2] + 5).all()
            assert (lm[36:48, 0] < 640 + 5).all()             # ... and the eyes are in the picture
        if x >= 640:
            assert not obs.success                             # gone: no face at all


@pytest.mark.skipif(not VIDEO.is_file(), reason="the shared real clip is not here")
def test_two_people_from_the_clip_the_largest_then_the_tracked_one():
    frames = [f[20:360, 270:610] for f in _clip_frames((0, 300))]    # the face, 340x340
    ex = Dlib68Extractor(detector="blazeface", verify_every=1)      # BlazeFace on every frame
    canvas = np.full((540, 960, 3), 100, np.uint8)
    big = _paste(canvas, frames[0], 40, 120, 300)
    _paste(canvas, frames[1], 700, 200, 170)
    obs = ex.extract(Frame(canvas, index=0))
    assert obs.success and _inside(obs.landmarks_2d, big)             # no track: the largest
    # The other person comes nearer and is now the larger face; the tracked one stays.
    for i, side in enumerate((200, 260, 340, 400)):
        scene = np.full_like(canvas, 100)
        tracked = _paste(scene, frames[0], 40 + 2 * i, 120, 300)
        _paste(scene, frames[1], 940 - side, 540 - side, side)
        obs = ex.extract(Frame(scene, index=i + 1))
        assert obs.success and _inside(obs.landmarks_2d, tracked), side
    assert ex.stats["full"] == 1                                      # never searched again
    fresh = Dlib68Extractor(detector="blazeface")
    obs = fresh.extract(Frame(scene, index=0))
    assert obs.success and obs.landmarks_2d[:, 0].min() > 940 - 400   # a new track takes the largest


def test_predictor_found_without_pkg_resources(monkeypatch):
    """face_recognition_models imports pkg_resources, which setuptools 81 and later do not have."""
    monkeypatch.setitem(sys.modules, "pkg_resources", None)          # `import pkg_resources` fails
    monkeypatch.delitem(sys.modules, "face_recognition_models", raising=False)
    assert extractor.available() is None
    path = extractor.predictor_path()                                 # what models() loads
    assert path.name == "shape_predictor_68_face_landmarks.dat" and path.stat().st_size > 90e6
