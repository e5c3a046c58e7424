"""Four face descriptors that a human and a robot face both have, for judging whether one follows
the other (mirror mode, issue 13).

Per frame, each divided by the inter-ocular distance (eye centres = means of points 36-41 and
42-47), from 3D landmarks de-rotated by the head pose where present, else from 2D landmarks:

================  ===========================================================================
``mouth_open``    ``|p62 - p66|``: inner upper to inner lower lip
``mouth_width``   ``|p48 - p54|``: outer mouth corners
``brow_height``   eye-centre height minus the mean height of the brows 17-26, along the face's
                  vertical (the de-rotated y axis in 3D; in 2D the perpendicular of the eye line)
``eye_open``      mean of ``|p37-p41|, |p38-p40|, |p43-p47|, |p44-p46|``
================  ===========================================================================

:func:`descriptor_correlations` gives Pearson's r between two equally long series (the human's
frames and the robot's, row by row), skipping rows where either has no face.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from faceapp.data.featurefile import FeatureTable
from faceapp.data.observation import Observation
from faceapp.features.kinds import frontal_landmarks
from faceapp.features.landmarks import LEFT_BROW, LEFT_EYE, RIGHT_BROW, RIGHT_EYE

DESCRIPTORS: tuple[str, ...] = ("mouth_open", "mouth_width", "brow_height", "eye_open")
_EYE_PAIRS = ((37, 41), (38, 40), (43, 47), (44, 46))
_BROWS = list(RIGHT_BROW + LEFT_BROW)


def _points(l2: np.ndarray, l3: np.ndarray, pose_r: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(n, 68, d)`` points to measure on and whether they are de-rotated 3D ones."""
    if np.isfinite(l3).all() and np.isfinite(pose_r).all():
        return frontal_landmarks(l3, pose_r), True
    return np.asarray(l2, dtype=float).reshape(-1, 68, 2), False


def descriptors_from_arrays(l2: np.ndarray, l3: np.ndarray, pose_r: np.ndarray) -> np.ndarray:
    """``(n, 4)`` descriptors (columns :data:`DESCRIPTORS`) of ``n`` frames; NaN rows where the
    landmarks are missing.  ``l2`` (n, 68, 2), ``l3`` (n, 68, 3), ``pose_r`` (n, 3)."""
    l2 = np.asarray(l2, dtype=float).reshape(-1, 68, 2)
    l3 = np.asarray(l3, dtype=float).reshape(-1, 68, 3)
    pose_r = np.asarray(pose_r, dtype=float).reshape(-1, 3)
    out = np.full((l2.shape[0], len(DESCRIPTORS)), np.nan)
    for i in range(l2.shape[0]):
        pts, frontal = _points(l2[i], l3[i], pose_r[i])
        p = pts[0]
        if not np.isfinite(p).all():
            continue
        right = p[list(RIGHT_EYE)].mean(axis=0)
        left = p[list(LEFT_EYE)].mean(axis=0)
        iod = float(np.linalg.norm(left - right))
        if iod <= 0:
            continue
        if frontal:
            down = np.array([0.0, 1.0, 0.0])
        else:
            u = (left - right) / iod
            down = np.array([-u[1], u[0]])       # the eye line turned by +90 degrees: image down
        eye_h = float(((left + right) / 2) @ down)
        brow_h = float((p[_BROWS] @ down).mean())
        out[i] = [np.linalg.norm(p[62] - p[66]) / iod, np.linalg.norm(p[48] - p[54]) / iod,
                  (eye_h - brow_h) / iod,
                  float(np.mean([np.linalg.norm(p[a] - p[b]) for a, b in _EYE_PAIRS])) / iod]
    return out


def descriptors(source: FeatureTable | Sequence[Observation]) -> np.ndarray:
    """``(n, 4)`` descriptors of every row of a feature table or every observation (NaN without a face)."""
    if isinstance(source, FeatureTable):
        n = len(source)
        l2 = source.landmarks_2d if source.has("landmarks_2d") else np.full((n, 68, 2), np.nan)
        l3 = source.landmarks_3d if source.has("landmarks_3d") else np.full((n, 68, 3), np.nan)
        pr = source.pose_r if source.has("pose") else np.full((n, 3), np.nan)
        ok = source.success.astype(bool)
    else:
        obs = list(source)
        l2 = np.array([np.asarray(o.landmarks_2d, float) for o in obs]).reshape(-1, 68, 2)
        l3 = np.array([np.asarray(o.landmarks_3d, float) for o in obs]).reshape(-1, 68, 3)
        pr = np.array([np.asarray(o.pose_r, float) for o in obs]).reshape(-1, 3)
        ok = np.array([bool(o.success) for o in obs], dtype=bool)
    out = descriptors_from_arrays(l2, l3, pr)
    out[~ok] = np.nan
    return out


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson's r over the rows where both are finite; NaN when fewer than 3 or one is constant."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return float("nan")
    x, y = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = float(np.sqrt((x * x).sum() * (y * y).sum()))
    return float((x * y).sum() / den) if den > 0 else float("nan")


def descriptor_correlations(human: np.ndarray, robot: np.ndarray) -> dict[str, float]:
    """Pearson r of each descriptor between two ``(n, 4)`` series, row by row, and their ``mean``."""
    h = np.asarray(human, dtype=float)
    r = np.asarray(robot, dtype=float)
    if h.shape != r.shape:
        raise ValueError(f"descriptor series differ in shape: {h.shape} vs {r.shape}")
    out = {name: pearson(h[:, j], r[:, j]) for j, name in enumerate(DESCRIPTORS)}
    vals = [v for v in out.values() if np.isfinite(v)]
    out["mean"] = float(np.mean(vals)) if len(vals) == len(DESCRIPTORS) else float("nan")
    return out
