"""Per-frame feature files in OpenFace 2.x CSV format (``features/<extractor>.csv``).

Our files use exactly OpenFace's column names, order and separator (a comma followed by a space),
so OpenFace's own ``FeatureExtraction`` output can stand in for our extractors and the other way
round.  We write, in this order, the groups we have::

    frame, face_id, timestamp, confidence, success,
    pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz,
    x_0..x_67, y_0..y_67, X_0..X_67, Y_0..Y_67, Z_0..Z_67,
    AU01_r .. AU45_r (the 17 of :data:`faceapp.data.observation.AU_NAMES`)

``frame`` is the 1-based row number, as in OpenFace.  Numbers are written as the shortest text that
reads back to the same float (Python ``repr``), so a file read and written again is unchanged;
extractors round their output to a sensible precision (e.g. 0.001 mm) to keep files small.  On rows
with ``success = 0`` the values mean nothing: OpenFace writes zeros there, and so do we; readers
mask those rows (:meth:`FeatureTable.observations` gives failed observations, and
:func:`faceapp.features.kinds.build` gives NaN rows).

Reading is forgiving where OpenFace versions differ and strict where data would be wrong:

- spaces after commas (OpenFace) or none (other tools) are both fine;
- ``face_id`` may be missing (OpenFace 2.0) and image output (``FaceLandmarkImg``) has
  ``face, confidence`` instead of ``frame, ..., success``: every row is then a found face;
- extra OpenFace columns (gaze, eye landmarks, shape parameters, ``AUxx_c``) are kept, in their
  order, and written back when a table read from a file is written again;
- a group that is present only in part (say ``X_0..X_67`` without ``Z_*``) is an error naming the
  missing columns, and so is a group a caller requires;
- an unfinished last line (a killed extraction) is dropped; any other bad row is an error naming the
  file, line, column and value.

This module holds the rows in memory (:class:`FeatureTable`) and reads files; the column layout is
:mod:`faceapp.data.featurecolumns` and writing (whole files, or appending during an extraction) is
:mod:`faceapp.data.featurewriter`.
"""
from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from faceapp.data.featurecolumns import COLUMNS, FRAME_COLUMNS, GROUP_LABELS, GROUPS, describe_columns
from faceapp.data.observation import N_LANDMARKS, Observation
from faceapp.util.errors import UserError
from faceapp.util.untrusted import read_regular_text

MAX_FEATURE_FILE_BYTES = 8 << 30
"""The feature file of the largest dataset (1,000,000 rows) is about 6 GB; only regular files are read."""
MAX_FEATURE_ABS = 1e6
"""Largest magnitude of a pose, landmark or AU value on a row with a face: pixels of a 64-megapixel
image, millimetres of a face metres away and AU intensities are all far below it."""

_NAN_TOKEN = re.compile(r"^[-+]?(nan(\(.*\))?|1\.#(ind|qnan))$", re.IGNORECASE)


