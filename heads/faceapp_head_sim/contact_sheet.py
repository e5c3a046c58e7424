"""Contact sheet of the simulated head: neutral, then each actuator at its maximum, labelled.

``python -m faceapp_head_sim.contact_sheet [OUT.png]`` (default ``docs/contact_sheet.png`` of the
source tree).  Every tile goes through the real pipeline: the ``sim`` transport sends the pose, the
virtual clock waits the head's settle time, the ``sim`` camera (no sensor noise, so the sheet is
stable) flushes and reads one frame.
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from faceapp.hardware.head import Head

from . import simulated_head
from .camera import SimCamera
from .transport import open_sim

TILE = (256, 192)          # tile width (the height follows CROP)
CROP = (160, 100, 480, 460)  # x0, y0, x1, y1 of the 640x480 frame kept in a tile (the face)


def frames(head: Head | None = None, seed: int = 0) -> list[tuple[str, np.ndarray]]:
    """(label, BGR frame) for neutral and for each actuator at its maximum (others neutral)."""
    head = head or simulated_head()
    out = []
    poses = [("neutral", head.neutral)]
    for i, a in enumerate(head.actuators):
        pose = head.neutral.copy()
        pose[i] = a.max
        poses.append((f"{a.label} = {a.max:g}", pose))
    for label, pose in poses:
        transport = open_sim(head, seed=seed)
        camera = SimCamera(transport.world, noise=0.0, flicker=0.0)
        transport.send_now(pose)
        transport.clock.sleep(max(head.settle, 0.4))
        camera.flush()
        out.append((label, camera.read().image))
        camera.close()
        transport.close()
    return out


def sheet(tiles: list[tuple[str, np.ndarray]], columns: int = 5) -> np.ndarray:
    """Tiles in a grid with a label bar under each."""
    x0, y0, x1, y1 = CROP
    tw = TILE[0]
    th = int(round(tw * (y1 - y0) / (x1 - x0)))
    bar = 26
    rows = (len(tiles) + columns - 1) // columns
    canvas = np.full((rows * (th + bar), columns * tw, 3), 255, np.uint8)
    for k, (label, img) in enumerate(tiles):
        r, c = divmod(k, columns)
        small = cv2.resize(img[y0:y1, x0:x1], (tw, th), interpolation=cv2.INTER_AREA)
        top, left = r * (th + bar), c * tw
        canvas[top:top + th, left:left + tw] = small
        cv2.putText(canvas, label, (left + 6, top + th + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1,
                    cv2.LINE_AA)
        cv2.rectangle(canvas, (left, top), (left + tw - 1, top + th + bar - 1), (200, 200, 200), 1)
    return canvas


def make(out: str | Path) -> Path:
    """Write the contact sheet PNG and return its path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), sheet(frames()), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {out}")
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    default = Path(__file__).resolve().parents[2] / "docs" / "contact_sheet.png"
    path = make(argv[0] if argv else default)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
