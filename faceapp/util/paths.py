"""Where faceapp keeps user files.

The platform folders come from platformdirs (``~/.config/faceapp`` and ``~/.local/share/faceapp`` on
Linux).  ``FACEAPP_CONFIG_DIR`` and ``FACEAPP_DATA_DIR`` override them, so tests and lab machines
with shared accounts can point faceapp somewhere else without touching the home folder.
"""
from __future__ import annotations

import os
from pathlib import Path

import platformdirs


def config_dir() -> Path:
    """The user's configuration folder (head files live in its ``heads/`` subfolder)."""
    env = os.environ.get("FACEAPP_CONFIG_DIR")
    return Path(env) if env else Path(platformdirs.user_config_dir("faceapp", appauthor=False))


def data_dir() -> Path:
    """The user's data folder (pose libraries, settings)."""
    env = os.environ.get("FACEAPP_DATA_DIR")
    return Path(env) if env else Path(platformdirs.user_data_dir("faceapp", appauthor=False))


def user_heads_dir() -> Path:
    """Head files dropped here are loaded like built-in heads."""
    return config_dir() / "heads"
