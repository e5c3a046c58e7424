"""Turn the smiling portrait into a neutral face: the one-off asset step behind ``face.png``.

The NASA portrait smiles with its teeth showing.  :func:`neutralize` (called by
:mod:`faceapp_head_sim.make_assets`, never by the simulator) makes the rest pose of the simulated
head from it, working on the photo scaled to the 640x480 frame:

1. **Close the lips.**  Per image column, the teeth and the dark mouth corners between the inner
   edge of the upper lip and the inner edge of the lower lip are found from their colour (teeth:
   bright and grey, corners: dark; lips: red).  A column-wise piecewise-linear map stretches the
   upper lip down and the lower lip up until they meet along a smooth line (the *meet line*), so
   the teeth are covered by lip texture and no pixel of them is read.
2. **Relax the mouth and the cheeks.**  A smooth thin-plate warp lowers and narrows the mouth
   corners (level with the middle of the meet line), flattens the lips' smile curve, and lets the
   raised cheeks and the nasolabial folds down; the nose, eyes, jaw line and a ring around the face
   stay still.
3. **Shade.**  A soft dark line along the meet line (where closed lips touch), a little darker at
   the corners of the mouth, and the smile's creases (nasolabial folds, the dimples beside the
   corners) lifted toward the surrounding skin tone.

It returns the neutral image and the meet line's points in the output frame; the landmarks are then
fitted by dlib on that image (see :mod:`faceapp_head_sim.make_assets`).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import PchipInterpolator, RBFInterpolator
from scipy.ndimage import gaussian_filter1d

UPPER_SHARE = 0.42      # where the lips meet, as a fraction of the way from the upper to the lower inner edge
CORNER_IN = 6.0         # the mouth corners move in this much (px; down: onto the straightened meet line)
SEAM_DARK = 0.26        # darkening at the middle of the meet line (0..1)
SEAM_SIGMA = 1.5        # its half width (px)
EDGE_MARGIN = 1.5       # px the lips are read from inside their measured inner edges
FOLD_LIFT = 0.7         # fraction of the crease shading removed in the fold zones


@dataclass
class Mouth:
    xs: np.ndarray      # columns (integer x) across the mouth
    u_out: np.ndarray   # top of the upper lip (a little above the outer lip line)
    u_in: np.ndarray    # inner edge of the upper lip (top of the teeth)
    l_in: np.ndarray    # inner edge of the lower lip (bottom of the teeth)
    l_out: np.ndarray   # bottom of the lower lip (a little below)
    meet: np.ndarray    # where the lips meet once closed

    def at(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """The five curves at float x (identity, u_in = l_in = meet, outside the mouth)."""
        return tuple(np.interp(x, self.xs, c) for c in (self.u_out, self.u_in, self.l_in, self.l_out, self.meet))


def _curve(pts: np.ndarray, xs: np.ndarray) -> np.ndarray:
    order = np.argsort(pts[:, 0])
    p = pts[order]
    return PchipInterpolator(p[:, 0], p[:, 1], extrapolate=True)(np.clip(xs, p[0, 0], p[-1, 0]))


def find_mouth(img: np.ndarray, lm: np.ndarray) -> Mouth:
    """The lip curves per column, the teeth/dark region between the lips measured from colour."""
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
    L = cv2.GaussianBlur(lab[..., 0], (3, 3), 0)
    a = cv2.GaussianBlur(lab[..., 1] - 128, (3, 3), 0)
    x0, x1 = int(np.floor(lm[48, 0])) - 2, int(np.ceil(lm[54, 0])) + 3
    xs = np.arange(x0, x1)
    top = _curve(lm[[48, 49, 50, 51, 52, 53, 54]], xs)
    bottom = _curve(lm[[48, 59, 58, 57, 56, 55, 54]], xs)
    mid_guess = (_curve(lm[[60, 61, 62, 63, 64]], xs) + _curve(lm[[60, 67, 66, 65, 64]], xs)) / 2
    u_in = np.full(xs.shape, np.nan)
    l_in = np.full(xs.shape, np.nan)
    for k, x in enumerate(xs):
        lo, hi = int(np.floor(top[k])), int(np.ceil(bottom[k]))
        if hi - lo < 3:
            continue
        ys = np.arange(lo, hi + 1)
        inner = (a[ys, x] < 12.0) | (L[ys, x] < 115.0)   # teeth (grey) or the dark mouth corners
        c = int(np.clip(round(mid_guess[k]) - lo, 0, len(ys) - 1))
        if not inner[c]:       # the guess may sit on the lip: take the nearest inner pixel
            near = np.flatnonzero(inner)
            if not near.size or np.abs(near - c).min() > 4:
                continue
            c = int(near[np.argmin(np.abs(near - c))])
        i = c
        while i > 0 and inner[i - 1]:
            i -= 1
        j = c
        while j < len(ys) - 1 and inner[j + 1]:
            j += 1
        u_in[k], l_in[k] = ys[i] - 0.5, ys[j] + 0.5
    ok = np.flatnonzero(np.isfinite(u_in))
    # the run of columns with teeth/dark between the lips, its ends pinched shut
    k0, k1 = ok[0], ok[-1]
    u_in = np.interp(np.arange(len(xs)), ok, u_in[ok])
    l_in = np.interp(np.arange(len(xs)), ok, l_in[ok])
    u_in, l_in = gaussian_filter1d(u_in, 2.0), gaussian_filter1d(l_in, 2.0)
    gap = np.clip(l_in - u_in, 0, None)
    ramp = np.clip(np.minimum(np.arange(len(xs)) - k0, k1 - np.arange(len(xs))) / 4.0, 0, 1)
    meet = u_in + UPPER_SHARE * gap
    meet = gaussian_filter1d(meet, 3.0)
    # read the lips from a pixel and a half inside their edges: the teeth's blurred fringe stays out
    u_in = np.minimum(u_in - EDGE_MARGIN, meet) * ramp + meet * (1 - ramp)
    l_in = np.maximum(l_in + EDGE_MARGIN, meet) * ramp + meet * (1 - ramp)
    u_out = np.minimum(top - 3.0, u_in - 2.0)
    l_out = np.maximum(bottom + 3.0, l_in + 2.0)
    return Mouth(xs.astype(float), u_out, u_in, l_in, l_out, meet)


def close_lips_map(m: Mouth, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Source y for points (x, y) of the closed-lips image: the upper lip [u_out, u_in] stretched
    over [u_out, meet], the lower lip [l_in, l_out] over [meet, l_out], identity elsewhere."""
    u_out, u_in, l_in, l_out, meet = m.at(x)
    inside = (x >= m.xs[0]) & (x <= m.xs[-1])
    src = y.copy()
    up = inside & (y >= u_out) & (y < meet)
    t = (y - u_out) / np.maximum(meet - u_out, 1e-3)
    src = np.where(up, u_out + t * (u_in - u_out), src)
    low = inside & (y >= meet) & (y <= l_out)
    t = (y - meet) / np.maximum(l_out - meet, 1e-3)
    src = np.where(low, l_in + t * (l_out - l_in), src)
    return src