@dataclass
class FeatureTable:
    """The rows of a feature file as numpy arrays, one column per OpenFace column.

    ``columns`` keeps the file's column order (so writing the table back reproduces the file) and
    ``data`` maps each name to an ``(n,)`` float array.  The typed properties stack the groups:
    ``landmarks_2d`` is ``(n, 68, 2)``, ``landmarks_3d`` ``(n, 68, 3)``, ``pose_t``/``pose_r``
    ``(n, 3)``, ``aus`` ``(n, 17)``; they raise :class:`UserError` naming the missing columns when
    the file does not have the group.  ``source`` names the file in messages.
    """

    columns: list[str]
    data: dict[str, np.ndarray]
    source: str = "features"
    _cache: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.success.shape[0])

    # -- per-row columns --------------------------------------------------------------------------
    @property
    def success(self) -> np.ndarray:
        """``(n,)`` bool.  Files without a ``success`` column (image output) count every row."""
        if "success" in self.data:
            return self.data["success"] > 0.5
        n = len(next(iter(self.data.values()))) if self.data else 0
        return np.ones(n, dtype=bool)

    @property
    def frame(self) -> np.ndarray:
        """``(n,)`` int: the ``frame`` column, or the 1-based row number when absent."""
        if "frame" in self.data:
            return self.data["frame"].astype(np.int64)
        return np.arange(1, len(self) + 1, dtype=np.int64)

    @property
    def face_id(self) -> np.ndarray:
        for name in ("face_id", "face"):
            if name in self.data:
                return self.data[name].astype(np.int64)
        return np.zeros(len(self), dtype=np.int64)

    @property
    def timestamp(self) -> np.ndarray:
        return self.data["timestamp"] if "timestamp" in self.data else np.zeros(len(self))

    @property
    def confidence(self) -> np.ndarray:
        if "confidence" in self.data:
            return self.data["confidence"]
        return self.success.astype(float)

    # -- groups -----------------------------------------------------------------------------------
    def has(self, group: str) -> bool:
        """Whether the file has every column of ``group`` (see :data:`GROUPS`)."""
        return all(c in self.data for c in GROUPS[group])

    @property
    def groups(self) -> list[str]:
        """The feature groups present, in OpenFace order."""
        return [g for g in GROUPS if self.has(g)]

    def require(self, *groups: str, why: str = "") -> None:
        """Raise :class:`UserError` naming the missing columns of any absent group."""
        missing = [c for g in groups for c in GROUPS[g] if c not in self.data]
        if missing:
            need = f" ({why})" if why else ""
            raise UserError(f"{self.source}: missing column(s) {describe_columns(missing)}{need}")

    def group(self, name: str) -> np.ndarray:
        """``(n, len(columns))`` array of one group's columns, in column order."""
        if name not in self._cache:
            self.require(name)
            self._cache[name] = np.column_stack([self.data[c] for c in GROUPS[name]]) if len(self) \
                else np.zeros((0, len(GROUPS[name])))
        return self._cache[name]

    @property
    def pose_t(self) -> np.ndarray:
        return self.group("pose")[:, :3]

    @property
    def pose_r(self) -> np.ndarray:
        return self.group("pose")[:, 3:]

    @property
    def landmarks_2d(self) -> np.ndarray:
        g = self.group("landmarks_2d")
        return np.stack([g[:, :N_LANDMARKS], g[:, N_LANDMARKS:]], axis=-1)

    @property
    def landmarks_3d(self) -> np.ndarray:
        g = self.group("landmarks_3d")
        n = N_LANDMARKS
        return np.stack([g[:, :n], g[:, n:2 * n], g[:, 2 * n:]], axis=-1)

    @property
    def aus(self) -> np.ndarray:
        return self.group("aus")

    # -- conversions ------------------------------------------------------------------------------
    def observations(self) -> list[Observation]:
        """One :class:`Observation` per row; rows with ``success = 0`` become failed observations
        (NaN arrays) whatever values the file holds there.  Absent groups stay NaN."""
        ok, conf, frame, ts = self.success, self.confidence, self.frame, self.timestamp
        l2 = self.landmarks_2d if self.has("landmarks_2d") else None
        l3 = self.landmarks_3d if self.has("landmarks_3d") else None
        pt = self.pose_t if self.has("pose") else None
        pr = self.pose_r if self.has("pose") else None
        au = self.aus if self.has("aus") else None
        out = []
        for i in range(len(self)):
            if not ok[i]:
                out.append(Observation.failed(frame=int(frame[i]), timestamp=float(ts[i])))
                continue
            obs = Observation(success=True, confidence=float(conf[i]), frame=int(frame[i]),
                              timestamp=float(ts[i]))
            if l2 is not None:
                obs.landmarks_2d = l2[i].copy()
                obs.face_box = _box(l2[i])
            if l3 is not None:
                obs.landmarks_3d = l3[i].copy()
            if pt is not None:
                obs.pose_t = pt[i].copy()
                obs.pose_r = pr[i].copy()
            if au is not None:
                obs.aus = au[i].copy()
            out.append(obs)
        return out

    def rows(self, index: Sequence[int] | np.ndarray) -> "FeatureTable":
        """A table of some rows (e.g. the frames of one hold), same columns."""
        idx = np.asarray(index, dtype=np.int64)
        return FeatureTable(list(self.columns), {c: v[idx] for c, v in self.data.items()}, self.source)

    @classmethod
    def from_observations(cls, observations: Iterable[Observation], source: str = "observations",
                          start_frame: int = 1) -> "FeatureTable":
        """The table :func:`~faceapp.data.featurewriter.write_features` would write for these
        observations."""
        obs = list(observations)
        mat = np.array([_row_values(o, start_frame + i) for i, o in enumerate(obs)], dtype=float) \
            if obs else np.zeros((0, len(COLUMNS)))
        return cls(list(COLUMNS), {c: mat[:, j].copy() for j, c in enumerate(COLUMNS)}, source)


def _box(l2: np.ndarray) -> tuple[float, float, float, float] | None:
    if not np.isfinite(l2).all():
        return None
    x0, y0 = l2.min(axis=0)
    x1, y1 = l2.max(axis=0)
    return float(x0), float(y0), float(x1 - x0), float(y1 - y0)


def _row_values(obs: Observation, frame: int) -> list[float]:
    """Values of one row in :data:`~faceapp.data.featurecolumns.COLUMNS` order; failed rows are zeros,
    as in OpenFace."""
    n_feat = len(COLUMNS) - len(FRAME_COLUMNS)
    if not obs.success:
        return [float(frame), 0.0, float(obs.timestamp), 0.0, 0.0] + [0.0] * n_feat
    l2 = np.asarray(obs.landmarks_2d, dtype=float).reshape(N_LANDMARKS, 2)
    l3 = np.asarray(obs.landmarks_3d, dtype=float).reshape(N_LANDMARKS, 3)
    values = np.concatenate([np.asarray(obs.pose_t, float).ravel(), np.asarray(obs.pose_r, float).ravel(),
                             l2[:, 0], l2[:, 1], l3[:, 0], l3[:, 1], l3[:, 2],
                             np.asarray(obs.aus, float).ravel()])
    if values.shape[0] != n_feat:
        raise ValueError(f"observation of frame {frame} has {values.shape[0]} feature values, "
                         f"expected {n_feat}")
    return [float(frame), 0.0, float(obs.timestamp), float(obs.confidence), 1.0] + values.tolist()


