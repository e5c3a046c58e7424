"""The random-motion recording protocol of the paper, as a pure, seeded function.

Heisler & Becker-Asano (after Auflem et al. 2022) drive the head through random poses, with neutral
poses between them (75 % of the static expressions are neutral, so that OpenFace's person-specific
normalisation sees enough neutral faces) and an interpolation over four frames between a neutral and
a random pose, both ways.  Seven frames of every static expression are filmed.

The exact pattern made by :func:`make_schedule` is, for every random pose ``r_i``::

    neutral hold x k_i  ->  interp x interp_steps  ->  random hold r_i  ->  interp x interp_steps

``k_i`` neutral holds open cycle ``i``; with ``q = neutral_ratio / (1 - neutral_ratio)`` neutral
holds per random hold, ``k_i = round(q * (i + 1)) - round(q * i)``, so the neutral holds are spread
evenly and their total is ``round(q * random_frames)`` (3 per cycle at the default 0.75).  The
interpolation frames are ``neutral + (r_i - neutral) * j / (interp_steps + 1)`` for ``j = 1..steps``
on the way there and the same points in reverse on the way back (the end points themselves are the
holds, not interpolation frames).  With the defaults, 500 random poses give 2000 static holds
(1500 neutral), 4000 interpolation frames and 2000 x 7 + 4000 = 18,000 frames.

Only ``learn = true`` actuators move; the others stay at neutral, except mirror followers, which
follow their leader as the transport would make them (every pose goes through ``head.resolve``, so
the schedule holds exactly what the transport sends).

Integer values: an actuator whose min, max and neutral are all whole numbers (the A-Lab head's
0-255 bytes, a servo head in degrees) gets whole-number commands: random values are drawn uniformly
from the integers ``min..max`` (each equally likely) and interpolation points are rounded.  Other
actuators get floats drawn uniformly from ``[min, max]``.  ``integer=False`` forces floats,
``integer=True`` forces rounding.

Samplers: ``uniform`` (NumPy ``default_rng(seed)``) or ``sobol`` (scrambled
``scipy.stats.qmc.Sobol`` seeded with ``seed``: a low-discrepancy sequence that covers the space of
learned actuators more evenly than independent draws).
"""
from __future__ import annotations

import functools

import math
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any, Iterator, Mapping

import numpy as np

from faceapp.hardware.head import Head
from faceapp.util.errors import UserError
from faceapp.util.params import Param

KINDS = ("neutral", "interp", "random")
SAMPLERS = ("uniform", "sobol")

# The protocol's parameters, declared once: ScheduleParams' defaults and checks, the options of
# `faceapp record` and a GUI form all come from these.
MAX_STEPS = 200_000
"""Most schedule steps (commanded poses) in one dataset: 33 times the paper's 6,000, about 14 hours of
0.25 s settles alone.  Checked on the parameters before any step is built (a step costs ~0.5 kB)."""
MAX_FRAMES = 1_000_000
"""Most frames in one dataset: 55 times the paper's 18,000 (about 80 GB of JPEG frames)."""

RANDOM_FRAMES = Param("random_frames", int, 500, vmin=1, vmax=MAX_STEPS, label="random poses", help="random poses")
NEUTRAL_RATIO = Param("neutral_ratio", float, 0.75, vmin=0, vmax=1, vmax_open=True, label="neutral ratio",
                      help="share of static holds that are neutral")
INTERP_STEPS = Param("interp_steps", int, 4, vmin=0, vmax=1000, unit="frames", label="interpolation steps",
                     help="interpolation frames between neutral and random, each way")
HOLD_FRAMES = Param("hold_frames", int, 7, vmin=1, vmax=1000, unit="frames", label="hold length",
                    help="frames filmed of every static hold")
SEED = Param("seed", int, 0, vmin=0, vmax=2 ** 63 - 1, label="seed", help="seed of the random poses")
SAMPLER = Param("sampler", str, "uniform", choices=SAMPLERS, label="sampler", flag="--sobol", switch="sobol",
                help="draw random poses from a scrambled Sobol sequence (even coverage) instead of uniform")
SCHEDULE_PARAMS: tuple[Param, ...] = (RANDOM_FRAMES, NEUTRAL_RATIO, INTERP_STEPS, HOLD_FRAMES, SEED, SAMPLER)