def relax_targets(lm: np.ndarray, m: Mouth) -> tuple[np.ndarray, np.ndarray]:
    """(points in the closed-lips image, where they go in the neutral face) for the smooth warp.

    The meet line is bent straight (tilted like the eyes), the outer and inner mouth corners go
    down to it and in, the lips follow the line at their column, the cheeks and the nasolabial
    folds drop a little; nose, eyes, brows and jaw line stay."""
    from .face import extra_points

    src = lm.copy()
    src[60:68, 1] = np.interp(lm[60:68, 0], m.xs, m.meet)      # the inner lips lie on the meet line now
    src[[60, 64], 0] = lm[[60, 64], 0]
    tilt = (lm[45, 1] - lm[36, 1]) / (lm[45, 0] - lm[36, 0])
    xc = float(lm[[51, 57, 62, 66], 0].mean())
    yc = float(np.interp(xc, m.xs, m.meet))
    half = (lm[54, 0] - lm[48, 0]) / 2

    def line(x):          # the neutral meet line: straight, a slight droop toward the corners
        u = (x - xc) / half
        return yc + tilt * (x - xc) + 1.0 * u * u

    dst = src.copy()
    lips = np.arange(48, 68)
    x = src[lips, 0]
    meet_here = np.interp(x, m.xs, m.meet)
    dy = line(x) - meet_here
    # the corners go fully onto the line; the lips in between follow their column's meet point
    dst[lips, 1] = src[lips, 1] + dy
    u = np.clip((x - xc) / half, -1, 1)
    dst[lips, 0] = x - CORNER_IN * u * np.abs(u)
    ex = extra_points(lm)
    extra_src = np.array([ex["cheek_l"], ex["cheek_r"], ex["nasolabial_l"], ex["nasolabial_r"],
                          ex["under_eye_l"], ex["under_eye_r"]])
    extra_dst = extra_src + np.array([[0, 3.0], [0, 3.0], [1.5, 5.0], [-1.5, 4.0], [0, 0.8], [0, 0.8]])
    fixed = list(range(0, 48))      # jaw line, brows, nose, eyes
    keep = fixed + list(lips)
    return np.vstack([src[keep], extra_src]), np.vstack([dst[keep], extra_dst])


