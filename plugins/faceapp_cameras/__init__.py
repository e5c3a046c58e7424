"""Built-in cameras: ``opencv`` (a webcam index such as ``0``, a video file or a stream URL, through
``cv2.VideoCapture``), ``images`` (a folder of images, read in natural sort order) and
``openface-csv`` (an OpenFace 2.x CSV replayed as observations, without pixels)."""
from __future__ import annotations

import faceapp
from faceapp.hardware.camera import FrameSourceKind

from .images import accepts_images, open_images
from .opencv import accepts_opencv, open_opencv
from .openface_csv import accepts_csv, open_csv


@faceapp.hookimpl
def faceapp_frame_sources():
    return [
        FrameSourceKind("opencv", "webcam index (0, 1, ...), video file or stream URL, via OpenCV",
                        accepts_opencv, open_opencv, live=True),
        FrameSourceKind("images", "a folder of images (png, jpg, ...), in natural sort order",
                        accepts_images, open_images, live=False),
        FrameSourceKind("openface-csv", "an OpenFace 2.x CSV (FILE.csv or openface:FILE), rows replayed as "
                        "observations at their timestamps", accepts_csv, open_csv, live=False),
    ]
