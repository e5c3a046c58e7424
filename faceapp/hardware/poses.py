"""Named poses per head, kept in the user's data folder (``poses/<head>.json``).

The ``neutral`` pose always comes from the head file and cannot be overwritten or deleted.  Poses
are stored by actuator name, so a head file that gains an actuator keeps its poses (the new one is
neutral); applying a pose clamps every value to the actuator limits.  Files are written atomically
(temporary file, then rename), so a crash never leaves half a library.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Mapping

import numpy as np

from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, is_number
from faceapp.util.paths import data_dir
from faceapp.util.files import atomic_write
from faceapp.util.untrusted import parse_json, read_regular

FORMAT = 1
NEUTRAL = "neutral"
MAX_POSE_FILE_BYTES = 16 << 20
"""A pose library of thousands of poses is a few MB; a larger file is refused before it is read."""


class PoseLibrary:
    """Named poses of one head."""

    def __init__(self, head: Head, path: Path | None = None):
        self.head = head
        self.path = path or default_path(head)
        self._poses: dict[str, dict[str, float]] = {}
        if self.path.exists():
            self._poses = read_pose_file(self.path, head)

    def names(self) -> list[str]:
        return [NEUTRAL] + sorted(n for n in self._poses if n != NEUTRAL)

    def __contains__(self, name: object) -> bool:
        return name == NEUTRAL or name in self._poses

    def get(self, name: str) -> np.ndarray:
        """The pose as a clamped value vector in channel order."""
        if name == NEUTRAL:
            return self.head.neutral
        if name not in self._poses:
            raise UserError(f"head {self.head.name!r} has no pose {name!r}; poses: {', '.join(self.names())}")
        return self.head.clamp({k: v for k, v in self._poses[name].items() if k in self.head.names})

    def save(self, name: str, values: Mapping[str, float] | np.ndarray, overwrite: bool = True) -> None:
        name = _check_name(name)
        if not overwrite and name in self._poses:
            raise UserError(f"pose {name!r} exists already")
        arr = self.head.clamp(values)
        self._poses[name] = {a.name: float(v) for a, v in zip(self.head.actuators, arr)}
        self.write()

    def rename(self, old: str, new: str) -> None:
        if old == NEUTRAL:
            raise UserError("the neutral pose comes from the head file and cannot be renamed")
        new = _check_name(new)
        if old not in self._poses:
            raise UserError(f"no pose {old!r}")
        if new in self._poses and new != old:
            raise UserError(f"pose {new!r} exists already")
        self._poses[new] = self._poses.pop(old)
        self.write()

    def delete(self, name: str) -> None:
        if name == NEUTRAL:
            raise UserError("the neutral pose comes from the head file and cannot be deleted")
        if name not in self._poses:
            raise UserError(f"no pose {name!r}")
        del self._poses[name]
        self.write()

    def import_file(self, path: Path, overwrite: bool = False) -> list[str]:
        """Add the poses of another file; returns the names added.  Existing names are kept unless
        ``overwrite``."""
        path = Path(path)
        incoming = read_pose_file(path, self.head, foreign=True)
        added = []
        for name, pose in incoming.items():
            if name == NEUTRAL or (name in self._poses and not overwrite):
                continue
            self._poses[name] = pose
            added.append(name)
        self.write()
        return added

    def export_file(self, path: Path) -> None:
        write_pose_file(Path(path), self.head, self._poses)

    def write(self) -> None:
        write_pose_file(self.path, self.head, self._poses)


def default_path(head: Head) -> Path:
    return data_dir() / "poses" / f"{head.name}.json"


def _check_name(name: str) -> str:
    name = (name or "").strip()
    if not name:
        raise UserError("a pose needs a name")
    if name == NEUTRAL:
        raise UserError("'neutral' is reserved: it is the head file's neutral pose")
    return name


def read_pose_file(path: Path, head: Head, foreign: bool = False) -> dict[str, dict[str, float]]:
    """Poses of a file.  A ``foreign`` file (one being imported) must be for this head and name only
    its actuators; the head's own library tolerates actuators the head file no longer has."""
    try:
        data = parse_json(read_regular(path, MAX_POSE_FILE_BYTES, "pose file"), f"pose file {path}")
    except FileNotFoundError:
        raise UserError(f"{path}: pose file not found") from None
    if not isinstance(data, dict) or not isinstance(data.get("poses"), dict):
        raise UserError(f"{path}: not a pose file (expected an object with 'poses')")
    if foreign and data.get("head") not in (None, head.name):
        raise UserError(f"{path}: poses for head {data.get('head')!r}, not for {head.name!r}; not imported")
    out: dict[str, dict[str, float]] = {}
    for name, pose in data["poses"].items():
        if not isinstance(pose, dict):
            raise UserError(f"{path}: poses.{name} must map actuator names to numbers")
        clean = {}
        for k, v in pose.items():
            if not is_number(v):  # finite, and an integer of at most 64 bits (float() cannot overflow)
                shown = repr(v) if not isinstance(v, int) or abs(v) < 10 ** 30 else f"a {len(str(v))}-digit integer"
                raise UserError(f"{path}: poses.{name}.{k} must be a finite number, got {shown}")
            if foreign and k not in head.names:
                raise UserError(f"{path}: poses.{name}.{k}: head {head.name!r} has no actuator {k!r}")
            clean[str(k)] = float(v)
        out[str(name)] = clean
    return out


def write_pose_file(path: Path, head: Head, poses: Mapping[str, Mapping[str, float]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "head": head.name, "actuators": head.names,
               "poses": {k: dict(v) for k, v in sorted(poses.items())}}
    with atomic_write(path) as fh:
        json.dump(payload, fh, indent=2)
