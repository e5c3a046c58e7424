"""What a recording will cost before it starts: frames, time on the head and bytes on disk.

A recording wizard shows these as the operator changes the protocol, so they are computed by
arithmetic (:func:`faceapp.data.schedule.planned_size`), never by building the schedule.  The bytes of
a frame are measured by encoding a sample frame with the chosen format (:func:`frame_bytes`); without
a sample the figures of :data:`TYPICAL_FRAME_BYTES` (the simulated head's 640 x 480 camera) stand in.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from faceapp.data.record.settings import RecordSettings
from faceapp.data.record.writer import encode_image
from faceapp.data.schedule import planned_size
from faceapp.hardware.head import Head

TYPICAL_FRAME_BYTES = {"jpg": 20_000, "png": 450_000}
"""Bytes of one 640 x 480 face frame (JPEG at the default quality 55: about 20 kB; PNG at level 1), when no sample
frame has been measured."""
PREVIEW_SHARE = 1 / 12
"""An interpolation frame kept as a quarter-size preview costs about this share of a full frame."""
CSV_ROW_BYTES = 120
"""samples.csv: one row of about this many bytes per frame (14 actuators)."""


@dataclass(frozen=True)
class Estimate:
    """The planned size of a recording: frames by kind, steps, seconds on the head's clock, bytes."""

    frames: int
    hold_frames: int
    interp_frames: int
    steps: int
    seconds: float
    bytes: int
    frame_bytes: int
    measured: bool       # frame_bytes comes from a sample frame (else a typical figure)

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def frame_bytes(image: np.ndarray, settings: RecordSettings, preview: bool = False) -> int:
    """Bytes of ``image`` encoded as the recording would store it."""
    return len(encode_image(image, settings, preview=preview))


def estimate(head: Head, values: Mapping[str, Any], fps: float | None = 30.0,
             sample: np.ndarray | None = None) -> Estimate:
    """Frames, time and disk size of a new recording of ``head`` with the protocol ``values`` (by
    parameter name, see ``RECORD_PARAMS``; checked); ``fps``: the camera's rate (None: unknown, frames
    cost no time); ``sample``: a frame of the camera to measure the bytes per frame with."""
    settings = RecordSettings.from_values(values, head)
    sched = settings.schedule
    steps, frames = planned_size(sched)
    interp = 2 * sched.random_frames * sched.interp_steps
    holds = int(frames) - interp
    if sample is not None:
        full = frame_bytes(sample, settings)
        small = frame_bytes(sample, settings, preview=True) if settings.interp_frames == "preview" else full
    else:
        full = TYPICAL_FRAME_BYTES[settings.image_format]
        small = int(full * PREVIEW_SHARE) if settings.interp_frames == "preview" else full
    if settings.interp_frames == "none":
        small = 0
    per_frame = 1.0 / fps if fps else 0.0
    seconds = steps * settings.settle + frames * per_frame
    size = holds * full + interp * small + int(frames) * CSV_ROW_BYTES
    return Estimate(frames=int(frames), hold_frames=holds, interp_frames=interp, steps=int(steps),
                    seconds=float(seconds), bytes=int(size), frame_bytes=int(full), measured=sample is not None)
