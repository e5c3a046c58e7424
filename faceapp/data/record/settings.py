"""How a recording is made: the protocol's parameters, declared once, and :class:`RecordSettings`.

:data:`RECORD_PARAMS` is the full list an operator can set (the schedule's, from
:mod:`faceapp.data.schedule`, plus timing and image format).  ``faceapp record`` makes its options
from it, :meth:`RecordSettings.check` validates with it, and a GUI recording form can build its fields
from it (type, default, unit, range, help).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from faceapp.data.dataset import META_FILE
from faceapp.data.schedule import (HOLD_FRAMES, INTERP_STEPS, NEUTRAL_RATIO, RANDOM_FRAMES, SAMPLER, SCHEDULE_PARAMS,
                                   SEED, ScheduleParams)
from faceapp.hardware.head import MAX_SETTLE_S, Head
from faceapp.util.errors import UserError
from faceapp.util.params import Param, by_name, check_values

PROTOCOL = "random-motion"
IMAGE_FORMATS = ("jpg", "png")

SETTLE = Param("settle", float, 0.25, vmin=0, vmax=MAX_SETTLE_S, vmax_open=True, unit="s", label="settle time",
               metavar="S", default_text="the head's settle, 0.25",
               help="seconds to wait after each command before filming")
IMAGE_FORMAT = Param("image_format", str, "jpg", choices=IMAGE_FORMATS, label="image format", flag="--png",
                     switch="png", help="store lossless PNG frames instead of JPEG")
JPEG_QUALITY = Param("jpeg_quality", int, 75, vmin=1, vmax=100, label="JPEG quality", metavar="Q",
                     help="JPEG quality of the random holds' frames, the ones the models learn from "
                          "(docs/PERFORMANCE.md compares the choices)")
NEUTRAL_JPEG_QUALITY = Param("neutral_jpeg_quality", int, 40, vmin=1, vmax=100, label="neutral JPEG quality",
                             metavar="Q",
                             help="JPEG quality of the other frames: the neutral holds (only their landmarks "
                                  "are used: the neutral-face reference) and the interpolation previews")
PNG_COMPRESSION = Param("png_compression", int, 1, vmin=0, vmax=9, label="PNG compression", cli=False,
                        help="zlib level of PNG frames; 1 (OpenCV's default) is fast, files ~10% larger than 9")
INTERP_FRAMES = ("preview", "full", "none")
INTERP_PIXELS = Param("interp_frames", str, "preview", choices=INTERP_FRAMES, label="interpolation frames",
                      metavar="HOW",
                      help="pixels kept of the frames filmed while the head moves between holds: 'preview' "
                           "(a quarter-size image; nothing learns from them, extraction skips them), "
                           "'full', or 'none' (rows with their values and time but no frame file; the "
                           "simulated head then does not render them)")
PREVIEW_SCALE = 4
"""An interpolation frame's preview is the frame at 1/4 of its width and height."""
RECORDING_PARAMS: tuple[Param, ...] = (SETTLE, IMAGE_FORMAT, JPEG_QUALITY, NEUTRAL_JPEG_QUALITY, PNG_COMPRESSION,
                                       INTERP_PIXELS)
RECORD_PARAMS: tuple[Param, ...] = (RANDOM_FRAMES, NEUTRAL_RATIO, INTERP_STEPS, HOLD_FRAMES, SEED, SETTLE, SAMPLER,
                                    IMAGE_FORMAT, JPEG_QUALITY, NEUTRAL_JPEG_QUALITY, PNG_COMPRESSION, INTERP_PIXELS)
"""Every parameter of a recording (the schedule's and these), in the order the CLI and a form show them."""


@dataclass(frozen=True)
class RecordSettings:
    """How a recording is made: the schedule plus timing and image format (stored in dataset.json)."""

    schedule: ScheduleParams = field(default_factory=ScheduleParams)
    settle: float = SETTLE.default
    image_format: str = IMAGE_FORMAT.default
    jpeg_quality: int = JPEG_QUALITY.default
    png_compression: int = PNG_COMPRESSION.default
    interp_frames: str = INTERP_PIXELS.default
    neutral_jpeg_quality: int = NEUTRAL_JPEG_QUALITY.default

    def quality_of(self, kind: str) -> int:
        """The JPEG quality of a frame of a step of ``kind`` (random, neutral, interp)."""
        return int(self.jpeg_quality if kind == "random" else self.neutral_jpeg_quality)

    def check(self) -> "RecordSettings":
        """Raise :class:`UserError` naming the first bad parameter."""
        self.schedule.check()
        for p in RECORDING_PARAMS:
            p.check(getattr(self, p.name))
        return self

    def values(self) -> dict[str, Any]:
        """Every parameter of :data:`RECORD_PARAMS` by name (what a form shows, what a resume compares)."""
        sched = self.schedule.to_dict()
        return {**{p.name: sched[p.name] for p in SCHEDULE_PARAMS},
                **{p.name: getattr(self, p.name) for p in RECORDING_PARAMS}}

    @classmethod
    def from_values(cls, values: Mapping[str, Any], head: Head | None = None) -> "RecordSettings":
        """Settings from the parameters given by name (the others take their defaults; the settle
        time defaults to ``head``'s own), checked."""
        check_values(RECORD_PARAMS, values)
        own = by_name(RECORDING_PARAMS)
        sched = ScheduleParams(**{k: v for k, v in values.items() if k not in own})
        rest = {k: v for k, v in values.items() if k in own}
        if "settle" not in rest and head is not None:
            rest["settle"] = head.settle
        return cls(schedule=sched, **rest).check()

    def protocol_dict(self) -> dict[str, Any]:
        d = self.schedule.to_dict()
        d.pop("seed")
        return {"name": PROTOCOL, **d, "settle": float(self.settle)}

    def frames_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": self.image_format}
        if self.image_format == "jpg":
            d["jpeg_quality"] = int(self.jpeg_quality)
            d["neutral_jpeg_quality"] = int(self.neutral_jpeg_quality)
        else:
            d["png_compression"] = int(self.png_compression)
        d["interp"] = self.interp_frames
        return d

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> "RecordSettings":
        """The settings a dataset was recorded with (``dataset.json``), so a resume continues them."""
        proto = dict(meta.get("protocol", {}))
        if proto.get("name") != PROTOCOL:
            raise UserError(f"dataset protocol {proto.get('name')!r} is not {PROTOCOL!r}: cannot resume it")
        frames = dict(meta.get("frames", {}))
        try:
            sched = ScheduleParams.from_dict({**proto, "seed": meta.get("seed", SEED.default)})
            return cls(schedule=sched, settle=float(proto.get("settle", SETTLE.default)),
                       image_format=str(frames.get("format", IMAGE_FORMAT.default)),
                       jpeg_quality=int(frames.get("jpeg_quality", JPEG_QUALITY.default)),
                       # recordings from before this setting used one quality for every frame
                       neutral_jpeg_quality=int(frames.get("neutral_jpeg_quality",
                                                           frames.get("jpeg_quality", NEUTRAL_JPEG_QUALITY.default))),
                       png_compression=int(frames.get("png_compression", PNG_COMPRESSION.default)),
                       # recordings from before this setting kept every frame whole
                       interp_frames=str(frames.get("interp", "full"))).check()
        except (TypeError, ValueError, UserError) as exc:
            raise UserError(f"{META_FILE}: bad protocol parameters: {exc}") from None