def neutralize(img: np.ndarray, lm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The neutral face (BGR, same size) made from the smiling photo ``img`` with its 68 landmarks,
    and the meet line of the closed lips in its pixels ((n, 2), left to right)."""
    from .face import anchors

    h, w = img.shape[:2]
    m = find_mouth(img, lm)
    src, dst = relax_targets(lm, m)
    anc = anchors(lm, (h, w))
    # backward warp: at each neutral-face point, where to read in the closed-lips image
    rbf = RBFInterpolator(np.vstack([dst, anc]), np.vstack([src - dst, np.zeros_like(anc)]),
                          kernel="thin_plate_spline", smoothing=0.5)
    step = 4
    gy, gx = np.mgrid[0:h + step:step, 0:w + step:step].astype(np.float64)
    coarse = rbf(np.column_stack([gx.ravel(), gy.ravel()])).reshape(gx.shape + (2,)).astype(np.float32)
    disp = cv2.resize(coarse, (gx.shape[1] * step, gx.shape[0] * step), interpolation=cv2.INTER_LINEAR)
    disp = disp[step // 2:step // 2 + h, step // 2:step // 2 + w]     # grid point k sits at pixel k*step
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    sx = xs + disp[..., 0]
    sy = ys + disp[..., 1]
    src_y = close_lips_map(m, sx, sy).astype(np.float32)
    out = cv2.remap(img, sx.astype(np.float32), src_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    out = _seam(out, m, sx, sy)
    out = _lift_folds(out, dst, lm)
    # the meet line in the output: its points pushed forward through the backward map
    mx = m.xs[::2]
    my = np.interp(mx, m.xs, m.meet)
    pts = _forward(np.column_stack([mx, my]), sx, sy)
    return out, pts


def _forward(pts: np.ndarray, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    """Output positions that read ``pts`` through the backward map (sx, sy), by fixed-point steps."""
    q = pts.astype(np.float64).copy()
    for _ in range(30):
        xi = np.clip(q[:, 0], 0, sx.shape[1] - 1.001)
        yi = np.clip(q[:, 1], 0, sx.shape[0] - 1.001)
        vx = cv2.remap(sx, xi.astype(np.float32)[None], yi.astype(np.float32)[None], cv2.INTER_LINEAR)[0]
        vy = cv2.remap(sy, xi.astype(np.float32)[None], yi.astype(np.float32)[None], cv2.INTER_LINEAR)[0]
        q[:, 0] += pts[:, 0] - vx
        q[:, 1] += pts[:, 1] - vy
    return q


def _seam(img: np.ndarray, m: Mouth, sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    """Darken along the meet line (in closed-lips coordinates sx, sy), most at the mouth's middle
    and again in the corners."""
    x0, x1 = m.xs[0], m.xs[-1]
    u = np.clip((sx - (x0 + x1) / 2) / ((x1 - x0) / 2), -1.2, 1.2)
    along = np.clip(1 - u ** 8, 0, 1) * (0.75 + 0.25 * np.cos(np.pi * np.clip(u, -1, 1)) ** 2)
    corner = np.exp(-((np.abs(u) - 0.93) / 0.06) ** 2) * 0.5
    meet = np.interp(sx, m.xs, m.meet)
    d = sy - meet
    sigma = SEAM_SIGMA * (1.0 + 0.8 * np.abs(u))
    dark = SEAM_DARK * (along + corner) * np.exp(-0.5 * (d / sigma) ** 2)
    dark = np.clip(dark, 0, 0.6).astype(np.float32)
    return (img.astype(np.float32) * (1 - dark[..., None])).clip(0, 255).astype(np.uint8)


def _lift_folds(img: np.ndarray, dst: np.ndarray, lm: np.ndarray) -> np.ndarray:
    """Lift the dark creases of the smile (nasolabial folds, beside the mouth corners) toward the
    local skin tone: the mid-scale dark band of the lightness is partly removed in two soft zones."""
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32)
    L = lab[..., 0]
    band = cv2.GaussianBlur(L, (0, 0), 2.0) - cv2.GaussianBlur(L, (0, 0), 9.0)
    crease = np.minimum(band, 0)
    mask = np.zeros(L.shape, np.float32)
    iod = float(np.linalg.norm(lm[45] - lm[36]))
    # a band from beside each nose wing down past the mouth corner (where the smile's crease runs)
    for wing, corner, side in ((lm[31], dst[48], -1.0), (lm[35], dst[54], 1.0)):
        path = np.array([wing + iod * np.array([0.10 * side, -0.04]),
                         corner + iod * np.array([0.09 * side, -0.10]),
                         corner + iod * np.array([0.08 * side, 0.02]),
                         corner + iod * np.array([0.03 * side, 0.22])])
        cv2.polylines(mask, [np.round(path).astype(np.int32)], False, 1.0, int(round(0.13 * iod)), cv2.LINE_AA)
    mask = cv2.GaussianBlur(mask, (0, 0), 0.05 * iod)
    lab[..., 0] = L - FOLD_LIFT * mask * crease
    return cv2.cvtColor(lab.clip(0, 255).astype(np.uint8), cv2.COLOR_LAB2BGR)
