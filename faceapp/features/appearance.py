"""The ``appearance`` feature kind: the face's grey-level appearance, aligned by its landmarks.

Why: the landmark features carry the extractor's error.  On the simulated head dlib68's
hold-averaged landmarks are off by about as much as the actuators move them (a bias that depends on
the image, so averaging frames does not remove it), which is why every landmark model levels off near
the same RMSE.  The pixels themselves hold far more: this kind is the face's grey-level appearance,
the way OpenFace estimates AUs (appearance on a face aligned by its landmarks), but regressed on the
actuators directly.

How: each frame is decoded at half resolution, warped by the similarity transform that puts the
stable landmarks (temples, nose, eye corners: :data:`APPEARANCE_ANCHORS`) where they sit in the
dataset's mean neutral face, cropped to ``APPEARANCE_SIZE`` squared pixels and normalised to zero mean
and unit variance (robust to exposure changes); the frames of a hold are averaged like the other
kinds.

It needs the frames and 2D landmarks, and it describes this head's own face: it is the best model of
the head, not a representation that transfers to a human face (for mirroring a person, use the
landmark kinds).  The crop geometry (:class:`AppearanceSpec`) is fitted per dataset and stored in the
model file, so live frames are cut exactly like the training frames.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from faceapp.data.dataset import Dataset
from faceapp.data.featurefile import FeatureTable
from faceapp.data.observation import Observation
from faceapp.features.kinds import FeatureKind
from faceapp.features.landmarks import STABLE
from faceapp.util.errors import UserError

APPEARANCE = "appearance"
APPEARANCE_SIZE = 48
APPEARANCE_ANCHORS: tuple[int, ...] = STABLE
APPEARANCE_SCALE = 2
"""Frames are decoded at 1/2 resolution (a 640x480 frame: the face about 130 px wide)."""
APPEARANCE_PAD = (0.08, 0.22, 0.08, 0.06)
"""Crop margins around the neutral landmarks' box (left, top, right, bottom; fractions of the box
size): more at the top, where raised brows go."""


@dataclass(frozen=True)
class AppearanceSpec:
    """Where the stable landmarks go in the crop: fixed per dataset, stored in the model file."""

    size: int
    anchors: tuple[int, ...]
    target: np.ndarray   # (len(anchors), 2) positions in the crop
    scale: int = APPEARANCE_SCALE

    def to_dict(self) -> dict[str, Any]:
        return {"size": self.size, "anchors": list(self.anchors), "target": self.target.round(4).tolist(),
                "scale": self.scale}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "AppearanceSpec":
        return cls(int(d["size"]), tuple(int(a) for a in d["anchors"]), np.asarray(d["target"], dtype=float),
                   int(d.get("scale", APPEARANCE_SCALE)))


def appearance_spec(table: FeatureTable, ds: Dataset, size: int = APPEARANCE_SIZE) -> AppearanceSpec:
    """The crop geometry from the mean 2D landmarks of the neutral holds (neither train nor test;
    the random holds are used only if a dataset has no neutral hold with a face)."""
    table.require("landmarks_2d", why="the appearance features are aligned by 2D landmarks")
    l2 = table.landmarks_2d
    ok = table.success & np.isfinite(l2).all(axis=(1, 2))
    neutral = np.concatenate([h.rows for h in ds.holds(kinds=("neutral",))] or [np.zeros(0, np.int64)])
    rows = neutral[ok[neutral]] if neutral.size else neutral
    if rows.size == 0:
        rows = np.flatnonzero(ok)
    if rows.size == 0:
        raise UserError(f"{ds.path}: no frame with a face to align the appearance features by")
    ref = l2[rows].mean(axis=0)
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    w, h = hi - lo
    pl, pt, pr, pb = APPEARANCE_PAD
    x0, y0, x1, y1 = lo[0] - pl * w, lo[1] - pt * h, hi[0] + pr * w, hi[1] + pb * h
    side = max(x1 - x0, y1 - y0)
    origin = np.array([(x0 + x1 - side) / 2, (y0 + y1 - side) / 2])
    target = (ref[list(APPEARANCE_ANCHORS)] - origin) * (size / side)
    return AppearanceSpec(size, APPEARANCE_ANCHORS, target)


def similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The 2x3 least-squares similarity transform (rotation, scale, shift) taking ``src`` to ``dst``
    (Umeyama 1991); deterministic, unlike a RANSAC fit."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sv) @ d) / max((a ** 2).sum() / len(src), 1e-12))
    m = np.empty((2, 3))
    m[:, :2] = scale * rot
    m[:, 2] = mu_d - scale * rot @ mu_s
    return m


def appearance_vector(gray: np.ndarray | None, landmarks_2d: np.ndarray, spec: AppearanceSpec) -> np.ndarray:
    """One frame's appearance features.  ``gray`` is the frame in grey at ``1/spec.scale`` of the
    resolution the landmarks are in (see :func:`appearance_gray`); NaN when there are no landmarks."""
    import cv2

    lm = np.asarray(landmarks_2d, dtype=float)
    if gray is None or not np.isfinite(lm).all():
        return np.full(spec.size * spec.size, np.nan)
    m = similarity(lm[list(spec.anchors)] / spec.scale, spec.target)
    crop = cv2.warpAffine(gray, m, (spec.size, spec.size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE).astype(np.float64).ravel()
    return (crop - crop.mean()) / (crop.std() + 1e-6)


def appearance_gray(image: np.ndarray, scale: int = APPEARANCE_SCALE) -> np.ndarray:
    """A live BGR (or grey) frame reduced the way dataset frames are decoded for appearance."""
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    h, w = gray.shape[:2]
    return cv2.resize(gray, (w // scale, h // scale), interpolation=cv2.INTER_AREA)


def appearance_frames(frames: Sequence[Path], table: FeatureTable, spec: AppearanceSpec) -> np.ndarray:
    """Appearance features of frame files (``table`` holds their feature rows, in the same order).

    JPEG frames are decoded straight at reduced size (``IMREAD_REDUCED_GRAYSCALE_2``), two at a time
    (OpenCV releases the GIL).  A missing frame file is an error: the dataset is incomplete.
    """
    import cv2

    flag = {1: cv2.IMREAD_GRAYSCALE, 2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
            8: cv2.IMREAD_REDUCED_GRAYSCALE_8}[spec.scale]
    l2 = table.landmarks_2d
    ok = table.success

    def one(i: int) -> np.ndarray:
        if not ok[i]:
            return np.full(spec.size * spec.size, np.nan)
        path = Path(frames[i])
        if not path.is_file():
            raise UserError(f"frame file {path} is missing; the appearance features need the dataset's frames")
        return appearance_vector(cv2.imread(str(path), flag), l2[i], spec)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return np.array(list(pool.map(one, range(len(table)))), dtype=np.float64).reshape(len(table), -1)


class AppearanceKind(FeatureKind):
    """``appearance`` as a registered feature kind; its state is the :class:`AppearanceSpec`."""

    name = APPEARANCE
    description = (f"the face's grey levels, a {APPEARANCE_SIZE}x{APPEARANCE_SIZE} crop aligned by the stable "
                   "landmarks (needs the frames; models this head's face only)")
    transfers = False
    needs_image = True

    def fit(self, ds: Dataset, table: FeatureTable) -> AppearanceSpec:
        return appearance_spec(table, ds)

    def save_state(self, state: AppearanceSpec) -> dict[str, Any]:
        return state.to_dict()

    def load_state(self, saved: Mapping[str, Any] | None) -> AppearanceSpec:
        if not saved:
            raise UserError("an appearance model must store its crop geometry (feature_params); this one does not")
        return AppearanceSpec.from_dict(saved)

    def columns(self, state: AppearanceSpec) -> list[str]:
        return [f"px_{i}" for i in range(state.size * state.size)]

    def from_table(self, table: FeatureTable, state: AppearanceSpec, frames: Sequence[Path] | None = None
                   ) -> np.ndarray:
        if frames is None:
            raise UserError("the appearance features need the dataset's frames, not only a feature file")
        table.require("landmarks_2d", why="the appearance features are aligned by 2D landmarks")
        return appearance_frames(frames, table, state)

    def from_observation(self, observation: Observation, state: AppearanceSpec,
                         image: np.ndarray | None = None) -> np.ndarray:
        if image is None:
            raise UserError("an appearance model needs the camera frame as well as the landmarks")
        gray = appearance_gray(np.asarray(image), state.scale)
        return appearance_vector(gray, observation.landmarks_2d, state)
