"""Extracting features for every frame of a dataset, resumably: ``features/<extractor>.csv``.

The feature file has one row per ``samples.csv`` row, in the same order (OpenFace 2.x columns, see
:mod:`faceapp.data.featurefile`).  Rows are appended as frames are done, so an interrupted extraction
keeps what it wrote; running it again continues after the last complete row (a half-written last
line is cut off first).  Nothing already written is rewritten.

Resuming is not bit-identical to one uninterrupted run.  Rows before the resume point are kept
byte for byte and the finished file has one row per sample.  A stateful extractor (``dlib68``) is
first shown the first frames again, so its neutral-face AU baseline is rebuilt from the same faces;
if the resume point falls inside those first frames, the replay simply runs on to it and nothing
differs.  Otherwise tracking restarts at the resume point (from the frame before it), so every row
after it can differ from an uninterrupted run by a few pixels of landmark position, and the AU
estimates, computed from those landmarks, noticeably (up to ~2 intensity units).  For bit-identical
results, move the features file away and extract again from scratch.

An extractor that can do many frames at once (``extract_files(paths)``, e.g. OpenFace's
``FeatureExtraction`` on an image sequence) gets all remaining frames in one call; the others get
one :class:`~faceapp.hardware.camera.Frame` at a time, with the next JPEG decoded on a second thread.

A missing frame file is an error (the dataset is incomplete; nothing is written for it).  A frame
file that exists but cannot be decoded gets a ``success = 0`` row and is reported, so one damaged
image does not block the other 18,000.

Progress goes to an ``on_progress(done, total)`` callback (rows done out of the rows of
``samples.csv``) and, for the terminal, an optional progress line; setting ``stop`` ends the run
after the frame in hand, with every row so far written, so the next run resumes there.  A
many-frames-at-once extractor reports once, at the end, and is not stopped midway.
"""
from __future__ import annotations

import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, TextIO

import cv2
import numpy as np

from faceapp.hardware.camera import Frame
from faceapp.data.dataset import Dataset
from faceapp.util.errors import UserError
from faceapp.features.extractor import Extractor, ExtractorKind
from faceapp.data.featurewriter import FeatureAppender
from faceapp.data.observation import Observation
from faceapp.plugins import Registries, registries
from faceapp.util.progress import Progress

FLUSH_ROWS = 20
"""Rows buffered before they are appended (the file is flushed after each append)."""

OnProgress = Callable[[int, int], None]
"""``on_progress(done, total)``: rows of the feature file done out of the dataset's samples."""


@dataclass
class ExtractionResult:
    """What an extraction run did."""

    dataset: str
    extractor: str
    features: str            # path of the feature file
    rows: int                # rows in samples.csv
    rows_before: int         # complete rows the feature file already had
    written: int             # rows written by this run
    faces: int               # of those, rows with a face
    unreadable: list[str] = field(default_factory=list)  # frame files that could not be decoded
    seconds: float = 0.0     # time spent on the frames (after the extractor was created)
    stopped: bool = False    # ``stop`` was set before the last frame

    @property
    def complete(self) -> bool:
        return self.rows_before + self.written == self.rows

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["complete"] = self.complete
        d["ms_per_frame"] = round(1000.0 * self.seconds / self.written, 3) if self.written else None
        return d


def extractor_kind(name: str, reg: Registries | None = None) -> ExtractorKind:
    """The registered extractor, refused with its own message when it cannot run here."""
    reg = reg or registries()
    kind = reg.extractors.get(name)
    msg = kind.available()
    if msg:
        raise UserError(f"extractor {name!r} is not available: {msg}")
    return kind


def _require_frame(path: Path) -> None:
    if not path.is_file():
        raise UserError(f"frame file {path} is missing; the dataset is incomplete")


def read_frame(path: Path) -> np.ndarray | None:
    """A frame image as BGR uint8; ``None`` if the file exists but cannot be decoded."""
    _require_frame(path)
    return cv2.imread(str(path), cv2.IMREAD_COLOR)