# -- reading ----------------------------------------------------------------------------------------

def read_features(path: str | Path, require: Sequence[str] = ()) -> FeatureTable:
    """Read an OpenFace 2.x CSV (ours, ``FeatureExtraction`` or ``FaceLandmarkImg`` output).

    ``require`` names groups of :data:`GROUPS` that must be present; a missing or partial group is
    a :class:`UserError` naming the file and the missing columns.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(f"feature file {path} does not exist")
    if path.is_dir():
        raise UserError(f"{path} is a folder, not a feature file")
    try:
        text = read_regular_text(path, MAX_FEATURE_FILE_BYTES, "feature file", encoding="utf-8-sig")
    except FileNotFoundError:
        raise UserError(f"feature file {path} does not exist") from None
    return parse_features(text, str(path), require=require)


def parse_features(text: str, source: str = "features", require: Sequence[str] = ()) -> FeatureTable:
    """:func:`read_features` on text already in memory."""
    lines = text.split("\n")
    header_text = lines[0].rstrip("\r")
    if not header_text.strip():
        raise UserError(f"{source}: empty file (no header line)")
    columns = [c.strip() for c in header_text.split(",")]
    if "" in columns:
        raise UserError(f"{source}: the header has an empty column name (line 1: {header_text[:80]!r})")
    dup = sorted({c for c in columns if columns.count(c) > 1})
    if dup:
        raise UserError(f"{source}: duplicate column(s) {', '.join(dup)}")
    if not any(c in columns for cols in GROUPS.values() for c in cols):
        raise UserError(f"{source}: not an OpenFace feature file: none of the columns pose_Tx, x_0, X_0, "
                        f"AU01_r is present (header starts {header_text[:60]!r})")
    body = [ln.rstrip("\r") for ln in lines[1:]]
    while body and not body[-1].strip():
        body.pop()
    ncol = len(columns)
    # A last line cut short by an interrupted writer is dropped; anything else is reported.
    if body and not text.endswith("\n") and body[-1].count(",") + 1 != ncol:
        body.pop()
    mat = _parse_body(body, ncol, columns, source)
    table = FeatureTable(columns, {c: mat[:, j].copy() for j, c in enumerate(columns)}, source)
    for g, cols in GROUPS.items():
        present = [c for c in cols if c in table.data]
        if present and len(present) != len(cols):
            missing = [c for c in cols if c not in table.data]
            raise UserError(f"{source}: the {GROUP_LABELS[g]} columns are incomplete: missing "
                            f"{describe_columns(missing)}")
    table.require(*require)
    _check_magnitudes(table, source)
    return table


def _check_magnitudes(table: FeatureTable, source: str) -> None:
    """Refuse a row with a face whose pose, landmark or AU value is infinite or beyond
    :data:`MAX_FEATURE_ABS`: no camera measures that, and a learner fed 1e308 overflows to NaN or a
    traceback.  NaN stays allowed: it means "not measured" (OpenFace writes it) and such frames are
    left out of hold averages.  Rows without a face (``success = 0``) are not looked at."""
    ok = table.success
    if not ok.any():
        return
    for cols in GROUPS.values():
        for c in cols:
            v = table.data.get(c)
            if v is None:
                continue
            bad = ok & (np.abs(v) > MAX_FEATURE_ABS)  # NaN compares False; inf is caught
            if bad.any():
                r = int(np.flatnonzero(bad)[0])
                raise UserError(f"{source}, line {r + 2}, column {c}: {float(v[r]):g} is not a plausible measurement "
                                f"(beyond +-{MAX_FEATURE_ABS:g}); the file is damaged or was edited: extract "
                                "the features again")


def _parse_body(body: list[str], ncol: int, columns: list[str], source: str) -> np.ndarray:
    if not body:
        return np.zeros((0, ncol))
    try:
        mat = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2, dtype=float,
                         comments=None)
        if mat.shape[1] == ncol:
            return mat
    except ValueError:
        pass
    return _parse_slow(body, ncol, columns, source)


def _parse_slow(body: list[str], ncol: int, columns: list[str], source: str) -> np.ndarray:
    """Line-by-line parse that accepts OpenFace's odd NaN spellings and names any bad field."""
    mat = np.empty((len(body), ncol))
    for i, line in enumerate(body):
        fields = line.split(",")
        if len(fields) != ncol:
            raise UserError(f"{source}, line {i + 2}: expected {ncol} values (one per header column), "
                            f"found {len(fields)}")
        for j, f in enumerate(fields):
            s = f.strip()
            try:
                mat[i, j] = float(s)
            except ValueError:
                if _NAN_TOKEN.match(s):
                    mat[i, j] = np.nan
                else:
                    raise UserError(f"{source}, line {i + 2}, column {columns[j]}: {s!r} is not a number") \
                        from None
    return mat
