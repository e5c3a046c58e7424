"""The Mirror page's session on a worker thread, and the newest state it leaves for the page.

:func:`mirror_job` is a :class:`~faceapp.gui.worker.Worker` job (``on_progress=``, ``stop=``): it
opens the session with :func:`faceapp.live.mirror_job.open_session` on the real clock (an operator
watches it live; the command line's virtual clock is for measuring) and runs it with
:func:`~faceapp.live.mirror_job.run_session`, so the GUI writes the same ``mirror.csv`` /
``summary.json`` as ``faceapp mirror --out``.  Each :class:`~faceapp.live.mirror.MirrorRow` goes
into a :class:`LiveState` that the next row overwrites; the page's display timer takes the newest,
so a slow display never holds the loop back and nothing queues on the event loop.

Each row carries its frame's picture (``MirrorRow.image``), which the display shows beside the robot.

The extractors named in :data:`PROCESS_EXTRACTORS` run in a process of their own
(:mod:`faceapp.features.extract_process`): dlib holds the GIL for its whole shape prediction, which in
this process would stall the page's painting and the renderers of the simulated person and robot.
So does the simulated person (:data:`PROCESS_SOURCES`, :mod:`faceapp.hardware.source_process`): its
render costs a core's 8-11 ms a frame, which the page's painting and the loop need.

Thread-safe by a lock; nothing here imports Qt.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from faceapp.features.extract_process import in_process_registries
from faceapp.hardware.head import Head
from faceapp.hardware.source_process import sources_in_processes
from faceapp.learn.modelfile import read_manifest, trained_head
from faceapp.live.feed import Feed
from faceapp.live.mirror import MirrorRow
from faceapp.live.mirror_files import STAGES
from faceapp.live.mirror_job import Session, open_session, run_session
from faceapp.live.mirror_settings import MirrorSettings
from faceapp.plugins import Registries
from faceapp.util.clock import RealClock
from faceapp.util.errors import UserError
from faceapp.util.progress import frames_text

MIN_PICTURE = 32
"""A frame image smaller than this (``sim-person:render=0``'s 8x8 blank, an OpenFace CSV's) is no
picture: the view then shows the landmarks alone."""
LATENCY_WINDOW = 60
"""Rows the live latency medians are taken over (about 2 s at 30 fps)."""
PROCESS_EXTRACTORS: tuple[str, ...] = ("dlib68",)
"""Extractor kinds the page runs in a process of their own (see the module docstring); the others
(``sim`` reads the ground truth, ``openface`` runs its own binary) cost this process little."""
PROCESS_SOURCES: tuple[str, ...] = ("sim-person",)
"""Human sources the page opens in a process of their own (standalone kinds that render)."""


@dataclass(frozen=True)
class MirrorRequest:
    """What the operator chose: the arguments of ``faceapp mirror``."""

    model: str
    camera: str
    settings: MirrorSettings
    head: str | None = None        # None: the head the model was trained for
    port: str | None = None
    out: str | None = None         # None: no recording


@dataclass
class Snapshot:
    """A copy of :class:`LiveState` for the GUI thread."""

    seq: int = 0
    row: MirrorRow | None = None
    rgb: np.ndarray | None = None
    rows: int = 0
    fps: float = 0.0
    medians: dict[str, float | None] = field(default_factory=dict)
    calibrated: int = 0
    """Frames with a face in the calibration in progress (or the last one)."""
    describe: dict[str, Any] | None = None
    dropped: int = 0
    """Frames the loop never processed so far (a live camera's, and a recording's skipped)."""
    skipped: int = 0
    """A recording's frames skipped so far to keep to its own speed (see :class:`~faceapp.live.feed.Feed`)."""
    behind: float = 0.0
    """The furthest the loop has been behind the recording's clock so far, seconds."""
    packets: dict[str, int] | None = None
    """A network source's counters (received, dropped, malformed...); None for any other source."""
    silent: float | None = None
    """Seconds since the network source's last frame arrived (None before the first)."""


