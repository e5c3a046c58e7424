"""The Mirror page's live readouts: a bar per actuator for the commanded values, and the latency of
each stage of the loop.  Both are fixed sets of items whose data is replaced on every update, so a
30 Hz display allocates nothing new."""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QComboBox, QGridLayout, QGroupBox, QLabel, QLineEdit

from faceapp.gui.mirror_run import NETWORK_KINDS, source_help, split_network
from faceapp.hardware.camera import SENDER_SILENT_S
from faceapp.hardware.head import Head
from faceapp.live.mirror_files import STAGES
from faceapp.util.progress import frames_text

STAGE_LABELS = {"extract": "extract (face)", "align": "align + features", "predict": "predict (model)",
                "smooth": "smooth", "safety": "safety stage (CPU)", "send": "send (transport, CPU)", "total": "total"}
"""Safety and send are the loop thread's CPU time (see :mod:`faceapp.live.mirror`): a wait for the
transport's lock or the GIL is not shown as the transport's cost."""
LEARNED = (45, 110, 200)
OTHER = (160, 160, 170)
TRUTH = (220, 60, 40)


def still_bars(widget: pg.PlotWidget) -> QFont:
    """Make ``widget`` a still horizontal bar chart (no menu, mouse or buttons; rows top down; a
    light vertical grid; small ticks); returns its tick font."""
    p = widget.getPlotItem()
    p.setMenuEnabled(False)
    p.setMouseEnabled(False, False)
    p.hideButtons()
    p.invertY(True)
    p.showGrid(x=True, y=False, alpha=0.25)
    font = QFont(widget.font().family(), 8)
    for axis in ("left", "bottom"):
        p.getAxis(axis).setStyle(tickFont=font)
    return font


def value_labels(plot: pg.PlotItem, n: int, font: QFont) -> list[pg.TextItem]:
    """One empty text beside each of ``n`` bars (rows 0..n-1, just right of a full bar)."""
    out = []
    for i in range(n):
        t = pg.TextItem("", color=(40, 40, 40), anchor=(0, 0.5))
        t.setFont(font)
        t.setPos(1.01, i)
        plot.addItem(t)
        out.append(t)
    return out


class ActuatorBars(pg.PlotWidget):
    """One horizontal bar per actuator of the head: the commanded value as a share of the
    actuator's range (its value written beside it), a grey tick at neutral and, when the source
    knows it (a simulated person), a red tick at the person's true value.  Learned actuators are
    blue; the others (held at neutral unless the neck follows) grey."""

    def __init__(self, parent: Any = None):
        super().__init__(parent, background="w")
        p = self.getPlotItem()
        self.tick_font = still_bars(self)
        p.getAxis("bottom").setTicks([[(0, "min"), (0.25, ""), (0.5, "half"), (0.75, ""), (1, "max")]])
        self.bars = pg.BarGraphItem(x0=[0], y=[0], height=0.62, width=[0])
        self.neutral_marks = pg.ScatterPlotItem(symbol="|", size=14, pen=pg.mkPen((90, 90, 90), width=2))
        self.truth_marks = pg.ScatterPlotItem(symbol="|", size=16, pen=pg.mkPen(TRUTH, width=3))
        for item in (self.bars, self.neutral_marks, self.truth_marks):
            p.addItem(item)
        self.texts: list[pg.TextItem] = []
        self.head: Head | None = None
        self.values: np.ndarray | None = None
        """The last commanded values shown (head channel order)."""
        self.updates = 0
        self._lo = self._span = np.zeros(0)

    def set_head(self, head: Head, learned: Sequence[str]) -> None:
        p = self.getPlotItem()
        for t in self.texts:
            p.removeItem(t)
        self.head = head
        n = len(head.actuators)
        self._lo = head.mins
        self._span = np.maximum(head.maxs - head.mins, 1e-9)
        learned = set(learned)
        brushes = [pg.mkBrush(*(LEARNED if a.name in learned else OTHER)) for a in head.actuators]
        self.bars.setOpts(x0=np.zeros(n), y=np.arange(n), width=np.zeros(n), brushes=brushes,
                          pens=[pg.mkPen(None)] * n)
        self.neutral_marks.setData(x=self._share(head.neutral), y=np.arange(n))
        self.truth_marks.clear()
        self.texts = value_labels(p, n, self.tick_font)
        p.getAxis("left").setTicks([[(i, a.label) for i, a in enumerate(head.actuators)]])
        p.setRange(xRange=(-0.04, 1.12), yRange=(-0.6, n - 0.4), padding=0)
        self.values = None

    def _share(self, values: np.ndarray) -> np.ndarray:
        return np.clip((np.asarray(values, dtype=float) - self._lo) / self._span, 0, 1)

    def show_command(self, command: np.ndarray, truth: Mapping[str, float] | None = None,
                     numbers: bool = True) -> None:
        """Draw ``command``; ``numbers=False`` leaves the values written beside the bars as they are
        (text items are the dearest part to redraw, so the page refreshes them less often)."""
        if self.head is None:
            return
        command = np.asarray(command, dtype=float)
        self.values = command.copy()
        self.updates += 1
        self.bars.setOpts(width=self._share(command))
        if numbers:
            for t, v in zip(self.texts, command):
                text = f"{v:.0f}"
                if t.toPlainText() != text:
                    t.setText(text)
        if truth:
            names = [a.name for a in self.head.actuators]
            idx = [i for i, n in enumerate(names) if n in truth]
            tv = np.array([truth[names[i]] for i in idx], dtype=float)
            self.truth_marks.setData(x=np.clip((tv - self._lo[idx]) / self._span[idx], 0, 1), y=idx)
        else:
            self.truth_marks.clear()


