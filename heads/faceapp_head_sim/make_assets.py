"""Regenerate the face photograph and its 68 landmarks shipped with the simulated head.

This is the documented, one-off procedure behind ``face.png`` and ``face_landmarks.json``; the
simulator itself only reads those two files.  It needs scikit-image (a development tool here, for
``skimage.data.astronaut()``), dlib and face_recognition_models::

    python -m faceapp_head_sim.make_assets

Steps:

1. ``skimage.data.astronaut()``: NASA portrait of astronaut Eileen Collins (public domain), 512x512 RGB.
2. Crop rows ``CROP_ROWS`` and columns ``CROP_COLS`` (head, hair and collar; 4:3 like the camera)
   and scale it to the render size (640x480, bicubic, exactly as :mod:`faceapp_head_sim.face` does).
3. Fit the 68 landmarks of the smiling photo: ``dlib.get_frontal_face_detector()`` (one upsampling)
   and ``dlib.shape_predictor`` with the 68-point iBUG model of ``face_recognition_models`` (found by
   :func:`faceapp_dlib.extractor.predictor_path`).
4. Make it neutral (:func:`faceapp_head_sim.neutralize.neutralize`): the photo smiles with its
   teeth showing, the simulator's rest pose must not, so the lips are closed over the teeth, the
   mouth corners lowered and narrowed, the cheeks and the smile's creases relaxed.
5. Scale the neutral face back to the crop's native resolution (267x200, area averaging) and save it
   as ``face.png`` (the renderer scales it to 640x480).
6. Fit the landmarks again, as in step 3, on ``face.png`` scaled to 640x480; the inner lips (60-67)
   are then put on the meet line of the closed lips (dlib places them within a pixel or two of it;
   the simulator's mouth opening cuts exactly there).  The 68 points, in pixels of the 640x480 render,
   go to ``face_landmarks.json``.

Fitting on the scaled image (rather than on the original photo) means dlib on a neutral rendered
frame reproduces the ground truth, so errors seen later come from the deformation alone.
"""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
CROP_ROWS = (10, 210)
CROP_COLS = (92, 359)
RENDER_SIZE = (640, 480)  # width, height
INNER_LIPS = (60, 61, 62, 63, 64, 65, 66, 67)


def _fit(bgr: np.ndarray):
    import dlib
    from faceapp_dlib.extractor import predictor_path

    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    detector = dlib.get_frontal_face_detector()
    predictor = dlib.shape_predictor(str(predictor_path()))
    rects = detector(rgb, 1)
    if len(rects) != 1:
        raise SystemExit(f"expected one face, dlib found {len(rects)}")
    shape = predictor(rgb, rects[0])
    return np.array([[float(p.x), float(p.y)] for p in shape.parts()]), rects[0]


def main() -> None:
    import skimage.data

    from .neutralize import neutralize

    rgb = skimage.data.astronaut()
    crop = rgb[CROP_ROWS[0]:CROP_ROWS[1], CROP_COLS[0]:CROP_COLS[1]]
    native = (crop.shape[1], crop.shape[0])
    bgr = cv2.cvtColor(np.ascontiguousarray(crop), cv2.COLOR_RGB2BGR)
    smiling = cv2.resize(bgr, RENDER_SIZE, interpolation=cv2.INTER_CUBIC)
    smile_lm, _ = _fit(smiling)
    neutral, meet = neutralize(smiling, smile_lm)
    small = cv2.resize(neutral, native, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(HERE / "face.png"), small, [cv2.IMWRITE_PNG_COMPRESSION, 9])

    big = cv2.resize(cv2.imread(str(HERE / "face.png")), RENDER_SIZE, interpolation=cv2.INTER_CUBIC)
    lm, r = _fit(big)
    fitted = lm[list(INNER_LIPS)].copy()
    lm[list(INNER_LIPS), 1] = np.interp(lm[list(INNER_LIPS), 0], meet[:, 0], meet[:, 1])
    moved = np.abs(lm[list(INNER_LIPS), 1] - fitted[:, 1])
    lm = np.round(lm, 2)
    payload = {
        "format": 1,
        "layout": "iBUG 68 (dlib/OpenFace), 0-based indices",
        "image": "face.png",
        "frame_size": list(RENDER_SIZE),
        "source": "skimage.data.astronaut()",
        "crop_rows": list(CROP_ROWS),
        "crop_cols": list(CROP_COLS),
        "neutralized": "faceapp_head_sim.neutralize: lips closed over the teeth, mouth corners and "
                       "cheeks relaxed",
        "method": "dlib.get_frontal_face_detector (upsample 1) + shape_predictor(the 68-point "
                  "model of face_recognition_models, found by faceapp_dlib.extractor."
                  "predictor_path()) on face.png scaled bicubically to frame_size; inner lips 60-67 "
                  "put on the closed lips' meet line",
        "dlib_face_box": [r.left(), r.top(), r.width(), r.height()],
        "landmarks": lm.tolist(),
        "meet_line": np.round(meet, 2).tolist(),
    }
    (HERE / "face_landmarks.json").write_text(json.dumps(payload, indent=1), encoding="utf-8")
    print(f"wrote face.png ({(HERE / 'face.png').stat().st_size} bytes) and 68 landmarks "
          f"(inner lips moved onto the meet line by at most {moved.max():.1f} px)")


if __name__ == "__main__":
    main()
