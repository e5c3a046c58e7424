"""Feature extractors: frames in, :class:`~faceapp.data.observation.Observation` out.

An extractor is stateful (it tracks the face between frames, and AU estimates may be relative to a
neutral face seen earlier), so each video or dataset gets a fresh one from ``ExtractorKind.create``
and ``reset()`` is called when frames stop being consecutive.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from faceapp.hardware.camera import Frame
from faceapp.data.observation import Observation


class Extractor:
    """Interface of a running extractor."""

    name = "base"
    reads_grey = False
    """True for an extractor that looks at grey levels only: a dataset's frames are then decoded
    straight to one channel (JPEG's luma without its colour: ~4x cheaper than decoding colour and
    converting, and within a grey level or two of that conversion)."""
    runs_apart = False
    """True when the extraction runs outside the caller's process (its waits free the GIL): a live
    loop then extracts one frame ahead (:class:`~faceapp.live.feed.Feed`'s ``prepare``)."""

    def extract(self, frame: Frame) -> Observation:
        """Features of one frame; a frame without a face gives ``success = False``, never raises."""
        raise NotImplementedError

    def reset(self) -> None:
        """Forget tracking state (the next frame is not a continuation of the last)."""

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class ExtractorKind:
    """A registered extractor.  ``available()`` returns ``None`` when it can run on this machine or
    a message saying what is missing and how to get it (e.g. the OpenFace binary)."""

    name: str
    description: str
    create: Callable[..., Extractor]
    available: Callable[[], str | None] = lambda: None
    estimates_aus: bool = True
    reads_truth: bool = False
    """It reads the simulator's ground truth carried by the frame, not the pixels: it sees a face
    only in frames from a source that :attr:`~faceapp.hardware.camera.FrameSource.carries_truth`."""
    feature_file: bool = True
    """Its observations fit a feature file (pose, landmarks, AUs: OpenFace's columns).  False for one
    that gives ARKit blendshapes only (``landmarker``): it serves mirror mode and the live camera,
    and dataset or file extraction refuses it."""