BARS_LEGEND = ("<b>Commanded values</b> &nbsp; <span style='color:#2d6ec8'>■</span> learned &nbsp; "
               "<span style='color:#8c8c96'>■</span> not learned &nbsp; "
               "<b>|</b> neutral &nbsp; <span style='color:#dc3c28'><b>|</b></span> the person's true value")
BARS_TIP = ("The model drives the learned actuators; the others stay at neutral unless the neck follows the "
            "human's head pose (Neck). The red tick is the simulated person's true value, where the source knows it.")


class LatencyPanel(QGroupBox):
    """Per stage of the loop: the newest frame's time and the median of the last ~2 s, in ms;
    below them the loop's frame rate and the frames the feed dropped (a live camera's frames that
    came while the loop was busy) or skipped (a recording's, to keep to its own speed)."""

    def __init__(self, parent: Any = None):
        super().__init__("Latency per stage (ms)", parent)
        grid = QGridLayout(self)
        grid.setContentsMargins(6, 4, 6, 4)
        grid.setVerticalSpacing(1)
        grid.setHorizontalSpacing(10)
        for col, text in enumerate(("stage", "now", "median")):
            head = QLabel(f"<b>{text}</b>")
            head.setAlignment(Qt.AlignmentFlag.AlignRight if col else Qt.AlignmentFlag.AlignLeft)
            grid.addWidget(head, 0, col)
        self.now: dict[str, QLabel] = {}
        self.median: dict[str, QLabel] = {}
        for i, stage in enumerate(STAGES, start=1):
            name = QLabel(f"<b>{STAGE_LABELS[stage]}</b>" if stage == "total" else STAGE_LABELS[stage])
            now, med = QLabel("–"), QLabel("–")
            for lbl in (now, med):
                lbl.setAlignment(Qt.AlignmentFlag.AlignRight)
                lbl.setMinimumWidth(lbl.fontMetrics().horizontalAdvance("0000.00"))
            now.setObjectName(f"latency_{stage}")
            grid.addWidget(name, i, 0)
            grid.addWidget(now, i, 1)
            grid.addWidget(med, i, 2)
            self.now[stage], self.median[stage] = now, med
        self.rate = QLabel("–")
        self.rate.setObjectName("loop_rate")
        self.rate.setWordWrap(True)
        grid.addWidget(self.rate, len(STAGES) + 1, 0, 1, 3)

    def show_times(self, times: Mapping[str, float | None], medians: Mapping[str, float | None],
                   fps: float, rows: int, dropped: int, behind: float = 0.0, skipped: int = 0) -> None:
        """``dropped`` counts every frame not processed; ``skipped`` the recording's among them,
        ``behind`` the furthest (seconds) the loop fell behind the recording's clock."""
        for stage in STAGES:
            self.now[stage].setText(_ms(times.get(stage)))
            self.median[stage].setText(_ms(medians.get(stage)))
        extra = f", {dropped - skipped} dropped" if dropped > skipped else ""
        if skipped:
            extra += f"; behind the recording (by up to {behind:.1f} s): {frames_text(skipped)} skipped"
        self.rate.setText(f"{fps:.1f} frames/s, {rows:,} frames{extra}")

    def clear(self) -> None:
        for stage in STAGES:
            self.now[stage].setText("–")
            self.median[stage].setText("–")
        self.rate.setText("–")


