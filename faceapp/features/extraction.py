"""Extracting features for every frame of a dataset, resumably and on several cores:
``features/<extractor>.csv``.

The feature file has one row per ``samples.csv`` row, in the same order (OpenFace 2.x columns, see
:mod:`faceapp.data.featurefile`).  Rows are appended as frames are done, so an interrupted extraction
keeps what it wrote; running it again continues after the last complete row (a half-written last
line is cut off first).  Nothing already written is rewritten.

**Chunks.**  A dataset is cut into chunks of about :data:`CHUNK_ROWS` rows, always at a hold
boundary (where the schedule step changes; a hold is never split).  Where the cuts fall depends only
on ``samples.csv`` (each cut is the first step boundary at least ``CHUNK_ROWS`` rows after the
previous one), never on how many processes run, so a stateful extractor restarts at the same rows
whatever ``jobs`` is: every chunk gets a fresh extractor; one that keeps a neutral-face reference
(``neutral_frames``, e.g. ``dlib68``'s AU baseline) is first shown the dataset's first frames until it
has seen that many faces, then its tracking is reset.  The file is therefore **byte-identical for
every ``jobs``** (a test holds 1 and 2 together), and a resumed run is byte-identical too: the chunk
the resume point falls in is replayed from its start (its rows before the resume point are
recomputed to rebuild the tracking state, not written).

``jobs > 1`` extracts chunks in that many worker processes (``spawn``: safe from a GUI's worker
thread) and appends them in order as they finish; ``jobs = 1`` runs in this process, with the next
JPEG decoded on a second thread.  Progress counts rows of the whole dataset across all workers.

An extractor that can do many frames at once (``extract_files(paths)``, e.g. OpenFace's
``FeatureExtraction`` on an image sequence) gets all remaining frames in one call, whatever ``jobs``.

**One extraction at a time.**  An extraction holds the feature file's lock
(``features/.<extractor>.lock``, :func:`faceapp.util.locks.take_lock`, the recorder's lock helper)
from before it reads the file until it has closed it, so a second extraction of the same dataset
and extractor is refused ("is being extracted by another faceapp process (pid N)") instead of
appending every row a second time.  A dataset that a recorder holds (its ``.lock``) is refused too:
:func:`follow_recording` is the way to extract beside a recording.  A feature file that does not
fit its dataset (more rows than ``samples.csv``, or rows out of order) is refused with the command
that rebuilds it, ``faceapp extract DIR --restart`` (``restart=True``), which keeps the old file as
``<extractor>.csv.bak`` (``.bak.1``, ... if that exists) and extracts from the first row.

**Workers die with their parent.**  A worker process asks the kernel for SIGKILL when its parent
goes (``PR_SET_PDEATHSIG`` on Linux) and, everywhere, watches its parent's pid on a thread and
exits when it changes, so a ``kill -9`` of the extraction leaves no worker behind.  Linux sends
the signal when the *thread* that started the worker ends: the pool is made, used and shut down
by one call on one thread (:func:`_run_pool`, :func:`follow_recording`), which outlives it.

A missing frame file is an error (the dataset is incomplete; nothing is written for it or after it).
A frame file that exists but cannot be decoded gets a ``success = 0`` row and is reported, so one
damaged image does not block the other 18,000.  An interpolation frame kept only as a preview (the
default, :data:`faceapp.data.record.settings.INTERP_PIXELS`) gets a ``success = 0`` row without
being read, and the tracker goes on to the next hold as if the frame had not been filmed.

Progress goes to an ``on_progress(done, total)`` callback (rows done out of the rows of
``samples.csv``) and, for the terminal, an optional progress line; setting ``stop`` ends the run
soon, with every row so far that follows the file's last row written (``jobs = 1``: after the frame
in hand; ``jobs > 1``: after each worker's frame in hand, keeping the finished chunks in order and the
done part of the first unfinished one), so the next run resumes there.  A many-frames-at-once
extractor reports once, at the end, and is not stopped midway.
"""
from __future__ import annotations

import contextlib
import multiprocessing
import os
import queue as queue_mod
import signal
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, TextIO

import numpy as np

from faceapp.data.dataset import Dataset
from faceapp.data.featurefile import FeatureTable
from faceapp.data.featurewriter import FeatureAppender, format_rows
from faceapp.data.observation import Observation
from faceapp.features.extractor import Extractor, ExtractorKind
from faceapp.hardware.camera import Frame
from faceapp.plugins import Registries, registries
from faceapp.util.cores import default_jobs  # noqa: F401 - re-exported
from faceapp.util.errors import UserError
from faceapp.util.images import read_image
from faceapp.util.locks import lock_holder, take_lock
from faceapp.util.progress import Progress

