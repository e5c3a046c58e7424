"""Starting the operator window: the Qt application, the head to open, and screenshot mode.

``faceapp gui --screenshot FILE.png`` runs the real window (offscreen when there is no display),
waits until a camera frame with landmarks has been drawn, lets the live figures settle, saves a
grab of the window and exits: the picture in the README is made this way, and it doubles as an
end-to-end check that the window, the simulated head, its camera and an extractor work together.
"""
from __future__ import annotations

import dataclasses
import os
import sys
from pathlib import Path

from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, load_head_file
from faceapp.plugins import Registries
from faceapp.hardware.camera import webcam_index
from faceapp.hardware.rig import DEFAULT_HEAD, camera_kind_for, resolve_head
from faceapp.util.settings import Settings

SCREENSHOT_TIMEOUT_S = 60.0
SCREENSHOT_SETTLE_MS = 1500
"""After the first frame with landmarks: time for the fps figures to show measured values."""


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("win32", "darwin")


def offscreen_without_display() -> None:
    """Without a display, let Qt draw offscreen (screenshots, the benchmark)."""
    if not has_display():
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


def pick_head(reg: Registries, settings: Settings, name: str | None, head_file: str | None) -> tuple[Head, str]:
    """The head to open and a note for the operator: the one asked for, else the last one used,
    else the simulated head, else the first registered head."""
    if name or head_file:
        return resolve_head(name, head_file, reg=reg), ""
    head, why = head_from_settings(settings, reg)
    if head is not None:
        return head, ""
    if DEFAULT_HEAD in reg.heads:
        return reg.heads.get(DEFAULT_HEAD), why
    heads = list(reg.heads)
    if not heads:
        raise UserError("no head is registered and none was given (--head-file FILE)")
    return heads[0], (why + "; " if why else "") + f"the {DEFAULT_HEAD!r} head is not registered"


def head_from_settings(settings: Settings, reg: Registries) -> tuple[Head | None, str]:
    """The head the operator used last, or None (with the reason) when it is gone."""
    path = settings.get("head_file") or ""
    if path:
        try:
            return load_head_file(path), ""
        except UserError as exc:
            return None, f"last head file cannot be loaded: {exc}"
    name = settings.get("head") or ""
    if name and name in reg.heads:
        return reg.heads.get(name), ""
    return None, (f"last head {name!r} is not registered any more" if name else "")


def require_qt() -> None:
    """Fail with a hint, not a traceback, where Qt cannot load: PySide6 missing (a broken install,
    it is a dependency of faceapp) or a system library it needs absent (``libEGL.so.1`` on a bare
    server).  Everything but the window works without Qt."""
    try:
        import PySide6.QtWidgets  # noqa: F401
    except ImportError as exc:
        raise UserError(f"the operator window cannot load Qt ({exc}): install PySide6-Essentials "
                        "and, on Linux, the system's OpenGL/EGL libraries") from None


XCB_LIBRARIES = {"xcb-cursor": "libxcb-cursor0", "xcb-icccm": "libxcb-icccm4", "xcb-keysyms": "libxcb-keysyms1",
                 "xcb-image": "libxcb-image0", "xcb-render-util": "libxcb-render-util0",
                 "xcb-xkb": "libxcb-xkb1", "xkbcommon-x11": "libxkbcommon-x11-0", "xcb-shape": "libxcb-shape0"}
"""System libraries Qt's xcb platform plugin needs that no wheel brings (Debian/Ubuntu package names)."""


def missing_xcb_libraries() -> list[str]:
    """Debian package names of the xcb libraries missing on this machine, when Qt is about to use
    its xcb plugin (a desktop session); empty otherwise."""
    import ctypes.util

    platform = os.environ.get("QT_QPA_PLATFORM", "")
    if platform and not platform.startswith("xcb") or not os.environ.get("DISPLAY") or sys.platform != "linux":
        return []
    return [pkg for lib, pkg in XCB_LIBRARIES.items() if ctypes.util.find_library(lib) is None]


def application():
    """The process's QApplication (created on first use)."""
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance()
    if app is None:
        missing = missing_xcb_libraries()
        if missing:
            # Qt aborts the process when its platform plugin cannot load; say how to fix it first.
            print("faceapp: Qt's xcb platform plugin needs system libraries that are missing here: "
                  f"{', '.join(missing)}.\n  Install them (Debian/Ubuntu: sudo apt-get install "
                  f"{' '.join(missing)}), or run headless with QT_QPA_PLATFORM=offscreen.",
                  file=sys.stderr, flush=True)
        app = QApplication(sys.argv[:1])
        app.setApplicationName("faceapp")
        app.setOrganizationName("faceapp")
    return app


