"""Built-in cameras: ``opencv`` (a webcam index such as ``0``, a video file or a stream URL, through
``cv2.VideoCapture``) and ``images`` (a folder of images, read in natural sort order)."""
from __future__ import annotations

import faceapp
from faceapp.hardware.camera import FrameSourceKind

from .images import accepts_images, open_images
from .opencv import accepts_opencv, open_opencv


@faceapp.hookimpl
def faceapp_frame_sources():
    return [
        FrameSourceKind("opencv", "webcam index (0, 1, ...), video file or stream URL, via OpenCV",
                        accepts_opencv, open_opencv, live=True),
        FrameSourceKind("images", "a folder of images (png, jpg, ...), in natural sort order",
                        accepts_images, open_images, live=False),
    ]
