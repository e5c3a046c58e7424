"""The window's pose session: the Qt-free :class:`faceapp.live.session.Session` with its events as
Qt signals, and the :class:`~faceapp.gui.link.TransportLink` it sends through.

The model decides (clamping, mirror links, what Esc does); this adapter only translates.  Widgets
hold the adapter and connect to its signals rather than to the model's plain events, so Qt
delivers them on the GUI thread and disconnects them when a widget is destroyed.  Its methods
hand straight to the model, so a widget never needs to know there are two objects.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
from PySide6.QtCore import QObject, Signal

from faceapp.hardware.head import Head
from faceapp.live.session import Session as SessionModel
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
        self.link = TransportLink(self.reg, parent=self)
        self.model = SessionModel(head, self.link)
        self.model.head_changed.connect(self.head_changed.emit)
        self.model.values_changed.connect(self.values_changed.emit)
        self.model.message.connect(self.message.emit)
        self.model.stop_requested.connect(self.stop_requested.emit)
        self.link.connected.connect(self._on_connected)

    @property
    def head(self) -> Head:
        return self.model.head

    @property
    def values(self) -> np.ndarray:
        return self.model.values

    def set_head(self, head: Head) -> None:
        self.model.set_head(head)

    def set_values(self, values: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        return self.model.set_values(values)

    def set_value(self, name: str, value: float) -> np.ndarray:
        return self.model.set_value(name, value)

    def neutral(self) -> np.ndarray:
        return self.model.neutral()

    def randomize(self, rng: np.random.Generator | None = None) -> np.ndarray:
        return self.model.randomize(rng)

    def escape(self) -> None:
        self.model.escape()

    def note(self, level: str, text: str) -> None:
        self.model.note(level, text)

    def connect_head(self, kind: str, port: str | None = None, baudrate: int | None = None) -> None:
        self.model.connect_head(kind, port, baudrate)

    def disconnect_head(self) -> None:
        self.model.disconnect_head()

    def shutdown(self) -> None:
        self.model.shutdown()

    def _on_connected(self, _describe: str) -> None:
        self.model.resend()
