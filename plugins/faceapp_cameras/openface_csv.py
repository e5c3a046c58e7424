"""``openface-csv`` camera: an OpenFace 2.x CSV (or a faceapp feature file) replayed as observations.

Each row becomes one frame without pixels (an empty image) that carries the row's
:class:`~faceapp.data.observation.Observation` in ``frame.meta["observation"]``, stamped with the
row's ``timestamp``; a loop that sees it skips its extractor (the face was measured already).  So
``faceapp mirror --camera recording.csv`` mirrors a face OpenFace saw, without OpenFace or a video.
Rows of other faces than the first (``face_id`` > 0) are left out.  Spec: a ``.csv`` file, or
``openface:FILE``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from faceapp.data.featurefile import read_features
from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.errors import UserError

PREFIX = "openface:"


def _path(spec: str) -> Path:
    return Path(spec[len(PREFIX):] if spec.startswith(PREFIX) else spec)


def accepts_csv(spec: str) -> bool:
    return spec.startswith(PREFIX) or (spec.lower().endswith(".csv") and Path(spec).is_file())


class OpenFaceCsvSource(FrameSource):
    """The rows of one feature file, then ``None``."""

    kind = "openface-csv"
    gives_observations = True

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise UserError(f"camera {self.path}: no such OpenFace CSV file")
        table = read_features(self.path)
        keep = np.flatnonzero(table.face_id == 0) if len(table) else np.zeros(0, dtype=np.int64)
        table = table.rows(keep)
        if not len(table):
            raise UserError(f"{self.path}: no rows")
        self.observations = table.observations()
        self.frame_count = len(self.observations)
        ts = table.timestamp
        self.fps = float(1.0 / np.median(np.diff(ts))) if len(ts) > 2 and np.median(np.diff(ts)) > 0 else None
        self._i = 0
        self._empty = np.zeros((0, 0, 3), np.uint8)

    def read(self) -> Frame | None:
        if self._i >= len(self.observations):
            return None
        obs = self.observations[self._i]
        frame = Frame(image=self._empty, t=float(obs.timestamp), index=self._i,
                      meta={"observation": obs, "source": str(self.path)})
        self._i += 1
        return frame

    def describe(self) -> str:
        return f"OpenFace CSV {self.path.name} ({self.frame_count} rows)"


def open_csv(spec: str, head: Any = None, transport: Any = None, **options: Any) -> OpenFaceCsvSource:
    return OpenFaceCsvSource(_path(spec))
