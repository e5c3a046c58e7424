"""Built-in extractor ``dlib68``: a face detector (BlazeFace, or dlib's HOG) and dlib's 68-point
predictor with tracking, head pose from a generic 3D face, 3D landmarks, and AU intensities
*estimated* from landmark geometry.

Works offline: ``dlib-bin`` is a prebuilt wheel, ``face_recognition_models`` ships the predictor
file, and the BlazeFace detector models are vendored in ``models/`` (run by OpenCV's own TFLite
importer: no other runtime).  See :mod:`faceapp_dlib.extractor` for the method,
:mod:`faceapp_dlib.tracker` for the detector's use and :mod:`faceapp_dlib.aus` for the geometry
behind each AU estimate.
"""
from __future__ import annotations

import faceapp
from faceapp.features.extractor import ExtractorKind


def _create(**options):
    from .extractor import Dlib68Extractor

    return Dlib68Extractor(**options)


def _available():
    from .extractor import available

    return available()


DLIB68 = ExtractorKind(
    name="dlib68",
    description="BlazeFace face detector (option detector=hog: dlib HOG) + dlib 68-point landmarks "
                "with tracking; pose via solvePnP; AU intensities are an estimate from landmark geometry",
    create=_create,
    available=_available,
    estimates_aus=True,
)


@faceapp.hookimpl
def faceapp_feature_extractors():
    return [DLIB68]
