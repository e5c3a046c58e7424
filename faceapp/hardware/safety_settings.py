"""Safety settings of a head file: ``[safety]``, per-actuator ``max_speed``/``max_accel`` and the
``prevent`` rules, parsed and checked with field paths like the rest of a head file.  The stage that
applies them is :mod:`faceapp.hardware.safety`."""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

DEFAULT_SPEED_SPANS = 4.0
"""``max_speed`` of an actuator when neither it nor ``[safety]`` sets one: four full ranges per
second (end to end in 0.25 s), so head files written before the safety stage stay valid and safe."""

_COND_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(<=|>=|<|>)\s*([-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)?)\s*$")


@dataclass(frozen=True)
class Condition:
    """``actuator op value``, e.g. ``jaw_down > 200``."""

    actuator: str
    op: str
    value: float

    def holds(self, v: float) -> bool:
        return {"<": v < self.value, "<=": v <= self.value, ">": v > self.value, ">=": v >= self.value}[self.op]

    def boundary(self) -> float:
        """The nearest value at which the condition does not hold (where a ramp must wait)."""
        if self.op == ">":
            return self.value
        if self.op == "<":
            return self.value
        return math.nextafter(self.value, -math.inf if self.op == ">=" else math.inf)

    def clamp(self, v: float) -> float:
        """``v`` moved into the condition (for limits, whose op is ``<=`` or ``>=``)."""
        return min(v, self.value) if self.op in ("<", "<=") else max(v, self.value)

    def __str__(self) -> str:
        return f"{self.actuator} {self.op} {self.value:g}"


@dataclass(frozen=True)
class PreventRule:
    """While ``when`` holds, every condition in ``limits`` must hold too."""

    when: Condition
    limits: tuple[Condition, ...]

    def to_dict(self) -> dict[str, Any]:
        return {"when": str(self.when), "limit": [str(c) for c in self.limits]}


@dataclass(frozen=True)
class SafetySettings:
    """The head file's safety settings after defaults, one entry per actuator in channel order."""

    max_speed: tuple[float, ...]
    max_accel: tuple[float, ...]          # inf: no acceleration limit
    watchdog_s: float = 1.0               # 0: off
    hold_limit_s: float = 0.0             # 0: off
    hold_band: float = 0.95
    hold_back: float = 0.8
    prevent: tuple[PreventRule, ...] = ()

    def to_dict(self, names: Sequence[str]) -> dict[str, Any]:
        return {
            "max_speed": dict(zip(names, self.max_speed)),
            "max_accel": {n: a for n, a in zip(names, self.max_accel) if math.isfinite(a)},
            "watchdog_s": self.watchdog_s, "hold_limit_s": self.hold_limit_s,
            "hold_band": self.hold_band, "hold_back": self.hold_back,
            "prevent": [r.to_dict() for r in self.prevent],
        }


SAFETY_FIELDS = {"max_speed", "max_accel", "watchdog_s", "hold_limit_s", "hold_band", "hold_back", "prevent"}
ACTUATOR_SAFETY_FIELDS = {"max_speed", "max_accel"}
MAX_SECONDS = 86_400.0


