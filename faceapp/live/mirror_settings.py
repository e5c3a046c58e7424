"""How the mirror loop runs: its parameters, declared once, and :class:`MirrorSettings`.

:data:`MIRROR_PARAMS` is what an operator can set; ``faceapp mirror`` makes its options from it
(:func:`faceapp.util.params.add_arguments`), :meth:`MirrorSettings.check` validates with it, and the
GUI's mirror tab can build its form from it.  The model, camera, head and output folder are not
parameters of the loop but of the session (``faceapp mirror`` options of their own).
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping

from faceapp.live.alignment import ALIGNMENTS, DEFAULT_ALIGNMENT
from faceapp.live.au_route import ROUTES
from faceapp.live.smoothing import SMOOTHERS
from faceapp.util.params import Param, check_values

ALIGNMENT = Param("alignment", str, DEFAULT_ALIGNMENT, choices=ALIGNMENTS,
                  help="how the human's features are aligned to the robot's (see faceapp.live.alignment)")
ROUTE = Param("route", str, "auto", choices=ROUTES,
              help="geometric: landmark features aligned to the robot's face; au: action units (from "
                   "blendshapes or the source's AUs) aligned per AU to the robot's ranges, no landmarks and no "
                   "calibration; auto: au for blendshape or AU-only sources, else geometric (see faceapp.live.au_route)")
SMOOTHING = Param("smoothing", str, "auto", choices=SMOOTHERS,
                  help="smoothing of the commands: none, ema or one-euro (Casiez et al. 2012); auto: none for a "
                       "blendshape source (its tracker filtered it already), else one-euro "
                       "(see faceapp.live.smoothing)")
NECK = Param("neck", bool, False,
             help="drive the neck actuators from the human's head pose (gains from the head file's [head.neck])")
FRAMES = Param("frames", int, 0, vmin=0, label="frames",
               help="stop after this many human frames (0: until the source ends or Ctrl-C)")
CALIBRATE_FRAMES = Param("calibrate_frames", int, 60, vmin=1, vmax=100_000, label="calibration frames",
                         metavar="K",
                         help="the first K frames with a face are the human's neutral face (about 2 s at 30 fps)")
NEUTRAL = Param("neutral", str, "", metavar="FILE", label="neutral file", default_text="calibrate",
                help="the human's neutral face from an earlier session's neutral.json instead of calibrating")
EXTRACTOR = Param("extractor", str, "", metavar="NAME", default_text="the model's extractor",
                  help="face extractor for the camera frames")
HOLD = Param("hold", float, 0.5, vmin=0, vmax=60, unit="s", label="face-lost hold", metavar="S",
             help="when the face is lost, hold the last command this long, then ease to neutral")
EMA_TAU = Param("ema_tau", float, 0.1, vmin=0.001, vmax=10, unit="s", label="EMA time constant", metavar="S",
                help="time constant of --smoothing ema")
MIN_CUTOFF = Param("min_cutoff", float, 1.5, vmin=0.01, vmax=100, unit="Hz", label="one-euro minimum cutoff",
                   metavar="HZ", help="cutoff of a still face (--smoothing one-euro)")
BETA = Param("beta", float, 0.01, vmin=0, vmax=10, label="one-euro beta", metavar="X",
             help="how fast the cutoff rises with speed, Hz per unit/s (--smoothing one-euro)")
D_CUTOFF = Param("d_cutoff", float, 1.0, vmin=0.01, vmax=100, unit="Hz", label="one-euro speed cutoff",
                 metavar="HZ", help="cutoff of the speed estimate (--smoothing one-euro)")
CLOCK = Param("clock", str, "auto", choices=("auto", "real", "virtual"),
              help="time base: virtual runs a simulated head as fast as the computer allows; auto = virtual "
                   "for the simulated head with a recorded or simulated source, real otherwise")

MIRROR_PARAMS: tuple[Param, ...] = (ALIGNMENT, ROUTE, SMOOTHING, NECK, FRAMES, CALIBRATE_FRAMES, NEUTRAL, EXTRACTOR, HOLD,
                                    EMA_TAU, MIN_CUTOFF, BETA, D_CUTOFF, CLOCK)


@dataclass(frozen=True)
class MirrorSettings:
    """One value per :data:`MIRROR_PARAMS` entry."""

    alignment: str = ALIGNMENT.default
    smoothing: str = SMOOTHING.default
    neck: bool = NECK.default
    frames: int = FRAMES.default
    calibrate_frames: int = CALIBRATE_FRAMES.default
    neutral: str = NEUTRAL.default
    extractor: str = EXTRACTOR.default
    hold: float = HOLD.default
    ema_tau: float = EMA_TAU.default
    min_cutoff: float = MIN_CUTOFF.default
    beta: float = BETA.default
    d_cutoff: float = D_CUTOFF.default
    clock: str = CLOCK.default
    route: str = ROUTE.default

    def check(self) -> "MirrorSettings":
        check_values(MIRROR_PARAMS, self.values())
        return self

    def values(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> "MirrorSettings":
        """Settings from the parameters given by name (others default), checked."""
        check_values(MIRROR_PARAMS, values)
        return cls(**values).check()
