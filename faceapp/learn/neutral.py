"""The robot's neutral face, measured on a dataset's neutral holds and stored in the model file.

Mirror mode aligns a human face to the robot's (:mod:`faceapp.live.alignment`): the displacement
and Procrustes alignments need the robot's neutral landmarks, and the MinMax alignment anchors the
human's range on the robot's neutral features.  Training measures them once, from the frames of the
dataset's ``neutral`` holds (frames without a face skipped), and stores them as ``meta["neutral"]``:

``landmarks``  (68, 3) mean 3D landmarks, centred and de-rotated by the head pose (``frontal``)
``aus``        (17,) mean AU intensities (NaN where the feature file has none)
``pose_r``     (3,) mean head pose, radians
``iod``        inter-ocular distance of ``landmarks`` (eye centres), the face's size
``frames``     how many frames went into the means
"""
from __future__ import annotations

from typing import Any

import numpy as np

from faceapp.data.dataset import Dataset
from faceapp.data.featurefile import FeatureTable
from faceapp.features.kinds import frontal_landmarks
from faceapp.features.landmarks import LEFT_EYE, RIGHT_EYE

MAX_FRAMES = 600
"""Neutral frames averaged at most (spread evenly over the recording)."""


def eye_centre_distance(landmarks: np.ndarray) -> float:
    """Distance between the eye centres (means of 36-41 and 42-47) of ``(68, d)`` landmarks."""
    lm = np.asarray(landmarks, dtype=float)
    return float(np.linalg.norm(lm[list(LEFT_EYE)].mean(axis=0) - lm[list(RIGHT_EYE)].mean(axis=0)))


def neutral_reference(ds: Dataset, table: FeatureTable) -> dict[str, Any] | None:
    """The neutral face of a dataset's head (see the module docstring); ``None`` when the feature file
    has no 3D landmarks and pose or no neutral frame with a face."""
    if not (table.has("landmarks_3d") and table.has("pose")):
        return None
    holds = ds.holds(kinds=("neutral",))
    if not holds:
        return None
    rows = np.concatenate([h.rows for h in holds])
    rows = rows[table.success[rows]]
    if rows.size == 0:
        return None
    if rows.size > MAX_FRAMES:
        rows = rows[np.linspace(0, rows.size - 1, MAX_FRAMES).round().astype(np.int64)]
    sub = table.rows(rows)
    front = frontal_landmarks(sub.landmarks_3d, sub.pose_r)
    good = np.isfinite(front).all(axis=(1, 2))
    if not good.any():
        return None
    lm = front[good].mean(axis=0)
    aus = np.nanmean(sub.aus[good], axis=0) if table.has("aus") else np.full(17, np.nan)
    return {"landmarks": lm.round(4).tolist(), "aus": aus.round(4).tolist(),
            "pose_r": sub.pose_r[good].mean(axis=0).round(6).tolist(),
            "iod": round(eye_centre_distance(lm), 4), "frames": int(good.sum())}
