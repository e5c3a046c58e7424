"""Recording a random-motion dataset: any Transport, any FrameSource, into a dataset folder.

Per schedule step (:mod:`faceapp.data.schedule`) the recorder sends the pose (``send_now``), waits the
settle time on the transport's clock (virtual for the simulated head, real for hardware), flushes
the camera so the next frame shows the commanded pose, and captures the step's frames (``hold_frames``
for a static hold, one for an interpolation frame).

Speed: capturing (which, for the simulator, is rendering) stays on the calling thread, while JPEG/PNG
encoding and file writes run on a small thread pool (OpenCV releases the GIL while encoding).  Rows
are committed in order as their frames finish, with at most ``max_inflight`` frames in flight.

Safety, in the order things reach the disk:

1. the frame file is written and closed;
2. its ground-truth row (``features/sim.csv``, when frames carry ``truth``) is appended;
3. its ``samples.csv`` row is appended, whole, with one ``os.write`` (no user-space buffer, so a
   killed process loses only rows not yet handed to the kernel: the frames in flight).

Files are fsync'ed every ``fsync_interval`` seconds and at the end, and ``dataset.json`` is
replaced atomically every ``meta_interval`` seconds and at the end.  ``--resume`` rebuilds the same
schedule from the stored parameters, cuts a half-written last row, drops rows whose frame file is
missing (power loss before an fsync), trims the feature file to the same row count, deletes frame
files of rows not committed, checks that every kept row matches the schedule, and continues at the
next row, inside a hold if it stopped inside one (sending the hold's pose and settling again first).

Stopping (``stop`` event, Ctrl-C) finishes the frames in flight and leaves a consistent dataset
marked ``aborted``.  A write error (full disk, read-only folder, file too large) stops the recording
with a :class:`UserError`; rows already written stay, the failed frame is removed and the dataset is
marked ``aborted`` if ``dataset.json`` can still be written.
"""
from __future__ import annotations

import collections
import datetime as _dt
import errno
import os
import shutil
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from faceapp import __version__
from faceapp.hardware.camera import FrameSource
from faceapp.data.dataset import (FEATURES_DIR, FORMAT, FRAMES_DIR, META_FILE, SAMPLES_FILE, fsync_dir, format_sample_row,
                      frame_name, read_meta, samples_header, write_meta)
from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, head_from_dict
from faceapp.data.schedule import Schedule, ScheduleParams, estimate_seconds, make_schedule
from faceapp.hardware.transport import Transport

PROTOCOL = "random-motion"
TRUTH_EXTRACTOR = "sim"
IMAGE_FORMATS = ("jpg", "png")
LOCK_FILE = ".lock"


@dataclass(frozen=True)
class RecordSettings:
    """How a recording is made: the schedule plus timing and image format (stored in dataset.json)."""

    schedule: ScheduleParams = field(default_factory=ScheduleParams)
    settle: float = 0.25
    image_format: str = "jpg"
    jpeg_quality: int = 95
    png_compression: int = 1  # zlib level 0-9; 1 is OpenCV's default: fast, files ~10% larger than 9

    def check(self) -> "RecordSettings":
        self.schedule.check()
        if not isinstance(self.settle, (int, float)) or not 0 <= self.settle < 3600:
            raise UserError(f"--settle must be a number of seconds >= 0, got {self.settle!r}")
        if self.image_format not in IMAGE_FORMATS:
            raise UserError(f"image format must be one of {', '.join(IMAGE_FORMATS)}, got {self.image_format!r}")
        if not 1 <= int(self.jpeg_quality) <= 100:
            raise UserError(f"JPEG quality must be 1..100, got {self.jpeg_quality!r}")
        if not 0 <= int(self.png_compression) <= 9:
            raise UserError(f"PNG compression must be 0..9, got {self.png_compression!r}")
        return self

    def protocol_dict(self) -> dict[str, Any]:
        d = self.schedule.to_dict()
        d.pop("seed")
        return {"name": PROTOCOL, **d, "settle": float(self.settle)}

    def frames_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": self.image_format}
        if self.image_format == "jpg":
            d["jpeg_quality"] = int(self.jpeg_quality)
        else:
            d["png_compression"] = int(self.png_compression)
        return d

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> "RecordSettings":
        proto = dict(meta.get("protocol", {}))
        if proto.get("name") != PROTOCOL:
            raise UserError(f"dataset protocol {proto.get('name')!r} is not {PROTOCOL!r}: cannot resume it")
        frames = dict(meta.get("frames", {}))
        try:
            sched = ScheduleParams.from_dict({**proto, "seed": meta.get("seed", 0)})
            return cls(schedule=sched, settle=float(proto.get("settle", 0.25)),
                       image_format=str(frames.get("format", "jpg")),
                       jpeg_quality=int(frames.get("jpeg_quality", 95)),
                       png_compression=int(frames.get("png_compression", 1))).check()
        except (TypeError, ValueError) as exc:
            raise UserError(f"{META_FILE}: bad protocol parameters: {exc}") from None


