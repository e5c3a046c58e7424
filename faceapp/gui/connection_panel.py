"""Head picker and connection panel: which head, how to reach it, and whether it is reached.

The status line is the operator's answer to "did the head get the command?": it says whether a
transport is open, what it is, how many poses went out, and the last error in red.
"""
from __future__ import annotations

import html
from pathlib import Path

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import (QComboBox, QFileDialog, QHBoxLayout, QLabel, QPushButton, QSizePolicy,
                               QToolButton, QWidget)

from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, load_head_file
from faceapp.gui.session import Session

BAUD_RATES = ("9600", "19200", "38400", "57600", "115200", "230400", "460800", "921600")


def list_serial_ports() -> list[tuple[str, str]]:
    """(device, description) of the serial ports on this machine."""
    try:
        from serial.tools import list_ports

        return [(p.device, p.description or "") for p in sorted(list_ports.comports())]
    except Exception:  # noqa: BLE001 - no port listing is not fatal; the operator can type a URL
        return []


class HeadPicker(QWidget):
    """Registered heads plus heads opened from files; ``picked(Head)`` when the operator changes."""

    picked = Signal(object)
    failed = Signal(str)

    def __init__(self, heads: list[Head], current: Head, parent: QWidget | None = None):
        super().__init__(parent)
        self.combo = QComboBox()
        self.combo.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToContents)
        self.open_button = QToolButton()
        self.open_button.setText("Open head file…")
        self.open_button.setToolTip("Load a head file (TOML) that is not registered")
        self._heads: list[Head] = []
        for h in heads:
            self._add(h)
        self.select(current)
        self.combo.currentIndexChanged.connect(lambda i: self.picked.emit(self._heads[i]) if i >= 0 else None)
        self.open_button.clicked.connect(lambda: self.open_file())
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(QLabel("Head"))
        layout.addWidget(self.combo)
        layout.addWidget(self.open_button)

    def _add(self, head: Head) -> int:
        for i, h in enumerate(self._heads):
            if h.name == head.name and h.source == head.source:
                return i
        self._heads.append(head)
        text = f"{head.label} ({head.name})" if head.label and head.label != head.name else head.name
        if head.source and Path(head.source).suffix == ".toml" and Path(head.source).is_file():
            text += f" — {Path(head.source).name}"
        self.combo.addItem(text)
        self.combo.setItemData(self.combo.count() - 1, head.source or head.name, Qt.ItemDataRole.ToolTipRole)
        return len(self._heads) - 1

    def select(self, head: Head) -> None:
        i = self._add(head)
        self.combo.blockSignals(True)
        self.combo.setCurrentIndex(i)
        self.combo.blockSignals(False)

    def current(self) -> Head:
        return self._heads[self.combo.currentIndex()]

    def open_file(self, path: str | Path | None = None) -> Head | None:
        if path is None:
            path, _ = QFileDialog.getOpenFileName(self, "Open head file", "", "Head files (*.toml);;All files (*)")
            if not path:
                return None
        try:
            head = load_head_file(path)
        except UserError as exc:
            self.failed.emit(str(exc))
            return None
        i = self._add(head)
        self.combo.setCurrentIndex(i)  # emits picked
        return head


