"""The cut operations near the eyes and the mouth: layer 1 of the map in :mod:`faceapp_head_sim.deform`.

They are computed at full resolution in small regions, since their edges are true discontinuities:
the upper lid slides down over the eye (the skin above it stretches, the lash line moves down and
hides the iris), the lower lid rises, the iris shifts inside the eye opening, and the lower lip
separates from the upper one along the line where the closed lips meet (the inner-lip landmarks),
leaving a gap that is painted as a dark inner mouth.  Each is a closed-form, piecewise-linear map, so its forward action on a landmark is exact
(:meth:`Cuts.eyes_forward`, :meth:`Cuts.mouth_forward`) and its backward action on the renderer's
map is the same formula inverted (:meth:`Cuts.apply_eyes`, :meth:`Cuts.apply_mouth`).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .face import LEFT_EYE, RIGHT_EYE
from .params import CH, DeformParams

UPPER_LIP_ROWS = (48, 49, 50, 51, 52, 53, 54, 60, 61, 62, 63, 64)
"""The landmarks of the upper lip (and the corners): at rest the inner upper lip lies on the cut."""


@dataclass
class EyeGeometry:
    xs: np.ndarray       # dense x samples from corner to corner
    upper: np.ndarray    # upper lid y at xs
    lower: np.ndarray    # lower lid y at xs
    center: np.ndarray   # (2,) centre of the opening
    half_width: float
    box: tuple[float, float, float, float]   # zone in source coords: x0, y0, x1, y1

    def __post_init__(self) -> None:
        x = np.arange(self.xs[0] - 4.0, self.xs[-1] + 4.0, 0.25)
        upper, lower = np.interp(x, self.xs, self.upper), np.interp(x, self.xs, self.lower)
        bump = np.clip(1 - ((x - self.center[0]) / self.half_width) ** 2, 0, None) ** 1.5
        self._table = _Table(x, np.stack([upper, lower, bump], -1))

    def columns(self, x: np.ndarray) -> np.ndarray:
        """(..., 3): upper lid y, lower lid y and the iris-shift weight across the eye, at x."""
        return self._table(x)


@dataclass
class MouthGeometry:
    """The lower face below the inner-lip line (the cut), per image column.

    ``cut``: y of the line where the closed lips meet (inner lips); ``prof``: 1 mid-mouth, 0 at and beyond the
    corners (the lips stay joined there); ``chin``: depth of the jaw line below the cut; ``side``:
    1 across the chin, 0 beyond the jaw angles (how much of the jaw drop a column takes).
    """

    xs: np.ndarray
    cut: np.ndarray
    x0: float            # inner mouth corners (60, 64)
    x1: float
    lip: float           # thickness of the lower lip, which drops rigidly
    fade: float          # below the chin the drop fades out over this depth
    box: tuple[float, float, float, float]
    chin_x: np.ndarray   # jaw line samples (x, depth below the cut)
    chin_d: np.ndarray
    side_x: tuple[float, float, float, float]   # side weight: 0 .. 1 .. 1 .. 0 at these x

    def __post_init__(self) -> None:
        lo = min(self.x0, self.side_x[0]) - 8
        hi = max(self.x1, self.side_x[3]) + 8
        xs = np.arange(lo, hi, 0.5)
        t = np.clip((xs - self.x0) / (self.x1 - self.x0), 0.0, 1.0)
        prof = np.sin(np.pi * t) ** 0.9     # a lens: the lips stay joined at the corners, the gap tapers
        a, b, c, d = self.side_x
        ramp_l = np.clip((xs - a) / (b - a), 0, 1)
        ramp_r = np.clip((d - xs) / (d - c), 0, 1)
        side = np.minimum(_smooth(ramp_l), _smooth(ramp_r))
        cut = np.interp(xs, self.xs, self.cut)
        from scipy.interpolate import PchipInterpolator

        chin_x = np.clip(xs, self.chin_x.min(), self.chin_x.max())
        chin = np.maximum(PchipInterpolator(self.chin_x, self.chin_d)(chin_x), self.lip + 4.0)
        self._table = _Table(xs, np.stack([cut, prof, side, chin], -1))

    def columns(self, x: np.ndarray) -> np.ndarray:
        """(..., 4): cut, prof, side, chin depth at x."""
        return self._table(x)

    @staticmethod
    def drops(prof, side, lip_drop: float, jaw_drop: float):
        """Drop of the lower lip (top of the block) and of the chin in each column."""
        return (lip_drop + jaw_drop) * prof * side, jaw_drop * side


def _smooth(t: np.ndarray) -> np.ndarray:
    return t * t * (3 - 2 * t)


class _Table:
    """Values tabulated every 1/4 pixel along x (ends held), looked up with linear interpolation by
    ``cv2.remap`` (a table of up to four channels is a 1-row image): a fast stand-in for
    ``np.interp`` over the thousands of pixels of an eye or mouth region."""

    STEP = 0.25

    def __init__(self, xs: np.ndarray, values: np.ndarray):
        self.x = np.arange(xs[0] - 4.0, xs[-1] + 4.0 + self.STEP, self.STEP)
        vals = np.column_stack([np.interp(self.x, xs, v) for v in np.asarray(values).T])
        if vals.shape[1] > 4:
            raise ValueError("a table holds at most four channels")
        self.channels = vals.shape[1]
        self.image = np.ascontiguousarray(vals.astype(np.float32)[None, :, :])   # (1, n, c)
        self.x0 = float(self.x[0])

    def __call__(self, x: np.ndarray) -> np.ndarray:
        mx = ((x - np.float32(self.x0)) * np.float32(1.0 / self.STEP)).astype(np.float32)
        my = np.zeros_like(mx)
        out = cv2.remap(self.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(x.shape + (self.channels,))


def _curve(points: np.ndarray, n: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A smooth y(x) through points ordered by x (monotone cubic, no overshoot)."""
    from scipy.interpolate import PchipInterpolator

    order = np.argsort(points[:, 0])
    p = points[order]
    xs = np.linspace(p[0, 0], p[-1, 0], n)
    return xs, PchipInterpolator(p[:, 0], p[:, 1])(xs)