@dataclass
class RecordResult:
    """What a run did."""

    path: Path
    status: str
    rows: int             # rows in samples.csv now
    total: int            # rows of the full schedule
    rows_this_run: int
    wall_seconds: float
    head_seconds: float   # time passed on the transport's clock
    bytes: int            # size of frames/ + samples.csv + features/
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["path"] = str(self.path)
        return d


def _now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _oserror_message(path: Path, exc: OSError) -> str:
    why = exc.strerror or str(exc)
    hint = {errno.ENOSPC: " (the disk is full: free space or record elsewhere)",
            errno.EDQUOT: " (disk quota exceeded)",
            errno.EROFS: " (the file system is read-only: record elsewhere)",
            errno.EACCES: " (no permission to write there)",
            errno.EPERM: " (no permission to write there)",
            errno.EFBIG: " (file too large for this file system or the process's file size limit)",
            errno.ENOTDIR: " (a part of the path is a file, not a folder)"}.get(exc.errno or 0, "")
    target = exc.filename or path
    return f"cannot write {target}: {why}{hint}"


def check_new_folder(out: Path) -> None:
    """Refuse to record into something that already holds data."""
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise UserError(f"--out {out} exists and is not a folder; pick a new folder name")
        if (out / META_FILE).exists():
            try:
                status = read_meta(out).get("status", "?")
            except UserError:
                status = "unreadable"
            raise UserError(f"{out} already holds a dataset (status {status}); nothing was changed. "
                            "Use --resume to continue it, or give another --out")
        entries = sorted(p.name for p in out.iterdir())
        if entries:
            shown = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
            raise UserError(f"{out} is not empty ({shown}); nothing was changed. Record into a new "
                            "or empty folder")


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