def extract_dataset(folder: str | Path, extractor: str, reg: Registries | None = None,
                    progress: bool = True, stream: TextIO | None = None,
                    options: dict[str, Any] | None = None, on_progress: OnProgress | None = None,
                    stop: threading.Event | None = None) -> ExtractionResult:
    """Extract (or continue extracting) ``features/<extractor>.csv`` of a dataset folder.

    ``progress`` draws a progress line on ``stream`` (stderr by default); ``options`` go to the
    extractor; ``on_progress`` and ``stop`` are for a caller that shows and cancels the work (see
    the module docstring)."""
    ds = Dataset.open(folder)
    samples = ds.samples()
    n = len(samples)
    kind = extractor_kind(extractor, reg)
    out = ds.features_path(extractor)
    stream = stream if stream is not None else sys.stderr
    with FeatureAppender(out) as app:
        done = app.rows
        if done > n:
            raise UserError(f"{out} has {done} rows but {ds.samples_path} has only {n}; it belongs to "
                            "another recording: move it away to extract again")
        result = ExtractionResult(str(ds.path), extractor, str(out), n, done, 0, 0)
        if done == n:
            return result
        ex = kind.create(**(options or {}))
        t0 = time.perf_counter()  # frames only: loading a model is not per-frame work
        try:
            paths = [ds.frame_path(str(name)) for name in samples.frame]
            with Progress(total=n, start=done, label=f"extract {extractor}", stream=stream,
                          enabled=progress) as prog:
                def report(rows: int) -> None:
                    prog.set(rows)
                    if on_progress is not None:
                        on_progress(rows, n)

                if hasattr(ex, "extract_files"):
                    _run_batch(ex, paths, done, app, report, result)
                else:
                    _prepare_resume(ex, paths, samples.time, done)
                    _run_frames(ex, paths, samples.time, done, app, report, result, stop)
        finally:
            ex.close()
            result.seconds = time.perf_counter() - t0
    return result


def _run_batch(ex: Any, paths: list[Path], start: int, app: FeatureAppender, report: Callable[[int], None],
               result: ExtractionResult) -> None:
    for p in paths[start:]:
        _require_frame(p)
    obs = ex.extract_files(paths[start:])
    if len(obs) != len(paths) - start:
        raise UserError(f"extractor {result.extractor!r} returned {len(obs)} rows for {len(paths) - start} frames")
    app.append(obs)
    result.written += len(obs)
    result.faces += sum(1 for o in obs if o.success)
    report(len(paths))


def _prepare_resume(ex: Extractor, paths: list[Path], times: np.ndarray, start: int) -> None:
    """Bring a stateful extractor to where an uninterrupted run would be at row ``start``."""
    if start == 0:
        return
    need = int(getattr(ex, "neutral_frames", 0) or 0)
    seen = 0
    last = -1
    for i in range(start):
        if seen >= need:
            break
        img = read_frame(paths[i])
        if img is not None and ex.extract(Frame(img, t=float(times[i]), index=i)).success:
            seen += 1
        last = i
    if last == start - 1:
        return  # the replay ran through every row before the resume point: same state as one run
    ex.reset()
    img = read_frame(paths[start - 1])
    if img is not None:
        ex.extract(Frame(img, t=float(times[start - 1]), index=start - 1))


def _prefetch(paths: list[Path], start: int) -> Iterator[tuple[int, np.ndarray | None]]:
    """Frames decoded one ahead on a worker thread (OpenCV releases the GIL while decoding)."""
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="faceapp-extract-read") as pool:
        pending = pool.submit(read_frame, paths[start]) if start < len(paths) else None
        for i in range(start, len(paths)):
            img = pending.result()
            pending = pool.submit(read_frame, paths[i + 1]) if i + 1 < len(paths) else None
            yield i, img


def _run_frames(ex: Extractor, paths: list[Path], times: np.ndarray, start: int, app: FeatureAppender,
                report: Callable[[int], None], result: ExtractionResult, stop: threading.Event | None) -> None:
    buf: list[Observation] = []
    frames = _prefetch(paths, start)
    try:
        for i, img in frames:
            if stop is not None and stop.is_set():
                result.stopped = True
                break
            if img is None:
                result.unreadable.append(str(paths[i]))
                obs = Observation.failed(frame=i, timestamp=float(times[i]))
            else:
                obs = ex.extract(Frame(img, t=float(times[i]), index=i))
            buf.append(obs)
            result.faces += int(bool(obs.success))
            if len(buf) >= FLUSH_ROWS:
                app.append(buf)
                result.written += len(buf)
                buf = []
            report(i + 1)
    finally:
        frames.close()   # the read-ahead thread finishes its frame before the rows are written
        if buf:
            app.append(buf)
            result.written += len(buf)
