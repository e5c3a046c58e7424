"""Writing feature files (OpenFace 2.x CSV, see :mod:`faceapp.data.featurefile`): a whole file
replaced at once, or rows appended as an extraction goes, so that an interrupted run can resume.

Numbers are written as the shortest text that reads back to the same float (Python ``repr``), so a
file read and written again is unchanged.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from faceapp.data.featurecolumns import COLUMNS, INT_COLUMNS, SEP
from faceapp.data.featurefile import FeatureTable
from faceapp.data.observation import Observation
from faceapp.util.errors import UserError
from faceapp.util.files import atomic_write


def format_rows(table: FeatureTable) -> str:
    """The text of a table's rows (no header), one line per row, newline-terminated."""
    cols = table.columns
    if not len(table):
        return ""
    mat = np.column_stack([table.data[c] for c in cols])
    lines = []
    int_cols = [j for j, c in enumerate(cols) if c in INT_COLUMNS]
    for row in mat.tolist():
        fields = [repr(v) for v in row]
        for j in int_cols:
            if np.isfinite(row[j]) and row[j].is_integer():
                fields[j] = str(int(row[j]))
        lines.append(SEP.join(fields))
    return "\n".join(lines) + "\n"


def header_line(columns: Sequence[str]) -> str:
    return SEP.join(columns) + "\n"


def write_features(path: str | Path, source: FeatureTable | Iterable[Observation]) -> Path:
    """Write observations (or a table read earlier) as an OpenFace 2.x CSV.

    The file is written to a temporary name beside ``path`` and renamed, so an existing file is
    replaced whole or not at all.  Returns the path.
    """
    path = Path(path)
    table = source if isinstance(source, FeatureTable) else FeatureTable.from_observations(source)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, newline="\n") as fh:
            fh.write(header_line(table.columns))
            fh.write(format_rows(table))
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc}") from None
    return path


class FeatureAppender:
    """Appends observation rows to a feature file, for extraction that can be resumed.

    A new file gets the header first.  An existing file must have our header; rows continue its
    ``frame`` numbering.  A half-written last line (a killed run) is cut off first.  Each
    :meth:`append` writes whole lines and flushes, so an interruption loses at most the line being
    written.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.rows = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists() and self.path.stat().st_size > 0:
                self.rows = _repair_for_append(self.path)
                self._fh = open(self.path, "a", encoding="utf-8", newline="\n")
            else:
                self._fh = open(self.path, "w", encoding="utf-8", newline="\n")
                self._fh.write(header_line(COLUMNS))
                self._fh.flush()
        except OSError as exc:
            raise UserError(f"cannot write {self.path}: {exc}") from None

    def append(self, observations: Sequence[Observation]) -> None:
        if not observations:
            return
        table = FeatureTable.from_observations(observations, start_frame=self.rows + 1)
        self._fh.write(format_rows(table))
        self._fh.flush()
        self.rows += len(observations)

    def append_text(self, text: str, rows: int) -> None:
        """Append ``rows`` lines formatted elsewhere (:func:`format_rows` with ``start_frame`` =
        :attr:`rows` + 1, e.g. by an extraction worker process)."""
        if not rows:
            return
        self._fh.write(text)
        self._fh.flush()
        self.rows += rows

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    def __enter__(self) -> "FeatureAppender":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _repair_for_append(path: Path) -> int:
    """Check an existing file's header, cut an unfinished last line, return the complete rows."""
    with open(path, "rb") as fh:
        data = fh.read()
    first = data.split(b"\n", 1)[0].decode("utf-8", "replace")
    header = [c.strip() for c in first.split(",")]
    if header != list(COLUMNS):
        raise UserError(f"{path} exists but was not written by faceapp's extractor (its columns differ); "
                        "move it away or delete it to extract again")
    if not data.endswith(b"\n"):
        cut = data.rfind(b"\n") + 1
        with open(path, "r+b") as fh:
            fh.truncate(cut)
        data = data[:cut]
    return max(0, data.count(b"\n") - 1)