class Recording:
    """A dataset folder open for writing: made by :meth:`create` or :meth:`resume`, run by :meth:`run`."""

    def __init__(self, path: Path, meta: dict[str, Any], head: Head, settings: RecordSettings, rows_done: int,
                 created_folder: bool = False, schedule: Schedule | None = None):
        self.path = path
        self.meta = meta
        self.head = head
        self.settings = settings
        self.schedule: Schedule = make_schedule(head, settings.schedule) if schedule is None else schedule
        self.rows_done = rows_done
        self.created_folder = created_folder
        self._lock_fd: int | None = None

    @property
    def truth_path(self) -> Path:
        """The ground-truth feature file (``features/sim.csv``), written when frames carry ``truth``."""
        return self.path / FEATURES_DIR / f"{TRUTH_EXTRACTOR}.csv"

    def _lock(self) -> None:
        """One writer per dataset: a second ``record``/``--resume`` on the same folder is refused
        (the lock goes away with the process, even after SIGKILL)."""
        import fcntl

        fd = os.open(self.path / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise UserError(f"{self.path} is being recorded by another faceapp process; wait for it or stop "
                            "it first") from None
        self._lock_fd = fd

    def close(self) -> None:
        """Release the folder (the CLI calls this; a garbage-collected Recording releases it too)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    # -- opening ----------------------------------------------------------------------------------
    @classmethod
    def create(cls, out: str | Path, head: Head, settings: RecordSettings, camera: Mapping[str, Any],
               transport: Mapping[str, Any] | None = None) -> "Recording":
        """Start a new dataset in ``out`` (which must not exist or be empty)."""
        out = Path(out)
        settings.check()
        check_new_folder(out)
        made = not out.exists()
        schedule = make_schedule(head, settings.schedule)  # before touching the disk: bad params fail here
        meta = {
            "format": FORMAT,
            "status": "recording",
            "app": {"name": "faceapp", "version": __version__},
            "created": _now_iso(),
            "updated": _now_iso(),
            "head": head.to_dict(),
            "protocol": settings.protocol_dict(),
            "seed": int(settings.schedule.seed),
            "camera": dict(camera),
            "transport": dict(transport or {}),
            "frames": settings.frames_dict(),
            "counts": _counts(schedule, 0),
            "planned": schedule.counts(),
            "sessions": [],
        }
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / FRAMES_DIR).mkdir()
            with open(out / SAMPLES_FILE, "x", encoding="utf-8", newline="") as fh:
                fh.write(",".join(samples_header(head.names)) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            write_meta(out, meta)
        except OSError as exc:
            _remove_created(out, made)
            raise UserError(_oserror_message(out, exc)) from None
        rec = cls(out, meta, head, settings, 0, created_folder=made, schedule=schedule)
        rec._lock()
        return rec

    @classmethod
    def resume(cls, out: str | Path, head: Head | None = None) -> "Recording":
        """Reopen an interrupted dataset, repaired so that it ends with whole, consistent rows."""
        out = Path(out)
        if not out.is_dir():
            raise UserError(f"--resume: {out} is not a dataset folder (it does not exist)")
        meta = read_meta(out)
        if meta["status"] == "complete":
            raise UserError(f"{out} is already complete ({meta.get('counts', {}).get('rows', '?')} rows); "
                            "nothing to resume")
        stored = head_from_dict(meta["head"], source=str(out / META_FILE))
        if head is not None:
            diffs = same_actuators(stored, head)
            if diffs:
                raise UserError(f"--resume: head {head.name!r} does not match the head {out} was recorded "
                                "with:\n  " + "\n  ".join(diffs))
        settings = RecordSettings.from_meta(meta)
        rec = cls(out, meta, stored, settings, 0)
        try:
            rec._lock()
            rec.meta = read_meta(out)  # as left by a writer that may have finished meanwhile
            if rec.meta["status"] == "complete":
                raise UserError(f"{out} is already complete; nothing to resume")
            rec.rows_done = rec._repair()
        except OSError as exc:
            rec.close()
            raise UserError(_oserror_message(out, exc)) from None
        except BaseException:
            rec.close()
            raise
        return rec

    def _repair(self) -> int:
        """Bring samples.csv, features and frames/ to the same whole-row count; return it."""
        samples = self.path / SAMPLES_FILE
        header = ",".join(samples_header(self.head.names))
        if not samples.exists():
            raise UserError(f"{samples} is missing; cannot resume")
        offsets = _line_offsets(samples)
        with open(samples, "rb") as fh:
            first = fh.readline().decode("utf-8", "replace").rstrip("\r\n")
        if first != header:
            raise UserError(f"{samples}: header does not match the recorded head; cannot resume")
        rows = len(offsets) - 1  # complete data rows
        ext = self.settings.image_format
        names = self._check_rows(samples, rows)
        for r in range(rows):  # a row whose frame never reached the disk (power loss) and all after it
            p = self.path / FRAMES_DIR / names[r]
            if not p.is_file() or p.stat().st_size == 0:
                rows = r
                break
        truth = self.truth_path
        if truth.exists():
            t_off = _line_offsets(truth)
            rows = min(rows, len(t_off) - 1)
            _truncate(truth, t_off[rows])
        _truncate(samples, offsets[rows])
        frames = self.path / FRAMES_DIR
        frames.mkdir(exist_ok=True)
        for p in frames.iterdir():  # frames of rows that were never committed
            stem = p.name.split(".")[0]
            if stem.isdigit() and int(stem) >= rows and p.name.endswith("." + ext):
                p.unlink()
        return rows

    def _check_rows(self, samples: Path, rows: int) -> list[str]:
        """Every kept row must be the schedule's row: same step, kind, index, values, frame name."""
        from faceapp.data.dataset import read_samples

        s = read_samples(samples, self.head.names)
        if rows > self.schedule.total_frames:
            raise UserError(f"{samples} has {rows} rows, more than the schedule's {self.schedule.total_frames}")
        exp = _expected_rows(self.schedule, rows, self.settings.image_format)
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

    # -- running ----------------------------------------------------------------------------------
    @property
    def total(self) -> int:
        return self.schedule.total_frames

    def estimate_seconds(self, fps: float | None) -> float:
        """Time left on the head's clock (settle per step + frames at the camera's rate)."""
        if self.rows_done >= self.total:
            return 0.0
        pos, _ = self.schedule.locate(self.rows_done)
        rest = Schedule(self.head, self.schedule.params, self.schedule.steps[pos:])
        return estimate_seconds(rest, self.settings.settle, fps)

    def run(self, transport: Transport, camera: FrameSource, *,
            on_progress: Callable[[int, int], None] | None = None,
            stop: threading.Event | None = None,
            workers: int = 2, max_inflight: int = 4,
            fsync_interval: float = 1.0, meta_interval: float = 5.0) -> RecordResult:
        """Record the rest of the schedule.

        Returns with status ``complete``, or ``aborted`` when ``stop`` was set or Ctrl-C came (the
        frames in flight are finished first).  Raises :class:`UserError` for a write error or a
        camera that ran out of frames, after marking the dataset ``aborted``.
        """
        clock = transport.clock
        first_row = self.rows_done
        wall0 = time.monotonic()
        head0 = clock.now()
        time_base = self._last_time()
        session = {"started": _now_iso(), "first_row": first_row, "app_version": __version__,
                   "transport": transport.describe(), "camera": camera.describe()}
        writer = _RowWriter(self, workers=workers, max_inflight=max_inflight, fsync_interval=fsync_interval)
        reason, error = "", None
        last_meta = time.monotonic()

        def progress() -> None:
            nonlocal last_meta
            if on_progress is not None:
                on_progress(writer.committed, self.total)
            if time.monotonic() - last_meta > meta_interval:
                last_meta = time.monotonic()
                self._save_meta("recording", writer.committed, None, durable=False)

        try:
            stopped = self._capture(transport, camera, writer, lambda: clock.now() - head0 + time_base,
                                    stop, progress)
            if stopped:
                reason = "stopped"
            writer.drain()
        except KeyboardInterrupt:
            reason = "interrupted"
            writer.drain(safe=True)
        except OSError as exc:  # full disk, read-only, file too large: drop what is not whole
            writer.abandon()
            error = UserError(_oserror_message(self.path, exc))
            reason = str(error)
        except BaseException as exc:  # camera ran out or crashed, transport failed: keep whole frames
            writer.drain(safe=True)
            error, reason = exc, str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"
        finally:
            writer.close()
        self.rows_done = writer.committed
        status = "complete" if self.rows_done == self.total else "aborted"
        session.update(ended=_now_iso(), rows=self.rows_done - first_row, status=status,
                       **({"reason": reason} if reason else {}))
        marked = f"dataset marked {status}"
        try:
            self._save_meta(status, self.rows_done, session, durable=True)
        except OSError as exc:
            marked = f"{META_FILE} could not be updated ({exc.strerror}), its status still says 'recording'"
            if error is None:
                error = UserError(_oserror_message(self.path, exc))
        self.close()  # release the folder: this Recording is finished
        if on_progress is not None:
            on_progress(self.rows_done, self.total)
        if isinstance(error, UserError):
            raise UserError(f"{error}\n{self.rows_done} of {self.total} rows kept, {marked}; fix the cause, then "
                            f"`faceapp record --out {self.path} --resume`") from None
        if error is not None:
            raise error  # a programming error stays a traceback (the dataset is consistent all the same)
        return RecordResult(path=self.path, status=status, rows=self.rows_done, total=self.total,
                            rows_this_run=self.rows_done - first_row, wall_seconds=time.monotonic() - wall0,
                            head_seconds=clock.now() - head0, bytes=folder_bytes(self.path), reason=reason)

    def _capture(self, transport: Transport, camera: FrameSource, writer: "_RowWriter",
                 elapsed: Callable[[], float], stop: threading.Event | None,
                 progress: Callable[[], None]) -> bool:
        """The protocol loop; returns True if stopped early."""
        if self.rows_done >= self.total:
            return False
        pos, idx0 = self.schedule.locate(self.rows_done)
        for step in self.schedule.steps[pos:]:
            if stop is not None and stop.is_set():
                return True
            transport.send_now(step.values)
            transport.clock.sleep(self.settings.settle)
            camera.flush()
            for idx in range(idx0, step.frames):
                frame = camera.read()
                if frame is None:
                    raise UserError(f"camera {camera.describe()} ran out of frames at row "
                                    f"{step.row + idx} of {self.total}")
                writer.submit(step, idx, elapsed(), frame)
                progress()
            idx0 = 0
        return False

    # -- internals --------------------------------------------------------------------------------
    def _last_time(self) -> float:
        if not self.rows_done:
            return 0.0
        with open(self.path / SAMPLES_FILE, "rb") as fh:
            fh.seek(max(0, os.path.getsize(self.path / SAMPLES_FILE) - 4096))
            last = fh.read().rstrip(b"\n").split(b"\n")[-1].decode()
        try:
            return float(last.split(",")[3])
        except (IndexError, ValueError):
            return 0.0

    def _save_meta(self, status: str, rows: int, session: dict[str, Any] | None, durable: bool) -> None:
        meta = dict(self.meta)
        meta["status"] = status
        meta["updated"] = _now_iso()
        meta["counts"] = _counts(self.schedule, rows)
        if self.truth_path.exists():
            meta["ground_truth"] = f"{FEATURES_DIR}/{TRUTH_EXTRACTOR}.csv"
        sessions = list(self.meta.get("sessions", []))
        if session is not None and durable:
            sessions.append(dict(session))
            self.meta["sessions"] = sessions
        meta["sessions"] = sessions
        write_meta(self.path, meta)
        if durable:
            self.meta = meta


def _counts(schedule: Schedule, rows: int) -> dict[str, Any]:
    """Rows written so far, by kind, and the holds they complete."""
    by_kind = {"neutral": 0, "interp": 0, "random": 0}
    holds = {"neutral": 0, "random": 0}
    steps_done = 0
    for s in schedule.steps:
        if s.row >= rows:
            break
        n = min(s.frames, rows - s.row)
        by_kind[s.kind] += n
        if n == s.frames:
            steps_done += 1
            if s.kind in holds:
                holds[s.kind] += 1
    return {"rows": rows, "planned_rows": schedule.total_frames, "rows_by_kind": by_kind,
            "steps_done": steps_done, "planned_steps": len(schedule), "holds_done": holds}


def _expected_rows(schedule: Schedule, rows: int, ext: str) -> dict[str, np.ndarray]:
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


def _line_offsets(path: Path) -> list[int]:
    """Byte offset after each complete line (offsets[0] is after the header)."""
    data = np.fromfile(path, dtype=np.uint8)
    ends = (np.flatnonzero(data == 10) + 1).tolist()
    return ends or [0]


def _truncate(path: Path, size: int) -> None:
    if path.stat().st_size != size:
        with open(path, "r+b") as fh:
            fh.truncate(size)
            fh.flush()
            os.fsync(fh.fileno())


def _remove_created(out: Path, made_folder: bool) -> None:
    """Undo a failed create: only what create itself made."""
    if made_folder:
        shutil.rmtree(out, ignore_errors=True)
        return
    for name in (SAMPLES_FILE, META_FILE, LOCK_FILE):
        try:
            (out / name).unlink()
        except OSError:
            pass
    try:
        (out / FRAMES_DIR).rmdir()
    except OSError:
        pass


def folder_bytes(path: Path) -> int:
    total = 0
    for root, _dirs, files in os.walk(path):
        for f in files:
            try:
                total += os.stat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


# -- the writer ---------------------------------------------------------------------------------------

def encode_image(image: np.ndarray, settings: RecordSettings) -> bytes:
    """Encode one BGR frame as the dataset stores it."""
    import cv2

    if settings.image_format == "png":
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, int(settings.png_compression)])
    else:
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(settings.jpeg_quality)])
    if not ok:
        raise ValueError(f"OpenCV could not encode a {image.shape} {image.dtype} frame as {settings.image_format}")
    return buf.tobytes()


