"""Continuing an interrupted recording: is it the same head, and bringing the folder back to whole rows.

A resume rebuilds the same schedule from the stored parameters, cuts a half-written last row, drops
rows whose frame file is missing (power loss before an fsync), trims the feature file to the same
row count, deletes frame files of rows not committed, and checks that every kept row matches the
schedule; the recording then continues at the next row (see :mod:`faceapp.data.record.loop`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from faceapp.data.dataset import FRAMES_DIR, SAMPLES_FILE, frame_name, read_samples, samples_header
from faceapp.data.record.writer import line_offsets, truncate, truth_path
from faceapp.data.schedule import Schedule
from faceapp.hardware.head import Head
from faceapp.util.errors import UserError


def same_actuators(a: Head, b: Head) -> list[str]:
    """Differences that would make a resumed recording inconsistent (head name, actuator names, order,
    channels, limits, neutral, learn flags, mirror links)."""
    diffs = []
    if a.name != b.name:  # same actuators under another name is still another head (dataset.json says so)
        diffs.append(f"head name: recorded {a.name!r}, now {b.name!r}")
    if a.names != b.names:
        return diffs + [f"actuators differ: recorded {', '.join(a.names)}; now {', '.join(b.names)}"]
    for x, y in zip(a.actuators, b.actuators):
        for attr in ("channel", "min", "max", "neutral", "learn", "mirror", "mirror_invert"):
            if getattr(x, attr) != getattr(y, attr):
                diffs.append(f"{x.name}.{attr}: recorded {getattr(x, attr)!r}, now {getattr(y, attr)!r}")
    return diffs


def check_same_head(stored: Head, head: Head, folder: Path) -> None:
    """Refuse to continue a dataset with a head that differs from the one it was recorded with."""
    diffs = same_actuators(stored, head)
    if diffs:
        raise UserError(f"cannot resume: head {head.name!r} does not match the head {folder} was recorded "
                        "with:\n  " + "\n  ".join(diffs))


def repair(folder: Path, schedule: Schedule, ext: str) -> int:
    """Bring samples.csv, features and frames/ to the same whole-row count; return it.

    The caller holds the folder's lock."""
    head = schedule.head
    samples = folder / SAMPLES_FILE
    header = ",".join(samples_header(head.names))
    if not samples.exists():
        raise UserError(f"{samples} is missing; cannot resume")
    offsets = line_offsets(samples)
    with open(samples, "rb") as fh:
        first = fh.readline().decode("utf-8", "replace").rstrip("\r\n")
    if first != header:
        raise UserError(f"{samples}: header does not match the recorded head; cannot resume")
    rows = len(offsets) - 1  # complete data rows
    names = check_rows(samples, schedule, rows, ext)
    for r in range(rows):  # a row whose frame never reached the disk (power loss) and all after it
        p = folder / FRAMES_DIR / names[r]
        if not p.is_file() or p.stat().st_size == 0:
            rows = r
            break
    truth = truth_path(folder)
    if truth.exists():
        t_off = line_offsets(truth)
        rows = min(rows, len(t_off) - 1)
        truncate(truth, t_off[rows])
    truncate(samples, offsets[rows])
    frames = folder / FRAMES_DIR
    frames.mkdir(exist_ok=True)
    for p in frames.iterdir():  # frames of rows that were never committed
        stem = p.name.split(".")[0]
        if stem.isdigit() and int(stem) >= rows and p.name.endswith("." + ext):
            p.unlink()
    return rows


def check_rows(samples: Path, schedule: Schedule, rows: int, ext: str) -> list[str]:
    """Every kept row must be the schedule's row: same step, kind, index, values, frame name.
    Returns the frame names of the schedule's first ``rows`` rows."""
    s = read_samples(samples, schedule.head.names)
    if rows > schedule.total_frames:
        raise UserError(f"{samples} has {rows} rows, more than the schedule's {schedule.total_frames}")
    exp = expected_rows(schedule, rows, ext)
    for name, got, want in [("step", s.step[:rows], exp["step"]), ("kind", s.kind[:rows], exp["kind"]),
                            ("index", s.index[:rows], exp["index"])]:
        bad = np.flatnonzero(got != want)
        if bad.size:
            raise UserError(f"{samples}, line {bad[0] + 2}: {name} does not match the stored schedule "
                            "(seed/protocol); cannot resume this dataset")
    bad = np.flatnonzero(s.frame[:rows].astype(str) != exp["frame"].astype(str))
    if bad.size:
        raise UserError(f"{samples}, line {bad[0] + 2}: frame name {s.frame[bad[0]]!r} is not the expected "
                        f"{exp['frame'][bad[0]]!r}; cannot resume this dataset")
    bad = np.flatnonzero(~np.isclose(s.values[:rows], exp["values"]).all(axis=1))
    if bad.size:
        raise UserError(f"{samples}, line {bad[0] + 2}: commanded values do not match the stored "
                        "schedule; cannot resume this dataset")
    return list(exp["frame"])


def expected_rows(schedule: Schedule, rows: int, ext: str) -> dict[str, np.ndarray]:
    """The first ``rows`` samples.csv rows the schedule makes, as arrays."""
    step, kind, index, values, frame = [], [], [], [], []
    for s in schedule.steps:
        if s.row >= rows:
            break
        for i in range(min(s.frames, rows - s.row)):
            step.append(s.step)
            kind.append(s.kind)
            index.append(i)
            values.append(s.values)
            frame.append(frame_name(s.row + i, ext))
    n = len(step)
    return {"step": np.array(step, dtype=np.int64), "kind": np.array(kind, dtype="<U7"),
            "index": np.array(index, dtype=np.int64),
            "values": np.array(values, dtype=float).reshape(n, len(schedule.head)), "frame": np.array(frame)}
