"""What the Record wizard's step pages use of the wizard and of each other, as protocols.

The steps live in their own modules (:mod:`~faceapp.gui.record_checks`, ``record_protocol``,
``record_output``, ``record_run``) and :mod:`~faceapp.gui.record_page` imports them all; typing a step's
wizard as ``RecordWizard`` would make each step import the page back (an import cycle, even when only
for type checking).  These protocols name the few things a step reaches instead, so the steps depend
only on this module and the page satisfies it structurally.
"""
from __future__ import annotations

from typing import Any, Callable, Protocol

import numpy as np
from PySide6.QtWidgets import QCheckBox, QWizardPage

from faceapp.data.record import RecordRequest
from faceapp.gui.record_rig import Rig
from faceapp.gui.worker import Worker
from faceapp.hardware.head import Head
from faceapp.plugins import Registries

RigSettings = tuple[Head, "str | None", "str | None", str]
"""Head, transport kind, port and camera spec, as the first page holds them."""


class HeadStep(Protocol):
    skip: QCheckBox

    def settings(self) -> RigSettings: ...

    def current_head(self) -> Head: ...


class ProtocolStep(Protocol):
    def values(self) -> dict[str, Any]: ...

    def update_estimate(self, *_: Any) -> None: ...


class OutputStep(Protocol):
    resume: QCheckBox

    def request(self, resume: bool | None = None) -> RecordRequest: ...

    def setCommitPage(self, on: bool) -> None: ...  # noqa: N802 - Qt's name


class RunStep(Protocol):
    outcome: dict[str, Any] | None
    error: str


class SignalLike(Protocol):
    def emit(self, *args: Any) -> Any: ...


class WizardHost(Protocol):
    """The Record wizard as its step pages see it."""

    reg: Registries
    rig: Rig | None
    sample_frame: np.ndarray | None
    camera_fps: float | None
    protocol_touched: bool
    release_head: Callable[[Head], Callable[[], None] | None] | None
    head_page: HeadStep
    protocol_page: ProtocolStep
    output_page: OutputStep
    run_page: RunStep
    open_in_train: SignalLike
    run_finished: SignalLike

    def start_job(self, fn: Callable[..., Any], returned: Callable[[Any], None],
                  failed: Callable[[BaseException], None], progress: Callable[[Any], None] | None = None,
                  aborted: Callable[[], None] | None = None, done: Callable[[], None] | None = None,
                  args: tuple = (), stopped: Callable[[], None] | None = None) -> Worker: ...

    def check_on_rig(self, settings: RigSettings, check: Callable[[Rig], Any]) -> tuple[Rig, Any]: ...

    def close_rig(self) -> None: ...

    def restart(self) -> None: ...


def complete_changed(page: QWizardPage) -> None:
    """``page.completeChanged``, said only while ``page`` is the wizard's current page.

    QWizard answers every page's ``completeChanged`` by recomputing its buttons with its page area
    hidden for a moment (its anti-flicker widget), and a spin box hidden while it is typed in
    rewrites its text from its value.  A check's result that arrives after the operator went on
    (the camera check started on its page, finished while the protocol page's "0.1" of "0.15" was
    typed) turned it into "0.100 s", so the "5" landed after the unit and was refused.  The
    buttons only follow the current page, and QWizard asks a page whether it is complete when it
    becomes current, so a page that is not current has nothing to say."""
    wizard = page.wizard()
    if wizard is not None and wizard.currentPage() is page:
        page.completeChanged.emit()


__all__ = ["HeadStep", "OutputStep", "ProtocolStep", "RigSettings", "RunStep", "WizardHost", "complete_changed"]
