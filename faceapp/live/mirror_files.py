"""What ``faceapp mirror --out DIR`` writes, row by row, so an interrupted session keeps every frame
it processed:

``mirror.csv``   one row per human frame: ``frame, timestamp, success``, the per-stage times
                 (:data:`TIME_COLUMNS`, milliseconds), the commanded value of every actuator (columns
                 named by actuator), and ``true_<actuator>`` where the source knows the truth.  A pose
                 stream: ``faceapp play mirror.csv`` replays it (it reads the actuator columns and
                 ``timestamp``).
``human.csv``    the human's features as extracted (OpenFace 2.x columns), one row per human frame.
``robot.csv``    the robot's features (a head whose transport can observe its face: the simulator's
                 ground truth) right after each command, one row per human frame.
``neutral.json`` the human's neutral face from the calibration (``--neutral`` takes it next time).
``summary.json`` written at the end (also when the session is interrupted).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

from faceapp.data.featurewriter import FeatureAppender
from faceapp.data.observation import Observation
from faceapp.util.errors import OutputExistsError, UserError
from faceapp.util.files import atomic_write, json_default

STAGES: tuple[str, ...] = ("extract", "align", "predict", "smooth", "safety", "send", "total")
TIME_COLUMNS: tuple[str, ...] = tuple(f"t_{s}_ms" for s in STAGES)
FILES = ("mirror.csv", "human.csv", "robot.csv", "neutral.json", "summary.json")


def check_out_dir(out: str | Path, overwrite: bool = False) -> Path:
    """Refuse an output folder that already holds a session (unless ``overwrite``) or is a file."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise UserError(f"--out {path} is a file; give a folder for the mirror session")
    present = [f for f in FILES if (path / f).exists()]
    if present and not overwrite:
        raise OutputExistsError(f"{path} already holds a mirror session ({', '.join(present)})")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create {path}: {exc}") from None
    if overwrite:
        for f in present:
            (path / f).unlink()
    return path


def _num(v: Any) -> str:
    if v is None:
        return ""
    f = float(v)
    if not math.isfinite(f):
        return "nan"
    return f"{f:.3f}".rstrip("0").rstrip(".") if not f.is_integer() else str(int(f))


class MirrorFiles:
    """The per-frame files of one session (see the module docstring)."""

    def __init__(self, folder: str | Path, actuators: Sequence[str], truth: Sequence[str] = ()):
        self.folder = Path(folder)
        self.actuators = list(actuators)
        self.truth = list(truth)
        self.columns = (["frame", "timestamp", "success", *TIME_COLUMNS, *self.actuators]
                        + [f"true_{a}" for a in self.truth])
        try:
            self._csv = open(self.folder / "mirror.csv", "w", encoding="utf-8", newline="\n")
        except OSError as exc:
            raise UserError(f"cannot write {self.folder / 'mirror.csv'}: {exc}") from None
        self._csv.write(",".join(self.columns) + "\n")
        self._csv.flush()
        self._human = FeatureAppender(self.folder / "human.csv")
        self._robot: FeatureAppender | None = None
        self.rows = 0

    def write(self, frame: int, timestamp: float, success: bool, times: dict[str, float | None],
              command: Sequence[float], truth: dict[str, float] | None, human: Observation,
              robot: Observation | None) -> None:
        fields = [str(frame), f"{timestamp:.4f}", "1" if success else "0"]
        fields += [_num(times.get(s)) for s in STAGES]
        fields += [_num(v) for v in command]
        fields += [_num((truth or {}).get(a)) for a in self.truth]
        self._csv.write(",".join(fields) + "\n")
        self._csv.flush()
        self._human.append([human])
        if robot is not None:
            if self._robot is None:
                self._robot = FeatureAppender(self.folder / "robot.csv")
            self._robot.append([robot])
        self.rows += 1

    def write_json(self, name: str, data: Any) -> Path:
        path = self.folder / name
        with atomic_write(path) as fh:
            json.dump(data, fh, indent=2, default=json_default, allow_nan=True)
        return path

    def close(self) -> None:
        if not self._csv.closed:
            self._csv.close()
        self._human.close()
        if self._robot is not None:
            self._robot.close()
