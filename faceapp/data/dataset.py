"""A recorded dataset folder (DESIGN.md "Data on disk"): reading it, and the pieces that write it.

Layout::

    D/dataset.json          format 1: status, counts, head description, protocol + params, seed,
                            camera, transport, frames format, app version, recording sessions
    D/samples.csv           step,kind,index,time,<one column per actuator, channel order>,frame
    D/frames/000000.jpg     one image per samples.csv row (JPEG quality 95 by default, or PNG)
    D/features/<name>.csv   one row per samples.csv row, same order, OpenFace 2.x columns

``samples.csv`` is append-only; every row is written whole after its frame file is on disk, so a
killed recording leaves complete rows (plus at most one half-written last line, which readers skip
and ``--resume`` cuts off).  ``time`` is seconds since the recording started, on the transport's
clock (virtual for the simulated head).  ``dataset.json`` is replaced atomically (temporary file,
fsync, rename), never edited in place.

Readers use :class:`Dataset`::

    ds = Dataset.open("D")                # UserError naming the file if missing or broken
    ds.head                               # the Head the dataset was recorded with
    s = ds.samples()                      # Samples: .values (n, n_actuators), .kind, .step, ...
    for hold in ds.holds():               # static holds: .step, .kind, .rows, .values
        frames = [ds.frame_path(s.frame[r]) for r in hold.rows]
    ds.features_path("dlib68")            # D/features/dlib68.csv
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from faceapp.util.errors import HeadFileError, UserError
from faceapp.hardware.head import Head, head_from_dict
from faceapp.util.files import atomic_write, json_default

FORMAT = 1
META_FILE = "dataset.json"
SAMPLES_FILE = "samples.csv"
FRAMES_DIR = "frames"
FEATURES_DIR = "features"
STATUSES = ("recording", "complete", "aborted")
FIXED_COLUMNS = ("step", "kind", "index", "time")
KINDS = ("neutral", "interp", "random")
HOLD_KINDS = ("neutral", "random")


@dataclass(frozen=True)
class Samples:
    """The rows of ``samples.csv`` as arrays (row ``i`` of every array is row ``i`` of the file)."""

    names: tuple[str, ...]  # actuator names, column order of ``values``
    step: np.ndarray        # (n,) int: schedule step; all frames of a static hold share it
    kind: np.ndarray        # (n,) str: neutral | interp | random
    index: np.ndarray       # (n,) int: frame index within its step
    time: np.ndarray        # (n,) float: seconds since the recording started
    values: np.ndarray      # (n, n_actuators) float: commanded values
    frame: np.ndarray       # (n,) str: file name relative to frames/

    def __len__(self) -> int:
        return int(self.step.shape[0])

    def column(self, name: str) -> np.ndarray:
        """Commanded values of one actuator."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no actuator {name!r}; actuators: {', '.join(self.names)}") from None

    def rows(self, kind: str) -> np.ndarray:
        """Row numbers of one kind."""
        return np.flatnonzero(self.kind == kind)


@dataclass(frozen=True)
class Hold:
    """One static hold (a neutral or random pose filmed for several frames)."""

    step: int
    kind: str
    rows: np.ndarray      # samples.csv row numbers of its frames
    values: np.ndarray    # (n_actuators,) commanded values


class Dataset:
    """A dataset folder opened for reading."""

    def __init__(self, path: Path, meta: dict[str, Any]):
        self.path = path
        self.meta = meta
        self._head: Head | None = None
        self._samples: Samples | None = None

    @classmethod
    def open(cls, path: str | Path) -> "Dataset":
        """Open a folder; raises :class:`UserError` naming the missing or broken file."""
        path = Path(path)
        if not path.exists():
            raise UserError(f"dataset folder {path} does not exist")
        if not path.is_dir():
            raise UserError(f"{path} is not a dataset folder (it is a file)")
        meta = read_meta(path)
        return cls(path, meta)

    # -- metadata ---------------------------------------------------------------------------------
    @property
    def status(self) -> str:
        return str(self.meta.get("status", ""))

    @property
    def complete(self) -> bool:
        return self.status == "complete"

    @property
    def head(self) -> Head:
        """The head as recorded (rebuilt from the stored description, not from today's registry)."""
        if self._head is None:
            try:
                self._head = head_from_dict(self.meta["head"], source=str(self.path / META_FILE))
            except HeadFileError as exc:
                raise UserError(f"{self.path / META_FILE}: stored head description is invalid:\n{exc}") from None
        return self._head

    @property
    def actuator_names(self) -> list[str]:
        return self.head.names

    @property
    def learned_names(self) -> list[str]:
        return self.head.learned_names

    @property
    def protocol(self) -> dict[str, Any]:
        return dict(self.meta.get("protocol", {}))

    @property
    def seed(self) -> int | None:
        return self.meta.get("seed")

    # -- files ------------------------------------------------------------------------------------
    @property
    def samples_path(self) -> Path:
        return self.path / SAMPLES_FILE

    @property
    def frames_dir(self) -> Path:
        return self.path / FRAMES_DIR

    @property
    def features_dir(self) -> Path:
        return self.path / FEATURES_DIR

    def frame_path(self, name: str | int) -> Path:
        """Path of a frame by its file name (the ``frame`` column) or by row number."""
        if isinstance(name, (int, np.integer)):
            name = str(self.samples().frame[int(name)])
        return self.frames_dir / name

    def features_path(self, extractor: str) -> Path:
        """Where the features of one extractor live (``features/<extractor>.csv``); may not exist."""
        return self.features_dir / f"{extractor}.csv"

    def feature_extractors(self) -> list[str]:
        """Extractors whose feature file exists, e.g. ``['sim']`` for a simulated recording."""
        if not self.features_dir.is_dir():
            return []
        return sorted(p.stem for p in self.features_dir.glob("*.csv"))

    # -- rows -------------------------------------------------------------------------------------
    def samples(self) -> Samples:
        """All complete rows of ``samples.csv`` (a half-written last line is skipped)."""
        if self._samples is None:
            self._samples = read_samples(self.samples_path, self.actuator_names)
        return self._samples

    def holds(self, kinds: Sequence[str] = HOLD_KINDS) -> list[Hold]:
        """Static holds in recording order, each with the rows of its frames."""
        s = self.samples()
        out: list[Hold] = []
        if not len(s):
            return out
        wanted = np.isin(s.kind, list(kinds))
        # A hold is a run of consecutive rows with the same step.
        bounds = np.flatnonzero(np.diff(s.step)) + 1
        for rows in np.split(np.arange(len(s)), bounds):
            r0 = rows[0]
            if wanted[r0]:
                out.append(Hold(step=int(s.step[r0]), kind=str(s.kind[r0]), rows=rows,
                                values=s.values[r0].copy()))
        return out

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, status={self.status!r})"