class LiveState:
    """The newest row of the running session, its picture, and rolling latency figures."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._snap = Snapshot()
        self._times: deque[dict[str, float | None]] = deque(maxlen=LATENCY_WINDOW)
        self._stamps: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self.session: Session | None = None
        self.recalibrate = threading.Event()
        """Set by the page: the loop takes the next frames as the human's neutral face again."""
        self._was_calibrating = False

    def opened(self, session: Session) -> None:
        with self._lock:
            self.session = session
            self._snap.describe = dict(session.describe)

    def put(self, row: MirrorRow, rgb: np.ndarray | None, feed: Feed | None = None) -> None:
        """The newest row; ``feed``'s counters are taken with it (on the loop's thread, between two
        frames, so they agree with each other)."""
        now = time.monotonic()
        with self._lock:
            s = self._snap
            if feed is not None:
                s.dropped, s.skipped, s.behind = feed.dropped, feed.skipped, feed.behind_max
                s.packets, s.silent = packet_counters(feed.source)
            self._times.append(row.times)
            self._stamps.append(now)
            calibrating = row.state == "calibrating"
            if calibrating and not self._was_calibrating:
                s.calibrated = 0
            if calibrating and row.success:
                s.calibrated += 1
            self._was_calibrating = calibrating
            s.seq += 1
            s.rows += 1
            s.row = row
            s.rgb = rgb

    def snapshot(self, figures: bool = True) -> Snapshot:
        """The newest state; ``figures=False`` leaves out the rolling medians and rate (the page
        asks for them only when it rewrites its numbers, a few times a second)."""
        with self._lock:
            s = self._snap
            fps = 0.0
            medians: dict[str, float | None] = {}
            if figures:
                stamps = self._stamps
                if len(stamps) > 1 and stamps[-1] > stamps[0]:
                    fps = (len(stamps) - 1) / (stamps[-1] - stamps[0])
                for stage in STAGES:
                    vals = [t[stage] for t in self._times if t.get(stage) is not None]
                    medians[stage] = float(np.median(vals)) if vals else None
            return Snapshot(s.seq, s.row, s.rgb, s.rows, fps, medians, s.calibrated,
                            None if s.describe is None else dict(s.describe), s.dropped, s.skipped, s.behind,
                            None if s.packets is None else dict(s.packets), s.silent)


def counts_packets(source: Any) -> bool:
    """Whether ``source`` counts the packets it receives (a network sender's source)."""
    return callable(getattr(source, "counters", None))


def packet_counters(source: Any) -> tuple[dict[str, int] | None, float | None]:
    """A network source's packet counters and seconds since its last frame (``(None, None)`` for a
    source that counts no packets); taken on the loop's thread, beside the feed's counters."""
    if not counts_packets(source):
        return None, None
    counters = source.counters
    silent = getattr(source, "silent_for", None)
    return dict(counters()), silent() if callable(silent) else None


def picture(image: np.ndarray | None) -> np.ndarray | None:
    """A frame's picture (BGR or grey) as RGB for display, or None when it is no real picture."""
    if image is None:
        return None
    img = np.asarray(image)
    if img.ndim < 2 or min(img.shape[:2]) < MIN_PICTURE:
        return None
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


@dataclass(frozen=True)
class NetworkKind:
    """A network sender the Mirror page offers: the field the operator fills (a port, the phone's
    address, an endpoint), its default, one line of help and, for its tooltip, how to set it up."""

    field: str
    default: str
    help: str
    how: str
    port_after: str = ""
    """Where the port is in the field: "" (the field is the port), ":" (after the last colon), or
    "-" (no port to check)."""


NETWORK_KINDS: dict[str, NetworkKind] = {
    "livelink": NetworkKind("Port", "11111", "Live Link Face (iPhone) over UDP",
                            "In the Live Link Face app: Settings, Live Link, add a target with this computer's "
                            "address and this port."),
    "ifacialmocap": NetworkKind("Phone address", "", "iFacialMocap (iPhone): its address",
                                "The address the iFacialMocap app shows; the page asks the phone to stream to "
                                "UDP port 49983. Left empty, the page only listens (for a phone already sending "
                                "here).", "-"),
    "vmc": NetworkKind("Port", "39539", "a VMC sender (VSeeFace, Warudo...)",
                       "In the sender: VMC protocol output to this computer's address and this UDP port."),
    "facsvatar": NetworkKind("Endpoint", "tcp://127.0.0.1:5571", "FACSvatar's ZeroMQ bridge",
                             "The address FACSvatar's bridge publishes on (needs the pyzmq package).", ":"),
}
"""The network sources by spec prefix (``kind`` or ``kind:FIELD``)."""


def split_network(spec: str) -> tuple[str, str] | None:
    """``(kind, field)`` of a network source spec, None for any other source."""
    kind, _, rest = spec.strip().partition(":")
    return (kind, rest) if kind in NETWORK_KINDS else None


def source_help(spec: str) -> tuple[str, str]:
    """What the human source ``spec`` is, for the operator: one short line, and a longer tooltip."""
    spec = spec.strip()
    net = split_network(spec)
    if net is not None:
        return NETWORK_KINDS[net[0]].help, NETWORK_KINDS[net[0]].how
    if spec.startswith("sim-person"):
        line = "a simulated person, no camera needed"
        return line, line + "; its true values are known, so the page marks them on the bars"
    if spec.isdigit():
        return f"webcam {spec} of this computer", "a camera plugged into this computer, by its number (0: the first)"
    if spec.lower().endswith(".csv"):
        return "a CSV file: OpenFace or Live Link Face", "a CSV file replayed at its own speed: an OpenFace CSV, " \
            "or a Live Link Face export (its blendshapes shown as bars)"
    line = "a video file or an image folder" if spec else "choose a human source"
    return line, "a webcam number, a video file, an image folder, a CSV file, or a network sender from the list"