FLUSH_ROWS = 20
"""Rows buffered before they are appended (the file is flushed after each append)."""
CHUNK_ROWS = 1000
"""Rows per chunk (cut at the next hold boundary): 18 chunks for a 500-pose recording, so two to
eight workers stay busy to the end, while a restart of tracking (one full-frame search) per chunk
costs nothing measurable."""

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
    seconds: float = 0.0     # wall time spent on the frames (after the extractor was created)
    stopped: bool = False    # ``stop`` was set before the last frame
    jobs: int = 1            # processes used
    chunks: int = 0          # chunks extracted (or started) by this run
    backup: str | None = None  # ``restart``: where the old feature file was kept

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
    if not kind.feature_file:
        raise UserError(f"extractor {name!r} gives ARKit blendshapes only, which a feature file does not hold: "
                        f"it is for mirror mode (`faceapp mirror --extractor {name}`) and the live camera; "
                        "extract with dlib68 or openface")
    msg = kind.available()
    if msg:
        raise UserError(f"extractor {name!r} is not available: {msg}")
    return kind


def _require_frame(path: Path) -> None:
    if not path.is_file():
        raise UserError(f"frame file {path} is missing; the dataset is incomplete")


def read_frame(path: Path | None, grey: bool = False) -> np.ndarray | None:
    """A frame image as BGR uint8 (``grey``: one channel, for an extractor that reads grey levels
    only, see :attr:`~faceapp.features.extractor.Extractor.reads_grey`); ``None`` if the file exists
    but cannot be decoded, or if the row keeps no pixels (``path`` is ``None``)."""
    if path is None:
        return None
    _require_frame(path)
    import cv2

    # refuses a frame above MAX_IMAGE_PIXELS before decoding it
    return read_image(path, cv2.IMREAD_GRAYSCALE if grey else None)


def plan_chunks(step: np.ndarray, chunk_rows: int = CHUNK_ROWS) -> list[tuple[int, int]]:
    """``[(start, end), ...]`` row ranges covering every row, each cut where the schedule step changes
    (a hold boundary), the first boundary at least ``chunk_rows`` after the previous cut.

    A cut depends only on the rows before it, so the cuts of a prefix of a dataset are the cuts of
    the whole (a resumed extraction, or one that follows a recording, cuts where a single run does)."""
    step = np.asarray(step)
    n = int(step.shape[0])
    if n == 0:
        return []
    cuts = [0]
    for b in (np.flatnonzero(np.diff(step)) + 1).tolist():
        if b - cuts[-1] >= chunk_rows:
            cuts.append(b)
    cuts.append(n)
    return list(zip(cuts[:-1], cuts[1:]))


def _frame_paths(ds: Dataset) -> list[Path | None]:
    """Each row's frame file, ``None`` where the row keeps no frame to extract from: an
    interpolation frame kept only as a preview (``dataset.json`` ``frames.interp = "preview"``) or
    not at all (``"none"``: an empty frame name)."""
    s = ds.samples()
    preview = (ds.meta.get("frames") or {}).get("interp") == "preview"
    return [None if (preview and kind == "interp") or not name else ds.frame_path(str(name))
            for name, kind in zip(s.frame, s.kind)]


@dataclass(frozen=True)
class ChunkJob:
    """Extract rows ``[skip, end)`` of a dataset, starting the extractor afresh at ``start``."""

    folder: str
    extractor: str
    options: dict[str, Any]
    start: int
    end: int
    skip: int   # rows [start, skip) are replayed for the tracking state only (a resume inside the chunk)


@dataclass
class ChunkResult:
    start: int                 # first row written (the job's ``skip``)
    rows: int                  # rows done (fewer than asked when stopped)
    text: str                  # their feature file lines
    faces: int
    unreadable: list[str]
    stopped: bool


def rebuild_hint(ds: Dataset, extractor: str) -> str:
    """The one command that replaces a feature file that does not fit its dataset (with the old file
    kept beside it): what every message about such a file advises."""
    return (f"rebuild it with `faceapp extract {ds.path} --extractor {extractor} --restart` (the old file "
            f"is kept beside it as {ds.features_path(extractor).name}.bak)")


