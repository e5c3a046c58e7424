"""The ``dlib68`` extractor: a face detector and dlib's 68-point shape predictor, with tracking.

The detector is an option (issue 20): ``detector="blazeface"`` (MediaPipe's BlazeFace, run by
OpenCV, finds the face, and HOG draws its box wherever it sees it; :mod:`faceapp_dlib.tracker` says
how it finds, follows and lets go of the face: the same steps as below, with BlazeFace searching the
whole frame instead of HOG, and confirming the face where HOG misses it instead of coasting,
the 68 points checked against its key points), ``detector="hog"`` (dlib's HOG detector alone, the
steps below), or ``"auto"`` (the default: BlazeFace when its vendored model file is present, else
HOG).  The landmarks, pose and AUs (steps 2-4) are the same for both.

Per frame with the HOG detector:

1. **Find the face.**  While tracking, the face is searched only *near the last one*.  The box the
   detector would give is predicted from the last landmarks (their rigid part: eye corners, nose,
   temples; the box's offset and size relative to them are learnt at every detection).

   - Most frames (``verify_every - 1`` of every ``verify_every``) take the cheap path: the
     predictor runs in the predicted box (once more, re-centred, if the face moved by over a tenth
     of its size), and the result is accepted if the face did not jump or change size and still
     looks like the face last confirmed by the detector: normalised cross-correlation of a 24x24
     grey patch >= ``min_similarity`` (0.6; a background patch scores near 0).
   - Every ``verify_every``-th frame, or when the cheap check fails, the detector confirms the face
     on a small crop around the predicted box, scaled so the face is about 90 px wide (dlib's HOG
     window is 80 px): about a tenth of the cost of a full-frame detection.  If it misses (an
     extreme expression) the predicted box is kept for up to ``grace`` checks while the patch
     still matches.
   - Otherwise tracking is lost and the whole frame is searched again: scaled to half size first
     (faster, and fine for faces over 160 px), then full size, then scaled up for small images.
     A face that leaves the picture is therefore dropped within a frame or two, and found again
     when it comes back.

2. **Landmarks**: the shape predictor on the full-resolution grey image in that box.  The predictor
   only reaches so far below the box it is given: when the chin it found lies more than
   :data:`CHIN_REACH` box heights below the box top (a long lower face with the jaw wide open), it
   predicts again in a box stretched down to put that chin at :data:`CHIN_REACH`, up to
   :data:`CHIN_PASSES` times, and the jaw line and lower lip (:data:`LOWER_FACE`) are taken from the
   last prediction; the rest of the face is kept from the first (issue 13).
3. **Pose and 3D landmarks**: :mod:`faceapp_dlib.pose` (``cv2.solvePnP`` against
   :mod:`faceapp.features.facemodel`).  Intrinsics come from
   ``frame.meta['camera_matrix']`` or ``frame.meta['focal_px']`` when the camera knows them, else
   OpenFace's guess from the image size.
4. **AU intensities**: an *estimate* from landmark geometry relative to the neutral face
   (:mod:`faceapp_dlib.aus`).

Frames without a face give ``Observation.failed`` (success 0); so do images too small to hold a
detectable face (under 16 px).  Grey (2-D) and BGRA images are accepted; other dtypes than uint8
are a :class:`~faceapp.util.errors.UserError`.  Outputs are rounded (3D landmarks and translation to
0.001 mm, angles to 1e-6 rad, AUs to 1e-4) so feature files stay small; 2D landmarks are whole
pixels, as dlib gives them.
"""
from __future__ import annotations

import importlib
import importlib.util
import threading
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from faceapp.hardware.camera import Frame
from faceapp.util.errors import UserError
from faceapp.features.extractor import Extractor
from faceapp.features.facemodel import camera_matrix
from faceapp.features.kinds import frontal_landmarks
from faceapp.features.landmarks import STABLE
from faceapp.data.observation import Observation

from .aus import AuEstimator
from .blazeface import missing as blazeface_missing
from .pose import fit_pose
from .tracker import FaceFinder, crop_around, fits, iou