@dataclass(frozen=True)
class ScheduleParams:
    """Everything the schedule depends on; stored in ``dataset.json`` so a resume rebuilds it."""

    random_frames: int = RANDOM_FRAMES.default
    neutral_ratio: float = NEUTRAL_RATIO.default
    interp_steps: int = INTERP_STEPS.default
    hold_frames: int = HOLD_FRAMES.default
    seed: int = SEED.default
    sampler: str = SAMPLER.default
    integer: bool | None = None  # None: per actuator, whole numbers if its limits are whole (not an operator setting)

    def check(self) -> "ScheduleParams":
        """Raise :class:`UserError` naming the first bad parameter (by its label, as declared), or
        saying that the schedule would be larger than :data:`MAX_STEPS` / :data:`MAX_FRAMES`."""
        for p in SCHEDULE_PARAMS:
            p.check(getattr(self, p.name))
        steps, frames = planned_size(self)
        if steps > MAX_STEPS or frames > MAX_FRAMES:
            raise UserError(f"these parameters make a recording of {_count(steps)} steps and {_count(frames)} frames; "
                            f"one dataset holds at most {MAX_STEPS:,} steps and {MAX_FRAMES:,} frames (the paper's "
                            "protocol is 6,000 steps, 18,000 frames): record fewer random poses, a lower "
                            "neutral ratio or shorter holds, or several datasets")
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ScheduleParams":
        known = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in data.items() if k in known}).check()


@dataclass(frozen=True)
class Step:
    """One commanded pose: a static hold (``frames`` = hold_frames) or one interpolation frame."""

    step: int
    kind: str
    values: np.ndarray = field(repr=False)
    frames: int
    row: int  # samples.csv row of this step's first frame


@dataclass(frozen=True)
class Schedule:
    """The steps of one recording, in order, and where each step's frames go in samples.csv."""

    head: Head
    params: ScheduleParams
    steps: tuple[Step, ...]

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[Step]:
        return iter(self.steps)

    @functools.cached_property
    def total_frames(self) -> int:
        """Rows of the whole schedule (kept: the recorder's progress asks for it at every frame,
        and summing 6,000 steps 18,000 times cost the demo's recording thread tens of seconds)."""
        return sum(s.frames for s in self.steps)

    @property
    def values(self) -> np.ndarray:
        """(n_steps, n_actuators) commanded values."""
        return np.array([s.values for s in self.steps], dtype=float).reshape(len(self.steps), len(self.head))

    def counts(self) -> dict[str, Any]:
        """Steps and frames by kind, and the share of neutral among the static holds."""
        steps = {k: 0 for k in KINDS}
        frames = {k: 0 for k in KINDS}
        for s in self.steps:
            steps[s.kind] += 1
            frames[s.kind] += s.frames
        holds = steps["neutral"] + steps["random"]
        return {"steps": len(self.steps), "frames": self.total_frames, "steps_by_kind": steps,
                "frames_by_kind": frames, "neutral_share_of_holds": steps["neutral"] / holds if holds else 0.0}

    def locate(self, row: int) -> tuple[int, int]:
        """(step position, frame index within the step) of samples.csv row ``row``."""
        if not 0 <= row < self.total_frames:
            raise IndexError(f"row {row} outside 0..{self.total_frames - 1}")
        starts = [s.row for s in self.steps]
        pos = int(np.searchsorted(starts, row, side="right")) - 1
        return pos, row - self.steps[pos].row


def planned_size(params: ScheduleParams) -> tuple[float, float]:
    """``(steps, frames)`` of the schedule ``params`` make, by arithmetic (nothing is built), so an
    absurd request is refused before it allocates anything.  Floats: a neutral ratio close to 1 can
    ask for more holds than any integer type should be trusted with."""
    n = params.random_frames
    q = params.neutral_ratio / (1.0 - params.neutral_ratio)
    neutral_holds = math.floor(q * n + 0.5 + 1e-9) if q * n < 1e18 else q * n  # what neutral_counts sums to
    steps = float(neutral_holds + n + 2 * n * params.interp_steps)
    frames = float((neutral_holds + n) * params.hold_frames + 2 * n * params.interp_steps)
    return steps, frames


