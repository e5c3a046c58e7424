"""What an extractor sees in one frame, in OpenFace 2.x terms.

Coordinates follow OpenFace: ``landmarks_2d`` in image pixels; ``landmarks_3d`` in camera
coordinates in millimetres (x right, y down, z away from the camera); ``pose_t`` in mm and
``pose_r`` as an axis-angle-free Euler triple in radians (``pose_Rx, pose_Ry, pose_Rz``, applied as
R = Rx * Ry * Rz as in OpenFace).  AU intensities are on OpenFace's 0-5 scale.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AU_NAMES: tuple[str, ...] = ("AU01", "AU02", "AU04", "AU05", "AU06", "AU07", "AU09", "AU10", "AU12",
                             "AU14", "AU15", "AU17", "AU20", "AU23", "AU25", "AU26", "AU45")
"""The 17 action units whose intensity OpenFace 2.x estimates (``AUxx_r`` columns)."""

N_LANDMARKS = 68

BLENDSHAPE_NAMES: tuple[str, ...] = (
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft",
    "EyeSquintLeft", "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight",
    "EyeLookOutRight", "EyeLookUpRight", "EyeSquintRight", "EyeWideRight", "JawForward", "JawRight",
    "JawLeft", "JawOpen", "MouthClose", "MouthFunnel", "MouthPucker", "MouthRight", "MouthLeft",
    "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight", "MouthDimpleLeft",
    "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight", "MouthRollLower", "MouthRollUpper",
    "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft", "MouthPressRight", "MouthLowerDownLeft",
    "MouthLowerDownRight", "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight",
    "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft",
    "CheekSquintRight", "NoseSneerLeft", "NoseSneerRight", "TongueOut")
"""The 52 ARKit blendshapes (0..1), in the order of Live Link Face's CSV exports (its UDP packets swap
JawLeft/JawRight and MouthLeft/MouthRight); every source decodes by name onto these."""


def _nan(shape: tuple[int, ...]) -> np.ndarray:
    return np.full(shape, np.nan)


@dataclass
class Observation:
    """Face features of one frame; arrays are NaN where ``success`` is false."""

    success: bool = False
    confidence: float = 0.0
    landmarks_2d: np.ndarray = field(default_factory=lambda: _nan((N_LANDMARKS, 2)))
    landmarks_3d: np.ndarray = field(default_factory=lambda: _nan((N_LANDMARKS, 3)))
    pose_t: np.ndarray = field(default_factory=lambda: _nan((3,)))
    pose_r: np.ndarray = field(default_factory=lambda: _nan((3,)))
    aus: np.ndarray = field(default_factory=lambda: _nan((len(AU_NAMES),)))
    blendshapes: np.ndarray = field(default_factory=lambda: _nan((len(BLENDSHAPE_NAMES),)))
    face_box: tuple[float, float, float, float] | None = None  # x, y, w, h in pixels
    frame: int = 0
    timestamp: float = 0.0

    @classmethod
    def failed(cls, frame: int = 0, timestamp: float = 0.0) -> "Observation":
        return cls(success=False, frame=frame, timestamp=timestamp)

    @property
    def has_2d(self) -> bool:
        """Whether the frame carries the 68 image landmarks (a blendshape frame has none)."""
        return bool(self.success and np.isfinite(self.landmarks_2d).all())

    @property
    def has_3d(self) -> bool:
        return bool(self.success and np.isfinite(self.landmarks_3d).all())

    @property
    def has_aus(self) -> bool:
        return bool(self.success and np.isfinite(self.aus).all())

    @property
    def has_blendshapes(self) -> bool:
        """Whether the frame carries ARKit blendshapes (an iPhone, Live Link Face, VMC sender...)."""
        return bool(self.success and np.isfinite(self.blendshapes).all())

    def au(self, name: str) -> float:
        return float(self.aus[AU_NAMES.index(name)])