# -- reading ----------------------------------------------------------------------------------------

def read_meta(folder: Path) -> dict[str, Any]:
    """``dataset.json`` parsed and checked for the fields every reader relies on."""
    f = folder / META_FILE
    if not f.exists():
        raise UserError(f"{folder} is not a dataset: {META_FILE} is missing")
    try:
        meta = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read {f}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise UserError(f"{f} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise UserError(f"{f}: expected a JSON object")
    fmt = meta.get("format")
    if fmt != FORMAT:
        raise UserError(f"{f}: format {fmt!r} is not supported (this faceapp reads format {FORMAT})")
    if meta.get("status") not in STATUSES:
        raise UserError(f"{f}: status must be one of {', '.join(STATUSES)}, got {meta.get('status')!r}")
    if not isinstance(meta.get("head"), dict):
        raise UserError(f"{f}: the head description ('head') is missing")
    return meta


def samples_header(names: Sequence[str]) -> list[str]:
    return [*FIXED_COLUMNS, *names, "frame"]


def read_samples(path: Path, names: Sequence[str]) -> Samples:
    """Parse ``samples.csv``; every problem names the file and line."""
    names = tuple(names)
    if not path.exists():
        raise UserError(f"{path} is missing")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read {path}: {exc}") from None
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # half-written last row of an interrupted recording
    lines = text.splitlines()
    if not lines:
        raise UserError(f"{path} is empty (no header)")
    want = samples_header(names)
    header = next(csv.reader([lines[0]]))
    if header != want:
        raise UserError(f"{path}: header does not match the dataset's head; expected "
                        f"{','.join(want)}, found {','.join(header)}")
    n, na = len(lines) - 1, len(names)
    step = np.empty(n, dtype=np.int64)
    index = np.empty(n, dtype=np.int64)
    time = np.empty(n, dtype=float)
    values = np.empty((n, na), dtype=float)
    kind: list[str] = []
    frame: list[str] = []
    for i, row in enumerate(csv.reader(lines[1:])):
        line = i + 2
        if len(row) != len(want):
            raise UserError(f"{path}, line {line}: expected {len(want)} columns, found {len(row)}")
        try:
            step[i] = int(row[0])
            index[i] = int(row[2])
            time[i] = float(row[3])
            values[i] = [float(v) for v in row[4:4 + na]]
        except ValueError as exc:
            raise UserError(f"{path}, line {line}: {exc}") from None
        if row[1] not in KINDS:
            raise UserError(f"{path}, line {line}: kind must be one of {', '.join(KINDS)}, got {row[1]!r}")
        kind.append(row[1])
        frame.append(row[-1])
    return Samples(names=names, step=step, kind=np.array(kind, dtype="<U7"), index=index, time=time,
                   values=values, frame=np.array(frame, dtype=object))


# -- writing ----------------------------------------------------------------------------------------

def write_meta(folder: Path, meta: Mapping[str, Any]) -> None:
    """Replace ``dataset.json`` atomically: a reader sees the old or the new file, never half."""
    data = (json.dumps(meta, indent=2, default=json_default) + "\n").encode("utf-8")
    with atomic_write(folder / META_FILE, binary=True) as fh:
        fh.write(data)
    fsync_dir(folder)


def fsync_dir(folder: Path) -> None:
    """Make a rename or a new file in ``folder`` durable (a no-op where directories can't be synced)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def format_value(v: float) -> str:
    """Commanded values as written to samples.csv: whole numbers without a decimal point."""
    v = float(v)
    return str(int(v)) if v.is_integer() else repr(v)


def format_sample_row(step: int, kind: str, index: int, time: float, values: Sequence[float],
                      frame: str) -> str:
    return ",".join([str(step), kind, str(index), f"{time:.6f}", *map(format_value, values), frame]) + "\n"


def frame_name(row: int, ext: str) -> str:
    """File name of row ``row``'s frame: fixed by the row number, so a resume rewrites the same name."""
    return f"{row:06d}.{ext}"


