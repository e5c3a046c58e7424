"""The model behind the window: which head, what pose the sliders hold, and the link to the head.

Widgets hold a :class:`Session` and listen to its signals (napari's model/Qt split): the actuator
panel, the pose library and Esc all change the pose here, and only here is it sent, so every way
of moving the head goes through the same clamping, mirror links and rate limit.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from PySide6.QtCore import QObject, Signal

from faceapp.hardware.head import Head
from faceapp.plugins import Registries, registries
from faceapp.gui.link import TransportLink


class Session(QObject):
    head_changed = Signal(object)
    """A new head was picked (argument: the :class:`~faceapp.hardware.head.Head`)."""
    values_changed = Signal(object)
    """The commanded pose changed (argument: resolved values in channel order)."""
    message = Signal(str, str)
    """(level, text) for the messages panel; level is ``info``, ``warning`` or ``error``."""
    stop_requested = Signal()
    """Esc: every running job must stop (jobs connect to this)."""

    def __init__(self, head: Head, reg: Registries | None = None, parent: QObject | None = None):
        super().__init__(parent)
        self.reg = reg or registries()
        self.head = head
        self.values = head.neutral
        self.link = TransportLink(self.reg, parent=self)
        self.link.connected.connect(self._on_connected)

    # -- head ----------------------------------------------------------------------------------
    def set_head(self, head: Head) -> None:
        """Switch heads: the old transport is closed, the sliders go to the new head's neutral."""
        self.link.close_transport()
        self.head = head
        self.values = head.neutral
        self.head_changed.emit(head)
        self.values_changed.emit(self.values.copy())

    # -- pose ----------------------------------------------------------------------------------
    def set_values(self, values: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """Make ``values`` the commanded pose (clamped, mirror links applied) and send it."""
        resolved = self.head.resolve(self.head.vector(values, base=self.values)
                                     if isinstance(values, Mapping) else values)
        changed = not np.array_equal(resolved, self.values)
        self.values = resolved
        if changed:
            self.values_changed.emit(resolved.copy())
        self.link.send(resolved)
        return resolved

    def set_value(self, name: str, value: float) -> np.ndarray:
        """Move one actuator.  Moving a follower of a mirror link moves its leader, so linked
        sliders move together whichever one the operator drags."""
        return self.set_values(self.head.with_value(self.values, name, value))

    def neutral(self) -> np.ndarray:
        return self.set_values(self.head.neutral)

    def randomize(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """Random values for the actuators the head file marks ``learn`` (the ones random-motion
        datasets move); the others keep their values."""
        rng = rng or np.random.default_rng()
        values = self.values.copy()
        for i, a in enumerate(self.head.actuators):
            if a.learn and not a.mirror:
                values[i] = float(np.round(rng.uniform(a.min, a.max)))
        return self.set_values(values)

    def escape(self) -> None:
        """Esc: stop every running job, then put the head at neutral."""
        self.stop_requested.emit()
        self.neutral()
        self.message.emit("info", "Esc: jobs stopped, head sent to neutral")

    # -- connection ----------------------------------------------------------------------------
    def connect_head(self, kind: str, port: str | None = None, baudrate: int | None = None) -> None:
        self.link.open(self.head, kind, port, baudrate)

    def disconnect_head(self) -> None:
        self.link.close_transport()

    def _on_connected(self, _describe: str) -> None:
        # The head gets what the sliders show as soon as it is reachable.
        self.link.send(self.values)

    def shutdown(self) -> None:
        self.link.shutdown()