def _ms(v: float | None) -> str:
    return "–" if v is None else (f"{v:.2f}" if v < 10 else f"{v:.1f}")


class SourceFields:
    """Under the Human source: one line of help for the chosen source and, for a network sender, the
    field it needs (a port, the phone's address, an endpoint), kept in step with the source's text
    (``kind:FIELD``), so the operator fills a port instead of editing a spec."""

    def __init__(self, source: QComboBox):
        self.source = source
        self.help = QLabel("")
        self.help.setObjectName("mirror_source_help")
        self.help.setWordWrap(True)
        self.help.setStyleSheet("color: #555;")
        self.label = QLabel("Port")
        self.field = QLineEdit()
        self.field.setObjectName("mirror_source_field")
        self.field.textEdited.connect(self._edited)
        source.currentTextChanged.connect(self._source_changed)
        self._kind = ""
        self._form: Any = None

    def add_rows(self, form: Any) -> None:
        form.addRow("", self.help)
        form.addRow(self.label, self.field)
        self._form = form
        self._source_changed(self.source.currentText())

    def _source_changed(self, text: str) -> None:
        line, how = source_help(text)
        self.help.setText(line)
        for w in (self.help, self.field):
            w.setToolTip(how)
        net = split_network(text)
        self._kind = net[0] if net else ""
        if net is not None:
            nk = NETWORK_KINDS[net[0]]
            self.label.setText(nk.field)
            self.field.setPlaceholderText(nk.default or "empty: only listen")
            if self.field.text() != net[1]:
                self.field.setText(net[1])
        if self._form is not None:
            self._form.setRowVisible(self.field, net is not None)

    def _edited(self, text: str) -> None:
        if self._kind:
            self.source.setCurrentText(f"{self._kind}:{text.strip()}" if text.strip() else self._kind)


class PacketPanel(QGroupBox):
    """A network sender's packets: received, dropped (a newer one came before the loop took it),
    malformed (could not be read: counted and skipped) and frames without a face; and whether the
    sender is still sending ("sender stopped" after :data:`SENDER_SILENT_S` without a frame)."""

    def __init__(self, parent: Any = None):
        super().__init__("Packets from the sender", parent)
        grid = QGridLayout(self)
        grid.setContentsMargins(6, 4, 6, 4)
        grid.setVerticalSpacing(1)
        self.counts: dict[str, QLabel] = {}
        for i, (key, text) in enumerate((("received", "received"), ("dropped", "dropped"),
                                         ("malformed", "malformed"), ("no_face", "without a face"))):
            grid.addWidget(QLabel(text), i, 0)
            lbl = QLabel("–")
            lbl.setAlignment(Qt.AlignmentFlag.AlignRight)
            lbl.setObjectName(f"packets_{key}")
            grid.addWidget(lbl, i, 1)
            self.counts[key] = lbl
        self.state = QLabel("–")
        self.state.setObjectName("packets_state")
        self.state.setWordWrap(True)
        grid.addWidget(self.state, 4, 0, 1, 2)
        self.setToolTip("dropped: a newer packet came before the loop took it (normal when the sender is faster "
                        "than the loop); malformed: a packet that could not be read, counted and skipped")

    def show_counts(self, packets: Mapping[str, int], silent: float | None, running: bool = True) -> None:
        for key, lbl in self.counts.items():
            lbl.setText(f"{packets.get(key, 0):,}")
        if not packets.get("received"):
            text, colour = "waiting for the sender: nothing received yet", "#9a6700"
        elif silent is not None and silent > SENDER_SILENT_S:
            text, colour = f"sender stopped: nothing for {silent:.1f} s", "#d1242f"
        else:
            text, colour = ("receiving" if running else "the session ended"), "#1a7f37"
        self.state.setText(f"<b style='color:{colour}'>{text}</b>")
