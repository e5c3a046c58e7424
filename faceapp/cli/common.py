"""Pieces shared by the subcommands: loading plugins with failures reported, head options, JSON,
progress lines for the core's long jobs."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from faceapp.util.errors import UserError
from faceapp.util.files import json_default
from faceapp.util.progress import Progress
from faceapp.hardware.head import Head
from faceapp.plugins import Registries, registries
from faceapp.hardware.rig import resolve_head

_reported_for: int | None = None


def load(report: bool = True) -> Registries:
    """The registries; plugin import failures are reported on stderr once per process."""
    global _reported_for
    reg = registries()
    if report and reg.failures and _reported_for != id(reg):
        _reported_for = id(reg)
        for f in reg.failures:
            print(f"faceapp: warning: plugin {f.name!r} ({f.source}) failed to load: {f.error}",
                  file=sys.stderr)
    return reg


def add_head_options(p: argparse.ArgumentParser, required: bool = False) -> None:
    p.add_argument("--head", metavar="NAME", required=False,
                   help="registered head name (see `faceapp heads`)" + ("" if required else
                                                                       "; default: simulated"))
    p.add_argument("--head-file", metavar="FILE", help="use this head file instead of a registered head")
    p.set_defaults(_head_required=required)


def head_from_args(args: argparse.Namespace) -> Head:
    if getattr(args, "_head_required", False) and not (args.head or args.head_file):
        raise UserError("give --head NAME or --head-file FILE (`faceapp heads` lists the heads)")
    return resolve_head(args.head, args.head_file, reg=load())


def parse_values(text: str, head: Head) -> dict[str, float] | list[float]:
    """``--values``: either one number per actuator in channel order (``0,10,...``) or
    ``name=value`` pairs (the others stay neutral)."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if not parts:
        raise UserError("--values is empty")
    if all("=" in p for p in parts):
        out: dict[str, float] = {}
        for p in parts:
            k, v = p.split("=", 1)
            k = k.strip()
            if k not in head.names:
                raise UserError(f"--values: head {head.name!r} has no actuator {k!r}; "
                                f"actuators: {', '.join(head.names)}")
            out[k] = _number(v, k)
        return out
    if len(parts) != len(head.actuators):
        raise UserError(f"--values: head {head.name!r} has {len(head.actuators)} actuators, got {len(parts)} "
                        "values (or give name=value pairs)")
    return [_number(v, head.actuators[i].name) for i, v in enumerate(parts)]


def _number(text: str, name: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise UserError(f"--values: {name} = {text.strip()!r} is not a number") from None
    if not np.isfinite(v):
        raise UserError(f"--values: {name} = {text.strip()!r} is not a finite number")
    return v


def clamp_report(head: Head, requested: Any, sent: np.ndarray) -> list[str]:
    """Messages for values that were clamped, so the operator knows what the head really got."""
    req = head.vector(requested)
    msgs = []
    for a, r, s in zip(head.actuators, req, sent):
        if abs(r - s) > 1e-9 and not a.mirror:
            msgs.append(f"{a.name}: {r:g} clamped to {s:g} (limits {a.min:g}..{a.max:g})")
    return msgs


def print_json(obj: Any) -> None:
    json.dump(obj, sys.stdout, indent=2, default=_json_default)
    sys.stdout.write("\n")


def _json_default(o: Any) -> Any:
    """NumPy values as numbers; anything else (paths, enums) by its text, so output never fails."""
    try:
        return json_default(o)
    except TypeError:
        return str(o)


class ProgressLine:
    """A progress line on stderr fed by a core job's ``on_progress(done, total)`` or
    ``on_progress(done, total, what)`` calls (``what`` joins the label: ``evaluating: AUs + LR``).

    The line is created at the first call, so its rate and ETA count the job's own steps, not the
    reading before them; a job that never calls draws nothing."""

    def __init__(self, label: str, unit: str = "frames", interval: float = 0.2, enabled: bool = True):
        self.label = label
        self.unit = unit
        self.interval = interval
        self.enabled = enabled
        self.prog: Progress | None = None

    def __call__(self, done: int, total: int, what: str | None = None) -> None:
        if self.prog is None:
            self.prog = Progress(total=total, label=self.label, unit=self.unit, interval=self.interval,
                                 enabled=self.enabled)
        if what is not None:
            self.prog.label = f"{self.label}: {what}"
        self.prog.set(done)

    def close(self, finished: str | None = None) -> None:
        """End the line; with ``finished`` (e.g. ``"done"``) it shows that label and a full count."""
        if self.prog is None:
            return
        if finished is not None:
            self.prog.label = f"{self.label}: {finished}"
            self.prog.done = self.prog.total
        self.prog.close()
