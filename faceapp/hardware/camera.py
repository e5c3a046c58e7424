"""Frame sources: where images of the face come from (webcam, video file, image folder, simulator).

Device code here knows nothing of Qt; the GUI reads frames on a worker thread.  A frame may carry
``truth``, the simulator's ground-truth :class:`~faceapp.data.observation.Observation`, which the ``sim``
extractor reports and the recorder stores as ``features/sim.csv``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from faceapp.util.clock import Clock, RealClock
from faceapp.util.errors import UserError

MAX_WEBCAM_INDEX = 99
"""Webcam indices are 0..99: OpenCV reads a number from 100 up as a backend code plus an index
(``200`` is V4L2's device 0), so a larger number would open some other device than the one named."""


def webcam_index(spec: str) -> int | None:
    """The webcam index a camera spec is (``"0"``, ``"12"``), or None if it is not a number.

    Only ASCII digits count: ``"²"`` is a digit to :meth:`str.isdigit` but not to :func:`int`.
    Raises :class:`UserError` for an index above :data:`MAX_WEBCAM_INDEX`, so no front end clamps
    or reinterprets it silently."""
    text = str(spec).strip()
    if not (text.isascii() and text.isdigit()):
        return None
    index = int(text)
    if index > MAX_WEBCAM_INDEX:
        raise UserError(f"camera {text}: a webcam index is 0..{MAX_WEBCAM_INDEX} (OpenCV reads larger numbers "
                        "as a backend code plus an index)")
    return index


@dataclass
class Frame:
    """One image (BGR uint8, row-major, like OpenCV) and when it was taken; ``image`` is ``None``
    for a frame taken with :meth:`FrameSource.grab`."""

    image: np.ndarray | None
    t: float = 0.0
    index: int = 0
    truth: Any = None
    meta: dict[str, Any] = field(default_factory=dict)


SENDER_SILENT_S = 1.0
"""A network source that has had no packet for longer than this has stopped sending: its summary
and the Mirror page's packet counters say so (a sender that merely lost the face still sends)."""


class FrameSource:
    """Interface of a camera.

    ``read()`` returns the next :class:`Frame` or ``None`` at the end of a file/folder.  ``grab()``
    takes the next frame like ``read()`` but without its pixels (``image`` is ``None``): a recorder
    calls it for frames whose pixels it will not keep, and a source that can skip making them
    overrides it (the simulator does not render them; a driver need not decode them).  ``flush()``
    drops frames a driver has buffered, so that the next ``read()`` shows the present (a recorder
    calls it after the settle time).  ``clock`` is the time base the frames are stamped with.
    """

    kind = "base"
    clock: Clock = RealClock()
    fps: float | None = None
    frame_count: int | None = None  # known for files and folders, None for live sources

    def read(self) -> Frame | None:
        raise NotImplementedError

    seekable = False
    """Whether :meth:`seek` works: files and folders, where an operator can step through frames."""
    carries_truth = False
    """Its frames carry the simulator's ground truth (``Frame.truth``), which an extractor with
    :attr:`~faceapp.features.extractor.ExtractorKind.reads_truth` needs."""

    def seek(self, position: int) -> None:
        """Make the frame at ``position`` (0-based, in file order) the next one ``read()`` returns."""
        raise NotImplementedError(f"{self.describe()} cannot seek")

    def grab(self) -> Frame | None:
        """The next frame without its pixels (same time, index, truth and meta as ``read()``)."""
        frame = self.read()
        if frame is not None:
            frame.image = None
        return frame

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return self.kind

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass(frozen=True)
class FrameSourceKind:
    """A registered camera kind.

    ``accepts(spec)`` says whether a ``--camera`` spec is for this kind (``sim``, ``0``, a video
    file, an image folder); ``open(spec, head=None, transport=None)`` opens it.  The simulated
    camera uses ``transport`` to film the same simulated head that the transport drives.
    """

    name: str
    description: str
    accepts: Callable[[str], bool]
    open: Callable[..., FrameSource]
    live: bool = True
    streams: bool = False
    """Frames arrive on a sender's clock (a phone streaming over the network), so a session that reads
    them runs on real time even with the simulated head; files and simulated people can be replayed on
    a virtual clock."""
    standalone: bool = False
    """It opens and runs without the head or its transport (a simulated person of its own), so it can
    run in a process of its own (:mod:`faceapp.hardware.source_process`)."""