def check_source(spec: str) -> None:
    """A network source's port in plain words (the rest is said when the source opens)."""
    net = split_network(spec)
    if net is None:
        return
    kind, rest = net
    nk = NETWORK_KINDS[kind]
    if nk.port_after == "-" or not rest:
        return
    port = rest.rsplit(":", 1)[-1] if nk.port_after == ":" or ":" in rest else rest
    if nk.port_after == ":" and port.startswith("//"):
        return                                   # an endpoint without a port: the source's default
    if not (port.isascii() and port.isdigit()) or not 1 <= int(port) <= 65535:
        raise UserError(f"Human, {nk.field.lower()}: {port!r} is not a port number; give a whole number from "
                        f"1024 to 65535 (the port the sender sends to; the usual one is "
                        f"{nk.default.rsplit(':', 1)[-1]})")
    if int(port) < 1024:
        raise UserError(f"Human, {nk.field.lower()}: port {port} needs administrator rights; use one from 1024 "
                        f"to 65535 (the usual one is {nk.default.rsplit(':', 1)[-1]})")


def check_request(request: MirrorRequest) -> None:
    """What can be said before anything opens: a model file that is not there, a recording folder
    that is a file.  (The session says the rest: a video that is missing, a bad model file.)"""
    if not request.model.strip():
        raise UserError("choose a model file (a .faceapp file from the Train page or `faceapp train`)")
    path = Path(request.model)
    if not path.exists():
        raise UserError(f"model file {path} does not exist")
    if path.is_dir():
        raise UserError(f"model file {path} is a folder; choose the .faceapp file")
    if not request.camera.strip():
        raise UserError("choose a human source: a webcam index, a video, an OpenFace CSV or sim-person")
    check_source(request.camera)
    if request.out is not None and Path(request.out).is_file():
        raise UserError(f"recording folder {request.out} is a file; choose a folder")


def mirror_job(request: MirrorRequest, live: LiveState, reg: Registries,
               wait_port: Callable[[], None] | None = None, *,
               on_progress: Callable[..., None], stop: threading.Event) -> dict[str, Any]:
    """Open and run one session (on the worker thread); returns its summary.  ``wait_port`` (from
    the window, when its Control page let go of the head's port) waits until the port is free;
    ``on_progress("opened", describe)`` tells the GUI the session is open (a single report, so the
    worker's throttling never drops it)."""
    check_request(request)
    if wait_port is not None:
        wait_port()
    apart = sources_in_processes(in_process_registries(reg, PROCESS_EXTRACTORS), PROCESS_SOURCES)
    session = open_session(request.model, request.camera, request.settings, head_name=request.head,
                           port=request.port, out=request.out, stop=stop, reg=apart, clock=RealClock())
    loop = session.loop
    try:
        live.opened(session)
        on_progress("opened", session.describe)
    except BaseException:
        session.close()
        raise

    def on_row(row: MirrorRow) -> None:
        # runs on this thread between two frames of the loop, so changing the loop here is safe
        if live.recalibrate.is_set():
            live.recalibrate.clear()
            loop.recalibrate()
        live.put(row, picture(row.image), loop.feed)

    return run_session(session, on_row)


def model_head(path: str | Path, reg: Registries) -> tuple[Head, dict[str, Any]]:
    """The head a model file was trained for, and its metadata, from the manifest alone (cheap:
    no pipeline is loaded)."""
    meta = read_manifest(path).get("meta") or {}
    return trained_head(meta, reg, source=str(path))[0], meta


def alignment_text(loop: Any) -> str:
    """How the loop aligns the human to the robot, for the status line: the geometric route's
    alignment, or the AU route (whose own per-AU range alignment replaces it)."""
    route = getattr(loop, "route", None)
    if route is not None:
        return f"AU route from the {'blendshapes' if route.signal == 'blendshapes' else 'AUs'}"
    return f"alignment {loop.settings.alignment}"


ENDED = {"stopped": "stopped", "frames": "done", "source ended": "the source ended",
         "source failed": "the source failed", "transport failed": "the transport failed"}


def summary_text(s: dict[str, Any]) -> str:
    """How a session ended, for the page's status line (HTML line breaks)."""
    text = f"{ENDED.get(s.get('ended'), s.get('ended'))}: {s.get('frames', 0):,} frames, " \
           f"{s.get('frames_with_face', 0):,} with a face"
    text += "; the head is back at neutral" if s.get("eased_to_neutral") else "; the head could NOT be eased to neutral"
    if s.get("error"):
        text += f"<br>{s['error']}"
    if s.get("skipped_frames"):
        text += (f"<br>the loop fell behind the recording (by up to {s.get('behind_max_s', 0):.1f} s): "
                 f"{frames_text(s['skipped_frames'])} skipped to keep to "
                 "its own speed")
    if s.get("rmse_mean") is not None:
        text += (f"<br>mean RMSE against the person's true values {s['rmse_mean']:.1f} "
                 f"(predicting their mean: {s.get('baseline_rmse_mean', float('nan')):.1f})")
    if s.get("out"):
        csv = Path(s["out"]) / "mirror.csv"
        text += f"<br>recorded to {csv} (to replay it on a head: faceapp play {csv}, in a terminal)"
    return text
