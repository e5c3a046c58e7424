"""The event-loop gap measure the GUI tests assert on (``helpers.LoopGaps``): a GUI thread that does
not return to its event loop shows in full, a stall of the whole machine is taken out."""
from __future__ import annotations

import os
import subprocess
import time

import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from PySide6.QtCore import QTimer  # noqa: E402

from helpers import LoopGaps  # noqa: E402


def test_a_blocked_gui_thread_shows_in_full(qtbot):
    done = []
    with LoopGaps() as loop:
        QTimer.singleShot(100, lambda: (time.sleep(0.4), done.append(1)))
        qtbot.waitUntil(lambda: bool(done), timeout=10000)
        qtbot.wait(100)
    assert max(loop.gaps()) >= 0.39
    assert max(loop.blocked()) >= 0.3, loop.report()


@pytest.mark.skipif(not hasattr(os, "kill") or os.name != "posix", reason="needs SIGSTOP")
def test_a_stall_of_the_whole_machine_is_taken_out(qtbot):
    """Both processes stopped for 0.5 s (as a machine that schedules neither): a bare gap of 0.5 s, of
    which the GUI is blamed for almost nothing."""
    with LoopGaps() as loop:
        qtbot.wait(100)
        stall = subprocess.Popen(["sh", "-c", f"kill -STOP {os.getpid()} {loop._ref.pid}; sleep 0.5; "
                                              f"kill -CONT {os.getpid()} {loop._ref.pid}"])
        stall.wait(10)
        qtbot.wait(100)
    assert max(loop.gaps()) >= 0.45, loop.report()
    assert max(loop.blocked()) < 0.15, loop.report()