def parse_safety(table: Any, actuators: Sequence[Mapping[str, Any]], names: Sequence[str],
                 spans: Sequence[float]) -> tuple[SafetySettings | None, list[tuple[str, str]]]:
    """Safety settings from ``[safety]`` and the actuators' ``max_speed``/``max_accel`` fields.

    ``actuators`` are the raw actuator tables (in channel order, already valid otherwise); every
    problem comes back as ``(field_path, message)`` like the rest of a head file.
    """
    problems: list[tuple[str, str]] = []
    if table is None:
        table = {}
    if not isinstance(table, Mapping):
        return None, [("safety", "must be a table")]
    for key in sorted(set(table) - SAFETY_FIELDS):
        problems.append((f"safety.{key}", "unknown field"))

    def number(path: str, v: Any, lo: float, hi: float, what: str, allow_zero: bool = False) -> float | None:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and \
            (lo <= v <= hi) and (v > 0 or allow_zero)
        if not ok:
            problems.append((path, f"must be {what}, got {v!r}"))
            return None
        return float(v)

    default_speed = None
    if "max_speed" in table:
        default_speed = number("safety.max_speed", table["max_speed"], 0, 1e9, "a number of units per second > 0")
    default_accel = math.inf
    if "max_accel" in table:
        default_accel = number("safety.max_accel", table["max_accel"], 0, 1e12,
                               "a number of units per second squared > 0") or math.inf
    speeds, accels = [], []
    for i, (raw, span) in enumerate(zip(actuators, spans)):
        s = raw.get("max_speed") if isinstance(raw, Mapping) else None
        if s is not None:
            s = number(f"actuators[{i}].max_speed", s, 0, 1e9, "a number of units per second > 0")
        speeds.append(s if s is not None else (default_speed if default_speed else DEFAULT_SPEED_SPANS * span))
        a = raw.get("max_accel") if isinstance(raw, Mapping) else None
        if a is not None:
            a = number(f"actuators[{i}].max_accel", a, 0, 1e12, "a number of units per second squared > 0")
        accels.append(a if a is not None else default_accel)
    watchdog = number("safety.watchdog_s", table.get("watchdog_s", 1.0), 0, MAX_SECONDS,
                      f"a number of seconds in [0, {MAX_SECONDS:g}] (0: off)", allow_zero=True)
    hold_limit = number("safety.hold_limit_s", table.get("hold_limit_s", 0.0), 0, MAX_SECONDS,
                        f"a number of seconds in [0, {MAX_SECONDS:g}] (0: off)", allow_zero=True)
    band = number("safety.hold_band", table.get("hold_band", 0.95), 0, 1, "a fraction in (0, 1]")
    back = number("safety.hold_back", table.get("hold_back", 0.8), 0, 1, "a fraction in (0, 1]")
    if band is not None and back is not None and back >= band:
        problems.append(("safety.hold_back", f"must be below hold_band ({band:g}), got {back:g}"))
    rules = _parse_rules(table.get("prevent", []), names, problems)
    if problems:
        return None, problems
    return SafetySettings(max_speed=tuple(float(s) for s in speeds), max_accel=tuple(float(a) for a in accels),
                          watchdog_s=watchdog, hold_limit_s=hold_limit, hold_band=band, hold_back=back,
                          prevent=tuple(rules)), []


def _parse_rules(raw: Any, names: Sequence[str], problems: list[tuple[str, str]]) -> list[PreventRule]:
    if not isinstance(raw, list):
        problems.append(("safety.prevent", "must be a list of [[safety.prevent]] tables"))
        return []
    rules = []
    for i, r in enumerate(raw):
        path = f"safety.prevent[{i}]"
        if not isinstance(r, Mapping):
            problems.append((path, "must be a table with 'when' and 'limit'"))
            continue
        for key in sorted(set(r) - {"when", "limit"}):
            problems.append((f"{path}.{key}", "unknown field (expected when, limit)"))
        when = _condition(r.get("when"), f"{path}.when", names, problems, ops=("<", "<=", ">", ">="))
        lim_raw = r.get("limit")
        if isinstance(lim_raw, str):
            lim_raw = [lim_raw]
        if not isinstance(lim_raw, list) or not lim_raw:
            problems.append((f"{path}.limit", f"must be a list like [\"lip_shrink <= 100\"], got {lim_raw!r}"))
            continue
        limits = [_condition(c, f"{path}.limit[{j}]", names, problems, ops=("<=", ">="))
                  for j, c in enumerate(lim_raw)]
        if when is None or any(c is None for c in limits):
            continue
        for j, c in enumerate(limits):
            if c.actuator == when.actuator:
                problems.append((f"{path}.limit[{j}]", "a rule cannot limit the actuator its condition is on"))
        rules.append(PreventRule(when, tuple(limits)))
    return rules


def _condition(text: Any, path: str, names: Sequence[str], problems: list[tuple[str, str]],
               ops: tuple[str, ...]) -> Condition | None:
    m = _COND_RE.match(text) if isinstance(text, str) else None
    if not m:
        problems.append((path, f"must read 'actuator {' | '.join(ops)} number', got {text!r}"))
        return None
    name, op, value = m.group(1), m.group(2), float(m.group(3))
    if name not in names:
        problems.append((path, f"names no actuator of this head: {name!r}"))
        return None
    if op not in ops:
        problems.append((path, f"operator must be one of {', '.join(ops)}, got {op!r}"))
        return None
    if not math.isfinite(value) or abs(value) > 1e12:
        problems.append((path, f"value must be a finite number, got {m.group(3)}"))
        return None
    return Condition(name, op, value)


def default_safety(head: Any) -> SafetySettings:
    """The settings of a head built without a head file (``Head(...)`` in code): defaults only."""
    settings, problems = parse_safety({}, [{} for _ in head.actuators], head.names,
                                      [float(a.max - a.min) for a in head.actuators])
    assert settings is not None and not problems
    return settings
