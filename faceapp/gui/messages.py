"""The messages panel: every status change and error the window reports, with the time.

Errors from worker threads (a port that vanished, a camera that failed, an extractor that is not
installed) all end up here and in the status bar, so nothing is only printed to a terminal.
"""
from __future__ import annotations

import html
import time

from PySide6.QtWidgets import QPlainTextEdit, QWidget

from faceapp.util.errors import UserError

COLORS = {"error": "#d1242f", "warning": "#b35900", "info": "#57606a"}
MAX_LINES = 2000


class MessagesPanel(QPlainTextEdit):
    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.setReadOnly(True)
        self.setMaximumBlockCount(MAX_LINES)
        # Long errors wrap instead of running off to the right; the panel is tall enough for
        # several of them (and can be dragged taller or floated from View).
        self.setLineWrapMode(QPlainTextEdit.LineWrapMode.WidgetWidth)
        self.setMinimumHeight(self.fontMetrics().lineSpacing() * 6)
        self.entries: list[tuple[str, str]] = []
        """(level, text) of every message, oldest first (the widget keeps the last MAX_LINES)."""

    def add(self, level: str, text: str) -> None:
        self.entries.append((level, text))
        stamp = time.strftime("%H:%M:%S")
        color = COLORS.get(level, COLORS["info"])
        body = html.escape(text).replace("\n", "<br>&nbsp;&nbsp;")
        weight = "bold" if level == "error" else "normal"
        self.appendHtml(f'<span style="color:#8c959f">{stamp}</span> '
                        f'<span style="color:{color}; font-weight:{weight}">{body}</span>')

    def texts(self, level: str | None = None) -> list[str]:
        return [t for lv, t in self.entries if level is None or lv == level]


def error_text(exc: BaseException, plain: tuple[type[BaseException], ...] = (UserError,)) -> str:
    """An exception as the operator reads it: the bare message for ``plain`` kinds (already worded
    for the operator), else prefixed with the exception's type."""
    text = str(exc) or type(exc).__name__
    return text if isinstance(exc, plain) else f"{type(exc).__name__}: {text}"