def run(reg: Registries, head_name: str | None = None, head_file: str | None = None,
        screenshot: str | Path | None = None, timeout: float = SCREENSHOT_TIMEOUT_S,
        camera: str | None = None, extractor: str | None = None, page: str = "control",
        dataset: str | None = None, model: str | None = None, size: tuple[int, int] | None = None) -> int:
    """Show the window until it is closed (or, with ``screenshot``, until the picture is saved).

    ``page`` opens that page (``control``, ``record``, ``train``, ``mirror``, ``emotions``; see
    :mod:`faceapp.gui.screenshots` for what each shows in a screenshot), ``dataset`` / ``model``
    are handed to it; ``size`` (width, height) resizes the window.

    ``camera`` (a ``--camera`` spec) and ``extractor`` replace the remembered choices.  A
    screenshot starts from blank settings, so the picture does not depend on who took it."""
    if screenshot is not None:
        screenshot = Path(screenshot)
        if screenshot.suffix.lower() not in (".png", ".jpg", ".jpeg"):
            raise UserError(f"--screenshot {screenshot}: give a .png (or .jpg) file name")
        if not screenshot.parent.is_dir():
            raise UserError(f"--screenshot {screenshot}: folder {screenshot.parent} does not exist")
        offscreen_without_display()
    elif not has_display() and not os.environ.get("QT_QPA_PLATFORM"):
        raise UserError("no display found (DISPLAY is not set): run on a desktop, or use "
                        "`faceapp gui --screenshot FILE.png` (or set QT_QPA_PLATFORM=offscreen)")
    if camera is not None:
        camera_kind_for(camera, reg)                    # no kind accepts it: UserError now
        webcam_index(camera)                            # an index the picker cannot show: UserError now
    if extractor is not None:
        missing = reg.extractors.get(extractor).available()
        if missing:
            raise UserError(f"extractor {extractor!r} cannot run here: {missing}")
    settings = Settings.blank() if screenshot is not None else Settings()
    head, note = pick_head(reg, settings, head_name, head_file)

    require_qt()
    app = application()
    from faceapp.gui.main_window import MainWindow

    window = MainWindow(head, reg, settings, remember=screenshot is None)
    if camera is not None or extractor is not None:
        from faceapp.gui.camera_panel import CameraChoice

        current = window.camera.choice()
        choice = CameraChoice.from_spec(camera, current.extractor) if camera is not None else current
        window.camera.set_choice(dataclasses.replace(choice, extractor=extractor or choice.extractor))
    if note:
        window.note("warning", note)
    from faceapp.gui.screenshots import open_page

    if size is not None:
        window.resize(*size)
    open_page(window, page, dataset=dataset, model=model, screenshot=screenshot is not None)
    window.show()
    if screenshot is None:
        app.exec()
        return 0
    if page != "control":
        from faceapp.gui.screenshots import page_screenshot

        return page_screenshot(app, window, page, screenshot, timeout)
    return _screenshot(app, window, screenshot, timeout)


def _screenshot(app, window, path: Path, timeout: float) -> int:
    from PySide6.QtCore import QTimer

    outcome: dict[str, object] = {}

    def grab() -> None:
        if outcome:
            return
        pixmap = window.grab()
        outcome["ok"] = bool(pixmap.save(str(path)))
        if not outcome["ok"]:
            outcome["error"] = f"could not write the screenshot to {path}"
        window.close()
        app.quit()

    def give_up(camera_failed: str = "") -> None:
        if outcome:
            return
        errors = window.messages.texts("error")
        outcome["ok"] = False
        if camera_failed:
            outcome["error"] = f"no screenshot: the camera failed: {camera_failed}"
        else:
            outcome["error"] = (f"no camera frame with landmarks was shown within {timeout:g} s"
                                + (f"; last error: {errors[-1]}" if errors else
                                   f"; camera figures: {window.camera.figures.text()}"))
        window.close()
        app.quit()

    window.camera.frame_with_landmarks_shown.connect(lambda: QTimer.singleShot(SCREENSHOT_SETTLE_MS, grab))
    # A camera that fails (a bad spec, a missing file) will not recover: give up at once instead
    # of waiting out the timeout.
    window.camera.worker.failed.connect(lambda m: QTimer.singleShot(0, lambda: give_up(m)))
    QTimer.singleShot(int(timeout * 1000), give_up)
    app.exec()
    if not outcome.get("ok"):
        raise UserError(str(outcome.get("error", "the window closed before the screenshot was taken")))
    print(f"screenshot saved to {path}")
    return 0