ANCHOR = np.array(STABLE)
"""Landmarks the predicted box is anchored to: they move little with expressions."""

MIN_IMAGE_PX = 16
CROP_FACE_PX = 90.0      # box width the crop is scaled to (dlib's HOG window is 80 px)
CROP_MARGIN = 1.35       # crop side relative to the predicted box
FULL_SCALE_MIN_FACE = 160  # full search tries half size first when a face this big would still show

CHIN_REACH = 1.12
"""Chin depth below the box top, in box heights, beyond which the box is stretched down (issue 13).

dlib's cascade starts from its mean shape fitted to the box and moves each point a bounded amount,
so a chin far below the box is stopped short, and goes back *up* as the jaw opens further: on a
simulated face with a 1.12x longer lower face, chin-to-nose by jaw quintile was truth
106/117/126/134/142 px, dlib 105/115/121/122/117.  The robot's own widest jaw reaches 1.22 and is
followed, but the tracked box's height relative to the face jitters by up to about 15 % between
detector checks (the robot's resting chin was seen at 1.02-1.16 box heights), so the threshold is
set below 1.22.  Trigger and target are the same value, so the stretched box is a continuous function
of the first chin (no jump in the features at the threshold).  1.12 was chosen on the mirror measures
of issue 13 (1.10 and 1.14 each miss one of its goals narrowly).  Cost: on the robot's own face about
0.7 extra predictions per frame, on that longer face about 1.5."""
CHIN_PASSES = 3
"""At most this many extra predictions per frame (each moves the chin further down, by less)."""
LOWER_FACE = np.r_[1:16, 55:60, 65:68]
"""Points taken from the stretched box: the jaw line below the temples and the lower lip.  The other
points (brows, eyes, nose, mouth corners and upper lip) were not limited by the box, and the taller
box's different starting shape only adds noise to them (replacing all 68 points: train RMSE 20.6
and identity 1 mouth_corner_back 62, against 19.7 and 56 with these only)."""

DETECTORS = ("auto", "blazeface", "hog")
"""The ``detector`` option's values (see the module docstring)."""

_models: dict[str, object] = {}
_models_lock = threading.Lock()


PREDICTOR_FILE = "models/shape_predictor_68_face_landmarks.dat"
"""The 68-point predictor inside the ``face_recognition_models`` package."""


def predictor_path() -> Path:
    """Where ``face_recognition_models`` keeps the 68-point predictor, found without importing it:
    its ``__init__`` imports ``pkg_resources``, which setuptools 81 and later no longer have (and a
    venv need not have setuptools at all), so importing it can fail where the file is there."""
    spec = importlib.util.find_spec("face_recognition_models")
    if spec is None or not spec.submodule_search_locations:
        raise UserError("the dlib68 extractor needs face_recognition_models (the 68-point predictor "
                        "file); pip install face_recognition_models")
    for folder in spec.submodule_search_locations:
        path = Path(folder) / PREDICTOR_FILE
        if path.is_file():
            return path
    raise UserError(f"face_recognition_models has no {PREDICTOR_FILE} (a broken install?); "
                    "pip install --force-reinstall face_recognition_models")


def models() -> tuple[object, object]:
    """The HOG detector and the 68-point predictor, loaded once per process (the predictor file is
    ~100 MB, shipped by ``face_recognition_models``)."""
    with _models_lock:
        if "predictor" not in _models:
            try:
                import dlib
            except ImportError as exc:  # pragma: no cover - a dependency
                raise UserError(f"the dlib68 extractor needs dlib: {exc}; pip install dlib-bin") from None
            path = predictor_path()
            _models["detector"] = dlib.get_frontal_face_detector()
            _models["predictor"] = dlib.shape_predictor(str(path))
        return _models["detector"], _models["predictor"]


def available() -> str | None:
    try:
        importlib.import_module("dlib")
        predictor_path()
    except ImportError as exc:
        return f"dlib68 needs dlib ({exc}); pip install dlib-bin"
    except UserError as exc:
        return str(exc)
    return None