def truth_line(obs: Any, frame_no: int, timestamp: float) -> bytes:
    """One ``features/sim.csv`` row of a frame's ground truth, byte for byte what
    :func:`faceapp.data.featurefile.format_rows` writes (a test holds the two together): OpenFace column
    order, ``", "`` separator, ``frame``/``face_id``/``success`` as integers, floats as ``repr``, zeros
    on a failed row.  ``frame`` is the 1-based row number, ``timestamp`` the samples.csv time.
    Values are rounded first, as featurefile asks of extractors: 0.001 mm / px for positions,
    1e-6 rad for rotations, 1e-4 for AU intensities (a third of the unrounded file size).

    Written out here because the general table writer costs ~1 ms per single row, which is a tenth
    of the whole per-frame budget of a simulated recording."""
    from faceapp.data.featurefile import COLUMNS, SEP

    n_feat = len(COLUMNS) - 5
    if not obs.success:
        values = [0.0] * n_feat
        head = [str(int(frame_no)), "0", repr(float(timestamp)), repr(0.0), "0"]
    else:
        l2 = np.asarray(obs.landmarks_2d, dtype=float).reshape(-1, 2)
        l3 = np.asarray(obs.landmarks_3d, dtype=float).reshape(-1, 3)
        values = np.concatenate([np.round(np.asarray(obs.pose_t, float).ravel(), 3),
                                 np.round(np.asarray(obs.pose_r, float).ravel(), 6),
                                 np.round(np.concatenate([l2[:, 0], l2[:, 1], l3[:, 0], l3[:, 1], l3[:, 2]]), 3),
                                 np.round(np.asarray(obs.aus, float).ravel(), 4)]).tolist()
        if len(values) != n_feat:
            raise ValueError(f"ground truth of row {frame_no} has {len(values)} values, expected {n_feat}")
        head = [str(int(frame_no)), "0", repr(float(timestamp)), repr(float(obs.confidence)), "1"]
    return (SEP.join(head + [repr(v) for v in values]) + "\n").encode()


