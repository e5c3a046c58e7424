"""A labelled contact sheet of rendered expressions: one tile per face, cropped around the face
found in the neutral frame, with the expression's name and its measured AU changes under it."""
from __future__ import annotations

from typing import Any, Sequence

import cv2
import numpy as np

TILE_W = 300
NOTE_SCALE = 0.33
NOTE_LINE = 13
MARGIN = 0.45
"""Crop margin around the landmarks' bounding box, as a fraction of its size."""


def face_box(frame: Any, extractor_kind: Any) -> tuple[int, int, int, int] | None:
    """``(x0, y0, x1, y1)`` around the face of ``frame`` (None: no face, the whole frame is used)."""
    ex = extractor_kind.create()
    try:
        obs = ex.extract(frame)
    finally:
        ex.close()
    if not obs.has_2d:
        return None
    h, w = frame.image.shape[:2]
    (x0, y0), (x1, y1) = obs.landmarks_2d.min(axis=0), obs.landmarks_2d.max(axis=0)
    mx, my = MARGIN * (x1 - x0), MARGIN * (y1 - y0)
    return (max(0, int(x0 - mx)), max(0, int(y0 - 1.3 * my)), min(w, int(x1 + mx)), min(h, int(y1 + 0.6 * my)))


def contact_sheet(tiles: Sequence[tuple[str, str, np.ndarray]], box: tuple[int, int, int, int] | None = None,
                  columns: int = 4, title: str = "") -> np.ndarray:
    """``(label, note, BGR image)`` tiles in a grid; ``note`` is a second, smaller line."""
    first = tiles[0][2]
    x0, y0, x1, y1 = box or (0, 0, first.shape[1], first.shape[0])
    th = int(round(TILE_W * (y1 - y0) / max(1, x1 - x0)))
    notes = [wrap(note, TILE_W - 12, NOTE_SCALE) for _, note, _ in tiles]
    bar, head = 30 + NOTE_LINE * max(1, max(len(n) for n in notes)), (30 if title else 0)
    rows = (len(tiles) + columns - 1) // columns
    canvas = np.full((head + rows * (th + bar), columns * TILE_W, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    if title:
        cv2.putText(canvas, title, (8, 21), font, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (label, _note, img) in enumerate(tiles):
        r, c = divmod(k, columns)
        small = cv2.resize(img[y0:y1, x0:x1], (TILE_W, th), interpolation=cv2.INTER_AREA)
        top, left = head + r * (th + bar), c * TILE_W
        canvas[top:top + th, left:left + TILE_W] = small
        cv2.putText(canvas, label, (left + 6, top + th + 17), font, 0.55, (20, 20, 20), 1, cv2.LINE_AA)
        for i, line in enumerate(notes[k]):
            cv2.putText(canvas, line, (left + 6, top + th + 36 + i * NOTE_LINE), font, NOTE_SCALE, (60, 60, 60), 1,
                        cv2.LINE_AA)
    return canvas


def wrap(text: str, width: int, scale: float) -> list[str]:
    """``text`` in lines of whole words that fit ``width`` pixels (a long AU list is not cut off)."""
    lines: list[str] = []
    for word in text.split():
        if lines and cv2.getTextSize(f"{lines[-1]} {word}", cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] <= width:
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    return lines
