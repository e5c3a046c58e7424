"""Head pose and 3D landmarks from 68 2D landmarks and the generic face (:mod:`faceapp.features.facemodel`).

Pose: ``cv2.solvePnP`` (iterative Levenberg-Marquardt, started from the previous frame's pose when
tracking, else from SQPnP) fits the generic face to the *rigid* landmarks only, those that an
expression hardly moves: the upper face outline 0-2 and 14-16 (temples), the nose 27-35 and the
four eye corners 36, 39, 42, 45.  Brows, lids, lips and jaw are left out, so opening the mouth does
not tilt the estimated head.

3D landmarks (camera coordinates, mm, as OpenFace's ``X_/Y_/Z_``): each model point is moved by the
fitted pose, which gives its depth ``Z_i``; then the point is put on the camera ray through its
*detected* 2D landmark at that depth: ``X_i = (u_i - cx) Z_i / fx``, ``Y_i = (v_i - cy) Z_i / fy``.
In words: the model's depth, the detector's shape.  So the 3D landmarks project exactly onto the 2D
landmarks and carry the expression (a raised brow, an open jaw), while depth, which one camera
cannot see, comes from the generic face.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from faceapp.features import landmarks as lm
from faceapp.features.facemodel import MODEL_MM, matrix_to_euler

RIGID = np.array(lm.JAW[:3] + lm.JAW[-3:] + lm.NOSE + lm.EYE_CORNERS)
"""Landmarks the pose is fitted to (see the module docstring)."""


@dataclass
class PoseFit:
    rvec: np.ndarray        # Rodrigues vector (OpenCV)
    tvec: np.ndarray        # (3,) mm: the model origin (landmark centroid) in camera coordinates
    pose_r: np.ndarray      # (3,) OpenFace Euler angles, radians
    landmarks_3d: np.ndarray  # (68, 3) mm, camera coordinates


def fit_pose(landmarks_2d: np.ndarray, camera: np.ndarray,
             guess: tuple[np.ndarray, np.ndarray] | None = None) -> PoseFit | None:
    """Fit the generic face to ``(68, 2)`` pixel landmarks; ``None`` if no plausible pose exists
    (the face would be behind the camera)."""
    img = np.ascontiguousarray(landmarks_2d, dtype=np.float64).reshape(68, 2)
    obj = np.ascontiguousarray(MODEL_MM[RIGID], dtype=np.float64)
    pts = np.ascontiguousarray(img[RIGID])
    dist = np.zeros(4)
    ok = False
    if guess is not None:
        rvec, tvec = guess[0].copy(), guess[1].copy()
        ok, rvec, tvec = cv2.solvePnP(obj, pts, camera, dist, rvec, tvec, useExtrinsicGuess=True,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        ok = bool(ok) and float(tvec[2, 0]) > 0
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, pts, camera, dist, flags=cv2.SOLVEPNP_SQPNP)
        if not ok:
            return None
        ok, rvec, tvec = cv2.solvePnP(obj, pts, camera, dist, rvec, tvec, useExtrinsicGuess=True,
                                      flags=cv2.SOLVEPNP_ITERATIVE)
        if not ok or float(tvec[2, 0]) <= 0:
            return None
    rot, _ = cv2.Rodrigues(rvec)
    t = tvec.reshape(3)
    cam = MODEL_MM @ rot.T + t
    z = cam[:, 2]
    if not (z > 1.0).all():
        return None
    fx, fy, cx, cy = camera[0, 0], camera[1, 1], camera[0, 2], camera[1, 2]
    lm3 = np.column_stack([(img[:, 0] - cx) * z / fx, (img[:, 1] - cy) * z / fy, z])
    return PoseFit(rvec.reshape(3, 1), tvec.reshape(3, 1), matrix_to_euler(rot), lm3)
