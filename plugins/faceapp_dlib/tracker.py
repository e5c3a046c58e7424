"""BlazeFace as the face finder of ``dlib68``: which face, which box, and when to let go.

BlazeFace finds the face; HOG, where it sees it, draws the box.  dlib's 68-point predictor was
trained on boxes from dlib's own HOG detector and its points move with the box it is given, and
every model faceapp has learnt was trained on those points.  So whenever HOG, run on a small crop
around the face, sees it there, the predictor gets HOG's box, exactly as without BlazeFace (on the
simulated head that is every frame: the landmarks, the datasets' features and the mirror's figures
stay within noise of HOG alone).  Only when HOG does not see it (a hand over the mouth, a turned
head, a small face: 33-43 % of the frames of the clip of issue 20) is BlazeFace's box turned into
the box HOG would have drawn (:func:`hog_like_box`: a shift and scale).  That relation depends on
the face (hair, proportions: HOG's box is 1.07 BlazeFace widths on the shared clip, 0.88 on the
simulated head), so it is *learnt on the face being tracked*: each time HOG and BlazeFace both see
it, the relation they show is kept, and the median of the last :data:`CALIBRATION_FRAMES` is used
(:meth:`FaceFinder.learn`); until HOG has seen this face :data:`TO_HOG` is used.  Then:

- **No box is carried over blind.**  Between two confirmations (every ``verify_every`` frames, 5
  by default) the extractor's cheap path predicts the 68 points where the face was and keeps them
  only if the face patch still correlates with its look at the last confirmation
  (``Dlib68Extractor._cheap``; a blank frame, another picture or points sliding off the face fail
  it).  A confirmation is HOG on a crop around the face, and where HOG misses, BlazeFace on a
  square crop around it (:data:`CROP_SIDE` face widths, so the face fills the short-range model's
  input whatever its size in the frame), taking the detection that overlaps the tracked box best
  (:data:`MIN_IOU`): the tracked person is followed, not whoever else walks in.  A frame neither
  confirms has no face (HOG alone coasts ``grace`` frames on the patch; here BlazeFace has
  already looked).  With no track the whole frame is searched by BlazeFace and the *largest* face
  is taken (the operator is the one nearest the camera); HOG is then asked about that face only,
  on a crop.  The whole-frame search uses the short-range model first; when it finds nothing it
  tries the full-range one (:data:`ACQUIRE_FALLBACK`), which sees faces down to about 20 px in a
  640 px frame (a wide shot) at about three times the cost; once found, such a face is followed in
  a crop, where it is large.
- **The 68 points must agree with the detector's key points** (:func:`fits`): their eye and mouth
  centres within :data:`FIT_TOLERANCE` inter-ocular distances of BlazeFace's.  A predictor that
  slid off the face (a hand, a profile turn beyond what it knows) fails that, and the frame has no
  face rather than a wrong one.
- A detector score below the model's threshold (MediaPipe's: 0.5 for the short-range model) is no
  face.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .blazeface import BlazeFace, Face, iou_with, missing

TO_HOG = (-0.035, -0.075, 1.066)
"""HOG box centre offset (x, y) and side, in BlazeFace box widths from the BlazeFace box centre:
medians over the 472 frames of the shared clip (interquartile ranges 0.09, 0.08 and 0.18: HOG's own
box jitters by about that much between frames)."""

CROP_SIDE = 2.2
"""Side of the tracking crop, in tracked-box widths: room for the face to move by more than half
its width between frames, and small enough that it stays large in the 128 px input."""

MIN_IOU = 0.3
"""A detection in the crop continues the track when its HOG-like box overlaps the tracked box by
more than this (the face moved less than about half its size)."""

FIT_TOLERANCE = 0.35
"""Largest distance, in inter-ocular distances, between the 68 points' eye (36-41, 42-47) and mouth
(48-67) centres and BlazeFace's key points.  On the shared clip the worst frame is at 0.21 (median
0.09); a predictor run on a box off the face lands further than half an eye width away."""


@dataclass(frozen=True)
class Found:
    """A face for the predictor: the HOG-like box, the detector score (0..1), BlazeFace's key points
    and its own box (all in image pixels)."""

    box: tuple[float, float, float, float]
    score: float
    keypoints: np.ndarray
    face_box: tuple[float, float, float, float]


CALIBRATION_FRAMES = 15
"""How many HOG confirmations the learnt BlazeFace-to-HOG relation is the median of."""


def hog_like_box(box: tuple[float, float, float, float], rel=TO_HOG) -> tuple[float, float, float, float]:
    """The square box dlib's HOG detector would give for a BlazeFace box, by the relation ``rel``
    (centre offset x, y and side, in BlazeFace box widths; :data:`TO_HOG` by default)."""
    x0, y0, x1, y1 = box
    w = x1 - x0
    cx, cy = (x0 + x1) / 2 + rel[0] * w, (y0 + y1) / 2 + rel[1] * w
    half = rel[2] * w / 2
    return cx - half, cy - half, cx + half, cy + half


def relation(face_box: tuple[float, ...], hog_box: tuple[float, ...]) -> np.ndarray:
    """The relation :func:`hog_like_box` uses, as shown by one pair of boxes of the same face."""
    w = face_box[2] - face_box[0]
    return np.array([((hog_box[0] + hog_box[2]) - (face_box[0] + face_box[2])) / 2 / w,
                     ((hog_box[1] + hog_box[3]) - (face_box[1] + face_box[3])) / 2 / w,
                     (hog_box[2] - hog_box[0]) / w])


def iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Intersection over union of two ``(x0, y0, x1, y1)`` boxes (BlazeFace's suppression's measure)."""
    return float(iou_with(np.asarray(a, dtype=float), np.asarray([b], dtype=float))[0])


