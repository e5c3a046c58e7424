"""The head files in the user's config folder, as a plugin (entry point ``faceapp_user_heads``).

Dropping ``my-head.toml`` into :func:`faceapp.util.paths.user_heads_dir` (``~/.config/faceapp/heads/``
on Linux) adds a head without writing a package.  This module is registered through the ``faceapp``
entry-point group like every other plugin, so the plugin manager itself never reads head files (it
sits below the hardware layer), and ``FACEAPP_DISABLE_PLUGINS=faceapp_user_heads`` switches the
folder off.

A file that does not parse is returned as a :class:`~faceapp.util.errors.PluginFailure` naming the
file, so it is reported while the other files and every package's heads still load.  The hookimpl is
``trylast``: user files contribute after all installed plugins, so a file that reuses a packaged head's
name is the one refused (and reported), never the package's head.
"""
from __future__ import annotations

from pathlib import Path

import faceapp
from faceapp.hardware.head import Head, load_head_file
from faceapp.util.errors import HeadFileError, PluginFailure
from faceapp.util.paths import user_heads_dir


def load_folder(folder: Path) -> list[Head | PluginFailure]:
    """Every ``*.toml`` in ``folder`` (sorted by name) as a head, or as a failure naming the file.

    Only regular files are read, and each within the head-file limits (size, nesting, numbers;
    see :func:`~faceapp.hardware.head.load_head_file`): one FIFO, folder or hostile file in the
    folder is reported and skipped instead of hanging or breaking every command."""
    if not folder.is_dir():
        return []
    out: list[Head | PluginFailure] = []
    for path in sorted(folder.glob("*.toml")):
        try:
            out.append(load_head_file(path))
        except HeadFileError as exc:
            out.append(PluginFailure(path.name, str(path), str(exc)))
    return out


@faceapp.hookimpl(trylast=True)
def faceapp_heads() -> list[Head | PluginFailure]:
    return load_folder(user_heads_dir())
