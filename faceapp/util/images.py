"""Decoding image files with a size limit checked on the header, before any pixel is allocated.

A 389 KB PNG can declare 20,000 x 20,000 pixels; decoding it takes 1.2 GB for the pixels and
several times that in an extractor.  :func:`read_image` reads the width and height from the file's
header (Pillow reads only the header on ``open``) and refuses anything above :data:`MAX_IMAGE_PIXELS`
before OpenCV decodes it.  Only regular files are read: a FIFO named ``x.png`` would block the reader.
"""
from __future__ import annotations

import os
import stat
import warnings
from pathlib import Path

import numpy as np

from faceapp.util.errors import UserError

MAX_IMAGE_PIXELS = 64_000_000
"""Largest image decoded: 64 megapixels (an 8K frame is 33 MP, a 50 MP photo fits; a 4K webcam
frame is 8 MP).  Its BGR pixels take 192 MB."""

try:  # Pillow warns from 89 MP on; we refuse from 64 MP ourselves, with our own message
    from PIL import Image

    warnings.filterwarnings("ignore", category=Image.DecompressionBombWarning)
except ImportError:  # pragma: no cover - Pillow comes with matplotlib, a dependency
    Image = None


class ImageTooLargeError(UserError):
    """An image whose header declares more than :data:`MAX_IMAGE_PIXELS` pixels."""


def image_size(path: str | Path) -> tuple[int, int] | None:
    """``(width, height)`` from the file's header, or None when the header cannot be read (not an
    image, damaged).  Raises :class:`ImageTooLargeError` for a size even Pillow will not open."""
    if Image is None:  # pragma: no cover
        return None
    try:
        with Image.open(path) as im:
            w, h = im.size
            return int(w), int(h)
    except Image.DecompressionBombError:
        raise ImageTooLargeError(f"image {path} is larger than {MAX_IMAGE_PIXELS / 1e6:g} megapixels; "
                                 "refused before decoding") from None
    except Exception:  # noqa: BLE001 - any unreadable header: the caller reports "cannot decode"
        return None


def check_image_size(width: int, height: int, what: str) -> None:
    """Refuse ``width x height`` above :data:`MAX_IMAGE_PIXELS` (also for video frames)."""
    if width * height > MAX_IMAGE_PIXELS:
        raise ImageTooLargeError(f"{what} is {width} x {height} pixels ({width * height / 1e6:.0f} megapixels), "
                                 f"more than the {MAX_IMAGE_PIXELS / 1e6:g} megapixels faceapp decodes; refused")


def read_image(path: str | Path, flags: int | None = None) -> np.ndarray | None:
    """The image at ``path`` decoded by OpenCV (``flags``: ``cv2.IMREAD_COLOR`` by default), or None
    when it cannot be decoded.  Raises :class:`ImageTooLargeError` above the pixel limit,
    :class:`UserError` for a path that is not a regular file, :class:`FileNotFoundError` when it is
    missing."""
    import cv2

    path = Path(path)
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise UserError(f"{path} is not a regular image file (a folder, FIFO or device); not read")
    size = image_size(path)
    if size is None:
        return None  # not an image Pillow can read the header of: nothing safe to decode
    check_image_size(size[0], size[1], f"image {path}")
    return cv2.imread(str(path), cv2.IMREAD_COLOR if flags is None else flags)
