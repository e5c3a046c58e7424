"""Head pose -> neck actuators (``faceapp mirror --neck``).

A head file says which actuators turn the neck, and how, in a ``[head.neck]`` table: one entry per
actuator, ``axis`` (``yaw`` = ``pose_Ry``, ``pitch`` = ``pose_Rx``, ``roll`` = ``pose_Rz``),
``gain`` in actuator units per degree (its sign says which way), and optional ``min``/``max`` in
actuator units (default the actuator's own range)::

    [head.neck]
    lean_head = { axis = "yaw", gain = -7.9 }
    nod = { axis = "pitch", gain = 11.5, min = 60, max = 200 }

The human's angle is taken relative to their neutral pose (the calibration), so a person who sits
a little turned does not turn the robot: ``value = neutral + gain * (angle - neutral angle)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from faceapp.hardware.head import Head, is_number
from faceapp.util.errors import UserError

AXES = {"pitch": 0, "yaw": 1, "roll": 2}


@dataclass(frozen=True)
class NeckLink:
    actuator: str
    axis: str
    gain: float
    lo: float
    hi: float
    neutral: float

    def value(self, pose_r: np.ndarray, neutral_pose_r: np.ndarray) -> float:
        i = AXES[self.axis]
        delta = math.degrees(float(pose_r[i]) - float(neutral_pose_r[i]))
        return float(min(max(self.neutral + self.gain * delta, self.lo), self.hi))


def neck_links(head: Head) -> list[NeckLink]:
    """The head's ``[head.neck]`` table, checked; :class:`UserError` naming the field when it is
    missing or wrong."""
    table = head.extra.get("neck")
    if not isinstance(table, Mapping) or not table:
        raise UserError(f"head {head.name!r} has no [head.neck] table, so --neck cannot drive its neck; add one "
                        "(see faceapp.live.neck) or drop --neck")
    out = []
    for name, spec in table.items():
        where = f"head.neck.{name}"
        if name not in head.names:
            raise UserError(f"{where}: head {head.name!r} has no actuator {name!r}")
        if not isinstance(spec, Mapping):
            raise UserError(f"{where}: must be a table such as {{ axis = \"yaw\", gain = 8 }}")
        axis = spec.get("axis")
        if axis not in AXES:
            raise UserError(f"{where}.axis: must be one of {', '.join(AXES)}, got {axis!r}")
        gain = spec.get("gain")
        if not is_number(gain) or not math.isfinite(gain):
            raise UserError(f"{where}.gain: must be a number (units per degree), got {gain!r}")
        act = head.actuator(name)
        lo, hi = spec.get("min", act.min), spec.get("max", act.max)
        if not (is_number(lo) and is_number(hi) and act.min <= lo <= hi <= act.max):
            raise UserError(f"{where}: min/max must lie within [{act.min:g}, {act.max:g}] with min <= max")
        out.append(NeckLink(name, str(axis), float(gain), float(lo), float(hi), act.neutral))
    return out


def neck_values(links: list[NeckLink], pose_r: np.ndarray, neutral_pose_r: np.ndarray) -> dict[str, Any]:
    return {link.actuator: link.value(pose_r, neutral_pose_r) for link in links}