def round_truth(obs: Any) -> Any:
    """The observation as :func:`truth_line` writes it (rounded), e.g. to compare with a file."""
    import dataclasses

    return dataclasses.replace(obs, pose_t=np.round(obs.pose_t, 3), pose_r=np.round(obs.pose_r, 6),
                               landmarks_2d=np.round(obs.landmarks_2d, 3), landmarks_3d=np.round(obs.landmarks_3d, 3),
                               aus=np.round(obs.aus, 4))


def truth_header() -> bytes:
    from faceapp.data.featurefile import COLUMNS, header_line

    return header_line(COLUMNS).encode()


class _AppendFile:
    """An append-only file written with one ``os.write`` per row; can roll back to the last row."""

    def __init__(self, path: Path):
        self.path = path
        self.fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        self.size = os.fstat(self.fd).st_size

    def append(self, data: bytes) -> None:
        try:
            n = os.write(self.fd, data)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(self.path)) from None
        if n != len(data):
            try:
                os.ftruncate(self.fd, self.size)
            except OSError:
                pass
            raise OSError(errno.ENOSPC, f"short write ({n} of {len(data)} bytes)", str(self.path))
        self.size += n

    def rollback_to(self, size: int) -> None:
        if os.fstat(self.fd).st_size != size:
            os.ftruncate(self.fd, size)
        self.size = size

    def fsync(self) -> None:
        os.fsync(self.fd)

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


