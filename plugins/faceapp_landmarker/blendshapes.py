"""MediaPipe's blendshape network: 146 of the mesh's points in, the 52 ARKit blendshapes out.

What it reads and how its outputs are named follow MediaPipe's ``face_blendshapes_graph.cc``: the
(x, y) image pixels of :data:`SUBSET` (the network normalises position and scale itself: the same
points at half the scale give the same values), and 52 outputs, the first ``_neutral`` (ignored),
then the ARKit shapes in :data:`OUTPUT_NAMES` order.  ARKit's ``tongueOut`` is not among them; it
stays 0.  The values are put in :data:`~faceapp.data.observation.BLENDSHAPE_NAMES` order by name,
the way every blendshape source of faceapp decodes its sender.
"""
from __future__ import annotations

import cv2
import numpy as np

from faceapp.data.observation import BLENDSHAPE_NAMES
from faceapp_cameras.blendshapes import arkit_index

from .mesh import MODELS_DIR, model_missing

BLENDSHAPES_FILE = "face_blendshapes.tflite"

SUBSET: tuple[int, ...] = (
    0, 1, 4, 5, 6, 7, 8, 10, 13, 14, 17, 21, 33, 37, 39, 40, 46, 52, 53, 54, 55, 58, 61, 63, 65, 66,
    67, 70, 78, 80, 81, 82, 84, 87, 88, 91, 93, 95, 103, 105, 107, 109, 127, 132, 133, 136, 144, 145,
    146, 148, 149, 150, 152, 153, 154, 155, 157, 158, 159, 160, 161, 162, 163, 168, 172, 173, 176,
    178, 181, 185, 191, 195, 197, 234, 246, 249, 251, 263, 267, 269, 270, 276, 282, 283, 284, 285,
    288, 291, 293, 295, 296, 297, 300, 308, 310, 311, 312, 314, 317, 318, 321, 323, 324, 332, 334,
    336, 338, 356, 361, 362, 365, 373, 374, 375, 377, 378, 379, 380, 381, 382, 384, 385, 386, 387,
    388, 389, 390, 397, 398, 400, 402, 405, 409, 415, 454, 466, 468, 469, 470, 471, 472, 473, 474,
    475, 476, 477)
"""The mesh points the network reads (MediaPipe's ``kLandmarksSubsetIdxs``; 468-477 are the irises)."""

OUTPUT_NAMES: tuple[str, ...] = (
    "_neutral", "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight", "eyeBlinkLeft", "eyeBlinkRight",
    "eyeLookDownLeft", "eyeLookDownRight", "eyeLookInLeft", "eyeLookInRight", "eyeLookOutLeft",
    "eyeLookOutRight", "eyeLookUpLeft", "eyeLookUpRight", "eyeSquintLeft", "eyeSquintRight",
    "eyeWideLeft", "eyeWideRight", "jawForward", "jawLeft", "jawOpen", "jawRight", "mouthClose",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthFrownLeft", "mouthFrownRight", "mouthFunnel",
    "mouthLeft", "mouthLowerDownLeft", "mouthLowerDownRight", "mouthPressLeft", "mouthPressRight",
    "mouthPucker", "mouthRight", "mouthRollLower", "mouthRollUpper", "mouthShrugLower",
    "mouthShrugUpper", "mouthSmileLeft", "mouthSmileRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthUpperUpLeft", "mouthUpperUpRight", "noseSneerLeft", "noseSneerRight")
"""The network's outputs, in order (MediaPipe's ``kBlendshapeNames``)."""


def _order() -> tuple[np.ndarray, np.ndarray]:
    """(output positions, their places in BLENDSHAPE_NAMES) for every output that is an ARKit shape."""
    pairs = [(i, arkit_index(n)) for i, n in enumerate(OUTPUT_NAMES)]
    kept = [(i, j) for i, j in pairs if j is not None]
    return np.array([i for i, _ in kept]), np.array([j for _, j in kept])


_FROM, _TO = _order()
_SUBSET = np.array(SUBSET)


def missing() -> str | None:
    return model_missing(BLENDSHAPES_FILE, "blendshape")


class BlendshapeNet:
    """The network.  Not thread-safe (one OpenCV net per instance)."""

    def __init__(self) -> None:
        self.net = cv2.dnn.readNetFromTFLite(str(MODELS_DIR / BLENDSHAPES_FILE))

    def raw(self, points: np.ndarray) -> np.ndarray:
        """The network's 52 outputs (:data:`OUTPUT_NAMES` order) for the 478 mesh points (pixels)."""
        xy = np.asarray(points, dtype=np.float32)[_SUBSET, :2]
        self.net.setInput(np.ascontiguousarray(xy[None]))
        return np.asarray(self.net.forward(), dtype=float).ravel()

    def run(self, points: np.ndarray) -> np.ndarray:
        """The 52 ARKit blendshapes in :data:`BLENDSHAPE_NAMES` order (0..1; TongueOut 0)."""
        out = np.zeros(len(BLENDSHAPE_NAMES))
        out[_TO] = np.clip(self.raw(points)[_FROM], 0.0, 1.0)
        return out
