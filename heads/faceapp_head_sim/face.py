"""The face photograph, its 68 landmarks and the named regions the simulator moves.

The photo (``face.png``, see PROVENANCE.md) is scaled to the 640x480 frame once; landmarks in
``face_landmarks.json`` are already in frame pixels.  :data:`REGIONS` names the iBUG-68 indices
each actuator is meant to move, so tests and docs can say "jaw moves the chin and lower lip"
by name.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib.resources import files

import cv2
import numpy as np

from faceapp.features import landmarks as lmk
from faceapp.features.landmarks import LEFT_EYE, RIGHT_EYE  # noqa: F401 - .cuts takes them from here

from .params import CAMERA, DEFORM, DeformParams

PACKAGE = __name__.rsplit(".", 1)[0]

REGIONS: dict[str, tuple[int, ...]] = {
    "jaw_line": lmk.JAW,
    "chin": lmk.CHIN,
    "brows": lmk.BROWS,
    "inner_brows": lmk.INNER_BROWS,
    "nose": lmk.NOSE,
    "nostrils": lmk.LOWER_NOSE,
    "eyes": lmk.EYES,
    "upper_lids": lmk.UPPER_LIDS,
    "lower_lids": lmk.LOWER_LIDS,
    "mouth": lmk.MOUTH,
    "mouth_corners": lmk.MOUTH_CORNERS,
    "upper_lip": lmk.UPPER_LIP,
    "lower_lip": lmk.LOWER_LIP,
}
"""The groups of 0-based iBUG-68 landmark indices (:mod:`faceapp.features.landmarks`) under the
names the simulator's docs and tests use.  ``RIGHT_EYE`` (the subject's right, on the image left)
and ``LEFT_EYE`` are imported from there too."""


@dataclass(frozen=True)
class FaceAsset:
    """The neutral face: image (BGR uint8, frame size), landmarks (68, 2) in pixels, extra points."""

    image: np.ndarray
    landmarks: np.ndarray
    extra: dict[str, np.ndarray]
    depth: np.ndarray          # (H, W) float32 face depth toward the camera, pixels

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])

    @property
    def iod(self) -> float:
        """Inter-ocular distance (outer eye corners 36-45), the usual landmark error scale."""
        return _iod(self.landmarks)

    @property
    def head_center(self) -> np.ndarray:
        """A point between the eyes and the mouth that stands for the head's position."""
        return _head_center(self.landmarks)


@lru_cache(maxsize=1)
def load_face() -> FaceAsset:
    """The shipped face, scaled to the camera frame (cached: it is read once per process)."""
    root = files(PACKAGE)
    data = json.loads((root / "face_landmarks.json").read_text(encoding="utf-8"))
    raw = np.frombuffer((root / data["image"]).read_bytes(), dtype=np.uint8)
    small = cv2.imdecode(raw, cv2.IMREAD_COLOR)
    w, h = data["frame_size"]
    if (w, h) != (CAMERA.width, CAMERA.height):
        raise ValueError(f"face_landmarks.json is for {w}x{h}, the camera renders "
                         f"{CAMERA.width}x{CAMERA.height}")
    image = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    image.setflags(write=False)
    lm = np.asarray(data["landmarks"], dtype=np.float64).reshape(68, 2)
    lm.setflags(write=False)
    extra = extra_points(lm)
    depth = depth_map(lm, (h, w), DEFORM)
    return FaceAsset(image=image, landmarks=lm, extra=extra, depth=depth)


def _iod(lm: np.ndarray) -> float:
    return float(np.linalg.norm(lm[45] - lm[36]))


def _head_center(lm: np.ndarray) -> np.ndarray:
    return lm[[27, 30, 33, 51]].mean(axis=0)


def extra_points(lm: np.ndarray) -> dict[str, np.ndarray]:
    """Skin points that are not iBUG landmarks but that the fields move (cheeks, forehead, ...)."""
    iod = _iod(lm)
    up = np.array([0.0, -0.22 * iod])
    return {
        "forehead_l": lm[19] + up,
        "forehead_r": lm[24] + up,
        "forehead_c": (lm[21] + lm[22]) / 2 + up,
        "glabella": (lm[21] + lm[22] + lm[27]) / 3,
        "cheek_l": 0.45 * lm[2] + 0.55 * lm[31] + np.array([0.0, -0.05 * iod]),
        "cheek_r": 0.45 * lm[14] + 0.55 * lm[35] + np.array([0.0, -0.05 * iod]),
        "under_eye_l": (lm[40] + lm[41]) / 2 + np.array([0.0, 0.14 * iod]),
        "under_eye_r": (lm[46] + lm[47]) / 2 + np.array([0.0, 0.14 * iod]),
        "nasolabial_l": (lm[31] + lm[48]) / 2 + np.array([-0.04 * iod, 0.0]),
        "nasolabial_r": (lm[35] + lm[54]) / 2 + np.array([0.04 * iod, 0.0]),
        "chin_low": lm[8] + np.array([0.0, 0.12 * iod]),
    }


def anchors(lm: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Points that every facial field leaves in place: a ring around the face and the frame edge."""
    h, w = size
    center = _head_center(lm)
    ring = []
    contour = np.vstack([lm[list(lmk.JAW)], lm[[26, 25, 24, 19, 18, 17]]])
    for p in contour:
        ring.append(center + (p - center) * 1.45)
    iod = _iod(lm)
    for t in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        ring.append(center + 1.9 * iod * np.array([np.cos(t), 1.2 * np.sin(t)]))
    xs = np.linspace(0, w - 1, 9)
    ys = np.linspace(0, h - 1, 7)
    border = [(x, 0) for x in xs] + [(x, h - 1) for x in xs] + [(0, y) for y in ys[1:-1]] + \
             [(w - 1, y) for y in ys[1:-1]]
    return np.vstack([np.array(ring), np.array(border, dtype=float)])


def depth_map(lm: np.ndarray, size: tuple[int, int], p: DeformParams) -> np.ndarray:
    """Depth toward the camera (pixels) of a rounded head with a nose: used by the neck rotation.

    A paraboloid over the head ellipse plus a Gaussian nose bump; its slope stays below one, so the
    approximate inverse rotation in :mod:`faceapp_head_sim.deform` converges.
    """
    h, w = size
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    c, (ax, ay) = head_ellipse(lm)
    r2 = ((xs - c[0]) / ax) ** 2 + ((ys - c[1]) / ay) ** 2
    z = p.head_depth * np.clip(1.0 - r2, 0.0, None)
    n = lm[30]
    z += p.nose_depth * np.exp(-((xs - n[0]) ** 2 + (ys - n[1]) ** 2) / (2 * p.nose_sigma ** 2))
    return z.astype(np.float32)


def head_ellipse(lm: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
    """Centre and semi-axes of an ellipse around face, hair and chin."""
    iod = _iod(lm)
    c = np.array([lm[27][0], (lm[27][1] + lm[8][1]) / 2 - 0.25 * iod])
    return c, (1.2 * iod, 1.6 * iod)
