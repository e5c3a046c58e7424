"""How fast the camera view updates while the operator drags sliders (``faceapp bench``, stage gui).

The real window runs (offscreen when there is no display) on the chosen head, camera and
extractor; once the first frame with landmarks is shown, a timer moves one slider after another
as a drag would (a new value every 20 ms) and the frames the view draws are counted over a fixed
wall-clock window.
"""
from __future__ import annotations

import statistics
import time
from typing import Any

from faceapp.util.errors import UserError
from faceapp.plugins import Registries, registries

SLIDER_INTERVAL_MS = 20


def measure_view_fps(head: str = "simulated", camera: str = "sim", extractor: str = "sim",
                     seconds: float = 5.0, reg: Registries | None = None,
                     start_timeout: float = 60.0) -> dict[str, Any]:
    """Frames shown per second (and the median interval) while sliders move."""
    from faceapp.gui.app import application, offscreen_without_display

    offscreen_without_display()
    reg = reg or registries()
    app = application()
    from PySide6.QtCore import Qt, QTimer

    from faceapp.gui.camera_panel import CameraChoice
    from faceapp.gui.main_window import MainWindow
    from faceapp.util.settings import Settings

    window = MainWindow(reg.heads.get(head), reg, settings=Settings.blank(), remember=False, autostart=False)
    window.camera.set_choice(CameraChoice.from_spec(camera, extractor))
    if window.camera.choice().extractor != extractor:
        window.close()
        raise UserError(f"extractor {extractor!r} is not available here")
    window.show()
    view = window.camera.view
    result: dict[str, Any] = {}
    shown_times: list[float] = []
    rows = list(window.actuators.rows.values())
    state = {"row": 0, "value": 0, "step": 7}

    def drag() -> None:
        row = rows[state["row"] % len(rows)]
        lo, hi = row.slider.minimum(), row.slider.maximum()
        v = state["value"] + state["step"]
        if v > hi or v < lo:
            state["step"] = -state["step"]
            v = max(lo, min(hi, v))
            if state["step"] > 0:
                state["row"] += 1
        state["value"] = v
        row.slider.setValue(v)

    slider_timer = QTimer()
    slider_timer.setTimerType(Qt.TimerType.PreciseTimer)
    slider_timer.timeout.connect(drag)

    def begin() -> None:
        if result:
            return
        view.shown_log = shown_times
        result["t0"] = time.monotonic()
        result["frames0"] = view.frames_shown
        result["writes0"] = _writes(window)
        slider_timer.start(SLIDER_INTERVAL_MS)
        end_timer.start(int(seconds * 1000))

    def finish() -> None:
        slider_timer.stop()
        result["elapsed"] = time.monotonic() - result["t0"]
        result["frames"] = view.frames_shown - result["frames0"]
        result["writes"] = _writes(window) - result["writes0"]
        result["stats"] = window.camera.worker.stats()
        app.quit()

    end_timer = QTimer()
    end_timer.setSingleShot(True)
    end_timer.setTimerType(Qt.TimerType.PreciseTimer)
    end_timer.timeout.connect(finish)

    def give_up() -> None:
        if "frames" not in result:
            result["error"] = (window.messages.texts("error") or ["no frame with landmarks"])[-1]
            app.quit()

    window.camera.frame_with_landmarks_shown.connect(begin)
    QTimer.singleShot(int((start_timeout + seconds) * 1000), give_up)
    if window.connection.needs_port():
        window.camera.start()                 # no head to reach: film without a transport
    else:
        window.connection.connect_head()      # the simulated camera starts once connected
    app.exec()
    window.close()
    if "error" in result:
        raise UserError(f"view fps ({camera} camera, {extractor}): {result['error']}")
    intervals = [b - a for a, b in zip(shown_times, shown_times[1:])]
    st = result["stats"]
    return {"fps": result["frames"] / result["elapsed"], "frames": result["frames"],
            "seconds": result["elapsed"],
            "median_interval_ms": statistics.median(intervals) * 1000.0 if intervals else float("nan"),
            "camera_fps": st.camera_fps, "extractor_ms": st.extractor_ms,
            "poses_sent": result["writes"], "slider_moves_per_s": 1000.0 / SLIDER_INTERVAL_MS}


def _writes(window) -> int:
    t = window.session.link.transport
    return t.writes if t is not None else 0