@contextlib.contextmanager
def features_locked(ds: Dataset, extractor: str, beside_recording: bool = False) -> Iterator[None]:
    """``with features_locked(ds, extractor): write features/<extractor>.csv``, the feature file's lock
    held for the block.  Refused while another process extracts the same file, and while ``ds`` is
    being recorded unless ``beside_recording`` (:func:`follow_recording`, which is made for that)."""
    from faceapp.data.record.folder import LOCK_FILE

    recorder = None if beside_recording else lock_holder(ds.path / LOCK_FILE)
    if recorder is not None:
        raise UserError(f"{ds.path} is being recorded by another faceapp process{recorder}; extract it when "
                        "the recording has finished")
    out = ds.features_path(extractor)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot write {out.parent}: {exc.strerror or exc}") from None
    fd = take_lock(out.parent / f".{extractor}.lock",
                   lambda holder: f"{out} is being extracted by another faceapp process{holder}; wait for it "
                                  "or stop it first")
    try:
        yield
    finally:
        os.close(fd)


def _back_up(path: Path) -> Path | None:
    """Move ``path`` to the first free ``NAME.bak``, ``NAME.bak.1``, ...; ``None`` if there is no file.
    Called under the feature file's lock, so no other extraction renames meanwhile."""
    if not path.exists():
        return None
    for k in range(1000):
        bak = path.with_name(f"{path.name}.bak" + (f".{k}" if k else ""))
        if not bak.exists() and not bak.is_symlink():
            try:
                os.rename(path, bak)
            except OSError as exc:
                raise UserError(f"cannot move {path} to {bak}: {exc.strerror or exc}") from None
            return bak
    raise UserError(f"{path}: 1000 backups already exist beside it; delete some of them")


def _last_frame(path: Path) -> int:
    """The ``frame`` number of a feature file's last complete row (0: header only)."""
    with open(path, "rb") as fh:
        size = fh.seek(0, os.SEEK_END)
        tail = 1 << 16
        while True:
            fh.seek(max(0, size - tail))
            lines = fh.read().rstrip(b"\n").split(b"\n")
            if len(lines) > 1 or tail >= size:
                break
            tail *= 4
    if len(lines) <= 1:
        return 0   # the whole file is one line: the header
    try:
        return int(float(lines[-1].split(b",", 1)[0]))
    except ValueError:
        return -1


def _check_fits(out: Path, rows: int, n: int, ds: Dataset, extractor: str) -> None:
    """Refuse a feature file of ``rows`` rows that cannot be continued for ``n`` samples: more rows
    than ``samples.csv`` or rows out of order (two extractions appending at once, before there was a
    lock), naming the fix."""
    if rows > n:
        raise UserError(f"{out} has {rows} rows but {ds.samples_path} has only {n} (rows written twice, or "
                        f"the file belongs to another recording); {rebuild_hint(ds, extractor)}")
    last = _last_frame(out) if rows else 0
    if last != rows:
        raise UserError(f"{out} has {rows} rows but its last row is frame {last} (rows written twice or out of "
                        f"order); {rebuild_hint(ds, extractor)}")


def extract_dataset(folder: str | Path, extractor: str, reg: Registries | None = None,
                    progress: bool = True, stream: TextIO | None = None,
                    options: dict[str, Any] | None = None, on_progress: OnProgress | None = None,
                    stop: threading.Event | None = None, jobs: int = 1,
                    chunk_rows: int = CHUNK_ROWS, restart: bool = False) -> ExtractionResult:
    """Extract (or continue extracting) ``features/<extractor>.csv`` of a dataset folder.

    ``jobs`` worker processes share the chunks (``1``: this process; see the module docstring; the
    CLI's default is :func:`default_jobs`); ``progress`` draws a progress line on ``stream`` (stderr
    by default); ``options`` go to the extractor; ``on_progress`` and ``stop`` are for a caller that
    shows and cancels the work; ``restart`` keeps the existing feature file as a backup and
    extracts from the first row (the fix for a file that does not fit the dataset)."""
    if jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {jobs}")
    ds = Dataset.open(folder)
    kind = extractor_kind(extractor, reg)
    out = ds.features_path(extractor)
    stream = stream if stream is not None else sys.stderr
    options = dict(options or {})
    with features_locked(ds, extractor):
        samples = ds.samples()   # read under the lock
        n = len(samples)
        backup = _back_up(out) if restart else None
        with FeatureAppender(out) as app:
            done = app.rows
            _check_fits(out, done, n, ds, extractor)
            result = ExtractionResult(str(ds.path), extractor, str(out), n, done, 0, 0, jobs=jobs,
                                      backup=str(backup) if backup else None)
            if done == n:
                return result
            with Progress(total=n, start=done, label=f"extract {extractor}", stream=stream,
                          enabled=progress) as prog:
                def report(rows: int) -> None:
                    prog.set(rows)
                    if on_progress is not None:
                        on_progress(rows, n)

                ex = kind.create(**options)
                t0 = time.perf_counter()  # frames only: loading a model is not per-frame work
                try:
                    if hasattr(ex, "extract_files"):
                        result.jobs = 1
                        _run_batch(ex, _frame_paths(ds), done, app, report, result)
                    else:
                        todo = [ChunkJob(str(ds.path), extractor, options, a, b, max(a, done))
                                for a, b in plan_chunks(samples.step, chunk_rows) if b > done]
                        result.chunks = len(todo)
                        result.jobs = min(jobs, len(todo))
                        if result.jobs <= 1:
                            _run_here(kind, ex, ds, todo, app, report, result, stop)
                            ex = None
                        else:
                            ex.close()
                            ex = None
                            _run_pool(todo, result.jobs, app, report, result, stop, done)
                finally:
                    if ex is not None:
                        ex.close()
                    result.seconds = time.perf_counter() - t0
    return result


