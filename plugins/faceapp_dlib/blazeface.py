"""MediaPipe's BlazeFace face detector, run by OpenCV's own TFLite importer (no new runtime).

Why this detector: on real footage dlib's HOG detector misses many frames (a hand over the mouth, a
turned head, a small face: 57-67 % on the clip of issue 20), and every miss drops the robot to
neutral.  BlazeFace finds nearly all of them and costs a few milliseconds on CPU.

Two models are vendored in ``models/`` (Apache-2.0, from the mediapipe 0.10.21 wheel; licence,
SHA-256 and how they were made in ``models/PROVENANCE.md``):

- ``short`` (``face_detection_short_range.tflite``): 128x128 input, 896 anchors, faces within about
  2 m of a front camera: the operator at a laptop, and a face crop while tracking.  The default.
- ``full`` (``face_detection_full_range.tflite``): 192x192 input, 2304 anchors, small faces far
  away too.  MediaPipe ships it sparse (``DENSIFY`` operators) and OpenCV reads neither that nor
  ``DEPTH_TO_SPACE``: the vendored file is the same network with its weights expanded once and the
  graph ended before the heads' ``DEPTH_TO_SPACE``, which :func:`depth_to_space` does here.

The decoding follows MediaPipe's ``face_detection_*_range.pbtxt`` graphs: SSD anchors (fixed size
1, centred in their cells), a regressor of 16 numbers per anchor (box centre offset and size, then
six key points: right eye, left eye, nose tip, mouth centre, right ear, left ear, all in input
pixels relative to the anchor), a raw score through a sigmoid, then weighted non-maximum
suppression (overlapping boxes are averaged with their scores as weights, IoU > 0.3).  The image is
letterboxed (aspect kept, zero padding) to the square input, as MediaPipe does.

No Qt; only numpy and cv2.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from faceapp.util.errors import UserError

MODELS_DIR = Path(__file__).with_name("models")


@dataclass(frozen=True)
class ModelSpec:
    """One BlazeFace variant: its file, input size and anchor layout (MediaPipe's SsdAnchors options)."""

    file: str
    size: int
    strides: tuple[int, ...]
    anchors_per_layer: int      # 2 with interpolated_scale_aspect_ratio 1.0 (short), 1 without (full)
    min_score: float            # MediaPipe's min_score_thresh for this model


MODELS: dict[str, ModelSpec] = {
    "short": ModelSpec("face_detection_short_range.tflite", 128, (8, 16, 16, 16), 2, 0.5),
    "full": ModelSpec("face_detection_full_range.tflite", 192, (4,), 1, 0.6),
}

NMS_IOU = 0.3
"""Boxes overlapping more than this are one face (MediaPipe's min_suppression_threshold)."""

KEYPOINTS = ("right_eye", "left_eye", "nose_tip", "mouth", "right_ear", "left_ear")


@dataclass(frozen=True)
class Face:
    """One detected face in image pixels: box ``(x0, y0, x1, y1)``, score 0..1, six key points
    (``KEYPOINTS`` order, shape (6, 2))."""

    box: tuple[float, float, float, float]
    score: float
    keypoints: np.ndarray

    @property
    def width(self) -> float:
        return self.box[2] - self.box[0]


def anchors(spec: ModelSpec) -> np.ndarray:
    """``(N, 2)`` anchor centres in 0..1, in the regressor's order.

    MediaPipe's SsdAnchorsCalculator groups consecutive layers with the same stride into one feature
    map; each of its cells holds ``anchors_per_layer`` anchors for every layer in the group, all of
    size 1 (fixed_anchor_size), centred in the cell (anchor_offset 0.5).  Cells run row by row."""
    out = []
    i = 0
    strides = spec.strides
    while i < len(strides):
        j = i
        while j < len(strides) and strides[j] == strides[i]:
            j += 1
        per_cell = spec.anchors_per_layer * (j - i)
        n = int(np.ceil(spec.size / strides[i]))
        ys, xs = np.mgrid[0:n, 0:n]
        centres = np.stack([(xs.ravel() + 0.5) / n, (ys.ravel() + 0.5) / n], axis=1)
        out.append(np.repeat(centres, per_cell, axis=0))
        i = j
    return np.concatenate(out).astype(np.float32)


def depth_to_space(x: np.ndarray, block: int) -> np.ndarray:
    """TFLite's DEPTH_TO_SPACE (DCR order) on an NCHW blob ``(1, C*b*b, H, W)``, as ``(H*b*W*b, C)``
    rows in the model's RESHAPE order (rows of the upsampled map, then columns)."""
    _, cbb, h, w = x.shape
    c = cbb // (block * block)
    t = x[0].reshape(block, block, c, h, w)          # (dy, dx, c, h, w)
    return t.transpose(3, 0, 4, 1, 2).reshape(h * block * w * block, c)


def decode(raw_boxes: np.ndarray, raw_scores: np.ndarray, anchor_xy: np.ndarray, size: int,
           min_score: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Raw regressor ``(N, 16)`` and score ``(N,)`` outputs to boxes ``(M, 4)`` (x0, y0, x1, y1 in
    0..1 of the square input), scores ``(M,)`` and key points ``(M, 6, 2)``, for scores >= min_score."""
    scores = 1.0 / (1.0 + np.exp(-np.clip(raw_scores.astype(np.float64), -100.0, 100.0)))
    keep = np.flatnonzero(scores >= min_score)
    r = raw_boxes[keep].astype(np.float64) / size
    a = anchor_xy[keep].astype(np.float64)
    cx, cy = r[:, 0] + a[:, 0], r[:, 1] + a[:, 1]
    w, h = r[:, 2], r[:, 3]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    kps = r[:, 4:16].reshape(-1, 6, 2) + a[:, None, :]
    return boxes, scores[keep].astype(np.float64), kps


def iou_with(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Intersection over union of one ``(x0, y0, x1, y1)`` box with each of ``(n, 4)`` boxes."""
    ix = np.clip(np.minimum(box[2], boxes[:, 2]) - np.maximum(box[0], boxes[:, 0]), 0, None)
    iy = np.clip(np.minimum(box[3], boxes[:, 3]) - np.maximum(box[1], boxes[:, 1]), 0, None)
    inter = ix * iy
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    return inter / np.maximum(area + areas - inter, 1e-12)


def weighted_nms(boxes: np.ndarray, scores: np.ndarray, kps: np.ndarray,
                 iou: float = NMS_IOU) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """MediaPipe's WEIGHTED non-max suppression: the best box and all boxes overlapping it by more
    than ``iou`` become one detection, their coordinates averaged with the scores as weights (a
    steadier box than the single best anchor), its score the best one's."""
    order = np.argsort(-scores, kind="stable")
    boxes, scores, kps = boxes[order], scores[order], kps[order]
    out = []
    alive = np.ones(len(scores), dtype=bool)
    for i in range(len(scores)):
        if not alive[i]:
            continue
        group = alive & (iou_with(boxes[i], boxes) > iou)
        group[i] = True
        wts = scores[group][:, None]
        box = (boxes[group] * wts).sum(axis=0) / wts.sum()
        kp = (kps[group] * wts[:, :, None]).sum(axis=0) / wts.sum()
        out.append((box, float(scores[i]), kp))
        alive &= ~group
    return out


def model_path(kind: str) -> Path:
    if kind not in MODELS:
        raise UserError(f"unknown BlazeFace model {kind!r}; choose one of {', '.join(MODELS)}")
    return MODELS_DIR / MODELS[kind].file


def missing(kind: str = "short") -> str | None:
    """Why the ``kind`` model cannot be used (its file is absent), or None."""
    p = model_path(kind)
    return None if p.is_file() else f"the BlazeFace model file {p} is missing (it ships with faceapp)"


class BlazeFace:
    """The detector: ``detect(image)`` gives the faces in an 8-bit grey, BGR or BGRA image.

    Not thread-safe (one OpenCV net per instance; each extractor makes its own)."""

    def __init__(self, kind: str = "short", min_score: float | None = None):
        why = missing(kind)
        if why:
            raise UserError(why)
        self.spec = MODELS[kind]
        self.kind = kind
        self.min_score = self.spec.min_score if min_score is None else float(min_score)
        self.net = cv2.dnn.readNetFromTFLite(str(model_path(kind)))
        self.outputs = self.net.getUnconnectedOutLayersNames()
        self.anchor_xy = anchors(self.spec)
        self._input = np.zeros((self.spec.size, self.spec.size, 3), dtype=np.uint8)

    def _letterbox(self, img: np.ndarray) -> tuple[np.ndarray, float, float, float]:
        """The image scaled into the square input (aspect kept, centred, zero padding), as MediaPipe
        does; returns the blob, the scale and the padding offsets in input pixels."""
        size = self.spec.size
        h, w = img.shape[:2]
        s = size / max(h, w)
        nw, nh = max(1, round(w * s)), max(1, round(h * s))
        small = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        if small.ndim == 2:
            small = cv2.cvtColor(small, cv2.COLOR_GRAY2RGB)
        elif small.shape[2] == 4:
            small = cv2.cvtColor(small, cv2.COLOR_BGRA2RGB)
        else:
            small = cv2.cvtColor(small, cv2.COLOR_BGR2RGB)
        ox, oy = (size - nw) // 2, (size - nh) // 2
        canvas = self._input
        canvas[:] = 0
        canvas[oy:oy + nh, ox:ox + nw] = small
        # Input in [-1, 1], NCHW (OpenCV's TFLite importer takes NCHW blobs).
        blob = cv2.dnn.blobFromImage(canvas, 1.0 / 127.5, (size, size), (127.5, 127.5, 127.5), swapRB=False)
        return blob, s, float(ox), float(oy)

    def raw(self, blob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The network's regressor ``(N, 16)`` and raw score ``(N,)`` outputs for one input blob."""
        self.net.setInput(blob)
        outs = self.net.forward(self.outputs)
        if self.kind == "full":
            by_c = {o.shape[1]: o for o in outs}
            return depth_to_space(by_c[64], 2), depth_to_space(by_c[4], 2)[:, 0]
        by_last = {o.shape[-1]: o.reshape(-1, o.shape[-1]) for o in outs}
        return by_last[16], by_last[1][:, 0]

    def detect(self, image: np.ndarray) -> list[Face]:
        """Faces in ``image``, best score first."""
        img = np.ascontiguousarray(image)
        if img.ndim == 3 and img.shape[2] == 1:
            img = np.ascontiguousarray(img[:, :, 0])
        blob, s, ox, oy = self._letterbox(img)
        raw_boxes, raw_scores = self.raw(blob)
        boxes, scores, kps = decode(raw_boxes, raw_scores, self.anchor_xy, self.spec.size, self.min_score)
        size = self.spec.size
        faces = []
        for box, score, kp in weighted_nms(boxes, scores, kps):
            b = (box * size - [ox, oy, ox, oy]) / s
            k = (kp * size - [ox, oy]) / s
            faces.append(Face((float(b[0]), float(b[1]), float(b[2]), float(b[3])), score, k))
        return faces

