"""The ``sim`` transport: commands go to a :class:`~faceapp_head_sim.world.SimWorld`.

It is a real :class:`~faceapp.hardware.transport.Transport` (clamping, mirror links, rate limit with
coalescing), so everything above it behaves exactly as with hardware; only ``_write`` differs.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from faceapp.data.observation import Observation
from faceapp.util.clock import Clock, VirtualClock
from faceapp.util.errors import TransportError
from faceapp.hardware.head import Head, is_int
from faceapp.hardware.transport import Transport, TransportKind

from .world import SimWorld

TABLE_KEYS = {"kind", "rate_hz", "seed"}


class SimTransport(Transport):
    """Drives a simulated head.  ``world`` is what the ``sim`` camera films; ``clock`` is the
    world's clock (virtual by default, so settle times cost no wall time)."""

    kind = "sim"

    def __init__(self, head: Head, world: SimWorld, rate_hz: float | None = None):
        super().__init__(head, rate_hz=rate_hz, clock=world.clock)
        self.world = world

    def _write(self, pose: np.ndarray) -> None:
        self.world.command(pose)

    def observe(self) -> Observation:
        """What the simulated face shows now (the simulator's ground truth, no pixels): the mirror
        loop records it after each command as the robot's features (``robot.csv``)."""
        return self.world.truth()

    def describe(self) -> str:
        clock = "virtual clock" if getattr(self.clock, "virtual", False) else "real time"
        return f"sim (seed {self.world.seed}, {clock})"


def open_sim(head: Head, port: str | None = None, clock: Clock | None = None, seed: int | None = None,
             **options: Any) -> SimTransport:
    """Open a simulated head.  ``clock``: None for a fresh :class:`VirtualClock` (headless), or
    e.g. ``RealClock()`` for the GUI.  ``seed``: physics noise seed (default: ``[transport] seed``
    of the head file, else 0).  A port makes no sense here and is refused rather than ignored."""
    if port:
        raise TransportError(f"the sim transport has no serial port (got --port {port!r}); "
                             "drop --port, or use a head whose transport is a serial one")
    if options:
        raise TransportError(f"sim transport: unknown option(s) {', '.join(sorted(options))}")
    if seed is None:
        seed = head.transport.get("seed", 0)
    world = SimWorld(head, clock=clock if clock is not None else VirtualClock(), seed=int(seed))
    return SimTransport(head, world)


def validate(table: Mapping[str, Any], head: Head) -> list[tuple[str, str]]:
    problems = []
    for key in sorted(set(table) - TABLE_KEYS):
        problems.append((f"transport.{key}", f"unknown setting for the sim transport "
                                             f"(known: {', '.join(sorted(TABLE_KEYS))})"))
    seed = table.get("seed", 0)
    if not is_int(seed) or seed < 0:
        problems.append(("transport.seed", f"must be an integer >= 0, got {seed!r}"))
    return problems


KIND = TransportKind(
    name="sim",
    description="the simulated android head (physics + photo-real face, no hardware)",
    open=open_sim,
    validate=validate,
    needs_port=False,
)
