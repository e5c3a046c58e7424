"""AU intensity *estimates* from 68-landmark geometry, relative to the person's neutral face.

dlib gives landmarks, not action units.  OpenFace learns AU intensities from appearance; here we
only have shape, so each AU is estimated from the one geometric change its muscle makes, measured
on the frontal 3D landmarks (head coordinates, so head rotation does not count as expression) and
divided by the inter-ocular distance (outer eye corners 36-45, so distance to the camera does not
count either).  The change is taken against a neutral reference (see :class:`AuEstimator`) and
mapped linearly to OpenFace's 0-5 scale: ``5 * change / full_scale``, clipped to 0..5.  These are
estimates: they follow the geometry, they are not trained on FACS-coded data, and appearance-only
AUs (wrinkles, AU09's nose furrows, AU06's crow's feet) are approximated by the landmark motion that
accompanies them.

All measures are in units of the inter-ocular distance (IOD); y points down in head coordinates;
"eye line" is the mean height of the four eye corners 36, 39, 42, 45.

=====  =======================  ==================================================================  ====
AU     name                     geometry (change against neutral, in IOD)                            full
=====  =======================  ==================================================================  ====
AU01   inner brow raiser        inner brow ends 21, 22 rise above the eye line                      0.12
AU02   outer brow raiser        outer brow 17, 18, 25, 26 rise above the eye line                   0.12
AU04   brow lowerer             brows 17-26 drop towards the eyes, plus inner brows 21-22 closing   0.08
AU05   upper lid raiser         eye opening grows (lids 37/41, 38/40, 43/47, 44/46)                 0.06
AU06   cheek raiser             lower lids 40, 41, 46, 47 rise towards the eye line                 0.05
AU07   lid tightener            eye opening shrinks (fraction of the neutral opening)               0.5
AU09   nose wrinkler            alae 31, 35 rise towards the nose bridge 29                         0.06
AU10   upper lip raiser         upper lip 51 rises towards the subnasale 33                         0.08
AU12   lip corner puller        mouth corners 48, 54 rise against the lip centre, and widen         0.12
AU14   dimpler                  mouth widens (48-54) while the red lips thin                        0.12
AU15   lip corner depressor     mouth corners 48, 54 drop against the lip centre                    0.08
AU17   chin raiser              chin 8 rises towards the lower lip 57                               0.1
AU20   lip stretcher            mouth widens while the corners do not rise                          0.12
AU23   lip tightener            red lips thin: (51 to 62) + (66 to 57)                              0.06
AU25   lips part                inner lips 62-66 apart (absolute: a closed mouth is 0)              0.2
AU26   jaw drop                 chin 8 moves away from the subnasale 33                             0.35
AU45   blink                    eye opening below 70 % of neutral; 5 when fully shut                0.7
=====  =======================  ==================================================================  ====

Two choices checked against the simulated head's ground truth (the correlation of the estimate
with the simulator's AU, over the 200 hold-averaged random holds of a ``faceapp demo`` dataset):

- **AU04** adds its two cues, each only when present (``max(0, drop) + max(0, closing / 2)``),
  instead of summing signed changes.  FACS scores AU04 on either sign; in AU1+4 (sadness, fear)
  the inner brows rise while drawn together, and a signed sum lets the rise cancel the closing:
  of the 171 holds where the simulator makes both AU1 and AU4, 2 had both estimates above 0.1
  (now 24).  r 0.44 -> 0.63.
- **AU09** measures the alae (31, 35) rising towards the nose bridge (29), not the distance of
  nasion 27 to subnasale 33: dlib's nasion follows the brows (a brow raise lifts it ~5 px on the
  simulated head, whose nasion does not move), so that distance read brow lowering as a nose
  wrinkle and missed the alar lift that FACS names first for AU9.  (The eye line as reference is
  no better: dlib's eye corners follow the closing lids.)  r 0.16 -> 0.58.
"""
from __future__ import annotations

import numpy as np

from faceapp.data.observation import AU_NAMES
from faceapp.features import landmarks as lm

MEASURES = ("brow_inner", "brow_outer", "brow_all", "brow_gap", "eye_open", "lower_lid", "alae",
            "upper_lip", "mouth_w", "corner_elev", "lip_thick", "lip_gap", "chin_lip", "jaw")
"""The geometric measures, each in IOD units (see the module table)."""

FULL_SCALE = {"AU01": 0.12, "AU02": 0.12, "AU04": 0.08, "AU05": 0.06, "AU06": 0.05, "AU07": 0.5,
              "AU09": 0.06, "AU10": 0.08, "AU12": 0.12, "AU14": 0.12, "AU15": 0.08, "AU17": 0.1,
              "AU20": 0.12, "AU23": 0.06, "AU25": 0.2, "AU26": 0.35, "AU45": 0.7}
