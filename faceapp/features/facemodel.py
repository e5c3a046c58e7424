"""The generic 3D face: 68 landmarks in millimetres, for head pose with ``cv2.solvePnP``.

Why a model of our own: the pose (and the 3D landmarks built from it) only needs a plausible adult
face in the iBUG 300-W 68-point scheme that dlib's predictor uses, and a model we define from
published average anthropometry is documented here number by number instead of being copied from
somewhere.  Its errors (a real face is not average) shift the estimated distance to the camera by a
few percent and the angles by a few degrees; for learning actuator values that is harmless, because
the same model is used for every frame.

Head coordinates (OpenFace's convention, so that a frontal face has pose ``R = 0``):
x to the right *in the image* (the subject's left), y down, z away from the camera; the origin is
the centroid of the 68 points.  Built on these adult averages (mm):

========================  =======  =============================================================
measure                   value    landmarks
========================  =======  =============================================================
outer eye corners         90       36-45 (exocanthion); inner corners 39-42: 32 (endocanthion)
eye opening               9        37/38 to 41/40, 43/44 to 47/46
brows above eye line      20..28   17-26, inner ends highest at 2/3 of the arch
nasion to subnasale       50       27-33; nose tip 30 is 30 mm in front of the eye corners
nose width (alae)         34       31-35
mouth width               50       48-54; stomion 70 below the eye line; red lips 8 + 11 mm
eye line to chin          115      8 (menton)
face outline width        140      0-16, an ellipse arc from the temples round the chin
========================  =======  =============================================================

Depth follows a face that curves back towards the ears (the outline points are 45 mm behind the
eye corners at the temples) with the nose, lips and chin in front.

:func:`camera_matrix` guesses intrinsics when a camera is not calibrated, as OpenFace does:
``fx = fy = 500 * width / 640``, principal point at the image centre, no distortion.  That is a
webcam-like field of view of about 65 degrees horizontally.
"""
from __future__ import annotations

import math

import numpy as np

from faceapp.features.landmarks import LOWER_NOSE, NOSE_BRIDGE, OUTER_EYE_CORNERS, RIGHT_BROW, RIGHT_EYE

INTER_OCULAR_MM = 90.0
"""Distance between the outer eye corners (landmarks 36 and 45) of the model."""

MIRROR = np.array([16, 15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0,
                   26, 25, 24, 23, 22, 21, 20, 19, 18, 17,
                   27, 28, 29, 30, 35, 34, 33, 32, 31,
                   45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40,
                   54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55,
                   64, 63, 62, 61, 60, 67, 66, 65])
"""``MIRROR[i]`` is the landmark that mirrors landmark ``i`` left-right in the 68-point scheme."""


def _right_half() -> dict[int, tuple[float, float, float]]:
    """Landmarks on the image-left half and the midline, as (x, y, z) with y = 0 at the eye line
    and z = 0 at the inner eye corners; the other half is their mirror image."""
    p: dict[int, tuple[float, float, float]] = {}
    # Face outline 0..8 (chin): ellipse x = 70 sin(phi), y = 15 + 100 cos(phi), phi from -95 deg.
    for i in range(9):
        phi = math.radians(-95.0 * (8 - i) / 8.0)
        z = -8.0 + 53.0 * (abs(phi) / math.radians(95.0)) ** 2
        p[i] = (70.0 * math.sin(phi), 15.0 + 100.0 * math.cos(phi), z)
    # Brow 17 (outer) .. 21 (inner).
    for i, xyz in zip(RIGHT_BROW, [(-52, -20, 14), (-43, -26, 4), (-33, -28, -3),
                                      (-23, -27, -7), (-13, -24, -8)]):
        p[i] = xyz
    # Nose bridge 27..30 and lower nose 31..33.
    for i, xyz in zip(NOSE_BRIDGE, [(0, -2, -10), (0, 10, -17), (0, 22, -24), (0, 34, -30)]):
        p[i] = xyz
    for i, xyz in zip(LOWER_NOSE[:3], [(-17, 44, -10), (-9, 47, -16), (0, 48, -19)]):
        p[i] = xyz
    # Eye 36 (outer corner), 37, 38 (upper lid), 39 (inner corner), 40, 41 (lower lid).
    for i, xyz in zip(RIGHT_EYE, [(-45, 0, 8), (-35.3, -4.5, 0), (-25.7, -4.5, -1),
                                      (-16, 0, 0), (-25.7, 4.5, -1), (-35.3, 4.5, 0)]):
        p[i] = xyz
    # Outer lip 48 (corner) .. 51 (top centre), 57 (bottom centre) .. 59.
    def lip_z(x: float, front: float) -> float:
        return front + 17.0 * (x / 25.0) ** 2

    for i, (x, y) in zip([48, 49, 50, 51], [(-25, 70), (-16, 64), (-7, 61), (0, 62)]):
        p[i] = (x, y, lip_z(x, -20.0))
    for i, (x, y) in zip([57, 58, 59], [(0, 81), (-7, 80), (-16, 77)]):
        p[i] = (x, y, lip_z(x, -17.0))
    # Inner lip 60 (corner), 61, 62 (upper centre), 66 (lower centre), 67; closed mouth.
    for i, (x, y) in zip([60, 61, 62], [(-21, 70), (-9, 69.5), (0, 69.5)]):
        p[i] = (x, y, lip_z(x, -16.0))
    for i, (x, y) in zip([66, 67], [(0, 70.5), (-9, 70.5)]):
        p[i] = (x, y, lip_z(x, -15.0))
    return {k: (float(a), float(b), float(c)) for k, (a, b, c) in p.items()}