class ConnectionPanel(QWidget):
    """Transport kind, port, baud rate, Connect/Disconnect and the connection status."""

    def __init__(self, session: Session, parent: QWidget | None = None):
        super().__init__(parent)
        self.session = session
        self.state = "disconnected"
        self.kind = QComboBox()
        self.kind.setToolTip("How commands reach the head (registered transport kinds)")
        for tk in session.reg.transports:
            self.kind.addItem(tk.name)
            self.kind.setItemData(self.kind.count() - 1, tk.description, Qt.ItemDataRole.ToolTipRole)
        self.port = QComboBox()
        self.port.setEditable(True)
        self.port.setMinimumContentsLength(16)
        self.port.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.port.setToolTip("Serial device or pyserial URL (loop://, socket://host:port, rfc2217://…)")
        self.refresh_button = QToolButton()
        self.refresh_button.setText("⟳")
        self.refresh_button.setToolTip("List the serial ports again")
        self.baud = QComboBox()
        self.baud.setEditable(True)
        self.baud.addItems(BAUD_RATES)
        self.baud.setToolTip("Baud rate")
        self.connect_button = QPushButton("Connect")
        self.connect_button.setMinimumWidth(96)
        self.status = QLabel()
        self.status.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        # The status takes the room that is left and never widens the window (full text in the
        # tooltip and in Messages).
        self.status.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.status.setMinimumWidth(180)
        self.port_label, self.baud_label = QLabel("Port"), QLabel("Baud")
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        for w in (QLabel("Transport"), self.kind, self.port_label, self.port, self.refresh_button,
                  self.baud_label, self.baud, self.connect_button, self.status):
            layout.addWidget(w)
        layout.setStretchFactor(self.status, 1)

        self.kind.currentTextChanged.connect(self._kind_changed)
        self.refresh_button.clicked.connect(self.refresh_ports)
        self.connect_button.clicked.connect(self._toggle)
        link = session.link
        link.connected.connect(self._on_connected)
        link.disconnected.connect(self._on_disconnected)
        link.failed.connect(self._on_failed)
        self._counter = QTimer(self)
        self._counter.setInterval(250)
        self._counter.timeout.connect(self._update_count)
        self._counter.start()
        self.refresh_ports()
        self.set_head(session.head)

    # -- values --------------------------------------------------------------------------------
    def set_head(self, head: Head, port: str | None = None, baudrate: int | None = None,
                 kind: str | None = None) -> None:
        """Fill the fields from the head file (or the given remembered values)."""
        kind = kind or head.transport_kind
        registered = self.kind.findText(kind) >= 0
        if registered:
            self.kind.setCurrentText(kind)
        self.port.setCurrentText(port or str(head.transport.get("port", "") or ""))
        self.baud.setCurrentText(str(baudrate or head.transport.get("baudrate", 115200)))
        self._kind_changed(self.kind.currentText())
        if not registered:
            self._show("error", f"transport {kind!r} of head {head.name} is not registered; "
                                f"pick another (e.g. null for a dry run)")
        else:
            self._show("disconnected", "not connected")

    def current_kind(self) -> str:
        return self.kind.currentText()

    def current_port(self) -> str:
        return self.port.currentText().strip()

    def current_baudrate(self) -> int | None:
        try:
            return int(self.baud.currentText())
        except ValueError:
            return None

    def needs_port(self) -> bool:
        name = self.current_kind()
        return bool(name) and name in self.session.reg.transports and self.session.reg.transports.get(name).needs_port

    def refresh_ports(self) -> None:
        typed = self.current_port()
        self.port.blockSignals(True)
        self.port.clear()
        for device, description in list_serial_ports():
            self.port.addItem(device)
            self.port.setItemData(self.port.count() - 1, description, Qt.ItemDataRole.ToolTipRole)
        self.port.setCurrentText(typed)
        self.port.blockSignals(False)

    # -- connect / disconnect ------------------------------------------------------------------
    def connect_head(self) -> None:
        kind = self.current_kind()
        if not kind:
            self._show("error", "no transport kind registered")
            return
        needs_port = self.needs_port()
        port = self.current_port() if needs_port else None
        if needs_port and not port:
            self._show("error", "give a serial port or URL to connect")
            return
        head = self.session.head
        if kind == "sim" and head.transport_kind != "sim":
            # The sim transport moves a simulated face of its own: "connected" would be a lie here.
            self._show("error", f"the sim transport drives only the simulated head, not {head.name}; "
                                f"pick {head.transport_kind} to reach it, or null for a dry run")
            return
        baud = self.current_baudrate()
        if needs_port and baud is None:
            self._show("error", f"baud rate {self.baud.currentText()!r} is not a number")
            return
        self._show("connecting", f"connecting via {kind}" + (f" on {port}…" if port else "…"))
        self.session.connect_head(kind, port, baud)

    def disconnect_head(self) -> None:
        self.session.disconnect_head()

    def toggle(self) -> None:
        """Connect, or disconnect when connected (the Head menu's Connect / Disconnect)."""
        self._toggle()

    def _toggle(self) -> None:
        if self.session.link.is_open or self.state == "connecting":
            self.disconnect_head()
        else:
            self.connect_head()

    def _kind_changed(self, _name: str) -> None:
        # Port and baud rate only for kinds that use a port: a greyed-out empty port field next to
        # the simulated head would only raise the question which port it wants.
        on = self.needs_port()
        for w in (self.port_label, self.port, self.refresh_button, self.baud_label, self.baud):
            w.setVisible(on)
        if self.state == "error":            # an old error belongs to the old choice
            self._show("disconnected", "not connected")

    def _on_connected(self, describe: str) -> None:
        t = self.session.link.transport
        rate = f" · ≤ {1.0 / t.min_interval:g}/s" if t is not None and t.min_interval else ""
        self._describe = f"connected: {describe}{rate}"
        self._show("connected", self._describe)

    def _on_disconnected(self, why: str) -> None:
        if why:
            self._show("error", f"disconnected: {why}")
        else:
            self._show("disconnected", "not connected")

    def _on_failed(self, message: str) -> None:
        self._show("error", message)

    def _update_count(self) -> None:
        t = self.session.link.transport
        if self.state == "connected" and t is not None:
            text = f"{self._describe} · {t.writes} pose{'s' if t.writes != 1 else ''} sent"
            self.status.setText(f"{self._dot('connected')} {html.escape(text)}")
            self.status.setToolTip(text)

    def _show(self, state: str, text: str) -> None:
        self.state = state
        short = text if len(text) <= 110 else text[:107] + "…"
        self.status.setText(f"{self._dot(state)} {html.escape(short)}")
        self.status.setToolTip(text)
        self.connect_button.setText("Disconnect" if state in ("connected", "connecting") else "Connect")
        self.kind.setEnabled(state not in ("connected", "connecting"))

    @staticmethod
    def _dot(state: str) -> str:
        color = {"connected": "#2da44e", "connecting": "#d4a72c", "error": "#d1242f"}.get(state, "#8c959f")
        return f'<span style="color:{color}; font-size:14pt;">●</span>'
