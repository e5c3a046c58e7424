"""MediaPipe's face mesh (478 points) on a rotated square crop of the face, run by OpenCV's DNN.

The FaceLandmarker task (``face_landmarker.task``) is a detector, this mesh network and the
blendshape network (:mod:`faceapp_landmarker.blendshapes`).  The mesh network sees a 256 px crop
whose rectangle follows MediaPipe's face landmarker graph:

- **from a detection** (:func:`roi_from_detection`): the detector's box centre, its longer side
  times :data:`ROI_SCALE`, turned so that the line between the two eye key points is level;
- **from the last frame's mesh** (:func:`roi_from_mesh`, tracking): the points' extent in the
  face's own frame, times :data:`ROI_SCALE`, turned so that the outer eye corners (points 33 and
  263) are level.

Besides the points the network gives a face-presence logit: MediaPipe drops the track when its
sigmoid is below 0.5, and so does the extractor (:data:`MIN_PRESENCE`): a crop that slid off the
face, or shows something else, is no face rather than a wrong one.

The input is RGB in [0, 1] (MediaPipe's ``ImageToTensor`` range for this model), NCHW for OpenCV's
TFLite importer; OpenCV's outputs match LiteRT's interpreter on the same crop within 2e-4 px (checked
when the plugin was written: docs/MIRROR.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

MODELS_DIR = Path(__file__).with_name("models")
MESH_FILE = "face_landmarks_detector.tflite"

INPUT = 256
"""The network's input side, pixels."""

ROI_SCALE = 1.5
"""Crop side over the face's extent (MediaPipe's ``RectTransformationCalculator`` scale for the face
landmarker, from a detection and from landmarks alike)."""

MIN_PRESENCE = 0.5
"""Face-presence probability below which a crop has no face (MediaPipe's default
``min_tracking_confidence``)."""

EYE_CORNERS = (33, 263)
"""The mesh's outer eye corners (subject's right, left): the roll of a tracked face."""

N_POINTS = 478


@dataclass(frozen=True)
class Roi:
    """A square crop of the image: centre (pixels), side (pixels) and angle (radians, the face's
    roll in the image: the crop's x axis points along ``(cos, sin)`` in image pixels)."""

    cx: float
    cy: float
    side: float
    angle: float

    def to_image(self) -> np.ndarray:
        """The 2x3 affine map from crop pixels (0..INPUT) to image pixels."""
        k = self.side / INPUT
        c, s = math.cos(self.angle) * k, math.sin(self.angle) * k
        h = INPUT / 2.0
        return np.array([[c, -s, self.cx - c * h + s * h],
                         [s, c, self.cy - s * h - c * h]])


@dataclass(frozen=True)
class Mesh:
    """The 478 points in image pixels (x, y; z in the same pixel scale, relative) and the presence
    probability of a face in the crop."""

    points: np.ndarray
    presence: float
    roi: Roi

    def box(self) -> tuple[float, float, float, float]:
        """The points' bounding box ``(x, y, w, h)`` (the observation's ``face_box``)."""
        lo, hi = self.points[:, :2].min(axis=0), self.points[:, :2].max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])


def level_angle(start: np.ndarray, end: np.ndarray) -> float:
    """The roll that makes the line from ``start`` to ``end`` (subject's right eye to left eye, so
    left to right in the picture) level."""
    return math.atan2(float(end[1] - start[1]), float(end[0] - start[0]))


def roi_from_detection(box: tuple[float, float, float, float], right_eye: np.ndarray,
                       left_eye: np.ndarray) -> Roi:
    """The crop for a detector's ``(x0, y0, x1, y1)`` box and its two eye key points."""
    x0, y0, x1, y1 = box
    side = max(x1 - x0, y1 - y0) * ROI_SCALE
    return Roi((x0 + x1) / 2.0, (y0 + y1) / 2.0, float(side), level_angle(right_eye, left_eye))


def roi_from_mesh(points: np.ndarray) -> Roi:
    """The next frame's crop from this frame's points (MediaPipe's tracking step)."""
    xy = np.asarray(points, dtype=float)[:, :2]
    angle = level_angle(xy[EYE_CORNERS[0]], xy[EYE_CORNERS[1]])
    c, s = math.cos(angle), math.sin(angle)
    # the points in the face's own (level) frame: their extent there is the face's, not its roll's
    local = xy @ np.array([[c, -s], [s, c]])
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = (lo + hi) / 2.0
    centre = np.array([[c, s], [-s, c]]).T @ mid  # back to the image frame
    side = float(max(hi - lo)) * ROI_SCALE
    return Roi(float(centre[0]), float(centre[1]), side, angle)


def crop(image: np.ndarray, roi: Roi) -> np.ndarray:
    """The ``INPUT`` x ``INPUT`` RGB float crop the network reads (black outside the image)."""
    img = image
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    to_crop = cv2.invertAffineTransform(roi.to_image())
    patch = cv2.warpAffine(img, to_crop, (INPUT, INPUT), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    rgb = cv2.cvtColor(patch, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(rgb.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)


def model_missing(file: str, what: str) -> str | None:
    """Why the vendored model ``file`` cannot be used (it is absent), or None."""
    p = MODELS_DIR / file
    return None if p.is_file() else f"the {what} model file {p} is missing (it ships with faceapp)"


def missing() -> str | None:
    """Why the mesh cannot run (its model file is absent), or None."""
    return model_missing(MESH_FILE, "face mesh")


class FaceMesh:
    """The network.  Not thread-safe (one OpenCV net per instance; each extractor makes its own)."""

    def __init__(self) -> None:
        self.net = cv2.dnn.readNetFromTFLite(str(MODELS_DIR / MESH_FILE))
        self.outputs = self.net.getUnconnectedOutLayersNames()

    def run(self, image: np.ndarray, roi: Roi) -> Mesh:
        """The mesh of the face in ``roi`` of ``image`` (8-bit grey, BGR or BGRA)."""
        self.net.setInput(crop(image, roi))
        outs = dict(zip(self.outputs, self.net.forward(self.outputs)))
        points = outs["Identity"].reshape(N_POINTS, 3).astype(float)
        logit = float(np.ravel(outs["Identity_1"])[0])
        presence = 1.0 / (1.0 + math.exp(-max(min(logit, 60.0), -60.0)))
        to_image = roi.to_image()
        xy = points[:, :2] @ to_image[:, :2].T + to_image[:, 2]
        z = points[:, 2] * (roi.side / INPUT)
        return Mesh(np.c_[xy, z], presence, roi)