def _count(x: float) -> str:
    return f"{int(x):,}" if x < 1e15 else f"{x:.3g}"


def integer_mask(head: Head, integer: bool | None = None) -> np.ndarray:
    """Which actuators get whole-number commands (see the module docstring)."""
    if integer is not None:
        return np.full(len(head), bool(integer))
    return np.array([all(float(v).is_integer() for v in (a.min, a.max, a.neutral)) for a in head.actuators])


def neutral_counts(random_frames: int, neutral_ratio: float) -> list[int]:
    """Neutral holds before each random hold, spread evenly (``k_i`` of the module docstring)."""
    q = neutral_ratio / (1.0 - neutral_ratio)
    return [_round_half_up(q * (i + 1)) - _round_half_up(q * i) for i in range(random_frames)]


def _round_half_up(x: float) -> int:
    # Python's round() rounds half to even; half-up keeps the spread monotone and predictable.
    return int(math.floor(x + 0.5 + 1e-9))


def random_poses(head: Head, params: ScheduleParams) -> np.ndarray:
    """(random_frames, n_actuators) random poses: learned actuators drawn, the rest neutral."""
    learned = np.array([a.learn for a in head.actuators])
    n, d = params.random_frames, int(learned.sum())
    if d == 0:
        raise UserError(f"head {head.name!r} has no actuator with learn = true: nothing to move in a "
                        "random-motion recording (set learn = true in the head file)")
    if params.sampler == "sobol":
        from scipy.stats import qmc

        with warnings.catch_warnings():
            # Sobol balance is exact for powers of two; a prefix of the sequence is still far more
            # even than independent draws, which is what we want.
            warnings.simplefilter("ignore", UserWarning)
            u = qmc.Sobol(d=d, scramble=True, seed=params.seed).random(n)
    else:
        u = np.random.default_rng(params.seed).random((n, d))
    ints = integer_mask(head, params.integer)[learned]
    lo, hi = head.mins[learned], head.maxs[learned]
    vals = np.where(ints, np.minimum(lo + np.floor(u * (hi - lo + 1)), hi), lo + u * (hi - lo))
    out = np.tile(head.neutral, (n, 1))
    out[:, learned] = vals
    return out


def make_schedule(head: Head, params: ScheduleParams | None = None, **overrides: Any) -> Schedule:
    """The full recording schedule for ``head``; the same params always give the same schedule."""
    params = (params or ScheduleParams())
    if overrides:
        params = ScheduleParams(**{**params.to_dict(), **overrides})
    params.check()
    ints = integer_mask(head, params.integer)
    neutral = _finish(head, head.neutral, ints)
    randoms = random_poses(head, params)
    ks = neutral_counts(params.random_frames, params.neutral_ratio)
    fracs = [j / (params.interp_steps + 1) for j in range(1, params.interp_steps + 1)]
    steps: list[Step] = []
    row = 0

    def add(kind: str, values: np.ndarray, frames: int) -> None:
        nonlocal row
        steps.append(Step(step=len(steps), kind=kind, values=values, frames=frames, row=row))
        row += frames

    for k, r in zip(ks, randoms):
        r = _finish(head, r, ints)
        for _ in range(k):
            add("neutral", neutral, params.hold_frames)
        for f in fracs:
            add("interp", _finish(head, neutral + (r - neutral) * f, ints), 1)
        add("random", r, params.hold_frames)
        for f in reversed(fracs):
            add("interp", _finish(head, neutral + (r - neutral) * f, ints), 1)
    for s in steps:
        s.values.setflags(write=False)
    return Schedule(head=head, params=params, steps=tuple(steps))


def _finish(head: Head, values: np.ndarray, ints: np.ndarray) -> np.ndarray:
    """What the transport will send: rounded where whole numbers are wanted, clamped, mirrored."""
    v = np.where(ints, np.round(values), values)
    v = head.resolve(v)
    return np.where(ints, np.round(v), v)


def estimate_seconds(schedule: Schedule, settle: float, fps: float | None) -> float:
    """Time on the head's clock: every step waits ``settle``, then its frames come at ``fps``."""
    per_frame = 1.0 / fps if fps else 0.0
    return len(schedule) * settle + schedule.total_frames * per_frame