def _build() -> np.ndarray:
    half = _right_half()
    pts = np.full((68, 3), np.nan)
    for i, (x, y, z) in half.items():
        pts[i] = (x, y, z)
        j = MIRROR[i]
        if j != i:
            pts[j] = (-x, y, z)
    assert np.isfinite(pts).all()
    return pts - pts.mean(axis=0)


MODEL_MM: np.ndarray = _build()
"""``(68, 3)`` float: the generic face in head coordinates (mm), centred on its centroid."""
MODEL_MM.setflags(write=False)


def camera_matrix(width: int, height: int, focal_px: float | None = None) -> np.ndarray:
    """3x3 intrinsics for an uncalibrated camera (OpenFace's guess) or a known focal length."""
    f = float(focal_px) if focal_px else 500.0 * float(width) / 640.0
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


# -- rotations in OpenFace's convention -------------------------------------------------------------

def euler_to_matrix(r: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R = Rx(rx) @ Ry(ry) @ Rz(rz)`` from OpenFace's ``pose_Rx..Rz`` (radians).

    ``X_camera = R @ X_head + T``.  Accepts ``(3,)`` or ``(n, 3)`` (returns ``(n, 3, 3)``).
    """
    r = np.asarray(r, dtype=float)
    single = r.ndim == 1
    r = r.reshape(-1, 3)
    s1, s2, s3 = np.sin(r[:, 0]), np.sin(r[:, 1]), np.sin(r[:, 2])
    c1, c2, c3 = np.cos(r[:, 0]), np.cos(r[:, 1]), np.cos(r[:, 2])
    m = np.empty((r.shape[0], 3, 3))
    m[:, 0, 0] = c2 * c3
    m[:, 0, 1] = -c2 * s3
    m[:, 0, 2] = s2
    m[:, 1, 0] = c1 * s3 + c3 * s1 * s2
    m[:, 1, 1] = c1 * c3 - s1 * s2 * s3
    m[:, 1, 2] = -c2 * s1
    m[:, 2, 0] = s1 * s3 - c1 * c3 * s2
    m[:, 2, 1] = c3 * s1 + c1 * s2 * s3
    m[:, 2, 2] = c1 * c2
    return m[0] if single else m


def matrix_to_euler(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_matrix` for one matrix: ``(rx, ry, rz)`` in radians."""
    m = np.asarray(m, dtype=float)
    ry = math.asin(max(-1.0, min(1.0, m[0, 2])))
    rx = math.atan2(-m[1, 2], m[2, 2])
    rz = math.atan2(-m[0, 1], m[0, 0])
    return np.array([rx, ry, rz])


def inter_ocular(landmarks: np.ndarray) -> np.ndarray:
    """Distance between the outer eye corners of ``(..., 68, d)`` landmarks."""
    a, b = OUTER_EYE_CORNERS
    lm = np.asarray(landmarks, dtype=float)
    return np.linalg.norm(lm[..., a, :] - lm[..., b, :], axis=-1)
