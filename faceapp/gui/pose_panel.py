"""The pose library of the current head: a list of named poses and what to do with them.

All storage is :class:`faceapp.hardware.poses.PoseLibrary` (the same files ``faceapp send --pose`` reads).
Each action takes its name or file as an optional argument and asks with a dialog only when it is
missing, so the buttons and the tests run the same code.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (QFileDialog, QGridLayout, QInputDialog, QListWidget, QMessageBox,
                               QPushButton, QVBoxLayout, QWidget)

from faceapp.util.errors import UserError
from faceapp.hardware.head import Head
from faceapp.hardware.poses import NEUTRAL, PoseLibrary
from faceapp.gui.session import Session


class PosePanel(QWidget):
    def __init__(self, session: Session, parent: QWidget | None = None):
        super().__init__(parent)
        self.session = session
        self.library = PoseLibrary(session.head)
        self.list = QListWidget()
        self.list.setToolTip("Double-click a pose to send it to the head")
        self.list.itemDoubleClicked.connect(lambda _item: self.apply())
        self.buttons: dict[str, QPushButton] = {}
        grid = QGridLayout()
        grid.setSpacing(4)
        specs = [("Apply", self.apply, "Send the selected pose to the head"),
                 ("Save current…", self.save_current, "Store the sliders as a named pose"),
                 ("Rename…", self.rename, "Rename the selected pose"),
                 ("Delete", self.delete, "Delete the selected pose"),
                 ("Import…", self.import_file, "Add the poses of a pose file"),
                 ("Export…", self.export_file, "Write this head's poses to a file")]
        for i, (text, fn, tip) in enumerate(specs):
            b = QPushButton(text)
            b.setToolTip(tip)
            b.clicked.connect(lambda _checked=False, fn=fn: fn())
            self.buttons[text.rstrip("…")] = b
            grid.addWidget(b, i // 3, i % 3)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(6, 6, 6, 6)
        layout.addWidget(self.list, 1)
        layout.addLayout(grid)
        self.list.currentTextChanged.connect(self._update_buttons)
        session.head_changed.connect(self.set_head)
        self.refresh()

    def set_head(self, head: Head) -> None:
        self.library = PoseLibrary(head)
        self.refresh()

    def refresh(self, select: str | None = None) -> None:
        current = select or self.selected()
        self.list.clear()
        self.list.addItems(self.library.names())
        items = self.list.findItems(current or NEUTRAL, Qt.MatchFlag.MatchExactly)
        self.list.setCurrentItem(items[0] if items else self.list.item(0))
        self._update_buttons()

    def selected(self) -> str | None:
        item = self.list.currentItem()
        return item.text() if item else None

    # -- actions -------------------------------------------------------------------------------
    def apply(self, name: str | None = None) -> None:
        name = name or self.selected()
        if name:
            self._guard(lambda: self.session.set_values(self.library.get(name)), f"pose {name!r} sent")

    def save_current(self, name: str | None = None, overwrite: bool | None = None) -> None:
        """Store the sliders as ``name``; an existing pose is replaced when ``overwrite`` (asked
        when None)."""
        if name is None:
            name, ok = QInputDialog.getText(self, "Save pose", "Name of the pose:")
            if not ok:
                return
        exists = name.strip() in self.library and name.strip() != NEUTRAL
        if exists and not (overwrite if overwrite is not None else self._confirm(
                f"Replace the pose {name.strip()!r} with the current sliders?")):
            return
        if self._guard(lambda: self.library.save(name, self.session.values), f"pose {name.strip()!r} saved"):
            self.refresh(select=name.strip())

    def rename(self, new: str | None = None, old: str | None = None) -> None:
        old = old or self.selected()
        if not old:
            return
        if new is None:
            new, ok = QInputDialog.getText(self, "Rename pose", f"New name for {old!r}:", text=old)
            if not ok:
                return
        if self._guard(lambda: self.library.rename(old, new), f"pose {old!r} renamed to {new.strip()!r}"):
            self.refresh(select=new.strip())

    def delete(self, name: str | None = None, confirm: bool = True) -> None:
        name = name or self.selected()
        if not name or (confirm and name != NEUTRAL and not self._confirm(f"Delete the pose {name!r}?")):
            return
        if self._guard(lambda: self.library.delete(name), f"pose {name!r} deleted"):
            self.refresh()

    def import_file(self, path: str | Path | None = None) -> None:
        if path is None:
            path, _ = QFileDialog.getOpenFileName(self, "Import poses", "", "Pose files (*.json);;All files (*)")
            if not path:
                return
        added: list[str] = []
        if self._guard(lambda: added.extend(self.library.import_file(Path(path))), None):
            self.session.note("info", f"imported {len(added)} pose(s) from {path}"
                                      + (f": {', '.join(added)}" if added else " (names already present kept)"))
            self.refresh()

    def export_file(self, path: str | Path | None = None) -> None:
        if path is None:
            default = f"{self.session.head.name}-poses.json"
            path, _ = QFileDialog.getSaveFileName(self, "Export poses", default, "Pose files (*.json)")
            if not path:
                return
        self._guard(lambda: self.library.export_file(Path(path)), f"poses exported to {path}")

    # -- helpers -------------------------------------------------------------------------------
    def _guard(self, fn, done: str | None) -> bool:
        try:
            fn()
        except UserError as exc:
            self.session.note("error", str(exc))
            return False
        if done:
            self.session.note("info", done)
        return True

    def _confirm(self, question: str) -> bool:
        answer = QMessageBox.question(self, "Pose library", question)
        return answer == QMessageBox.StandardButton.Yes

    def _update_buttons(self, *_args) -> None:
        name = self.selected()
        fixed = name == NEUTRAL
        self.buttons["Apply"].setEnabled(bool(name))
        self.buttons["Rename"].setEnabled(bool(name) and not fixed)
        self.buttons["Delete"].setEnabled(bool(name) and not fixed)
