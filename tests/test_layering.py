"""The core never imports Qt: everything outside faceapp/gui/ must work without PySide6."""
from __future__ import annotations

import subprocess
import sys

import pytest

SCRIPT = r"""
import importlib, pkgutil, sys
import faceapp
skipped = []
for info in pkgutil.walk_packages(faceapp.__path__, "faceapp."):
    if info.name == "faceapp.gui" or info.name.startswith("faceapp.gui."):
        skipped.append(info.name)
        continue
    if info.name == "faceapp.__main__":
        continue
    importlib.import_module(info.name)
from faceapp.cli import build_parser
build_parser()
from faceapp.plugins import build_registries
build_registries()
qt = sorted(m for m in sys.modules if m.split(".")[0] in ("PySide6", "shiboken6", "pyqtgraph", "superqt", "PyQt5", "PyQt6", "qtpy"))
print("QT:" + ",".join(qt))
"""


def test_core_and_plugins_import_no_qt():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("QT:")][-1]
    assert line == "QT:", f"Qt imported outside faceapp.gui: {line}"


def test_the_check_would_see_a_qt_import():
    """Guard against a vacuous test: the GUI modules, walked the same way, do pull in Qt."""
    pytest.importorskip("PySide6")
    script = ("import importlib, pkgutil, sys, faceapp.gui\n"
              "for m in pkgutil.walk_packages(faceapp.gui.__path__, 'faceapp.gui.'):\n"
              "    importlib.import_module(m.name)\n"
              "print(any(m.startswith('PySide6') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.stdout.strip() == "True", out.stderr


def _imported_modules(path):
    import ast

    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):          # function-level imports count too
        if isinstance(node, ast.Import):
            yield from (a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module.split(".")[0]


def test_no_test_module_imports_another():
    """Shared helpers live in conftest.py or helper modules, so a test module never runs another's
    module-level code (or its tests twice)."""
    from pathlib import Path

    tests = Path(__file__).parent
    names = {p.stem for p in tests.glob("test_*.py")}
    offenders = {p.name: sorted(set(_imported_modules(p)) & names) for p in tests.glob("*.py")}
    assert {k: v for k, v in offenders.items() if v} == {}
    assert {"pytest", "subprocess"} <= set(_imported_modules(Path(__file__)))   # the walk sees imports


def test_lint_imports_contracts_hold():
    """The layers and the Qt contracts of pyproject.toml (import-linter)."""
    import shutil
    from pathlib import Path

    exe = shutil.which("lint-imports")
    if exe is None:
        pytest.skip("import-linter is not installed (it is in the test extra)")
    root = Path(__file__).parent.parent
    out = subprocess.run([exe], capture_output=True, text=True, timeout=300, cwd=root)
    assert out.returncode == 0, out.stdout[-3000:]
    assert "Stages import only the stages below them KEPT" in out.stdout
    assert "Only faceapp.gui imports Qt KEPT" in out.stdout