class _RowWriter:
    """Encodes and writes frames on a thread pool; commits rows in order as their frames land."""

    def __init__(self, rec: Recording, workers: int, max_inflight: int, fsync_interval: float):
        self.rec = rec
        self.committed = rec.rows_done      # rows in samples.csv
        self.truth_rows = rec.rows_done     # rows in features/sim.csv
        self.pool = ThreadPoolExecutor(max_workers=max(1, workers), thread_name_prefix="faceapp-record")
        self.pending: collections.deque[tuple[Future, int, bytes]] = collections.deque()
        self.max_inflight = max(1, max_inflight)
        self.fsync_interval = fsync_interval
        self.samples = _AppendFile(rec.path / SAMPLES_FILE)
        self.truth_path = rec.truth_path
        self.truth: _AppendFile | None = None
        # Ground truth is kept only if it covers every row so far (it always does for a sim recording).
        self.truth_ok = self.truth_path.exists() or rec.rows_done == 0
        if self.truth_path.exists():
            self.truth = _AppendFile(self.truth_path)
        self._last_sync = time.monotonic()
        self.frames_dir = rec.path / FRAMES_DIR
        self.ext = rec.settings.image_format

    def submit(self, step: Any, idx: int, t: float, frame: Any) -> None:
        row = step.row + idx
        name = frame_name(row, self.ext)
        line = format_sample_row(step.step, step.kind, idx, t, step.values, name).encode()
        image = np.array(frame.image, copy=True)  # the source may reuse its buffer
        want_truth = frame.truth is not None and self.truth_ok
        fut = self.pool.submit(self._write_frame, self.frames_dir / name, image,
                               frame.truth if want_truth else None, row + 1, t)
        self.pending.append((fut, row, line))
        self._commit(block=len(self.pending) >= self.max_inflight)

    def _write_frame(self, path: Path, image: np.ndarray, truth: Any, frame_no: int, t: float) -> bytes | None:
        """On a pool thread: encode and write one frame; return its ground-truth row, if any."""
        truth_row = truth_line(truth, frame_no, t) if truth is not None else None
        data = encode_image(image, self.rec.settings)
        try:
            with open(path, "wb") as fh:
                fh.write(data)
        except OSError as exc:
            try:
                path.unlink()
            except OSError:
                pass
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        return truth_row

    def _commit(self, block: bool = False, all_: bool = False) -> None:
        """Append the rows whose frames are on disk, in order.  The row counters make a commit that
        was interrupted halfway safe to repeat (no row is appended twice)."""
        while self.pending and (all_ or block or self.pending[0][0].done()):
            fut, row, line = self.pending[0]
            truth_row = fut.result()  # re-raises a failed frame write (OSError) on the recording thread
            if truth_row is not None and self.truth_rows == row:
                if self.truth is None:
                    self._open_truth()
                self.truth.append(truth_row)
                self.truth_rows = row + 1
            if self.committed == row:
                self.samples.append(line)
                self.committed = row + 1
            self.pending.popleft()
            block = False
        if time.monotonic() - self._last_sync > self.fsync_interval:
            self.sync()

    def _open_truth(self) -> None:
        self.truth_path.parent.mkdir(exist_ok=True)
        self.truth = _AppendFile(self.truth_path)
        if self.truth.size == 0:
            self.truth.append(truth_header())

    def sync(self) -> None:
        self._last_sync = time.monotonic()
        if self.truth is not None:
            self.truth.fsync()
        self.samples.fsync()

    def drain(self, safe: bool = False) -> None:
        """Commit every frame in flight (``safe``: on a failure keep what is whole instead of raising)."""
        if not safe:
            self._commit(all_=True)
            return
        try:
            self._commit(all_=True)
        except BaseException:  # noqa: BLE001 - already stopping: keep what is whole
            self.abandon()

    def abandon(self) -> None:
        """After a failure: keep the rows committed so far, delete the frames of the rest."""
        for fut, row, _line in self.pending:
            try:
                fut.result()
            except BaseException:  # noqa: BLE001
                pass
            try:
                (self.frames_dir / frame_name(row, self.ext)).unlink()
            except OSError:
                pass
        self.pending.clear()

    def close(self) -> None:
        """Finish: no thread left, files ending with whole rows, ground truth cut to samples.csv."""
        self.pool.shutdown(wait=True)
        if self.pending:
            self.abandon()
        self._reconcile()
        try:
            self.sync()
        except OSError:
            pass
        self.samples.close()
        if self.truth is not None:
            self.truth.close()
        fsync_dir(self.frames_dir)

    def _reconcile(self) -> None:
        # Count from the disk, not from the counters: an interrupt between a write and its counter
        # update must not leave a row twice or a feature row without its sample row.
        try:
            offs = _line_offsets(self.samples.path)
            rows = len(offs) - 1
            self.samples.rollback_to(offs[rows])
            self.committed = rows
            if self.truth is not None:
                t_offs = _line_offsets(self.truth.path)
                self.truth.rollback_to(t_offs[min(rows, len(t_offs) - 1)])
        except OSError:
            pass
