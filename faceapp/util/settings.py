"""Settings that persist between runs of the operator window (last head, port, camera, layout).

Kept as one small JSON file in :func:`faceapp.util.paths.config_dir` (``gui.json``) and free of Qt, so the
same store can be read by scripts and tested without a display.  Values are plain JSON (window
geometry arrives as base64 text).  A settings file that cannot be read is never overwritten: it is
moved aside to ``gui.json.bad`` on the next save, and the window starts with defaults.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from faceapp.util.errors import UserError
from faceapp.util.paths import config_dir
from faceapp.util.files import atomic_write
from faceapp.util.untrusted import parse_json, read_regular

FORMAT = 1
FILENAME = "gui.json"
MAX_SETTINGS_BYTES = 4 << 20
"""The settings are a few KB; a larger file (or a FIFO, or one nested deeper than
:data:`~faceapp.util.untrusted.MAX_DEPTH`) is not used, and the window starts with defaults."""


def default_path() -> Path:
    return config_dir() / FILENAME


class Settings:
    """A dictionary of JSON values with dotted keys (``"camera.source"``) and atomic saving."""

    def __init__(self, path: Path | None = None):
        self.path = Path(path) if path else default_path()
        self.data: dict[str, Any] = {}
        self.problem: str | None = None
        """Why the file on disk could not be used (shown to the operator), or None."""
        self._load()

    @classmethod
    def blank(cls) -> "Settings":
        """Empty settings in a fresh temporary folder: screenshots and benchmarks neither see nor
        change the operator's own choices."""
        return cls(Path(tempfile.mkdtemp(prefix="faceapp-settings-")) / FILENAME)

    def _load(self) -> None:
        if not self.path.exists():
            return
        try:
            raw = parse_json(read_regular(self.path, MAX_SETTINGS_BYTES, "settings file"), str(self.path))
        except FileNotFoundError:
            return
        except UserError as exc:
            self.problem = f"{self.path}: settings unreadable ({exc}); starting with defaults"
            return
        if not isinstance(raw, dict) or not isinstance(raw.get("settings"), dict):
            self.problem = f"{self.path}: not a faceapp settings file; starting with defaults"
            return
        self.data = raw["settings"]

    def get(self, key: str, default: Any = None) -> Any:
        node: Any = self.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                return default
            node = node[part]
        return node

    def set(self, key: str, value: Any) -> None:
        parts = key.split(".")
        node = self.data
        for part in parts[:-1]:
            child = node.get(part)
            if not isinstance(child, dict):
                child = node[part] = {}
            node = child
        node[parts[-1]] = value

    def save(self) -> None:
        """Write atomically (temporary file, then rename); a corrupt old file is kept as ``.bad``."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.problem and self.path.exists():
            os.replace(self.path, self.path.with_name(self.path.name + ".bad"))
            self.problem = None
        payload = {"format": FORMAT, "settings": self.data}
        with atomic_write(self.path) as fh:
            json.dump(payload, fh, indent=2, sort_keys=True)
