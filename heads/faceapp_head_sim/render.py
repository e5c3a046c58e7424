"""Render the simulated face for given channel values: the picture and its ground truth.

:class:`Renderer` owns the precomputed deformation (:class:`~faceapp_head_sim.deform.Deformer`),
the neutral photo and a bank of sensor-noise frames.  :meth:`Renderer.render` returns the image
(BGR uint8, 640x480) and a :class:`Geometry` with the 68 landmarks in pixels and in millimetres
(camera coordinates, OpenFace convention: x right, y down, z away from the camera) and the head pose.

Speed: the smooth fields live on an 80x60 grid and are combined with one ``tensordot``; the neck
rotation is composed into that coarse map (never a second full-frame pass); the map is upsampled
once with ``cv2.resize`` (padded so that an unmoved map is exactly the identity), the cut
operations touch only the eye and mouth regions, and only the bounding box of what moves is
remapped, with 16-bit fixed-point maps, from a BGRA copy of the photo into reused buffers; the rest
of the frame is the photo.  The noise comes from a precomputed bank (two saturating adds).  See
``faceapp/bench/stage_render.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from faceapp.features.landmarks import INNER_LIPS, LEFT_EYE, RIGHT_EYE

from .deform import Deformer, shared_deformer
from .params import CAMERA, CH, CameraParams

NOISE_MARGIN = 48


@dataclass
class Geometry:
    """Ground truth of one rendered frame."""

    landmarks_2d: np.ndarray    # (68, 2) pixels
    landmarks_3d: np.ndarray    # (68, 3) mm, camera coordinates
    pose_t: np.ndarray          # (3,) mm
    pose_r: np.ndarray          # (3,) rad: pose_Rx (pitch, + = looking down), pose_Ry, pose_Rz
    face_box: tuple[float, float, float, float]


class Renderer:
    """Stateless apart from caches: the same channel values always give the same geometry.

    It reuses its own working buffers between frames (never the returned image), so one renderer
    serves one thread at a time: each camera has its own."""

    def __init__(self, deformer: Deformer | None = None, camera: CameraParams = CAMERA, seed: int = 0):
        if deformer is None:
            deformer = shared_deformer()
        self.deformer = deformer
        self.face = deformer.face
        self.cam = camera
        self.base = np.ascontiguousarray(self.face.image)
        rng = np.random.default_rng([int(seed), 0xCA3])
        # one noise picture a little larger than the frame; each frame reads it at its own offset
        m = NOISE_MARGIN
        shape = (camera.height + m, camera.width + m, 3)
        noise = rng.normal(0.0, camera.noise, size=shape) if camera.noise > 0 else np.zeros(shape)
        noise = np.clip(np.round(noise), -40, 40)
        self._noise_pos = np.clip(noise, 0, None).astype(np.uint8)
        self._noise_neg = np.clip(-noise, 0, None).astype(np.uint8)
        self._noise_offsets = rng.integers(0, m, size=(257, 2))
        self._flicker_phase = rng.uniform(0, 2 * np.pi, size=2)
        self._mouth_dark = np.array(deformer.p.mouth_dark, dtype=np.float32)
        self._mouth_floor = np.array(deformer.p.mouth_floor, dtype=np.float32)
        self.base4 = cv2.cvtColor(self.base, cv2.COLOR_BGR2BGRA)
        self._tmp4 = np.empty_like(self.base4)          # remap output (a fresh one costs page faults)
        self._out = np.empty_like(self.base)            # the warped frame before sensor effects
        self._kernel = np.ones((3, 3), np.uint8)
        self._pad = np.empty((deformer.gh + 2, deformer.gw + 2, 2), np.float32)   # see _upsample
        # the full-resolution map; only the moving block of a frame is filled (and read) each time
        self._full = np.empty((camera.height, camera.width, 2), np.float32)
        if camera.height != deformer.gh * deformer.p.grid_step or camera.width != deformer.gw * deformer.p.grid_step:
            raise ValueError("the sim camera's frame must be a whole number of grid cells")

    # -- public -----------------------------------------------------------------------------------
    def render(self, ch: np.ndarray, t: float = 0.0, frame_index: int = 0,
               noise: bool = True) -> tuple[np.ndarray, Geometry]:
        """The frame for channel values ``ch`` (see :data:`~faceapp_head_sim.params.CHANNELS`)."""
        d = self.deformer
        coarse = d.coarse_map(ch)
        geo, boxes = _geometry(d, ch, coarse, self.cam)
        mouth_open = d.cuts.mouth_open(ch)
        warp = d.cuts.apply_mouth(coarse, ch) if mouth_open else coarse
        img = self._remap(warp, ch, boxes)
        if mouth_open:
            box = _box(geo.landmarks_2d[list(INNER_LIPS)], self.cam)   # the gap: inner lips, down to the lower lip
            self._paint_mouth(img, d.cuts.mouth_gap(coarse, ch, box), box)
        self._lid_shadow(img, ch, geo)
        if noise:
            img = self._sensor(img, t, frame_index)
        if img is self._out:     # never hand out the reused buffer: callers keep their frames
            img = img.copy()
        return img, geo

    # -- pieces -----------------------------------------------------------------------------------
    def _upsample(self, coarse: np.ndarray, rows: tuple[int, int], cols: tuple[int, int]) -> np.ndarray:
        """The full-resolution map over pixel rows ``rows`` and columns ``cols`` (half-open, multiples
        of the grid step): ``cv2.resize`` of the coarse map, padded by one linearly extrapolated
        grid point on every side.

        Without the pad, resize holds the outermost grid points over the frame's outer half cell,
        so even an unmoved map would read a few pixels inwards there (a smeared frame edge); with
        it, an unmoved map is the identity everywhere, and only what moves needs remapping.  Only
        the block of padded grid points that the wanted pixels read (plus one point each side, so
        no crop edge is clamped) is resized: at the same integer scale, so every pixel gets the
        very value a resize of the whole frame gives it, for a fraction of the work (the moving
        part of a frame is usually the face, a third of it)."""
        g = self.deformer.p.grid_step
        pad = self._pad
        pad[1:-1, 1:-1] = coarse
        pad[0, 1:-1] = 2 * coarse[0] - coarse[1]
        pad[-1, 1:-1] = 2 * coarse[-1] - coarse[-2]
        pad[:, 0] = 2 * pad[:, 1] - pad[:, 2]
        pad[:, -1] = 2 * pad[:, -2] - pad[:, -3]
        # pixel p (of the frame) reads padded point (p + g + 0.5) / g - 0.5 = p / g + 0.5 + 0.5 / g
        (y0, y1), (x0, x1) = rows, cols
        r0, c0 = max(y0 // g - 1, 0), max(x0 // g - 1, 0)
        r1, c1 = min(y1 // g + 3, pad.shape[0]), min(x1 // g + 3, pad.shape[1])
        block = cv2.resize(pad[r0:r1, c0:c1], ((c1 - c0) * g, (r1 - r0) * g), interpolation=cv2.INTER_LINEAR)
        oy, ox = g - r0 * g, g - c0 * g
        return block[y0 + oy:y1 + oy, x0 + ox:x1 + ox]

    def _remap(self, warp: np.ndarray, ch: np.ndarray, boxes: dict) -> np.ndarray:
        """Warp only the part of the frame that moves; the rest is the photo as it is.

        An output pixel reads the map bilinearly from the coarse points of its own cell row/column
        and the next one either side, so the moving coarse cells grown by one cell (plus the eye
        boxes) hold every pixel whose map is not the identity; their bounding box is upsampled
        (with the eye operations applied at full resolution inside it) and remapped in one call
        (measured: cheaper than several bands that hug the moving region, even though the box
        holds some still pixels, which the identity map reads back unchanged)."""
        d = self.deformer
        g = d.p.grid_step
        shift = cv2.absdiff(warp, d.grid)
        moving = cv2.dilate((np.maximum(shift[..., 0], shift[..., 1]) > 0.05).view(np.uint8), self._kernel)
        for x0, y0, x1, y1 in (boxes["eye_r"], boxes["eye_l"]):
            moving[y0 // g:(y1 - 1) // g + 1, x0 // g:(x1 - 1) // g + 1] = 1
        img = self._out
        np.copyto(img, self.base)
        rows = np.flatnonzero(moving.any(axis=1))
        if not rows.size:
            return img
        cols = np.flatnonzero(moving.any(axis=0))
        y0, y1, x0, x1 = rows[0] * g, (rows[-1] + 1) * g, cols[0] * g, (cols[-1] + 1) * g
        full = self._full
        full[y0:y1, x0:x1] = self._upsample(warp, (y0, y1), (x0, x1))
        # the eye operations work in frame coordinates inside their boxes, which lie in this block
        d.cuts.apply_eyes(full, ch, boxes)
        # fixed-point maps make the remap cheaper than float maps; the photo is read as BGRA
        # (four-channel remaps are vectorised better than three-channel ones)
        m1, m2 = cv2.convertMaps(full[y0:y1, x0:x1], None, cv2.CV_16SC2)
        tmp = self._tmp4[:y1 - y0, :x1 - x0]
        cv2.remap(self.base4, m1, m2, cv2.INTER_LINEAR, dst=tmp, borderMode=cv2.BORDER_REPLICATE)
        cv2.cvtColor(tmp, cv2.COLOR_BGRA2BGR, dst=img[y0:y1, x0:x1])
        return img

    def _paint_mouth(self, img: np.ndarray, gap: tuple[np.ndarray, np.ndarray],
                     box: tuple[int, int, int, int]) -> None:
        """Blend the inner mouth's colour (dark under the upper lip, redder toward the lower lip) into
        the gap; ``gap`` is (alpha, depth) over ``box`` from :meth:`~faceapp_head_sim.cuts.Cuts.mouth_gap`."""
        alpha, depth = gap
        rows = np.flatnonzero(alpha.max(axis=1) > 0)
        if not rows.size:
            return
        cols = np.flatnonzero(alpha.max(axis=0) > 0)
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        x0, y0 = box[0], box[1]
        a = alpha[r0:r1, c0:c1, None]
        view = img[y0 + r0:y0 + r1, x0 + c0:x0 + c1]
        t = depth[r0:r1, c0:c1, None]
        color = self._mouth_dark + (self._mouth_floor - self._mouth_dark) * t
        # (casting the uint8 view to float32 first: a mixed uint8 x float32 product is slower)
        view[:] = (view.astype(np.float32) * (1 - a) + color * a).astype(np.uint8)

    def _lid_shadow(self, img: np.ndarray, ch: np.ndarray, geo: Geometry) -> None:
        """A closing lid darkens a little along its lash line (lashes bunch over the lower lid)."""
        amount = self.deformer.p.lid_edge_dark * max(0.0, float(ch[CH["lid_upper"]])) ** 2
        if amount < 0.02:
            return
        lm = geo.landmarks_2d
        for idx in (RIGHT_EYE[:4], LEFT_EYE[:4]):     # the corners and the upper lid between them
            pts = np.round(lm[list(idx)]).astype(np.int32)
            x0, y0 = np.maximum(pts.min(axis=0) - 3, 0)
            x1, y1 = pts.max(axis=0) + 4
            roi = img[y0:y1, x0:x1]
            if roi.size == 0:
                continue
            mask = np.zeros(roi.shape[:2], np.float32)
            cv2.polylines(mask, [pts - [x0, y0]], False, 1.0, 2, cv2.LINE_AA)
            mask = cv2.GaussianBlur(mask, (3, 3), 0) * amount
            roi[:] = (roi.astype(np.float32) * (1 - mask[..., None])).astype(np.uint8)

    def _sensor(self, img: np.ndarray, t: float, frame_index: int) -> np.ndarray:
        cam = self.cam
        gain = 1.0
        if cam.flicker > 0:
            ph = self._flicker_phase
            gain += cam.flicker * (0.7 * np.sin(2 * np.pi * cam.flicker_hz * t + ph[0])
                                   + 0.3 * np.sin(2 * np.pi * 2.3 * cam.flicker_hz * t + ph[1]))
        if cam.noise > 0:
            oy, ox = self._noise_offsets[frame_index % len(self._noise_offsets)]
            h, w = cam.height, cam.width
            # one pass for flicker and the positive half of the noise, one for the negative half
            img = cv2.addWeighted(img, gain, self._noise_pos[oy:oy + h, ox:ox + w], 1.0, 0.0)
            img = cv2.subtract(img, self._noise_neg[oy:oy + h, ox:ox + w])
        elif gain != 1.0:
            img = cv2.convertScaleAbs(img, alpha=gain)
        return img


def _box(pts: np.ndarray, cam: CameraParams) -> tuple[int, int, int, int]:
    """Output box (x0, y0, x1, y1) around points with a few pixels to spare, inside the frame and
    never empty."""
    (lx, ly), (hx, hy) = pts.min(axis=0), pts.max(axis=0)
    x0 = min(max(math.floor(lx) - 3, 0), cam.width - 1)
    x1 = min(max(math.ceil(hx) + 4, x0 + 1), cam.width)
    y0 = min(max(math.floor(ly) - 3, 0), cam.height - 1)
    y1 = min(max(math.ceil(hy) + 4, y0 + 1), cam.height)
    return x0, y0, x1, y1


def geometry_only(d: Deformer, ch: np.ndarray, cam: CameraParams = CAMERA) -> Geometry:
    """Ground truth for channel values without rendering pixels."""
    return _geometry(d, ch, d.coarse_map(ch), cam)[0]


def _geometry(d: Deformer, ch: np.ndarray, coarse: np.ndarray, cam: CameraParams):
    """Landmarks (after the exact cut operations, then through the inverted map) and the output
    boxes of the eye and mouth operations (their zone outlines pushed through the same map)."""
    moved = d.cuts.mouth_forward(d.cuts.eyes_forward(d.face.landmarks.copy(), ch), ch)
    zones, keys = d.cuts.zone_outlines
    out = d.forward_points(coarse, np.vstack([moved, zones]))
    lm2 = out[:68]
    boxes = {}
    k = 68
    for key, n in keys:
        boxes[key] = _box(out[k:k + n], cam)
        k += n
    return _truth(d, ch, lm2, cam), boxes


def _truth(d: Deformer, ch: np.ndarray, lm2: np.ndarray, cam: CameraParams) -> Geometry:
    """3D landmarks and pose: the depth model rotated like the neck, back-projected through the
    pinhole camera so that projecting ``landmarks_3d`` gives ``landmarks_2d`` exactly."""
    yaw, pitch, roll = d.neck_angles(ch)
    # the deformer turns (yaw), then nods (pitch), then tilts (roll): R = Rz Rx Ry
    rot = _rz(roll) @ _rx(pitch) @ _ry(-yaw)
    s = cam.mm_per_px
    z0 = cam.focal_px * s  # distance of the face plane, mm
    # head-frame points (mm): neutral landmarks with their depth, centred on the head centre
    c = d.face.head_center
    p = np.column_stack([(d.face.landmarks - c) * s, -d.depth_at_landmarks * s])
    z = (p @ rot.T)[:, 2] + z0
    cx, cy = cam.width / 2, cam.height / 2
    x3 = (lm2[:, 0] - cx) * z / cam.focal_px
    y3 = (lm2[:, 1] - cy) * z / cam.focal_px
    l3 = np.column_stack([x3, y3, z])
    head2 = lm2[[27, 30, 33, 51]].mean(axis=0)
    pose_t = np.array([(head2[0] - cx) * z0 / cam.focal_px, (head2[1] - cy) * z0 / cam.focal_px, z0])
    x0, y0 = lm2.min(axis=0)
    x1, y1 = lm2.max(axis=0)
    return Geometry(lm2, l3, pose_t, euler_xyz(rot),
                    (float(x0), float(y0), float(x1 - x0), float(y1 - y0)))


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_xyz(rot: np.ndarray) -> np.ndarray:
    """(Rx, Ry, Rz) with ``rot = Rx @ Ry @ Rz``, OpenFace's pose_R convention."""
    ry = np.arcsin(np.clip(rot[0, 2], -1.0, 1.0))
    rx = np.arctan2(-rot[1, 2], rot[2, 2])
    rz = np.arctan2(-rot[0, 1], rot[0, 0])
    return np.array([rx, ry, rz])
