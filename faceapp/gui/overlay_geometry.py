"""What the camera view draws over a face, as plain arrays (no Qt here, so it is easy to test).

The 68 landmarks follow the iBUG 300-W layout that dlib and OpenFace share: jaw 0-16, right brow
17-21, left brow 22-26, nose bridge 27-30, lower nose 31-35, eyes 36-41 and 42-47, outer lips 48-59,
inner lips 60-67.  Contours are returned as one polyline with NaN rows between the parts, so a
single pyqtgraph curve (``connect="finite"``) draws them all in one call.
"""
from __future__ import annotations

import numpy as np

from faceapp.features import landmarks as lm

CONTOURS: tuple[tuple[str, tuple[int, ...], bool], ...] = (
    ("jaw", lm.JAW, False),
    ("right brow", lm.RIGHT_BROW, False),
    ("left brow", lm.LEFT_BROW, False),
    ("nose bridge", lm.NOSE_BRIDGE, False),
    ("lower nose", (lm.NOSE_TIP, *lm.LOWER_NOSE, lm.NOSE_TIP), False),
    ("right eye", lm.RIGHT_EYE, True),
    ("left eye", lm.LEFT_EYE, True),
    ("outer lips", lm.OUTER_LIPS, True),
    ("inner lips", lm.INNER_LIPS, True),
)
"""(part, landmark indices, closed loop) for every contour."""

NOSE_TIP = lm.NOSE_TIP


SEQUENCES: tuple[list[int], ...] = tuple(list(idx) + ([idx[0]] if closed else []) for _, idx, closed in CONTOURS)
"""The landmark indices each contour is drawn through (a closed one back to its first point)."""


def contour_lines(landmarks: np.ndarray) -> list[np.ndarray]:
    """The (k, 2) points of each contour."""
    pts = np.asarray(landmarks, dtype=float)
    return [pts[seq] for seq in SEQUENCES]


def contour_polyline(landmarks: np.ndarray) -> np.ndarray:
    """(M, 2) points of every contour in turn, separated by NaN rows."""
    pieces = []
    for line in contour_lines(landmarks):
        pieces += [line, np.full((1, 2), np.nan)]
    return np.concatenate(pieces[:-1])


def box_polyline(box: tuple[float, float, float, float]) -> np.ndarray:
    """The closed outline of an ``(x, y, w, h)`` face box."""
    x, y, w, h = (float(v) for v in box)
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h], [x, y]])


def rotation_matrix(pose_r: np.ndarray) -> np.ndarray:
    """R = Rx * Ry * Rz from OpenFace's ``pose_Rx, pose_Ry, pose_Rz`` (radians)."""
    rx, ry, rz = (float(v) for v in pose_r)
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    mx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    my = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    mz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return mx @ my @ mz


def pose_axes(pose_r: np.ndarray, origin: np.ndarray, length: float) -> np.ndarray | None:
    """Image end points of the head's x (right), y (down) and z (toward the camera) axes.

    Returns a (3, 2, 2) array ``[axis][start/end][x/y]`` drawn from ``origin`` (the nose tip), or
    None when the pose is unknown.  The projection is orthographic: the view has no camera
    intrinsics, and the axes are there to show which way the head turns, not to measure it.
    OpenFace's head frame looks along +z away from the camera, so the drawn z axis is flipped to
    point out of the face.
    """
    pose_r = np.asarray(pose_r, dtype=float)
    origin = np.asarray(origin, dtype=float)
    if pose_r.shape != (3,) or not np.isfinite(pose_r).all() or not np.isfinite(origin).all():
        return None
    rot = rotation_matrix(pose_r)
    out = np.empty((3, 2, 2))
    for axis in range(3):
        direction = rot[:2, axis] * (-1.0 if axis == 2 else 1.0)
        out[axis, 0] = origin
        out[axis, 1] = origin + direction * length
    return out
