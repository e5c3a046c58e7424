"""A synthetic dataset folder in the shared format, for the learning, evaluation and analysis tests.

The face is a fixed 68-point 3D shape that the nine learned actuators of the A-Lab layout deform
through saturating, coupled responses (mouth corner up also raises the cheeks; jaw and lips interact),
so the models have real, non-linear structure to learn.  Every frame gets landmark noise and every
hold a small offset, as a real extractor would give.  AU10 is pure noise: no actuator moves it.

Nothing here is a test; the module sits beside the tests so they can import it.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from faceapp import __version__
from faceapp.hardware.head import Head, head_resource
from faceapp.data.observation import AU_NAMES

REGIONS = {  # landmark indices (iBUG 68) each learned actuator moves
    "upper_eyelid_down": list(range(37, 39)) + list(range(43, 45)),
    "lower_eyelid_up": [40, 41, 46, 47],
    "eyebrow_up": list(range(17, 27)),
    "eyebrow_shrink": [20, 21, 22, 23],
    "mouth_corner_up": [48, 54, 1, 2, 14, 15],
    "mouth_corner_back": [48, 54, 49, 53, 59, 55],
    "lip_shrink": list(range(49, 54)) + list(range(55, 60)),
    "lips_open": list(range(61, 64)) + list(range(65, 68)),
    "jaw_down": list(range(5, 12)) + list(range(56, 59)) + [65, 66, 67],
}

AU_DRIVERS = {  # AU -> (actuator, weight) ; AU10 has none on purpose
    "AU01": [("eyebrow_up", 3.0), ("upper_eyelid_down", 0.8)],
    "AU02": [("eyebrow_up", 2.5), ("eyebrow_shrink", -0.6)],
    "AU04": [("eyebrow_shrink", 3.0)],
    "AU05": [("upper_eyelid_down", -2.0)],
    "AU06": [("mouth_corner_up", 2.0), ("lower_eyelid_up", 1.0)],
    "AU07": [("lower_eyelid_up", 2.5), ("mouth_corner_up", 0.8)],
    "AU09": [("mouth_corner_up", 1.2)],
    "AU12": [("mouth_corner_up", 3.0)],
    "AU14": [("mouth_corner_back", 2.5)],
    "AU15": [("mouth_corner_up", -1.5)],
    "AU17": [("lip_shrink", 1.5), ("jaw_down", -1.0)],
    "AU20": [("mouth_corner_back", 2.0)],
    "AU23": [("lip_shrink", 2.5)],
    "AU25": [("lips_open", 2.5), ("jaw_down", 1.5)],
    "AU26": [("jaw_down", 3.0)],
    "AU45": [("upper_eyelid_down", 3.0)],
}


def alab_head() -> Head:
    return head_resource("faceapp_head_alab", "head.toml")


def base_face(rng: np.random.Generator) -> np.ndarray:
    """A face-like 68 x 3 shape in mm (x right, y down, z away), centred on the origin."""
    t = np.linspace(-1.0, 1.0, 17)
    jaw = np.c_[70 * t, 40 + 60 * (1 - t ** 2) ** 0.5 * 0.9, 20 * t ** 2]
    brows = np.c_[np.r_[np.linspace(-60, -10, 5), np.linspace(10, 60, 5)], np.full(10, -45.0), np.zeros(10)]
    nose = np.c_[np.r_[np.zeros(4), np.linspace(-15, 15, 5)], np.r_[np.linspace(-30, 5, 4), np.full(5, 12.0)],
                 np.r_[np.linspace(-20, -35, 4), np.full(5, -15.0)]]
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    eye_l = np.c_[-35 + 14 * np.cos(ang), -25 + 5 * np.sin(ang), np.zeros(6)]
    eye_r = np.c_[35 + 14 * np.cos(ang), -25 + 5 * np.sin(ang), np.zeros(6)]
    ang12 = np.linspace(0, 2 * np.pi, 13)[:-1]
    mouth_o = np.c_[28 * np.cos(ang12 + np.pi), 45 + 10 * np.sin(ang12), np.full(12, -5.0)]
    ang8 = np.linspace(0, 2 * np.pi, 9)[:-1]
    mouth_i = np.c_[20 * np.cos(ang8 + np.pi), 45 + 4 * np.sin(ang8), np.full(8, -3.0)]
    face = np.vstack([jaw, brows, nose, eye_l, eye_r, mouth_o, mouth_i])
    assert face.shape == (68, 3)
    return face + rng.normal(0, 0.5, face.shape)


class SyntheticFace:
    """Actuator values -> (3D landmarks, AUs), non-linear and coupled, with noise."""

    def __init__(self, head: Head, seed: int = 0):
        self.head = head
        rng = np.random.default_rng(seed)
        self.base = base_face(rng)
        self.fields = {}
        for name, idx in REGIONS.items():
            d = np.zeros((68, 3))
            d[idx] = rng.normal(0, 1, (len(idx), 3)) * [4.0, 6.0, 2.0]
            self.fields[name] = d
        self.coupling = np.zeros((68, 3))
        self.coupling[REGIONS["lips_open"]] = rng.normal(0, 3.0, (len(REGIONS["lips_open"]), 3))

    def responses(self, values: np.ndarray) -> dict[str, float]:
        """Saturating response of each learned actuator, 0..1, plus the cheek coupling."""
        out = {}
        for a in self.head.learned:
            u = (values[self.head.index(a.name)] - a.min) / a.span
            out[a.name] = float(np.tanh(1.5 * u) / np.tanh(1.5))
        out["lower_eyelid_up"] = min(1.0, out["lower_eyelid_up"] + 0.3 * out["mouth_corner_up"])
        return out

    def frame(self, values: np.ndarray, rng: np.random.Generator, hold_offset: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        r = self.responses(values)
        lm = self.base.copy()
        for name, f in self.fields.items():
            lm += r[name] * f
        lm += r["lips_open"] * r["jaw_down"] * self.coupling
        lm += hold_offset + rng.normal(0, 0.15, lm.shape)
        aus = np.zeros(len(AU_NAMES))
        for i, au in enumerate(AU_NAMES):
            drive = sum(w * r[a] ** 1.5 for a, w in AU_DRIVERS.get(au, []))
            aus[i] = drive + rng.normal(0, 0.25) + (1.0 if au in ("AU05", "AU15") else 0.0)
        return lm, np.clip(aus, 0.0, 5.0)


FACE_LINES = [range(0, 17), range(17, 22), range(22, 27), range(27, 31), range(31, 36)]
FACE_LOOPS = [range(36, 42), range(42, 48), range(48, 60), range(60, 68)]


def render(xy: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A 640x480 grey drawing of the face (soft dark lines, eyes and mouth on a skin tone) with
    sensor noise: enough for the appearance features to see what the landmarks do."""
    import cv2

    img = np.full((480, 640), 150, np.uint8)
    cv2.ellipse(img, (int(xy[:, 0].mean()), int(xy[:, 1].mean())), (140, 170), 0, 0, 360, 185, -1)
    pts = [np.round(xy[list(r)]).astype(np.int32) for r in FACE_LINES]
    cv2.polylines(img, pts, False, 60, 2, cv2.LINE_AA)
    for r in FACE_LOOPS:
        shade = {36: 90, 42: 90, 48: 110, 60: 30}[r.start]  # eyes, lips, dark inner mouth
        cv2.fillPoly(img, [np.round(xy[list(r)]).astype(np.int32)], shade, cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), 6)  # soft edges: shading that changes smoothly as parts move
    noisy = img.astype(np.int16) + rng.integers(-3, 4, img.shape)
    return np.clip(noisy, 0, 255).astype(np.uint8)


