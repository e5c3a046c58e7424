"""Dense warps of the face photo, and the landmark positions that go with them.

Rendering is one ``cv2.remap`` of the neutral photo through a backward map ``M`` (for every output
pixel: where in the photo to read).  ``M`` is built in three layers, in the order a point of skin
goes through them (forward), undone in reverse order (backward):

1. **Cut operations** near the eyes and the mouth, computed at full resolution in small regions
   (:mod:`faceapp_head_sim.cuts`, held by the deformer as ``cuts``): the lids slide over the eye,
   the iris shifts, the lower lip separates from the upper one.  Each is a closed-form, piecewise-linear
   map, so its forward action on a landmark is exact.
2. **Smooth fields**: per channel a backward displacement field on a coarse grid (thin-plate spline
   through the channel's landmark displacements, centred at the displaced positions, with every other
   landmark and a ring of anchors held still), combined linearly with the channel values.
3. **Neck**: a rotation (yaw, pitch, roll) of a depth-mapped head about pivots behind the face and
   below the chin, blended into the still background outside the head.

Landmarks are never moved separately from the pixels: after the cut operations (exact), their
output positions are found by inverting the very map that the pixels are read through (Newton
iterations on the bilinear interpolation of the coarse map, which is what ``cv2.resize`` produces),
so ground truth and picture agree to a fraction of a pixel.
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from .cuts import Cuts
from .face import FaceAsset, anchors, head_ellipse, load_face
from .params import CH, CHANNELS, DEFORM, FIELDS, DeformParams


class Deformer:
    """Precomputed geometry and fields of one face; turns channel values into maps and landmarks."""

    def __init__(self, face: FaceAsset, params: DeformParams = DEFORM):
        self.face = face
        self.p = params
        self.h, self.w = face.height, face.width
        g = params.grid_step
        if self.w % g or self.h % g:
            raise ValueError(f"frame size {self.w}x{self.h} is not a multiple of grid_step {g}")
        self.gw, self.gh = self.w // g, self.h // g
        gx = (np.arange(self.gw) + 0.5) * g - 0.5
        gy = (np.arange(self.gh) + 0.5) * g - 0.5
        self.grid = np.stack(np.meshgrid(gx, gy), axis=-1).astype(np.float32)   # (gh, gw, 2)
        self.field_names = [n for n in CHANNELS if n in FIELDS]
        self.field_index = np.array([CH[n] for n in self.field_names])
        self.fields = np.stack([self._field(FIELDS[n]) for n in self.field_names])  # (K, gh, gw, 2)
        lm = face.landmarks
        self.head_c, self.head_axes = head_ellipse(lm)
        self.weight = self._head_weight()                                         # (gh, gw)
        self.depth_c = cv2.resize(face.depth, (self.gw, self.gh), interpolation=cv2.INTER_AREA)
        self.neck_pivot = np.array([lm[27][0], lm[8][1] + params.neck_below_chin])
        self.depth_at_landmarks = self.sample(self.depth_c, lm)
        # every output pixel's position in grid coordinates, as sample_grid computes it
        pix = np.stack(np.meshgrid(np.arange(self.w, dtype=np.float32), np.arange(self.h, dtype=np.float32)), -1)
        self._pixel_grid = ((pix + 0.5) / g - 0.5).astype(np.float32)
        self.cuts = Cuts(lm, params, self._pixel_grid)
        self._grid_max = np.array([self.gw - 1.0, self.gh - 1.0])     # clamp of grid coordinates
        self._cell_max = np.array([self.gw - 2, self.gh - 2])         # last cell with a right/lower neighbour
        # the neck's lever (depth + axis distance) and its value at the unmoved grid points
        self._lever_map = (self.depth_c + np.float32(params.axis_depth)).astype(np.float32)
        self._grid_lever = self.sample_grid(self._lever_map, self.grid)
        # keep every facial field on the face: identity (exactly) on hair edge and background, which
        # also keeps the region that has to be remapped small
        self.fields *= self._face_weight()[None, :, :, None]

    # -- precomputation ---------------------------------------------------------------------------
    def _field(self, spec: list[tuple[int | str, float, float]]) -> np.ndarray:
        from scipy.interpolate import RBFInterpolator   # here, not at import: plugin loading stays light

        lm = self.face.landmarks
        disp = np.zeros_like(lm)
        extra_pts, extra_disp = [], []
        for key, dx, dy in spec:
            if isinstance(key, str):
                extra_pts.append(self.face.extra[key])
                extra_disp.append((dx, dy))
            else:
                disp[key] = (dx, dy)
        pts = [lm + disp]
        vals = [disp]
        if extra_pts:
            pts.append(np.array(extra_pts) + np.array(extra_disp))
            vals.append(np.array(extra_disp, dtype=float))
        anc = anchors(lm, (self.h, self.w))
        pts.append(anc)
        vals.append(np.zeros_like(anc))
        rbf = RBFInterpolator(np.vstack(pts), np.vstack(vals), kernel="thin_plate_spline",
                              smoothing=self.p.rbf_smoothing)
        return rbf(self.grid.reshape(-1, 2).astype(float)).reshape(self.gh, self.gw, 2).astype(np.float32)

    def _face_weight(self) -> np.ndarray:
        iod = self.face.iod
        c = self.face.head_center
        r = np.sqrt(((self.grid[..., 0] - c[0]) / (0.95 * iod)) ** 2 +
                    ((self.grid[..., 1] - c[1] + 0.1 * iod) / (1.45 * iod)) ** 2)
        t = np.clip((r - 1.0) / 0.45, 0.0, 1.0)
        return (1.0 - t * t * (3 - 2 * t)).astype(np.float32)

    def _head_weight(self) -> np.ndarray:
        c, (ax, ay) = self.head_c, self.head_axes
        r = np.sqrt(((self.grid[..., 0] - c[0]) / ax) ** 2 + ((self.grid[..., 1] - c[1]) / ay) ** 2)
        t = np.clip((r - 1.0) / self.p.head_falloff, 0.0, 1.0)
        return (1.0 - t * t * (3 - 2 * t)).astype(np.float32)

    # -- sampling helpers -------------------------------------------------------------------------
    def sample(self, coarse: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """Bilinear value of a coarse-grid array at full-resolution points, exactly as
        ``cv2.resize(..., INTER_LINEAR)`` of that array would give (edges clamped; the renderer
        extrapolates its map instead over the frame's outer half cell, where no face point lies)."""
        g = self.p.grid_step
        cx = np.clip((pts[..., 0] + 0.5) / g - 0.5, 0.0, self.gw - 1.0)
        cy = np.clip((pts[..., 1] + 0.5) / g - 0.5, 0.0, self.gh - 1.0)
        x0 = np.minimum(cx.astype(np.int32), self.gw - 2)
        y0 = np.minimum(cy.astype(np.int32), self.gh - 2)
        fx = (cx - x0)[..., None]
        fy = (cy - y0)[..., None]
        a = coarse[y0, x0]
        b = coarse[y0, x0 + 1]
        c = coarse[y0 + 1, x0]
        d = coarse[y0 + 1, x0 + 1]
        if coarse.ndim == 2:
            fx, fy = fx[..., 0], fy[..., 0]
        return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy

    # -- the coarse backward map ------------------------------------------------------------------
    def coarse_map(self, ch: np.ndarray) -> np.ndarray:
        """(gh, gw, 2) float32: for each coarse output point, where to read in the expression frame
        (before the cut operations): neck undone, then the smooth fields undone."""
        u = np.tensordot(ch[self.field_index].astype(np.float32), self.fields, axes=1)
        q = self.neck_inverse(self.grid, ch)
        if q is self.grid:
            return self.grid - u
        return q - self.sample_grid(u, q)

    def neck_angles(self, ch: np.ndarray) -> tuple[float, float, float]:
        """(yaw, pitch, roll) in radians; positive yaw turns the face to the image right, positive
        pitch nods the face down, positive roll turns the picture clockwise."""
        p = self.p
        return (np.radians(p.yaw_deg) * float(ch[CH["yaw"]]),
                np.radians(p.pitch_deg) * float(ch[CH["pitch"]]),
                np.radians(p.roll_deg) * float(ch[CH["roll"]]))

    def neck_inverse(self, pts: np.ndarray, ch: np.ndarray) -> np.ndarray:
        """Undo roll, pitch and yaw (in that order) at output points; background is blended still."""
        yaw, pitch, roll = self.neck_angles(ch)
        if abs(yaw) < 1e-5 and abs(pitch) < 1e-5 and abs(roll) < 1e-5:
            return pts
        pv = self.neck_pivot
        q = pts.astype(np.float32)
        rolled = abs(roll) >= 1e-5
        if rolled:
            c, s = np.cos(roll), np.sin(roll)
            d = q - pv
            q = np.stack([pv[0] + c * d[..., 0] + s * d[..., 1], pv[1] - s * d[..., 0] + c * d[..., 1]],
                         -1).astype(np.float32)
        if abs(pitch) >= 1e-5 or abs(yaw) >= 1e-5:
            # forward: x' = cx + (x - cx) cos(yaw) + (z + axis) sin(yaw), and the same for pitch in y,
            # with z the depth at the source point; undone by a joint fixed-point iteration.  The
            # iteration runs in coarse-grid coordinates (what cv2.remap reads), where each step is
            # one remap of the depth and one multiply-add per axis: x = a - lever * b.
            g = np.float32(self.p.grid_step)
            cx = np.float32(self.head_c[0])
            py = np.float32(pv[1])
            cy_, sy_ = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
            cp, sp = np.float32(np.cos(pitch)), np.float32(np.sin(pitch))
            off = np.float32(0.5) / g - np.float32(0.5)
            ax = ((cx + (q[..., 0] - cx) / cy_) / g + off).astype(np.float32)
            ay = ((py + (q[..., 1] - py) / cp) / g + off).astype(np.float32)
            bx, by = float(sy_ / cy_ / g), float(sp / cp / g)
            lever_map = self._lever_map
            if rolled or pts is not self.grid:
                mx = (q[..., 0] / g + off).astype(np.float32)
                my = (q[..., 1] / g + off).astype(np.float32)
                lever = cv2.remap(lever_map, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            else:   # the unrolled grid: its lever is precomputed
                lever = self._grid_lever
            for k in range(4):
                if k:
                    lever = cv2.remap(lever_map, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
                mx = cv2.scaleAdd(lever, -bx, ax)
                my = cv2.scaleAdd(lever, -by, ay)
            q = np.stack([(mx - off) * g, (my - off) * g], -1)
        return (pts + self.weight[..., None] * (q - pts)).astype(np.float32)

    def forward_points(self, coarse: np.ndarray, targets: np.ndarray, iters: int = 12) -> np.ndarray:
        """Output positions whose backward map reads ``targets``: Newton on the bilinear map.

        Works in grid coordinates (``(p + 0.5) / grid_step - 0.5``), where each cell of the map is
        ``A + B fx + C fy + D fx fy`` (A..D from the cell's four corners, gathered in one go)."""
        t = np.asarray(targets, dtype=np.float64)
        flat = coarse.reshape(-1, coarse.shape[-1])
        g = self.p.grid_step
        lim = self._grid_max
        corner = np.array([0, 1, self.gw, self.gw + 1])

        def at(q):
            q = np.minimum(np.maximum(q, 0.0), lim)        # (np.clip costs more on small arrays)
            i0 = np.minimum(q.astype(np.intp), self._cell_max)
            f = q - i0
            k = flat[(i0[:, 1] * self.gw + i0[:, 0])[:, None] + corner].astype(np.float64)
            a = k[:, 0]
            b = k[:, 1] - a
            c = k[:, 2] - a
            d = k[:, 3] - k[:, 1] - c
            fx, fy = f[:, :1], f[:, 1:]
            return b, c, d, fx, fy, a + b * fx + (c + d * fx) * fy

        q = (t + 0.5) * (1.0 / g) - 0.5
        val = at(q)[-1]
        q = q + (t - val) * (1.0 / g)               # first-order inverse as the start
        for _ in range(iters):
            kb, kc, kd, fx, fy, val = at(q)
            f = val - t
            if np.abs(f).max() < 0.01:
                break
            jx = kb + kd * fy                       # d val / d grid x, (n, channels)
            jy = kc + kd * fx
            a, b, c, d = jx[:, 0], jy[:, 0], jx[:, 1], jy[:, 1]
            det = a * d - b * c
            det[np.abs(det) < 1e-6 * g * g] = 1e-6 * g * g      # 1e-6 in pixel units
            step = np.stack([d * f[:, 0] - b * f[:, 1], a * f[:, 1] - c * f[:, 0]], -1) / det[:, None]
            q -= np.minimum(np.maximum(step, -20.0 / g), 20.0 / g)
        return (q + 0.5) * g - 0.5

    def sample_grid(self, coarse: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """:meth:`sample` for a whole coarse grid of points at once, through ``cv2.remap``."""
        g = self.p.grid_step
        m = ((pts + 0.5) / g - 0.5).astype(np.float32)
        return cv2.remap(coarse, m, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


@lru_cache(maxsize=1)
def shared_deformer() -> Deformer:
    """The precomputed fields (about 0.3 s to build), shared by every world, camera and renderer:
    they depend only on the face asset, so one copy per process is enough."""
    return Deformer(load_face())