"""Change (IOD units, or a fraction for AU07/AU45) that maps to intensity 5."""

EYE_CORNERS = list(lm.EYE_CORNERS)


def measures(frontal: np.ndarray) -> np.ndarray:
    """The :data:`MEASURES` of one face, from ``(68, 3)`` frontal landmarks (head coordinates)."""
    p = np.asarray(frontal, dtype=float)
    x, y = p[:, 0], p[:, 1]
    iod = float(np.linalg.norm(p[36] - p[45]))
    if not np.isfinite(iod) or iod <= 1e-9:
        return np.full(len(MEASURES), np.nan)
    eye_y = y[EYE_CORNERS].mean()
    lip_mid = 0.5 * (y[62] + y[66])
    m = np.array([
        eye_y - y[[21, 22]].mean(),                                      # brow_inner (up +)
        eye_y - y[[17, 18, 25, 26]].mean(),                              # brow_outer (up +)
        eye_y - y[list(lm.BROWS)].mean(),                                # brow_all (up +)
        abs(x[22] - x[21]),                                              # brow_gap
        np.mean([y[41] - y[37], y[40] - y[38], y[47] - y[43], y[46] - y[44]]),  # eye_open
        y[list(lm.LOWER_LIDS)].mean() - eye_y,                           # lower_lid (down +)
        y[[31, 35]].mean() - y[29],                                      # alae (below 29: +)
        y[51] - y[33],                                                   # upper_lip
        abs(x[54] - x[48]),                                              # mouth_w
        lip_mid - 0.5 * (y[48] + y[54]),                                 # corner_elev (up +)
        (y[62] - y[51]) + (y[57] - y[66]),                               # lip_thick
        max(0.0, y[66] - y[62]),                                         # lip_gap
        y[8] - y[57],                                                    # chin_lip
        y[8] - y[33],                                                    # jaw
    ])
    return m / iod


def intensities(m: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """The 17 AU estimates (0-5, :data:`AU_NAMES` order) of measures ``m`` against ``neutral``."""
    d = dict(zip(MEASURES, np.asarray(m, float) - np.asarray(neutral, float)))
    n = dict(zip(MEASURES, np.asarray(neutral, float)))
    cur = dict(zip(MEASURES, np.asarray(m, float)))
    open_frac = cur["eye_open"] / n["eye_open"] if n["eye_open"] > 1e-9 else 1.0
    raw = {
        "AU01": d["brow_inner"],
        "AU02": d["brow_outer"],
        "AU04": max(0.0, -d["brow_all"]) + max(0.0, -0.5 * d["brow_gap"]),
        "AU05": d["eye_open"],
        "AU06": -d["lower_lid"],
        "AU07": 1.0 - open_frac,
        "AU09": -d["alae"],
        "AU10": -d["upper_lip"],
        "AU12": d["corner_elev"] + 0.5 * d["mouth_w"],
        "AU14": d["mouth_w"] - d["lip_thick"] - max(0.0, d["corner_elev"]),
        "AU15": -d["corner_elev"],
        "AU17": -d["chin_lip"],
        "AU20": d["mouth_w"] - max(0.0, d["corner_elev"]),
        "AU23": -d["lip_thick"],
        "AU25": cur["lip_gap"],
        "AU26": d["jaw"],
        "AU45": 0.7 - open_frac,
    }
    out = np.array([5.0 * raw[a] / FULL_SCALE[a] for a in AU_NAMES])
    return np.clip(np.nan_to_num(out, nan=0.0), 0.0, 5.0)


class AuEstimator:
    """Keeps the neutral reference and turns frontal landmarks into AU estimates.

    The neutral reference is the element-wise median of the measures of the first
    ``neutral_frames`` faces seen (a recording starts on the neutral pose, and 75 % of its holds
    are neutral); until that many have been seen it is the median of those so far, so the very
    first face reads as neutral.
    """

    def __init__(self, neutral_frames: int = 10):
        self.neutral_frames = max(1, int(neutral_frames))
        self._seen: list[np.ndarray] = []
        self._neutral: np.ndarray | None = None

    def reset(self) -> None:
        self._seen = []
        self._neutral = None

    def estimate(self, frontal: np.ndarray) -> np.ndarray:
        m = measures(frontal)
        if not np.isfinite(m).all():
            return np.full(len(AU_NAMES), np.nan)
        if len(self._seen) < self.neutral_frames:
            self._seen.append(m)
            self._neutral = np.median(np.array(self._seen), axis=0)
        return intensities(m, self._neutral)
