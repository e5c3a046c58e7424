"""Built-in extractor ``openface``: OpenFace 2.x output read into observations, and OpenFace's
``FeatureExtraction`` / ``FaceLandmarkImg`` binaries run when they are installed.

OpenFace is not a Python package; it is a C++ program users build themselves.  Its CSV files can be
used without it (``faceapp extract-file out.csv --extractor openface``); extracting from images or
video needs the binary, found on ``PATH`` or through ``OPENFACE_BIN``.  See
:mod:`faceapp_openface.runner`.
"""
from __future__ import annotations

import faceapp
from faceapp.features.extractor import ExtractorKind


def _create(**options):
    from .runner import OpenFaceExtractor

    return OpenFaceExtractor(**options)


def _available():
    from .runner import available

    return available()


OPENFACE = ExtractorKind(
    name="openface",
    description="OpenFace 2.x: reads its CSV output, or runs FeatureExtraction when installed "
                "(PATH or OPENFACE_BIN)",
    create=_create,
    available=_available,
    estimates_aus=True,
)


@faceapp.hookimpl
def faceapp_feature_extractors():
    return [OPENFACE]
