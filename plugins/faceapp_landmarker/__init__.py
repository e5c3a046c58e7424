"""Built-in extractor ``landmarker``: MediaPipe FaceLandmarker's 52 ARKit blendshapes from a plain
camera, so a webcam drives the head through the same AU route as an iPhone (issue 20).

Works offline with no runtime beside OpenCV: the face mesh and blendshape networks of MediaPipe's
``face_landmarker.task`` are vendored in ``models/`` (Apache-2.0; PROVENANCE.md, SHA256SUMS) and
run by OpenCV's TFLite importer; the face is found by ``dlib68``'s BlazeFace finder.
"""
from __future__ import annotations

import faceapp
from faceapp.features.extractor import ExtractorKind


def _create(**options):
    from .extractor import LandmarkerExtractor

    return LandmarkerExtractor(**options)


def _available():
    from .extractor import available

    return available()


LANDMARKER = ExtractorKind(
    name="landmarker",
    description="MediaPipe face mesh + blendshape networks on a BlazeFace-found face: the 52 ARKit "
                "blendshapes from camera pixels (mirrors through the AU route); no 68 landmarks",
    create=_create,
    available=_available,
    estimates_aus=False,
    feature_file=False,
)


@faceapp.hookimpl
def faceapp_feature_extractors():
    return [LANDMARKER]