class Cuts:
    """The eye and mouth zones of one face, and the cut operations on points and on maps.

    ``pixel_grid`` is every output pixel's position in coarse-grid coordinates (from the
    :class:`~faceapp_head_sim.deform.Deformer`), which :meth:`mouth_gap` samples the map at."""

    def __init__(self, landmarks: np.ndarray, params: DeformParams, pixel_grid: np.ndarray):
        self.p = params
        self.eyes = [self._eye(landmarks, RIGHT_EYE), self._eye(landmarks, LEFT_EYE)]
        self.mouth = self._mouth(landmarks)
        self._pixel_grid = pixel_grid
        self.zone_outlines = self._zone_outlines()

    # -- precomputation ---------------------------------------------------------------------------
    def _eye(self, lm: np.ndarray, idx: tuple[int, ...]) -> EyeGeometry:
        c0, u1, u2, c1, l1, l2 = (lm[i] for i in idx)
        xs, upper = _curve(np.array([c0, u1, u2, c1]))
        _, lower = _curve(np.array([c0, l2, l1, c1]))
        lower = np.maximum(lower, upper)
        band = self.p.lid_band
        box = (xs[0] - 2, upper.min() - band - 2, xs[-1] + 2, lower.max() + band + 2)
        center = np.array([(xs[0] + xs[-1]) / 2, float(np.mean((upper + lower) / 2))])
        return EyeGeometry(xs, upper, lower, center, (xs[-1] - xs[0]) / 2, box)

    def _mouth(self, lm: np.ndarray) -> MouthGeometry:
        xs, cut = _curve(lm[[60, 67, 66, 65, 64]])
        lip = float(lm[57][1] - lm[66][1]) + 3.0
        jaw = lm[2:15]
        chin_d = jaw[:, 1] - np.interp(jaw[:, 0], xs, cut)
        side_x = (float(lm[3][0]), float(lm[6][0]), float(lm[10][0]), float(lm[13][0]))
        fade = self.p.jaw_fade
        box = (side_x[0] - 2, float(cut.min()) - 2, side_x[3] + 2, float(lm[8][1]) + fade + 2)
        return MouthGeometry(xs, cut, float(xs[0]), float(xs[-1]), lip, fade, box,
                             jaw[:, 0].astype(float), chin_d.astype(float), side_x)

    def _zone_outlines(self) -> tuple[np.ndarray, list[tuple[str, int]]]:
        """Outline points of each cut operation's zone, whose images bound its output box."""
        pts, keys = [], []
        for key, box in (("eye_r", self.eyes[0].box), ("eye_l", self.eyes[1].box)):
            x0, y0, x1, y1 = box
            xs, ys = np.linspace(x0, x1, 4), np.linspace(y0, y1, 4)
            ring = [(x, y0) for x in xs] + [(x, y1) for x in xs] + [(x0, y) for y in ys[1:-1]] + \
                   [(x1, y) for y in ys[1:-1]]
            pts.extend(ring)
            keys.append((key, len(ring)))
        return np.array(pts, dtype=float), keys

    # -- cut operations (expression frame), forward on points and backward on maps ----------------
    def _lid_amounts(self, ch: np.ndarray) -> tuple[float, float]:
        """Fractions of the eye opening covered by the upper and the lower lid."""
        a = self.p.lid_close * max(0.0, float(ch[CH["lid_upper"]]))
        b = self.p.lid_raise * max(0.0, float(ch[CH["lid_lower"]]))
        if a + b > 0.995:
            scale = 0.995 / (a + b)
            a, b = a * scale, b * scale
        return a, b

    def eyes_forward(self, pts: np.ndarray, ch: np.ndarray) -> np.ndarray:
        """Upper-lid landmarks onto the lowered lid line, lower-lid ones onto the raised one."""
        a, b = self._lid_amounts(ch)
        if a <= 0 and b <= 0:
            return pts
        out = pts.copy()
        for eye, idx in zip(self.eyes, (RIGHT_EYE, LEFT_EYE)):
            ups, lows = [idx[1], idx[2]], [idx[4], idx[5]]
            both = ups + lows
            x = out[both, 0]
            upper = np.interp(x, eye.xs, eye.upper)
            lower = np.interp(x, eye.xs, eye.lower)
            height = lower - upper
            out[ups, 1] = (upper + a * height)[:2]
            out[lows, 1] = (lower - b * height)[2:]
        return out

    def mouth_drops(self, ch: np.ndarray) -> tuple[float, float]:
        """(lower-lip drop from the lips, drop of the whole lower face from the jaw), pixels."""
        p = self.p
        return (p.lip_part * max(0.0, float(ch[CH["lip_part"]])), p.jaw_drop * max(0.0, float(ch[CH["jaw"]])))

    def mouth_forward(self, pts: np.ndarray, ch: np.ndarray) -> np.ndarray:
        """Landmarks (68, 2) below the cut move down: the lower lip rigidly, the skin to the chin
        stretching or compressing linearly, the neck below the chin absorbing the jaw drop.  The
        upper lip's landmarks stay, although the inner ones lie on the cut (the lips are closed)."""
        lip_drop, jaw_drop = self.mouth_drops(ch)
        if lip_drop <= 0 and jaw_drop <= 0:
            return pts
        m = self.mouth
        col = m.columns(pts[:, 0])
        cut, prof, side, chin = (col[:, i].astype(np.float64) for i in range(4))
        g_top, g_chin = m.drops(prof, side, lip_drop, jaw_drop)
        d = pts[:, 1] - cut
        lip, fade = m.lip, m.fade
        shift = np.where(d <= lip, g_top, g_top + (g_chin - g_top) * (d - lip) / (chin - lip))
        shift = np.where(d > chin, g_chin * (1 - (d - chin) / fade), shift)
        shift = np.where((d < -0.5) | (d > chin + fade), 0.0, shift)
        if len(pts) == 68:
            # the closed lips meet on the cut: the upper lip's landmarks lie on it and stay put
            shift[list(UPPER_LIP_ROWS)] = 0.0
        out = pts.copy()
        out[:, 1] = pts[:, 1] + shift
        return out

    def apply_eyes(self, full: np.ndarray, ch: np.ndarray, boxes: dict[str, tuple[int, int, int, int]]) -> None:
        """Apply the lid and gaze operations to the full-resolution map in place, in each eye's
        output box (x0, y0, x1, y1).  The lid edge is a true discontinuity (lashes slide over the
        eye), so this runs at full resolution."""
        a, b = self._lid_amounts(ch)
        gaze = abs(float(ch[CH["gaze_x"]])) > 1e-4 or abs(float(ch[CH["gaze_y"]])) > 1e-4
        if a <= 0 and b <= 0 and not gaze:
            return
        for eye, key in zip(self.eyes, ("eye_r", "eye_l")):
            if key in boxes:
                self._eye_backward(full, eye, ch, boxes[key])

    def mouth_open(self, ch: np.ndarray) -> bool:
        return sum(self.mouth_drops(ch)) > 0.05

    def apply_mouth(self, coarse: np.ndarray, ch: np.ndarray) -> np.ndarray:
        """The coarse map with the lips/jaw operation applied (a new array).

        That operation is continuous (the gap reads one source row, the lips above and below it
        meet there), only kinked at the gap's edges, so it is applied on the coarse grid; bilinear
        upsampling rounds the kinks by at most a couple of pixels, under the gap's soft edge."""
        out = coarse.copy()
        if self.mouth_open(ch):
            # the operation is the identity outside its zone (``mouth.box``, source coordinates):
            # work on the block of grid points that read from inside it
            x0, y0, x1, y1 = self.mouth.box
            mx, my = out[..., 0], out[..., 1]
            inside = (mx >= x0) & (mx <= x1) & (my >= y0) & (my <= y1)
            rows, cols = np.flatnonzero(inside.any(axis=1)), np.flatnonzero(inside.any(axis=0))
            if rows.size:
                block = out[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
                y, _, _ = self._mouth_inverse(block[..., 0], block[..., 1], ch)
                block[..., 1] = y
        return out

    def mouth_gap(self, coarse: np.ndarray, ch: np.ndarray,
                  box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Over an output box: alpha of the open mouth's gap and its shade (0: darkest, under the
        upper lip and in the corners; 1: the tongue's red mid-mouth above the lower lip), from the smooth map before the mouth operation, sampled as ``cv2.resize``
        would (so the gap sits exactly where the landmarks say)."""
        x0, y0, x1, y1 = box
        # what sample_grid(coarse, pixel coordinates) gives, with the coordinates precomputed
        pre_x, pre_y = cv2.split(cv2.remap(coarse, self._pixel_grid[y0:y1, x0:x1], None, cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_REPLICATE))
        cut, prof, side, _ = cv2.split(self.mouth.columns(pre_x))
        lip_drop, jaw_drop = self.mouth_drops(ch)
        g_top = np.float32(lip_drop + jaw_drop) * prof * side
        d_out = pre_y - cut
        # soft edges about as wide as the photo's own (it is upscaled 2.4 times): the lips' inner
        # edges shade into the dark rather than ending in a cut-out line
        alpha = (np.clip((d_out + 1.0) * 0.5, 0, 1) * np.clip((g_top - d_out + 1.0) * 0.5, 0, 1)
                 * np.clip(g_top * 0.4, 0, 1))
        depth = np.clip(d_out / np.maximum(g_top, 1e-3), 0, 1)
        # darkest under the upper lip and deep in the corners, the tongue's red only mid-mouth
        return alpha, depth * depth * np.sqrt(prof) * np.clip(g_top * (1 / 12.0), 0, 1)

    def _eye_backward(self, full: np.ndarray, eye: EyeGeometry, ch: np.ndarray,
                      box: tuple[int, int, int, int]) -> None:
        """Inverse of the lid and gaze operations on one eye's output box of the map (in place).

        Above the eye the skin from ``lid_band`` over the lid down to the lash band stretches
        while the lash band (``lash_px``) slides down rigidly to the new lid edge; below it the
        lower lid rises the same way; between the two edges the eye shows, its iris shifted."""
        x0, y0, x1, y1 = box
        roi = full[y0:y1, x0:x1]
        # contiguous planes: elementwise work on interleaved views is about twice as slow
        rx, ry = cv2.split(roi)
        upper, lower, weight = cv2.split(eye.columns(rx))
        height = lower - upper
        a, b = self._lid_amounts(ch)
        nu = upper + np.float32(a) * height
        nl = lower - np.float32(b) * height
        band = np.float32(self.p.lid_band)
        out_y = ry.copy()
        if a > 0:
            top = upper - band
            lash = np.float32(self.p.lash_px)
            hinge_out = nu - lash
            k = (band - lash) / np.maximum(hinge_out - top, 1e-3)
            src = np.where(ry < hinge_out, top + (ry - top) * k, ry - (nu - upper))
            np.copyto(out_y, src, where=(ry >= top) & (ry < nu))
        if b > 0:
            bottom = lower + band
            src = bottom - (bottom - ry) * band / np.maximum(bottom - nl, 1e-3)
            np.copyto(out_y, src, where=(ry > nl) & (ry <= bottom))
        gx, gy = float(ch[CH["gaze_x"]]), float(ch[CH["gaze_y"]])
        if abs(gx) > 1e-4 or abs(gy) > 1e-4:
            inside = (ry >= nu) & (ry <= nl)
            sy = (ry - (upper + lower) * 0.5) / (height * 0.5 + 2.0)
            bump = weight * np.maximum(1 - sy * sy, 0) * inside
            roi[..., 0] = rx - np.float32(self.p.gaze_x * gx) * bump
            out_y -= np.float32(self.p.gaze_y * gy) * bump
        roi[..., 1] = out_y

    def _mouth_inverse(self, mx: np.ndarray, my: np.ndarray, ch: np.ndarray):
        """Inverse of :meth:`mouth_forward` (piecewise linear per column, closed form).

        Returns the source y, and for the gap: the depth below the cut and the lip's drop there."""
        m = self.mouth
        col = m.columns(mx)
        cut, prof, side, chin = col[..., 0], col[..., 1], col[..., 2], col[..., 3]
        lip_drop, jaw_drop = self.mouth_drops(ch)
        g_top, g_chin = m.drops(prof, side, np.float32(lip_drop), np.float32(jaw_drop))
        lip, fade = np.float32(m.lip), np.float32(m.fade)
        d_out = my - cut
        b_lip = lip + g_top                 # output depth of the lower lip's bottom edge
        b_chin = chin + g_chin              # output depth of the chin
        b_end = chin + fade                 # nothing moves below this
        d_src = np.where(d_out <= b_lip, d_out - g_top,
                         lip + (d_out - b_lip) * (chin - lip) / np.maximum(b_chin - b_lip, 1e-3))
        d_src = np.where(d_out > b_chin, chin + (d_out - b_chin) * fade / np.maximum(fade - g_chin, 1e-3), d_src)
        gap = (d_out >= 0) & (d_out < g_top)
        keep = (d_out < 0) | (d_out > b_end)
        d_src[gap] = 0.0
        d_src[keep] = d_out[keep]
        return (cut + d_src).astype(np.float32), d_out, g_top
