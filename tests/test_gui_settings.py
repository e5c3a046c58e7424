"""The window's settings store (Qt-free) and the ``faceapp gui`` command's input checks."""
from __future__ import annotations

import json
import sys

from faceapp.cli import main
from faceapp.util.settings import Settings, default_path


def test_settings_round_trip_with_dotted_keys():
    s = Settings()
    assert s.path == default_path() and s.get("camera.source", "sim") == "sim"
    s.set("camera.source", "webcam")
    s.set("heads.alab-android.port", "/dev/ttyUSB1")
    s.save()
    again = Settings()
    assert again.get("camera.source") == "webcam"
    assert again.get("heads.alab-android") == {"port": "/dev/ttyUSB1"}
    assert again.problem is None
    assert json.loads(default_path().read_text())["format"] == 1


def test_unreadable_settings_are_kept_aside_not_overwritten():
    path = default_path()
    path.parent.mkdir(parents=True)
    path.write_text("{ not json", encoding="utf-8")
    s = Settings()
    assert s.problem and str(path) in s.problem and s.get("head") is None
    s.set("head", "simulated")
    s.save()
    assert path.with_name("gui.json.bad").read_text(encoding="utf-8") == "{ not json"
    assert Settings().get("head") == "simulated"


def test_gui_command_rejects_a_bad_screenshot_name(tmp_path, capsys):
    assert main(["gui", "--head", "alab-android", "--screenshot", str(tmp_path / "shot.gif")]) == 2
    assert "give a .png" in capsys.readouterr().err
    assert main(["gui", "--head", "alab-android", "--screenshot", str(tmp_path / "no" / "shot.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_gui_command_without_display_says_what_to_do(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["gui", "--head", "alab-android"]) == 2
    assert "no display" in capsys.readouterr().err


def test_gui_command_unknown_head(tmp_path, capsys):
    assert main(["gui", "--head", "unknown-head", "--screenshot", str(tmp_path / "x.png")]) == 2
    assert "unknown head" in capsys.readouterr().err


def test_gui_command_without_qt_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "PySide6.QtWidgets", None)   # import fails as if not installed
    assert main(["gui", "--head", "alab-android", "--screenshot", str(tmp_path / "x.png")]) == 2
    assert "install PySide6" in capsys.readouterr().err