def _run_batch(ex: Any, paths: list[Path | None], start: int, app: FeatureAppender,
               report: Callable[[int], None], result: ExtractionResult) -> None:
    rows = [i for i in range(start, len(paths)) if paths[i] is not None]
    todo = [paths[i] for i in rows]
    for p in todo:
        _require_frame(p)
    got = ex.extract_files(todo)
    if len(got) != len(todo):
        raise UserError(f"extractor {result.extractor!r} returned {len(got)} rows for {len(todo)} frames")
    by_row = dict(zip(rows, got))
    obs = [by_row.get(i) or Observation.failed(frame=i, timestamp=0.0) for i in range(start, len(paths))]
    app.append(obs)
    result.written += len(obs)
    result.faces += sum(1 for o in obs if o.success)
    report(len(paths))


# -- one chunk ---------------------------------------------------------------------------------------

def _prime(ex: Extractor, paths: list[Path | None], times: np.ndarray, start: int) -> None:
    """Give a fresh extractor for the chunk at ``start`` the state a chunk-0 extractor has built by
    then that does not depend on tracking: its neutral-face reference (the dataset's first
    ``neutral_frames`` faces, replayed from row 0), then forget the tracked face."""
    need = int(getattr(ex, "neutral_frames", 0) or 0)
    if start == 0 or need == 0:
        return
    seen = 0
    for i in range(start):
        if seen >= need:
            break
        img = read_frame(paths[i], _reads_grey(ex))
        if img is not None and ex.extract(Frame(img, t=float(times[i]), index=i)).success:
            seen += 1
    ex.reset()


def _reads_grey(ex: Extractor) -> bool:
    return bool(getattr(ex, "reads_grey", False))


def _prefetch(paths: list[Path | None], start: int, end: int, grey: bool = False
              ) -> Iterator[tuple[int, np.ndarray | None]]:
    """Frames decoded one ahead on a worker thread (OpenCV releases the GIL while decoding)."""
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="faceapp-extract-read") as pool:
        pending = pool.submit(read_frame, paths[start], grey) if start < end else None
        for i in range(start, end):
            img = pending.result()
            pending = pool.submit(read_frame, paths[i + 1], grey) if i + 1 < end else None
            yield i, img


_DATASETS: dict[str, tuple[Dataset, list[Path | None]]] = {}


def _open(folder: str, rows: int) -> tuple[Dataset, list[Path | None]]:
    """In a worker process: the dataset and its frame paths, read once per run (again if the
    chunk lies past the rows read: the recording grew)."""
    ds, paths = _DATASETS.get(folder, (None, []))
    if ds is None or len(paths) < rows:
        ds = Dataset.open(folder)
        paths = _frame_paths(ds)
        _DATASETS[folder] = (ds, paths)
    return ds, paths


