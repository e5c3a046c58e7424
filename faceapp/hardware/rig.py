"""Resolving what the operator named (head, transport, camera) into live objects.

The CLI and the GUI both go through these functions, so ``--head``, ``--head-file``, ``--port`` and
``--camera`` mean the same everywhere.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from faceapp.hardware.camera import FrameSource
from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, load_head_file
from faceapp.plugins import Registries, registries
from faceapp.hardware.transport import Transport

DEFAULT_HEAD = "simulated"


def resolve_head(name: str | None = None, head_file: str | Path | None = None,
                 reg: Registries | None = None) -> Head:
    """A head from a file (``--head-file``) or from the registry by name."""
    if head_file:
        return load_head_file(head_file)
    reg = reg or registries()
    return reg.heads.get(name or DEFAULT_HEAD)


def open_transport(head: Head, port: str | None = None, kind: str | None = None,
                   reg: Registries | None = None, **options: Any) -> Transport:
    """Open the head's transport (or ``kind`` instead), on ``port`` if given."""
    reg = reg or registries()
    tk = reg.transports.get(kind or head.transport_kind)
    return tk.open(head, port=port, **options)


def camera_kind_for(spec: str, reg: Registries | None = None):
    reg = reg or registries()
    for kind in reg.frame_sources:
        try:
            if kind.accepts(spec):
                return kind
        except Exception:  # noqa: BLE001 - a faulty accepts() must not hide the others
            continue
    if _looks_like_a_path(spec) and not Path(spec).exists():
        raise UserError(f"camera {spec}: no such file or folder (give a video file, an image folder, "
                        "a webcam index or sim)")
    known = ", ".join(f"{k.name} ({k.description})" for k in reg.frame_sources) or "none registered"
    raise UserError(f"no camera kind accepts {spec!r}; known kinds: {known}")


def _looks_like_a_path(spec: str) -> bool:
    """A spec meant as a file or folder: it has a folder separator or a file suffix, and no URL
    scheme (``rtsp://...`` is a stream for OpenCV, not a path)."""
    return "://" not in spec and (("/" in spec or "\\" in spec) or bool(Path(spec).suffix))


def open_camera(spec: str, head: Head | None = None, transport: Transport | None = None,
                reg: Registries | None = None, **options: Any) -> FrameSource:
    """Open a ``--camera`` spec: ``sim``, a webcam index, a video file or an image folder."""
    kind = camera_kind_for(str(spec), reg)
    return kind.open(str(spec), head=head, transport=transport, **options)


def default_camera(head: Head) -> str:
    """The camera a head is filmed with when none is named: its own (``[head] camera``), or ``0``."""
    return str(head.extra.get("camera", "0"))