def crop_around(box: tuple[float, float, float, float], side: float, width: int, height: int
                ) -> tuple[int, int, int, int] | None:
    """The pixel window ``side`` box widths square around ``box``'s centre, cut to the image; None
    when less than 8 px of it is left."""
    half = side * (box[2] - box[0]) / 2
    cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    x0, y0 = int(max(0, np.floor(cx - half))), int(max(0, np.floor(cy - half)))
    x1, y1 = int(min(width, np.ceil(cx + half))), int(min(height, np.ceil(cy + half)))
    return None if x1 - x0 < 8 or y1 - y0 < 8 else (x0, y0, x1, y1)


def fit_error(landmarks: np.ndarray, keypoints: np.ndarray) -> float:
    """Largest distance between the 68 points' eye and mouth centres and BlazeFace's key points,
    in BlazeFace inter-ocular distances."""
    lm = np.asarray(landmarks, dtype=float)
    ours = np.stack([lm[36:42].mean(axis=0), lm[42:48].mean(axis=0), lm[48:68].mean(axis=0)])
    theirs = np.asarray(keypoints, dtype=float)[[0, 1, 3]]
    iod = float(np.linalg.norm(theirs[0] - theirs[1]))
    if iod < 1e-6:
        return float("inf")
    return float(np.linalg.norm(ours - theirs, axis=1).max() / iod)


def fits(landmarks: np.ndarray, keypoints: np.ndarray, tolerance: float = FIT_TOLERANCE) -> bool:
    """Whether the 68 points sit on the face BlazeFace found (see :data:`FIT_TOLERANCE`)."""
    return fit_error(landmarks, keypoints) <= tolerance


def largest(faces: list[Face]) -> Face | None:
    return max(faces, key=lambda f: f.width) if faces else None


ACQUIRE_FALLBACK = "full"
"""The model the whole-frame search tries when the tracking model finds no face (if its file is there)."""


class FaceFinder:
    """Finds the face to track in a grey or colour image with BlazeFace (see module)."""

    def __init__(self, model: str = "short", min_score: float | None = None,
                 fallback: str | None = ACQUIRE_FALLBACK):
        self.detector = BlazeFace(model, min_score)
        self._fallback_kind = fallback if fallback and fallback != model and not missing(fallback) else None
        self._fallback: BlazeFace | None = None
        self._seen: list[np.ndarray] = []
        self.rel = np.array(TO_HOG)
        """The BlazeFace-to-HOG relation in use (:data:`TO_HOG` until :meth:`learn` is called)."""

    def learn(self, found: Found, hog_box: tuple[float, float, float, float]) -> None:
        """Take in HOG's box for the face of ``found`` (the relation the next HOG-like boxes use)."""
        self._seen = (self._seen + [relation(found.face_box, hog_box)])[-CALIBRATION_FRAMES:]
        self.rel = np.median(np.array(self._seen), axis=0)

    @property
    def fallback(self) -> BlazeFace | None:
        """The whole-frame search's second model, loaded when first needed (about 10 ms, and most
        sessions never need it: the operator's face is near the camera)."""
        if self._fallback is None and self._fallback_kind is not None:
            self._fallback = BlazeFace(self._fallback_kind)
        return self._fallback

    def _found(self, face: Face, dx: float = 0.0, dy: float = 0.0) -> Found:
        fb = (face.box[0] + dx, face.box[1] + dy, face.box[2] + dx, face.box[3] + dy)
        return Found(hog_like_box(fb, self.rel), face.score, face.keypoints + [dx, dy], fb)

    def search(self, image: np.ndarray) -> Found | None:
        """The largest face in the whole image, or None."""
        face = largest(self.detector.detect(image))
        if face is None and self.fallback is not None:
            face = largest(self.fallback.detect(image))
        return None if face is None else self._found(face)

    def follow(self, image: np.ndarray, near: tuple[float, float, float, float]) -> Found | None:
        """The face continuing the track whose HOG-like box is predicted at ``near``, found in a crop
        around it; None when the detector does not see it there (the track is lost)."""
        window = crop_around(near, CROP_SIDE, image.shape[1], image.shape[0])
        if window is None:
            return None
        x0, y0, x1, y1 = window
        best, best_iou = None, MIN_IOU
        for face in self.detector.detect(image[y0:y1, x0:x1]):
            cand = self._found(face, x0, y0)
            ov = iou(cand.box, near)
            if ov > best_iou:
                best, best_iou = cand, ov
        return best