def chunk_observations(job: ChunkJob, ex: Extractor, ds: Dataset, paths: list[Path | None], stop: Any = None
                       ) -> Iterator[tuple[int, Observation, str | None]]:
    """``(row, observation, unreadable path or None)`` for rows ``[job.skip, job.end)`` of ``ds``
    (``paths``: its frame files); ``ex`` must be fresh.  Ends early when ``stop`` is set (checked
    before each frame)."""
    times = ds.samples().time
    _prime(ex, paths, times, job.start)
    frames = _prefetch(paths, job.start, job.end, _reads_grey(ex))
    try:
        for i, img in frames:
            if stop is not None and stop.is_set():
                return
            bad = None
            if img is None:
                if paths[i] is not None:
                    bad = str(paths[i])
                obs = Observation.failed(frame=i, timestamp=float(times[i]))
            else:
                obs = ex.extract(Frame(img, t=float(times[i]), index=i))
            if i >= job.skip:
                yield i, obs, bad
    finally:
        frames.close()   # the read-ahead thread finishes its frame first


def _run_here(kind: ExtractorKind, first: Extractor, ds: Dataset, todo: list[ChunkJob], app: FeatureAppender,
              report: Callable[[int], None], result: ExtractionResult, stop: threading.Event | None) -> None:
    """Every chunk in this process (``first``: a fresh extractor for the first), rows appended every
    :data:`FLUSH_ROWS`."""
    buf: list[Observation] = []
    paths = _frame_paths(ds)
    ex: Extractor | None = first
    try:
        for job in todo:
            ex = ex or kind.create(**job.options)
            try:
                for i, obs, bad in chunk_observations(job, ex, ds, paths, stop):
                    if bad is not None:
                        result.unreadable.append(bad)
                    buf.append(obs)
                    result.faces += int(bool(obs.success))
                    if len(buf) >= FLUSH_ROWS:
                        app.append(buf)
                        result.written += len(buf)
                        buf = []
                    report(i + 1)
            finally:
                ex.close()
                ex = None
            if stop is not None and stop.is_set():
                result.stopped = app.rows + len(buf) < result.rows
                break
    finally:
        if ex is not None:
            ex.close()
        if buf:
            app.append(buf)
            result.written += len(buf)


# -- worker processes -----------------------------------------------------------------------------

_worker_queue: Any = None
_worker_stop: Any = None
REPORT_ROWS = 20
"""A worker reports its progress every this many rows."""
PARENT_POLL_S = 0.5
"""How often a worker looks whether its parent is still there (where the kernel does not tell it)."""
PR_SET_PDEATHSIG = 1   # <linux/prctl.h>