def write_synthetic_dataset(root: Path, n_random: int = 120, hold_frames: int = 3, interp_steps: int = 2,
                            seed: int = 0, extractor: str = "sim", fail_every: int = 0,
                            frames: bool = True) -> Path:
    """Write a complete dataset folder: dataset.json, samples.csv, features/<extractor>.csv and,
    with ``frames``, a rendered JPEG for every static-hold frame (interpolation frames are never
    read by the learning code, so they are not rendered, to keep the tests fast).

    ``fail_every`` > 0 marks every n-th frame as a failed detection (``success = 0``, zeros).
    """
    import cv2

    head = alab_head()
    rng = np.random.default_rng(seed)
    face = SyntheticFace(head, seed)
    root.mkdir(parents=True, exist_ok=True)
    (root / "frames").mkdir(exist_ok=True)
    (root / "features").mkdir(exist_ok=True)
    learned = [head.index(n) for n in head.learned_names]
    neutral = head.neutral
    rows: list[tuple[int, str, int, np.ndarray]] = []  # step, kind, index, values
    step = 0

    def hold(kind: str, values: np.ndarray) -> None:
        nonlocal step
        for i in range(hold_frames):
            rows.append((step, kind, i, values))
        step += 1

    def interp(a: np.ndarray, b: np.ndarray) -> None:
        nonlocal step
        for k in range(1, interp_steps + 1):
            rows.append((step, "interp", 0, a + (b - a) * k / (interp_steps + 1)))
            step += 1

    for _ in range(n_random):
        pose = neutral.copy()
        pose[learned] = rng.uniform(head.mins[learned], head.maxs[learned])
        pose = np.round(pose)
        hold("neutral", neutral)
        interp(neutral, pose)
        hold("random", pose)
        interp(pose, neutral)

    names = head.names
    with open(root / "samples.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "kind", "index", "time", *names, "frame"])
        for n, (s, kind, i, values) in enumerate(rows):
            w.writerow([s, kind, i, f"{n / 30:.4f}", *[f"{v:g}" for v in values], f"{n:06d}.jpg"])

    header = (["frame", "face_id", "timestamp", "confidence", "success",
               "pose_Tx", "pose_Ty", "pose_Tz", "pose_Rx", "pose_Ry", "pose_Rz"]
              + [f"x_{i}" for i in range(68)] + [f"y_{i}" for i in range(68)]
              + [f"X_{i}" for i in range(68)] + [f"Y_{i}" for i in range(68)] + [f"Z_{i}" for i in range(68)]
              + [f"{au}_r" for au in AU_NAMES])
    pose_t = np.array([0.0, 0.0, 600.0])
    offsets: dict[int, np.ndarray] = {}
    with open(root / "features" / f"{extractor}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for n, (s, kind, i, values) in enumerate(rows):
            if s not in offsets:
                offsets[s] = rng.normal(0, 0.2, (1, 3))
            lm, aus = face.frame(values, rng, offsets[s])
            ok = not (fail_every and n % fail_every == fail_every - 1)
            cam = lm + pose_t
            xy = cam[:, :2] * (800.0 / cam[:, 2:3]) + [320.0, 240.0]
            if frames and kind != "interp":
                cv2.imwrite(str(root / "frames" / f"{n:06d}.jpg"), render(xy, rng), [cv2.IMWRITE_JPEG_QUALITY, 90])
            vals = np.r_[pose_t, 0.0, 0.0, 0.0, xy[:, 0], xy[:, 1], cam[:, 0], cam[:, 1], cam[:, 2], aus]
            if not ok:
                vals = np.zeros_like(vals)  # OpenFace writes zeros on rows without a face
            w.writerow([n + 1, 0, f"{n / 30:.4f}", "0.98" if ok else "0", int(ok),
                        *[f"{v:.4f}" for v in vals]])

    meta = {
        "format": 1, "head": head.to_dict(),
        "protocol": {"name": "random-motion", "random_frames": n_random, "hold_frames": hold_frames,
                     "interp_steps": interp_steps, "neutral_ratio": 0.5, "settle": 0.25},
        "seed": seed, "camera": {"spec": "synthetic", "kind": "synthetic"}, "app_version": __version__, "status": "complete",
        "counts": {"rows": len(rows), "random_holds": n_random},
    }
    (root / "dataset.json").write_text(json.dumps(meta, indent=2))
    return root


def random_hold_truth(root: Path) -> dict[int, np.ndarray]:
    """Commanded values of each random hold's step, read straight from samples.csv."""
    out: dict[int, np.ndarray] = {}
    with open(root / "samples.csv", newline="") as f:
        r = csv.DictReader(f)
        names = [c for c in r.fieldnames if c not in ("step", "kind", "index", "time", "frame")]
        for row in r:
            if row["kind"] == "random":
                out[int(row["step"])] = np.array([float(row[n]) for n in names])
    return out