def check_image(image: np.ndarray) -> np.ndarray:
    """The image as an array if it is 8-bit grey, BGR or BGRA; else a clear :class:`UserError`."""
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise UserError(f"dlib68 needs 8-bit images (uint8), got {img.dtype}; convert the frames to 8-bit first")
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] in (1, 3, 4))):
        raise UserError(f"dlib68 cannot read an image of shape {img.shape}; expected HxW (grey), HxWx3 (BGR) "
                        "or HxWx4 (BGRA)")
    return img


def to_gray(image: np.ndarray) -> np.ndarray:
    """A C-contiguous uint8 grey image from BGR, BGRA or grey input."""
    img = check_image(image)
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    if img.shape[2] == 1:
        return np.ascontiguousarray(img[:, :, 0])
    code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    return cv2.cvtColor(np.ascontiguousarray(img), code)


@dataclass
class _Track:
    landmarks: np.ndarray       # (68, 2) last landmarks
    box_rel: np.ndarray         # detector box relative to the anchor: (dx, dy, w, h) / scale
    rvec: np.ndarray
    tvec: np.ndarray
    misses: int = 0             # consecutive detector checks that did not confirm the face
    score: float = 0.0
    template: np.ndarray | None = None  # appearance at the last detector confirmation
    since: int = 0              # frames since the last detector check

    def __post_init__(self) -> None:
        self.anchor = _anchor(self.landmarks)


Anchor = tuple[np.ndarray, float]


def _anchor(lm: np.ndarray) -> Anchor:
    """Centre and RMS radius of the :data:`ANCHOR` landmarks: where the face is and how big."""
    pts = lm[ANCHOR]
    c = pts.sum(axis=0) / len(ANCHOR)
    d = pts - c
    return c, float(np.sqrt((d * d).sum() / len(ANCHOR)))


def _box_rel(anchor: Anchor, box: tuple[float, float, float, float]) -> np.ndarray:
    c, s = anchor
    x0, y0, x1, y1 = box
    return np.array([((x0 + x1) / 2 - c[0]) / s, ((y0 + y1) / 2 - c[1]) / s, (x1 - x0) / s, (y1 - y0) / s])


def _box_from(anchor: Anchor, rel: np.ndarray) -> tuple[float, float, float, float]:
    c, s = anchor
    cx, cy = c[0] + rel[0] * s, c[1] + rel[1] * s
    w, h = rel[2] * s, rel[3] * s
    return cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2


def _confidence(score: float) -> float:
    """Detector score (0 at dlib's threshold, about 1-3 for clear faces) mapped to 0..1."""
    return float(1.0 / (1.0 + np.exp(-(2.0 * score + 1.0))))