def _die_with_parent(parent: int) -> None:
    """End this worker process when ``parent`` (the pid that started it) ends, however it ends.

    On Linux the kernel sends SIGKILL at once (``PR_SET_PDEATHSIG``; it fires when the parent's
    *thread* that started this process ends, which outlives the pool, see the module docstring).
    Everywhere, a daemon thread sees the parent pid change (the worker is re-parented) and exits.
    The check after asking covers a parent that was gone before the request."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):   # no prctl here: the thread below still watches
            pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)   # nobody is left to take our rows

    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=watch, name="faceapp-extract-parent", daemon=True).start()


def _init_worker(progress_queue: Any, stop_event: Any, parent: int) -> None:
    global _worker_queue, _worker_stop
    _die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # the parent handles Ctrl-C and tells us to stop
    _worker_queue, _worker_stop = progress_queue, stop_event
    import cv2

    cv2.setNumThreads(1)   # one of ``jobs`` processes sized to the cores: no thread pool inside each


def run_chunk(job: ChunkJob) -> ChunkResult:
    """In a worker process: extract one chunk and return its rows as feature file text."""
    kind = extractor_kind(job.extractor)
    ds, paths = _open(job.folder, job.end)
    ex = kind.create(**job.options)
    obs: list[Observation] = []
    faces = 0
    unreadable: list[str] = []
    try:
        for i, o, bad in chunk_observations(job, ex, ds, paths, _worker_stop):
            obs.append(o)
            faces += int(bool(o.success))
            if bad is not None:
                unreadable.append(bad)
            if _worker_queue is not None and len(obs) % REPORT_ROWS == 0:
                _worker_queue.put((job.start, len(obs)))
    finally:
        ex.close()
    if _worker_queue is not None:
        _worker_queue.put((job.start, len(obs)))
    text = format_rows(FeatureTable.from_observations(obs, start_frame=job.skip + 1))
    return ChunkResult(job.skip, len(obs), text, faces, unreadable, len(obs) < job.end - job.skip)


def _run_pool(todo: list[ChunkJob], jobs: int, app: FeatureAppender, report: Callable[[int], None],
              result: ExtractionResult, stop: threading.Event | None, done: int) -> None:
    """Chunks on ``jobs`` worker processes, appended in order as they finish."""
    ctx = multiprocessing.get_context("spawn")
    progress_q = ctx.Queue()
    stop_ev = ctx.Event()
    per_chunk: dict[int, int] = {}
    finished: dict[int, ChunkResult] = {}
    order = [j.start for j in todo]
    next_i = 0

    def write_ready() -> None:
        nonlocal next_i
        while next_i < len(order) and order[next_i] in finished:
            r = finished.pop(order[next_i])
            if r.start != app.rows:   # a gap before it (an earlier chunk stopped short): keep nothing after
                next_i = len(order)
                return
            app.append_text(r.text, r.rows)
            result.written += r.rows
            result.faces += r.faces
            result.unreadable += r.unreadable
            next_i += 1
            if r.stopped:
                next_i = len(order)
                return

    def drain() -> None:
        try:
            while True:
                start, rows = progress_q.get_nowait()
                per_chunk[start] = max(rows, per_chunk.get(start, 0))
        except queue_mod.Empty:
            pass
        report(done + sum(per_chunk.values()))

    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                               initargs=(progress_q, stop_ev, os.getpid()))
    futures: dict[Future, int] = {pool.submit(run_chunk, j): j.start for j in todo}
    try:
        pending = set(futures)
        while pending:
            if stop is not None and stop.is_set() and not stop_ev.is_set():
                stop_ev.set()
            ready, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for fut in ready:
                if fut.cancelled():
                    continue
                r = fut.result()   # re-raises a worker's error (e.g. a missing frame)
                finished[futures[fut]] = r
                per_chunk[futures[fut]] = r.rows   # a result can overtake its last progress message
            write_ready()
            drain()
    except BaseException:
        stop_ev.set()
        for fut in futures:
            fut.cancel()
        # the running chunks stop after their frame in hand; keep what follows the file in order
        for fut, start in futures.items():
            if not fut.cancelled():
                try:
                    finished[start] = fut.result()
                except BaseException:  # noqa: BLE001 - already failing: keep what is whole
                    pass
        write_ready()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        progress_q.close()
    result.stopped = app.rows < result.rows


def follow_recording(folder: str | Path, extractor: str, growing: Callable[[], bool], jobs: int = 1,
                     options: dict[str, Any] | None = None, chunk_rows: int = CHUNK_ROWS,
                     poll: float = 0.5) -> int:
    """While a recording into ``folder`` goes on (``growing()`` is true), extract each chunk as soon
    as it is closed (the recording has passed its end), on ``jobs`` worker processes; return the
    rows written.  When ``growing()`` turns false the chunks in hand are finished and written, and
    the rest is left to :func:`extract_dataset`, which continues after them: the file is the one a
    single run writes (chunks are cut where a single run cuts them, see :func:`plan_chunks`).

    ``faceapp demo`` runs this beside the recording, so that extraction uses the core the
    recording leaves idle.  It holds the feature file's lock like :func:`extract_dataset` (a second
    extraction is refused) but, unlike it, runs while the dataset is being recorded."""
    folder = Path(folder)
    options = dict(options or {})
    while growing() and not (folder / "dataset.json").exists():
        time.sleep(poll)
    if not (folder / "dataset.json").exists():
        return 0
    ds = Dataset.open(folder)
    extractor_kind(extractor)
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                               initargs=(None, ctx.Event(), os.getpid()))
    written = 0
    inflight: dict[int, Future] = {}
    try:
        with (features_locked(ds, extractor, beside_recording=True),
              FeatureAppender(ds.features_path(extractor)) as app):
            submitted = app.rows
            while True:
                still = growing()
                if still and len(inflight) < jobs:
                    ds = Dataset.open(folder)
                    closed = plan_chunks(ds.samples().step, chunk_rows)[:-1]   # the last one may grow
                    for a, b in closed:
                        if b > submitted and len(inflight) < jobs:
                            inflight[a] = pool.submit(run_chunk, ChunkJob(str(folder), extractor, options, a, b,
                                                                          max(a, submitted)))
                            submitted = b
                if not inflight and not still:
                    break
                for a in sorted(inflight):
                    fut = inflight[a]
                    if not fut.done():
                        break
                    r = fut.result()
                    del inflight[a]
                    if r.start != app.rows:
                        raise RuntimeError(f"chunk at row {r.start} does not follow row {app.rows}")
                    app.append_text(r.text, r.rows)
                    written += r.rows
                if inflight:
                    wait(list(inflight.values()), timeout=poll, return_when=FIRST_COMPLETED)
                elif still:
                    time.sleep(poll)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    return written
