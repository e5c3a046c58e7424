"""``images`` camera: a folder of images read one per frame, in natural sort order (``frame2`` before
``frame10``), so a folder of numbered frames or a dataset's ``frames/`` replays in order.

Frames are stamped ``index / fps`` (``fps`` option, default 30), like a video at that rate.
An image that cannot be decoded stops the read with a :class:`UserError` naming the file.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from faceapp.hardware.camera import Frame, FrameSource
from faceapp.util.errors import UserError
from faceapp.util.images import read_image

PREFIX = "images:"
IMAGE_EXTENSIONS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}


def _folder(spec: str) -> Path:
    return Path(spec[len(PREFIX):] if spec.startswith(PREFIX) else spec)


def accepts_images(spec: str) -> bool:
    return spec.startswith(PREFIX) or _folder(spec).is_dir()


def natural_key(name: str) -> list[Any]:
    """Sort key that orders embedded numbers by value: ``a2`` < ``a10``."""
    return [int(part) if part.isdecimal() else part.lower() for part in re.split(r"(\d+)", name)]


def list_images(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS),
                  key=lambda p: natural_key(p.name))


class ImageFolderSource(FrameSource):
    """Each image of a folder once, then ``None``."""

    kind = "images"

    def __init__(self, folder: str | Path, *, fps: float = 30.0, loop: bool = False):
        folder = Path(folder)
        if not folder.is_dir():
            raise UserError(f"camera: image folder {folder} does not exist")
        self.folder = folder
        self.files = list_images(folder)
        if not self.files:
            raise UserError(f"camera: {folder} holds no images ({', '.join(sorted(IMAGE_EXTENSIONS))})")
        self.fps = float(fps)
        self.frame_count = len(self.files)
        self.loop = loop
        self._pos = 0
        self._index = 0

    def read(self) -> Frame | None:
        if self._pos >= len(self.files):
            if not self.loop:
                return None
            self._pos = 0
        path = self.files[self._pos]
        image = read_image(path)  # refused above MAX_IMAGE_PIXELS, before decoding
        if image is None:
            raise UserError(f"camera: cannot read image {path} (damaged or not an image)")
        frame = Frame(image=image, t=self._index / self.fps, index=self._index,
                      meta={"source": str(path), "file": path.name, "position": self._pos,
                            "count": len(self.files)})
        self._pos += 1
        self._index += 1
        return frame

    seekable = True

    def seek(self, position: int) -> None:
        """Step to another picture (wrapping around the folder, as the looping player does)."""
        self._pos = int(position) % len(self.files)

    def describe(self) -> str:
        return f"images {self.folder}"


def open_images(spec: str, head: Any = None, transport: Any = None, **options: Any) -> ImageFolderSource:
    return ImageFolderSource(_folder(spec), **options)