class Dlib68Extractor(Extractor):
    """dlib 68-point landmarks with tracking, pose, 3D landmarks and AU estimates (see module)."""

    name = "dlib68"
    reads_grey = True   # HOG detection, the shape predictor and the NCC patches all work on grey
    aus_note = ("AU intensities from dlib68 are an estimate from landmark geometry relative to the "
                "neutral face (see faceapp_dlib.aus), not OpenFace's trained AU models")

    def __init__(self, tracking: bool = True, verify_every: int = 5, grace: int = 2,
                 min_similarity: float = 0.6, neutral_frames: int = 10, focal_px: float | None = None,
                 crop_threshold: float = -0.4, detector: str = "auto", blazeface_model: str = "short"):
        self.tracking = bool(tracking)
        if detector not in DETECTORS:
            raise UserError(f"dlib68: unknown detector {detector!r}; choose one of {', '.join(DETECTORS)}")
        if detector == "auto":
            detector = "hog" if blazeface_missing(blazeface_model) else "blazeface"
        self.detector = detector
        """``blazeface`` or ``hog``: the detector this instance uses (``auto`` resolved)."""
        self._finder = FaceFinder(blazeface_model) if detector == "blazeface" else None
        self.verify_every = max(1, int(verify_every))
        self.grace = int(grace)
        self.min_similarity = float(min_similarity)
        self.focal_px = focal_px
        self.crop_threshold = float(crop_threshold)
        self._detector, self._predictor = models()
        self.au_estimator = AuEstimator(neutral_frames)
        self._track: _Track | None = None
        self.stats: Counter = Counter()
        """How frames were handled: ``track`` (cheap path), ``crop`` (confirmed by the detector near
        the last face), ``coast`` (detector missed, patch still matched), ``lost`` (track dropped),
        ``full`` (whole-frame searches) and ``none`` (frames without a face); with BlazeFace also
        ``blaze`` (confirmed by the detector in a crop around the last face) and ``misfit`` (68
        points that did not sit on the detected face, dropped)."""

    # -- Extractor ----------------------------------------------------------------------------------
    @property
    def neutral_frames(self) -> int:
        return self.au_estimator.neutral_frames

    def reset(self) -> None:
        """Forget the tracked face (the neutral reference of the AU estimates is kept: same person)."""
        self._track = None

    def extract(self, frame: Frame) -> Observation:
        idx, ts = int(frame.index), float(frame.t)
        img = check_image(frame.image)
        if img.shape[0] < MIN_IMAGE_PX or img.shape[1] < MIN_IMAGE_PX:
            self._track = None
            self.stats["none"] += 1
            return Observation.failed(frame=idx, timestamp=ts)
        gray = to_gray(img)
        h, w = gray.shape
        found = None
        if self.tracking and self._track is not None:
            found = self._follow(gray)
            if found is None:
                self.stats["lost"] += 1
                self._track = None
        if found is None:
            found = self._search(gray)
        if found is None:
            self._track = None
            self.stats["none"] += 1
            return Observation.failed(frame=idx, timestamp=ts)
        lm, box_rel, score, misses, template = found
        cam = self._camera(frame, w, h)
        guess = (self._track.rvec, self._track.tvec) if self._track is not None else None
        fit = fit_pose(lm, cam, guess)
        if fit is None:
            self._track = None
            self.stats["none"] += 1
            return Observation.failed(frame=idx, timestamp=ts)
        if self.tracking:
            since = self._track.since if self._track is not None else 0
            self._track = _Track(lm, box_rel, fit.rvec, fit.tvec, misses, score, template, since)
        frontal = frontal_landmarks(fit.landmarks_3d[None], fit.pose_r[None])[0]
        aus = self.au_estimator.estimate(frontal)
        x0, y0 = lm.min(axis=0)
        x1, y1 = lm.max(axis=0)
        conf = score * (0.5 ** misses)
        return Observation(
            success=True, confidence=round(conf, 4), landmarks_2d=lm,
            landmarks_3d=np.round(fit.landmarks_3d, 3), pose_t=np.round(fit.tvec.reshape(3), 3),
            pose_r=np.round(fit.pose_r, 6), aus=np.round(aus, 4) + 0.0,  # + 0.0: no '-0.0'
            face_box=(float(x0), float(y0), float(x1 - x0), float(y1 - y0)), frame=idx, timestamp=ts)

    # -- steps ------------------------------------------------------------------------------------
    def _camera(self, frame: Frame, w: int, h: int) -> np.ndarray:
        meta = frame.meta or {}
        m = meta.get("camera_matrix")
        if m is not None:
            return np.asarray(m, dtype=float).reshape(3, 3)
        return camera_matrix(w, h, meta.get("focal_px") or self.focal_px)

    def _predict(self, gray: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
        """The 68 landmarks in ``box``; the lower face again in a taller box when the chin is beyond
        :data:`CHIN_REACH` (see there why)."""
        first = lm = self._predict_in(gray, box)
        x0, y0, x1, y1 = box
        for _ in range(CHIN_PASSES):
            if lm[8, 1] - y0 <= CHIN_REACH * (y1 - y0):
                break
            y1 = y0 + (lm[8, 1] - y0) / CHIN_REACH
            lm = self._predict_in(gray, (x0, y0, x1, y1))
        if lm is first:
            return first
        out = first.copy()
        out[LOWER_FACE] = lm[LOWER_FACE]
        return out

    def _predict_in(self, gray: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
        import dlib

        # Boxes here are half-open [x0, x1); dlib's right/bottom are inclusive.
        rect = dlib.rectangle(int(round(box[0])), int(round(box[1])), int(round(box[2])) - 1, int(round(box[3])) - 1)
        shape = self._predictor(gray, rect)
        return np.array([(p.x, p.y) for p in shape.parts()], dtype=float)

    def _detect(self, img: np.ndarray, threshold: float = 0.0) -> list[tuple[tuple[float, ...], float]]:
        rects, scores, _ = self._detector.run(img, 0, threshold)
        return [((r.left(), r.top(), r.right() + 1, r.bottom() + 1), float(s)) for r, s in zip(rects, scores)]

    def _search(self, gray: np.ndarray):
        """Full-frame search: scaled down first when the frame is large, then full size, then up."""
        self.stats["full"] += 1
        if self._finder is not None:
            return self._blaze(gray, self._finder.search(gray))
        h, w = gray.shape
        scales = []
        if min(h, w) >= 2 * FULL_SCALE_MIN_FACE:
            scales.append(0.5)
        scales.append(1.0)
        if max(h, w) < 400:
            scales.append(2.0)
        if max(h, w) < 200:
            scales.append(4.0)
        for s in scales:
            img = gray if s == 1.0 else cv2.resize(
                gray, (max(1, round(w * s)), max(1, round(h * s))),
                interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
            hits = self._detect(img)
            if hits:
                (x0, y0, x1, y1), score = max(hits, key=lambda hs: (hs[0][2] - hs[0][0]) * (hs[1] + 2.0))
                box = (x0 / s, y0 / s, x1 / s, y1 / s)
                lm = self._predict(gray, box)
                return lm, _box_rel(_anchor(lm), box), _confidence(score), 0, _patch(gray, box)
        return None

    def _follow(self, gray: np.ndarray):
        """Search near the last face; ``None`` when the track is lost."""
        tr = self._track
        assert tr is not None
        pred = _box_from(tr.anchor, tr.box_rel)
        if pred[2] - pred[0] < 8:
            return None
        tr.since += 1
        if tr.template is not None and tr.since < self.verify_every:
            cheap = self._cheap(gray, tr, pred)
            if cheap is not None:
                return cheap
        tr.since = 0
        # Confirm with the detector on a small crop around the predicted box.
        box = self._detect_near(gray, pred)
        if box is not None:
            (box, score) = box
            lm = self._predict(gray, box)
            a = _anchor(lm)
            if not self._plausible(tr.anchor, a):
                return None
            self.stats["crop"] += 1
            return lm, _box_rel(a, box), _confidence(score), 0, _patch(gray, box)
        if self._finder is not None:
            # HOG missed it: BlazeFace in a crop around the face decides (tracker.FaceFinder.follow),
            # with no grace frames: when it does not see the face there either, the face is lost
            found = self._blaze(gray, self._finder.follow(gray, pred), hog_missed=True)
            if found is not None and not self._plausible(tr.anchor, _anchor(found[0])):
                return None
            if found is not None:
                self.stats["blaze"] += 1
            return found
        misses = tr.misses + 1
        if misses > self.grace:
            return None
        lm = self._predict(gray, pred)
        a = _anchor(lm)
        if not self._plausible(tr.anchor, a):
            return None
        ncc = _ncc(tr.template, _patch(gray, _box_from(a, tr.box_rel))) if tr.template is not None else 0.0
        if ncc < self.min_similarity:
            return None
        self.stats["coast"] += 1
        return lm, tr.box_rel, tr.score, misses, tr.template

    def _cheap(self, gray: np.ndarray, tr: _Track, pred: tuple[float, float, float, float]):
        """The cheap path between two detector confirmations: landmarks in the predicted box,
        accepted if the face still looks as it did at the last confirmation (normalised
        cross-correlation of the face patch with its template); None sends the frame to the
        detector.  A blank or other picture, or landmarks sliding off the face, fail the
        correlation, so the detector decides at once."""
        lm = self._predict(gray, pred)
        a = _anchor(lm)
        if np.linalg.norm(a[0] - tr.anchor[0]) > 0.1 * tr.anchor[1]:
            lm = self._predict(gray, _box_from(a, tr.box_rel))  # moved: once more, centred on it
            a = _anchor(lm)
        if not self._plausible(tr.anchor, a):
            return None
        if _ncc(tr.template, _patch(gray, _box_from(a, tr.box_rel))) < self.min_similarity:
            return None
        self.stats["track"] += 1
        return lm, tr.box_rel, tr.score, tr.misses, tr.template

    def _blaze(self, gray: np.ndarray, found, hog_missed: bool = False):
        """Landmarks for a BlazeFace detection (a :class:`~faceapp_dlib.tracker.Found` or None), in
        the tuple :meth:`_search` gives; None when the 68 points do not sit on the detected face.

        The predictor is given HOG's own box whenever HOG, run on a small crop around the detection,
        sees the face there (the box it was trained on: the landmarks, and so every model trained on
        them, stay what they were with HOG alone), and the HOG-like box made from BlazeFace's only
        when it does not (a hand over the mouth, a turned head, a small face)."""
        if found is None:
            return None
        hog = None if hog_missed else self._detect_near(gray, found.box)
        if hog is not None:
            self._finder.learn(found, hog[0])
            box, score = hog[0], _confidence(hog[1])
        else:
            box, score = found.box, found.score
        lm = self._predict(gray, box)
        if not fits(lm, found.keypoints):
            self.stats["misfit"] += 1
            return None
        return lm, _box_rel(_anchor(lm), box), score, 0, _patch(gray, box)

    def _detect_near(self, gray: np.ndarray, pred: tuple[float, float, float, float]):
        """The detector on a crop around ``pred`` scaled so the face is ~90 px: (box, score) or None."""
        window = crop_around(pred, CROP_MARGIN, gray.shape[1], gray.shape[0])
        if window is None:
            return None
        x0, y0, x1, y1 = window
        s = CROP_FACE_PX / (pred[2] - pred[0])
        crop = cv2.resize(gray[y0:y1, x0:x1], (max(1, round((x1 - x0) * s)), max(1, round((y1 - y0) * s))),
                          interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        best = None
        for (a0, b0, a1, b1), sc in self._detect(crop, self.crop_threshold):
            cand = (a0 / s + x0, b0 / s + y0, a1 / s + x0, b1 / s + y0)
            ov = iou(cand, pred)
            if ov > 0.3 and (best is None or ov > best[0]):
                best = (ov, cand, sc)
        return None if best is None else (best[1], best[2])

    @staticmethod
    def _plausible(old: Anchor, new: Anchor) -> bool:
        """The face cannot jump or change size much between two frames."""
        c_old, s_old = old
        c_new, s_new = new
        return bool(0.75 < s_new / s_old < 1.33 and np.linalg.norm(c_new - c_old) < 0.75 * s_old)


PATCH_PX = 24


def _patch(gray: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray | None:
    """The face box scaled to 24x24, zero-mean and unit-norm (for normalised cross-correlation);
    ``None`` if the box is mostly outside the image."""
    h, w = gray.shape
    x0, y0 = int(max(0, round(box[0]))), int(max(0, round(box[1])))
    x1, y1 = int(min(w, round(box[2]))), int(min(h, round(box[3])))
    bw, bh = box[2] - box[0], box[3] - box[1]
    if x1 - x0 < 0.8 * bw or y1 - y0 < 0.8 * bh or x1 - x0 < 4 or y1 - y0 < 4:
        return None
    # Bilinear from a strided view: a fraction of the cost of area averaging, and the template and
    # the patch it is compared with are made the same way.
    step = max(1, int((x1 - x0) // (2 * PATCH_PX)))
    p = cv2.resize(gray[y0:y1:step, x0:x1:step], (PATCH_PX, PATCH_PX),
                   interpolation=cv2.INTER_LINEAR).astype(np.float32)
    p -= p.mean()
    n = float(np.linalg.norm(p))
    return p / n if n > 1e-6 else None


def _ncc(a: np.ndarray | None, b: np.ndarray | None) -> float:
    if a is None or b is None:
        return -1.0
    return float(np.dot(a.ravel(), b.ravel()))
